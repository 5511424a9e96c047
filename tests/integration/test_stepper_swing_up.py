"""The stepper's 4 -> 2 swing-up onto the rear wheels (firmware.stepper.core.swing_up) against the MuJoCo
stepper, in process, through the plant's sensor models (the rig of stepper_balance_rig: 16-bit encoder
counters, gyro with bias, drift and noise, attitude with the bias known to 0.5 mrad/s).

From rest on four wheels at psi = 0: the structure motor shears the CoG back towards the rear axle in
2.5 s (the rear wheel motor holding its axle); at the shear whose balance pitch is 2.5 deg the balancer
takes over, lifts the front (its nose-up torque) and, with the shear reference on a 3 s minimum-jerk ramp
to the target shear, raises the robot with its equilibrium to the pitch that lifts the front wheel 0.14 m
(27.8 deg), then holds it. Measured (seed 0): hand-over at tick 2500 (psi -0.704 rad, front load 2.5 N),
front free from tick 2501 on; pitch 3.1 deg at 2750, 15.5 at 4000, 26.8 at 4750, 29.2 peak at ~5250 (1.4 deg
over: the balancer's position loop), 27.84 deg after the 3 s hold; peak torques 8.4 N m (wheel, at the
hand-over) and 27.3 N m (structure, gravity + wheel reaction, at the hand-over); no body contact. Seeds 1-3
(and a bias error of the other sign) alike: peak 29.2 deg, 27.7-27.8 deg at the end.

The bounds below are regression pins around these figures, not requirements (2026-12-24,
`pytest tests/integration/test_stepper_swing_up.py`).
"""

from __future__ import annotations

import math

import numpy as np

from firmware.stepper.core import attitude as att
from firmware.stepper.core import swing_up as su
from firmware.stepper.core.params import NOMINAL, unwrap_delta
from plant_sim.stepper.mujoco_sim import StepperMujoco
from tests.integration.stepper_balance_rig import (
    DT_S,
    FLAT,
    GYRO,
    STRUCT_ENCODER,
    WHEEL_ENCODER,
    absolute_shear_rad,
)

FRONT_LIFT_M = 0.14
TARGET_PITCH_RAD = math.asin(FRONT_LIFT_M / NOMINAL.wheelbase_m)  # 27.8 deg


class SwingUpRig:
    """Physics, sensors and the swing-up (then balancer) on the rear wheels, from rest on four wheels."""

    def __init__(self, seed: int = 0, bias_error_radps: float = 0.0005) -> None:
        self.plant = StepperMujoco(terrain=FLAT)
        self.plant.reset()
        self.rng = np.random.default_rng(seed)
        self.gyro_bias = GYRO.bias_radps
        self.attitude = att.initial_attitude(self.plant.state().pitch_rad, self.gyro_bias + bias_error_radps)
        self.att_params = att.AttitudeParams()
        self.params = su.swing_up_params("rear", TARGET_PITCH_RAD)
        self.state = su.initial_swing_up()
        self.counts = self.start_counts = self._counts()
        self.angles = (0.0, 0.0)
        self.log: list[tuple[float, ...]] = []

    def _counts(self) -> tuple[int, int]:
        s = self.plant.state()
        return WHEEL_ENCODER.counts(s.wheel_rear_rad), STRUCT_ENCODER.counts(s.psi_rad)

    def tick(self) -> su.SwingUpPhase:
        plant = self.plant
        gyro, _ = GYRO.measure(plant.state().pitch_rate_radps, self.gyro_bias, self.rng)
        self.gyro_bias = GYRO.next_bias(self.gyro_bias, DT_S, self.rng)
        counts = self._counts()
        d_wheel, d_psi = (unwrap_delta(c, last) for c, last in zip(counts, self.counts, strict=True))
        self.counts = counts
        self.angles = (
            self.angles[0] + d_wheel * NOMINAL.wheel_rad_per_count,
            self.angles[1] + d_psi * NOMINAL.struct_rad_per_count,
        )
        self.attitude = att.attitude_step(self.attitude, att.AttitudeInputs(gyro, False, False), self.att_params, DT_S)
        psi_abs = self.angles[1] + absolute_shear_rad(self.start_counts[1])
        inputs = su.SwingUpInputs(self.attitude.pitch_rad, gyro - self.attitude.bias_radps, self.angles[0], psi_abs)
        self.state, out = su.swing_up_step(self.state, inputs, self.params, DT_S)
        plant.step(out.front_nm, out.rear_nm, out.struct_nm, DT_S)
        forces = plant.contact_forces()
        s = plant.state()
        lift = plant.axle_position_m("front")[1] - plant.axle_position_m("rear")[1]
        self.log.append(
            (
                out.phase.value,
                s.pitch_rad,
                s.psi_rad,
                out.rear_nm + out.front_nm,
                out.struct_nm,
                float(forces.body_contact),
                forces.front_n,
                lift,
                float(out.wheel_saturated),
            )
        )
        return out.phase


PHASE, PITCH, PSI, TAU_WHEEL, TAU_STRUCT, BODY, FRONT_N, LIFT, SAT = range(9)


def test_swings_up_from_four_wheels_onto_the_rear_wheels_and_holds_3_s() -> None:
    rig = SwingUpRig()
    ticks = 0
    while rig.tick() is not su.SwingUpPhase.BALANCED:
        ticks += 1
        assert ticks < 8000, "not balanced within 8 s"
    for _ in range(3000):
        assert rig.tick() is su.SwingUpPhase.BALANCED
    log = np.array(rig.log)
    handover = int(np.argmax(log[:, PHASE] >= su.SwingUpPhase.RISE.value))
    balanced = int(np.argmax(log[:, PHASE] >= su.SwingUpPhase.BALANCED.value))
    assert 2000 < handover < 3000  # the 2.5 s shear
    assert log[:handover, FRONT_N].min() > 0.0  # four wheels down until the hand-over ...
    assert log[handover + 50 :, FRONT_N].max() == 0.0  # ... and the front up for good right after it
    assert log[:, BODY].max() == 0.0  # no body contact
    assert np.abs(log[:, TAU_WHEEL]).max() < 10.0  # wheel motor within its 15 N m, with reserve
    assert np.abs(log[:, TAU_STRUCT]).max() < 29.0  # structure motor below its 30 N m limit
    assert log[:, SAT].max() == 0.0
    # Rising with the equilibrium: at most 2 deg past the target, never tipping.
    assert np.degrees(log[:, PITCH].max() - TARGET_PITCH_RAD) < 2.0
    hold = log[balanced:]
    assert np.degrees(np.abs(hold[:, PITCH] - TARGET_PITCH_RAD)).max() < 1.5
    assert (
        np.degrees(np.abs(hold[-1000:, PITCH] - TARGET_PITCH_RAD)).max() < 0.5
    )  # settled (0.31 deg at the start of the last second)
    assert np.abs(hold[-1000:, LIFT] - FRONT_LIFT_M).max() < 0.005  # the front wheel 0.14 m up
    assert np.abs(hold[:, PSI] - rig.params.psi_target_rad).max() < 0.005
