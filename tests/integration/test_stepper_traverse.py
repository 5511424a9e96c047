"""The stepper's step traverse (firmware.stepper.core.traverse) against the MuJoCo stepper with the default
step (0.12 m = 1.2 x the wheel radius, face at x = 1 m), in process, through the plant's sensor models
(16-bit encoder counters on both wheel pairs and the shear, gyro with bias, drift and noise).

From rest on four wheels 1 m before the step: approach on four wheels to a 0.14 m stand-off, swing up onto
the rear wheels (firmware.stepper.core.swing_up) while driving towards the step (the front tyre kept clear
of the edge), the last centimetres balancing (DRIVE, 0.22 s), lower the front pair onto the top while
creeping on, detect the touch-down and the height (first two tests). Then (the slow test): the CoG sheared
forward towards 80 % of the weight on the front pair (four wheels astride the edge), the rear tyre rolled up
the face and over its edge while the shear ends, four wheels on top within the requirement's 4 s.

Bounds from the requirements use tests/stepper_requirements.py; the others are regression pins (they hold on
2026-12-24, `pytest tests/integration/test_stepper_traverse.py`). The figures in the comments are the tuning's
(seed 0 unless said); those marked "regression pin" were measured that day, the others may lag the code.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware.stepper.core import attitude as att
from firmware.stepper.core import traverse as tr
from firmware.stepper.core.params import NOMINAL, unwrap_delta
from plant_sim.stepper.model import DEFAULT_TERRAIN
from plant_sim.stepper.mujoco_sim import StepperMujoco
from tests import stepper_requirements as req
from tests.integration.stepper_balance_rig import DT_S, GYRO, STRUCT_ENCODER, WHEEL_ENCODER, absolute_shear_rad

STEP_H_M = DEFAULT_TERRAIN.step_height_m
TARGET_PITCH_RAD = math.asin(0.14 / NOMINAL.wheelbase_m)  # front tyre 0.14 m up, 2 cm over the step


class TraverseRig:
    """Physics with the step, sensors, attitude and the traverse, from rest on four wheels at x = 0."""

    def __init__(self, seed: int = 0, bias_error_radps: float = 0.0005) -> None:
        self.plant = StepperMujoco(terrain=DEFAULT_TERRAIN)
        self.plant.reset()
        self.rng = np.random.default_rng(seed)
        self.gyro_bias = GYRO.bias_radps
        self.attitude = att.initial_attitude(self.plant.state().pitch_rad, self.gyro_bias + bias_error_radps)
        self.att_params = att.AttitudeParams()
        rear_x = self.plant.axle_position_m("rear")[0]
        self.params = tr.traverse_params(DEFAULT_TERRAIN.step_x_m - rear_x, TARGET_PITCH_RAD)
        self.state = tr.initial_traverse()
        self.counts = self.start_counts = self._counts()
        self.angles = (0.0, 0.0, 0.0)
        self.four_wheels = True
        self.reference_pitch_rad = 0.0
        self.log: list[tuple[float, ...]] = []

    def _counts(self) -> tuple[int, int, int]:
        s = self.plant.state()
        return (
            WHEEL_ENCODER.counts(s.wheel_rear_rad),
            WHEEL_ENCODER.counts(s.wheel_front_rad),
            STRUCT_ENCODER.counts(s.psi_rad),
        )

    def tick(self) -> tr.TraversePhase:
        plant = self.plant
        gyro, _ = GYRO.measure(plant.state().pitch_rate_radps, self.gyro_bias, self.rng)
        self.gyro_bias = GYRO.next_bias(self.gyro_bias, DT_S, self.rng)
        counts = self._counts()
        deltas = [unwrap_delta(c, last) for c, last in zip(counts, self.counts, strict=True)]
        self.counts = counts
        self.angles = (
            self.angles[0] + deltas[0] * NOMINAL.wheel_rad_per_count,
            self.angles[1] + deltas[1] * NOMINAL.wheel_rad_per_count,
            self.angles[2] + deltas[2] * NOMINAL.struct_rad_per_count,
        )
        self.attitude = att.attitude_step(
            self.attitude,
            att.AttitudeInputs(gyro, self.four_wheels, False, self.reference_pitch_rad),
            self.att_params,
            DT_S,
        )
        psi_abs = self.angles[2] + absolute_shear_rad(self.start_counts[2])
        inputs = tr.TraverseInputs(
            self.attitude.pitch_rad, gyro - self.attitude.bias_radps, self.angles[0], self.angles[1], psi_abs
        )
        self.state, out = tr.traverse_step(self.state, inputs, self.params, DT_S)
        self.four_wheels = out.four_wheels_expected
        self.reference_pitch_rad = out.reference_pitch_rad
        plant.step(out.front_nm, out.rear_nm, out.struct_nm, DT_S)
        f = plant.contact_forces()
        s = plant.state()
        self.log.append(
            (
                out.phase.value,
                s.pitch_rad,
                s.psi_rad,
                plant.axle_position_m("rear")[0],
                plant.axle_position_m("front")[0],
                f.front_floor_n,
                f.front_step_n,
                f.rear_floor_n,
                f.rear_step_n,
                float(f.body_contact),
                out.front_nm,
                out.rear_nm,
                out.struct_nm,
                self.attitude.pitch_rad,
            )
        )
        return out.phase


(PHASE, PITCH, PSI, REAR_X, FRONT_X, FF_N, FS_N, RF_N, RS_N, BODY, TAU_F, TAU_R, TAU_S, PITCH_EST) = range(14)


def run_to_touch_down(seed: int = 0, bias_error_radps: float = 0.0005) -> tuple[TraverseRig, np.ndarray]:
    """From rest on four wheels at x = 0 until 0.2 s after the detected touch-down (at most 20 s)."""
    rig = TraverseRig(seed=seed, bias_error_radps=bias_error_radps)
    while rig.state.touch_tick < 0:
        rig.tick()
        assert len(rig.log) < 20000, f"no touch-down within 20 s (phase {rig.state.phase})"
    for _ in range(200):
        rig.tick()
    return rig, np.array(rig.log)


def test_approaches_swings_up_drives_over_the_step_and_lands_the_front_wheels_softly_on_top() -> None:
    rig, log = run_to_touch_down()
    state, static_n = rig.state, NOMINAL.static_wheel_load_n
    phases = log[:, PHASE].astype(int)
    first = {p: int(np.argmax(phases == p.value)) for p in tr.TraversePhase}
    assert first[tr.TraversePhase.APPROACH] == 0
    assert 0 < first[tr.TraversePhase.SWING_UP] < first[tr.TraversePhase.LAND]  # DRIVE may be skipped
    assert np.all(np.diff(phases) >= 0)  # the phases in order, none skipped back
    assert log[:, BODY].max() == 0.0  # no body contact with floor or step, all along
    assert np.degrees(np.abs(log[:, PITCH])).max() < 36.0  # never tipped: 32.6 deg, the rise braking

    # (1) Approach on four wheels to the stand-off: front tyre 0.14 m short of the face, both pairs down.
    approach = log[: first[tr.TraversePhase.SWING_UP]]
    assert approach[:, FF_N].min() > 0.0 and approach[:, RF_N].min() > 0.0
    standoff = DEFAULT_TERRAIN.step_x_m - 0.30 - 0.10 - rig.params.standoff_gap_m
    assert abs(approach[-1, REAR_X] - standoff) < 0.025  # 2 cm tolerance
    # (2) + (3) Swing-up and drive: the front pair never touches the step's face or top before landing, and
    # its tyre stays 1 cm clear of the step's edge (the distance from the tyre's circle to the edge). A
    # regression pin, 2026-12-24 (`pytest tests/integration/test_stepper_traverse.py`): 25.1 mm; the rise drives
    # towards the step, its clearance law keeps 4 cm for the mission's +-2 cm of face and the lag; 7.5 mm in
    # vsbot stepper-trials' run 0, the face 1.8 cm nearer.
    before = slice(0, first[tr.TraversePhase.LAND])
    assert log[before, FS_N].max() == 0.0
    dx = log[before, FRONT_X] - DEFAULT_TERRAIN.step_x_m
    dz = NOMINAL.wheel_radius_m + NOMINAL.wheelbase_m * np.sin(log[before, PITCH]) - STEP_H_M
    clearance = np.where(dx < 0.0, np.where(dz > 0.0, np.hypot(dx, dz), -dx), dz) - NOMINAL.wheel_radius_m
    assert clearance.min() > 0.01
    lifted = first[tr.TraversePhase.SWING_UP] + int(np.argmax(log[first[tr.TraversePhase.SWING_UP] :, FF_N] == 0.0))
    assert log[lifted + 100 : first[tr.TraversePhase.LAND], FF_N].max() == 0.0
    land = log[first[tr.TraversePhase.LAND]]
    assert land[FRONT_X] > DEFAULT_TERRAIN.step_x_m + 0.04  # the front axle over the top (pin: 7.0 cm) ...
    # ... and more at the touch (7.2 cm; 8.7 cm before the 0.14 m stand-off and the 1.5 s RISE)
    assert log[rig.state.touch_tick - 1, FRONT_X] > DEFAULT_TERRAIN.step_x_m + 0.06
    assert land[REAR_X] < DEFAULT_TERRAIN.step_x_m - NOMINAL.wheel_radius_m  # the rear tyre short of it

    # (4) Soft landing on top, detected from gyro and structure encoder, the height from the pitch.
    touch = state.touch_tick - 1  # log row of the detecting tick
    on_step = log[first[tr.TraversePhase.LAND] : touch + 1, FS_N]
    assert on_step.max() > 0.0 and log[touch - 50 : touch + 1, FS_N].max() > 0.0  # it touched just before
    assert log[first[tr.TraversePhase.LAND] : touch + 1, FF_N].max() == 0.0  # on top, not on the floor
    ratio = log[first[tr.TraversePhase.LAND] : touch + 1, FS_N].max() / static_n
    # The requirement; LAND's pre-shift makes the fall onto the step, braked by the rear wheel, the largest
    # part of it (1.48 in seed 0).
    assert ratio < req.MAX_TOUCHDOWN_RATIO
    # The height from the structure encoder (the balance pitch of the measured shear at the pre-shift's start
    # plus the gyro's pitch change since): -1.2 mm (seed 0; +2.4 mm from the shear at the touch, no pre-shift).
    # The gyro's integrated pitch drifts: -0.7 mm here, more in other seeds.
    assert abs(state.height_m - STEP_H_M) < 0.004
    assert abs(state.gyro_height_m - STEP_H_M) < 0.010
    # Time from the first lift (the swing-up's hand-over) to the detected touch-down: 2.15 s (seed 0; RISE
    # 1.5 s driving from the 0.14 m stand-off, DRIVE 0.17 s, LAND 0.48 s with its fast first part and the
    # pre-shift; 2.23 s with the 1.6 s RISE from 0.18 m; 2.38 s without the pre-shift; 2.81 s with LAND slow
    # all the way, 5.19 s with DRIVE after a 2 s rise on the spot). The paper's 4 s are for the whole step.
    lift_to_touch_s = (state.touch_tick - state.lift_tick) * DT_S
    assert 2.0 < lift_to_touch_s < 2.8


def test_touch_down_stays_soft_in_another_seed_with_the_bias_error_of_the_other_sign() -> None:
    rig, log = run_to_touch_down(seed=2, bias_error_radps=-0.0005)
    phases = log[:, PHASE].astype(int)
    land = int(np.argmax(phases == tr.TraversePhase.LAND.value))
    assert log[:, BODY].max() == 0.0 and log[:land, FS_N].max() == 0.0
    assert log[land:, FS_N].max() / NOMINAL.static_wheel_load_n < req.MAX_TOUCHDOWN_RATIO  # the requirement
    # Regression pin, 2026-12-24 (`pytest tests/integration/test_stepper_traverse.py`): -1.5 mm, within the
    # requirement's 5 mm.
    assert abs(rig.state.height_m - STEP_H_M) < 0.004


def all_four_on_top(log: np.ndarray) -> np.ndarray:
    """Per log row: both pairs on the step's top (the rear axle past the face), none on the floor."""
    on_step = (log[:, FS_N] > 0.0) & (log[:, RS_N] > 0.0)
    return on_step & (log[:, FF_N] == 0.0) & (log[:, RF_N] == 0.0) & (log[:, REAR_X] > DEFAULT_TERRAIN.step_x_m)


def run_over_the_step(seed: int = 0, bias_error_radps: float = 0.0005) -> tuple[TraverseRig, np.ndarray]:
    """From rest on four wheels at x = 0 until 1 s after it holds still on top (at most 30 s)."""
    rig = TraverseRig(seed=seed, bias_error_radps=bias_error_radps)
    while not rig.state.on_top_held:
        rig.tick()
        assert len(rig.log) < 30000, f"not over the step within 30 s (phase {rig.state.phase})"
    for _ in range(1000):
        rig.tick()
    return rig, np.array(rig.log)


@pytest.mark.slow
def test_the_whole_step_front_landed_cog_sheared_forward_rear_climbs_the_face_and_all_four_end_on_top() -> None:
    rig, log = run_over_the_step()
    state, static_n = rig.state, NOMINAL.static_wheel_load_n
    phases = log[:, PHASE].astype(int)
    assert np.all(np.diff(phases) >= 0) and phases[-1] == tr.TraversePhase.ON_TOP.value
    first = {p: int(np.argmax(phases == p.value)) for p in tr.TraversePhase}
    assert log[:, BODY].max() == 0.0  # no body contact with floor or step, all along
    assert np.degrees(log[:, PITCH].max()) < 36.0  # never tipped (a regression pin: 32.6 deg, at the rise's end)

    # 2 -> 4 astride the edge (0.49 s, then the climb drives while the shear finishes its ramp, shortened by
    # LAND's pre-shift): the nose lifts a little while the shear moves the CoG forward (measured 0.19 deg) and
    # the front pair stays ~1 mm up, touching softly (its force peaks at 1.07 x the static wheel load).
    touch = state.touch_tick - 1
    handover = log[touch : first[tr.TraversePhase.CLIMB]]
    assert np.degrees(handover[:, PITCH].max() - log[touch, PITCH]) < 1.0
    assert handover[:, FS_N].max() / static_n < 1.5
    # The climb drives from 1.15 s before the ramp's end (0.49 s after the touch), the front still ~1 mm up;
    # it re-lands 0.16 s into the climb (above 0.5 x), and is down when the rear tyre meets the face (0.58 s
    # into it: >= 1.38 x over the 50 ms before); the rear on the floor until then, >= 1.11 x 0.2-0.4 s into the
    # climb. (Before the faster climb: four wheels down 0.2-0.4 s into it, >= 0.56 x front, >= 0.76 x rear.)
    climb0 = first[tr.TraversePhase.CLIMB]
    face = climb0 + int(np.argmax(log[climb0:, RS_N] > 0.0))  # the rear tyre meets the face
    assert log[face - 50 : face, FS_N].min() > 0.5 * static_n
    assert log[climb0 + 200 : climb0 + 400, RF_N].min() > 0.6 * static_n
    assert log[climb0:face, FF_N].max() == 0.0

    # The climb (1.28 s; 1.91 s before the faster climb: 0.3 m/s towards the face until 2 cm from the
    # mission's, 0.25 m/s into it, 0.3 m/s up the face and 0.22 m/s onto the top): the rear tyre lands ~10 cm
    # from the face and meets it 0.58 s into the climb, rolls up the face and over its edge; its contact with
    # the step (face, edge, top) peaks at 2.22 x the static wheel load as it meets the face at ~0.3 m/s (1.28
    # x before, at ~0.15 m/s; not a landing by vsbot stepper-trials' measure: the rear pair's force never goes
    # to zero, floor then face), 1.05 x once its axle is over the edge (its landing on top); the front pair,
    # carrying ~80 % of the weight and pushing (and re-landing), at 2.45 x (2.11 x before).
    climb = log[first[tr.TraversePhase.CLIMB] :]
    assert climb[:, RS_N].max() / static_n < 2.5
    assert climb[:, FS_N].max() / static_n < 2.7
    over_the_edge = log[:, REAR_X] > DEFAULT_TERRAIN.step_x_m - 0.005
    assert log[over_the_edge, RS_N].max() / static_n < 1.5

    # All four on top: 3.87 s after the first lift (seed 0; 4.75 s before the faster climb and the 1.5 s RISE,
    # 4.94 s before LAND's pre-shift; 5.62 s with LAND slow all the way, the rear landing 9 cm from the face
    # and the 2 s hand-over ramp; 8.13 s with DRIVE after the rise). The requirement, here without its tolerance.
    on_top = all_four_on_top(log)
    assert on_top[-1000:].all()
    lift_to_top_s = (int(np.argmax(on_top)) + 1 - state.lift_tick) * DT_S
    assert lift_to_top_s < req.TRAVERSE_TIME_S
    end = log[-500:]
    assert end[:, FS_N].min() > 0.6 * static_n and end[:, RS_N].min() > 0.6 * static_n  # 66 N / 66 N
    assert np.abs(np.degrees(end[:, PITCH])).max() < 0.5 and np.ptp(end[:, REAR_X]) < 0.002
    # Regression pin, 2026-12-24 (`pytest tests/integration/test_stepper_traverse.py`): -2.1 mm, within the
    # requirement's 5 mm.
    assert abs(state.height_m - STEP_H_M) < 0.004
