"""The MuJoCo stepper (plant_sim.stepper.mujoco_sim) behaves like the robot of paper 2 should.

At rest on four wheels each wheel pair carries its static share of the weight (the load the trials compare
touch-down forces against); energy does not grow without torque; the DBC's sign conventions hold (wheel
torque forward, structure torque shears the CoG forward, pitch positive front up); the shear moves the CoG
by the amount of the geometry; the structure motor, inside its torque limit, lifts the front wheels higher
than the step; a step of 1.2 x the wheel radius blocks a wheel that is not lifted (a low one does not); a
push changes the momentum by its impulse; runs are deterministic.

The structure hold used here is a test-side PD on the true shear angle: with no hold, wheel torque shears
the pantograph (its reaction acts on the legs), so the firmware has to hold psi in every mode.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from plant_sim.stepper.model import DEFAULT_BODY, GRAVITY_MPS2, Terrain
from plant_sim.stepper.mujoco_sim import StepperMujoco

DT_S = 0.001
BODY = DEFAULT_BODY
R_M = BODY.wheel_radius_m
FLAT = Terrain(step_height_m=0.0)


def hold_psi(plant: StepperMujoco, psi_ref_rad: float = 0.0) -> float:
    """Structure torque [N m] of a stiff PD on the true shear angle (a stand-in for the firmware's)."""
    s = plant.state()
    return 200.0 * (psi_ref_rad - s.psi_rad) - 20.0 * s.psi_rate_radps


def test_settles_on_four_wheels_with_the_static_wheel_load() -> None:
    plant = StepperMujoco(terrain=FLAT)
    static_n = BODY.static_wheel_load_n
    for _ in range(500):  # 0.5 s more at rest, released, no torque: gear friction holds psi = 0
        plant.step(0.0, 0.0, 0.0, DT_S)
    forces = plant.contact_forces()
    s = plant.state()
    report = f"static wheel load {static_n:.2f} N; front {forces.front_n:.2f} N, rear {forces.rear_n:.2f} N"
    assert forces.front_n == pytest.approx(static_n, rel=0.005), report
    assert forces.rear_n == pytest.approx(static_n, rel=0.005), report
    assert forces.front_n + forces.rear_n == pytest.approx(BODY.total_mass_kg * GRAVITY_MPS2, rel=1e-3)
    assert not forces.body_contact
    assert abs(s.pitch_rad) < 1e-3 and abs(s.psi_rad) < 1e-3
    sink_m = BODY.wheel_radius_m + BODY.leg_length_m - s.z_m
    assert 0.0 < sink_m < 0.002  # the tyres give a little, not more than a couple of millimetres


@pytest.mark.parametrize(
    ("case", "psi0_rad", "v0_mps"),
    [("coasting at 0.5 m/s, then the unheld shear collapses", 0.0, 0.5), ("shear released at 17 deg", 0.3, 0.0)],
)
def test_energy_does_not_grow_without_torque(case: str, psi0_rad: float, v0_mps: float) -> None:
    plant = StepperMujoco(terrain=FLAT, lossless=True)
    plant.reset(psi_rad=psi0_rad, vx_mps=v0_mps)
    e0 = plant.energy_j()
    energies = []
    for _ in range(2000):
        plant.step(0.0, 0.0, 0.0, DT_S)
        energies.append(plant.energy_j())
    growth = max(energies) - e0
    # MuJoCo's energy counts gravity and motion, not what the soft tyre contacts and parallelogram couplings
    # hold as springs while the load shifts; that is the slack (measured: 13 mJ and 10 mJ over 45 J).
    assert growth < 1e-3 * e0, f"{case}: energy grew by {growth * 1e3:.2f} mJ over {e0:.2f} J"
    assert min(energies) < e0 - 1.0  # both cases end with the body on the ground: the contacts dissipated


@pytest.mark.parametrize(("speed_mps", "low", "high"), [(0.05, 1.2, 1.6), (0.1, 1.6, 2.0), (0.3, 3.3, 4.1)])
def test_touch_down_force_grows_with_the_landing_speed(speed_mps: float, low: float, high: float) -> None:
    """The tyre model the trials' touch-down metric sees: the robot lands flat on all four wheels at
    ``speed_mps``; peak wheel force over the static wheel load (measured 1.46, 1.92, 3.81): a soft landing
    within 2 x the static load has to come down slower than about 0.1 m/s. The windows are regression pins
    around those figures (2026-12-24, `pytest tests/integration/test_stepper_mujoco.py`)."""
    plant = StepperMujoco(terrain=FLAT)
    z = plant.model.jnt_dofadr[mujoco.mj_name2id(plant.model, mujoco.mjtObj.mjOBJ_JOINT, "z")]
    plant.data.qvel[z] = -speed_mps  # from the resting contact: the tyres start loaded by the weight
    mujoco.mj_forward(plant.model, plant.data)
    peak_n = 0.0
    for _ in range(300):
        plant.step(0.0, 0.0, hold_psi(plant), DT_S)
        peak_n = max(peak_n, plant.contact_forces().front_n)
    assert low < peak_n / BODY.static_wheel_load_n < high


def test_positive_wheel_torque_drives_forward() -> None:
    for sign in (1.0, -1.0):
        plant = StepperMujoco(terrain=FLAT)
        for _ in range(1000):
            plant.step(sign * 1.0, sign * 1.0, hold_psi(plant), DT_S)
        s = plant.state()
        assert sign * s.x_m > 0.2 and sign * s.vx_mps > 0.3
        assert sign * s.wheel_front_rad > 2.0 and sign * s.wheel_rear_rad > 2.0
        assert not plant.contact_forces().body_contact


def test_a_rolling_wheel_turns_by_its_encoder_angle_plus_the_shear_minus_the_pitch() -> None:
    """Odometry for the firmware: the motor encoders measure the wheel against its leg, and the leg turns
    with the shear and the pitch, so a wheel rolling without slip advances r (phi + psi - theta)."""
    plant = StepperMujoco(terrain=FLAT)
    s0, x0 = plant.state(), plant.axle_position_m("front")[0]
    for k in range(3000):  # drive while the shear ramps to +0.4 rad and back to -0.2 rad
        psi_ref = 0.4 * min(1.0, k / 1000) if k < 1500 else 0.4 - 0.6 * min(1.0, (k - 1500) / 1000)
        plant.step(0.3, 0.3, hold_psi(plant, psi_ref), DT_S)
    s, x = plant.state(), plant.axle_position_m("front")[0]
    encoder_only = R_M * (s.wheel_front_rad - s0.wheel_front_rad)
    rolled = encoder_only + R_M * ((s.psi_rad - s0.psi_rad) - (s.pitch_rad - s0.pitch_rad))
    assert x - x0 > 1.0
    assert rolled == pytest.approx(x - x0, abs=2e-3)
    assert abs(encoder_only - (x - x0)) > 0.02  # the encoder alone is off by r x the shear


def test_wheel_torque_reacts_on_the_legs_and_shears_an_unheld_pantograph() -> None:
    """Why the firmware must hold psi: 2 x 1 N m of forward wheel torque, structure motor off."""
    plant = StepperMujoco(terrain=FLAT)
    for _ in range(300):
        plant.step(1.0, 1.0, 0.0, DT_S)
    assert plant.state().psi_rad < -0.2


@pytest.mark.parametrize("psi_ref_rad", [0.35, -0.35])
def test_structure_motor_shears_and_moves_the_cog_by_the_geometry(psi_ref_rad: float) -> None:
    plant = StepperMujoco(terrain=FLAT)
    for _ in range(1500):
        plant.step(0.0, 0.0, hold_psi(plant, psi_ref_rad), DT_S)
    s = plant.state()
    assert math.copysign(1.0, s.psi_rad) == math.copysign(1.0, psi_ref_rad)  # positive torque: CoG forward
    assert abs(s.psi_rad) > 0.3
    cog_x, _ = plant.cog_m()
    shift_m = cog_x - plant.axle_midpoint_x_m()
    expected_m = BODY.cog_shear_gain_m * math.sin(s.psi_rad)
    assert shift_m == pytest.approx(expected_m, abs=0.5e-3), f"CoG shift {shift_m:.5f} m, geometry {expected_m:.5f} m"
    assert abs(s.pitch_rad) < 2e-3  # the beam stays level on four wheels
    # The beam drops by L (1 - cos psi) over the axles.
    assert s.z_m == pytest.approx(R_M + BODY.leg_length_m * math.cos(s.psi_rad), abs=1e-3)
    forces = plant.contact_forces()
    loaded, unloaded = (forces.front_n, forces.rear_n) if psi_ref_rad > 0 else (forces.rear_n, forces.front_n)
    assert loaded > unloaded > 0.0  # the load moved towards the axle the CoG moved to


def test_structure_torque_lifts_the_front_wheels_higher_than_the_step() -> None:
    """4 -> 2 in principle: -30 N m (the motor's peak, the DBC's limit) shears the CoG behind the rear axle
    and the robot rises on its rear wheels; the front wheel clears 1.2 r + 2 cm before anything else
    touches (no controller catches it here, so it falls over afterwards)."""
    plant = StepperMujoco(terrain=FLAT)
    target_m = 1.2 * R_M + 0.02
    highest_m = 0.0
    for _ in range(1500):
        applied = plant.step(0.0, 0.0, -30.0, DT_S)
        assert abs(applied.struct_nm) <= BODY.struct_motor.peak_torque_nm + 1e-9
        forces = plant.contact_forces()
        if forces.body_contact:
            break
        bottom_m = plant.axle_position_m("front")[1] - R_M
        highest_m = max(highest_m, bottom_m)
        if bottom_m > 0.005:
            assert forces.front_n == 0.0  # (the rear may hop when the shear hits its stop)
    assert highest_m > target_m, f"front wheel rose {highest_m:.3f} m before the body touched"


@pytest.mark.parametrize(
    ("height_m", "passes"),
    [(1.2 * R_M, False), (0.4 * R_M, True)],
)
def test_a_step_higher_than_the_wheel_radius_blocks_a_wheel_that_is_not_lifted(height_m: float, passes: bool) -> None:
    step_x_m = 0.4
    plant = StepperMujoco(terrain=Terrain(step_height_m=height_m, step_x_m=step_x_m))
    pressed = False
    for _ in range(1500):
        plant.step(3.0, 3.0, hold_psi(plant), DT_S)
        pressed |= plant.contact_forces().front_step_n > 10.0
    front_x, front_z = plant.axle_position_m("front")
    assert pressed
    assert not plant.contact_forces().body_contact
    if passes:
        assert front_x > step_x_m + R_M and front_z == pytest.approx(height_m + R_M, abs=2e-3)
    else:
        assert front_x < step_x_m - R_M + 2e-3, f"front axle at {front_x:.4f} m, the face at {step_x_m} m"
        assert front_z == pytest.approx(R_M, abs=2e-3)


def test_a_push_changes_the_momentum_by_its_impulse() -> None:
    plant = StepperMujoco(terrain=FLAT)
    for _ in range(50):
        plant.step(0.0, 0.0, hold_psi(plant), DT_S)
    before = plant.cog_m()[0]
    plant.step(0.0, 0.0, hold_psi(plant), DT_S)
    v_before = (plant.cog_m()[0] - before) / DT_S
    impulse_ns = 5.0
    plant.apply_impulse(impulse_ns, duration_s=0.01)
    for _ in range(10):
        plant.step(0.0, 0.0, hold_psi(plant), DT_S)
    before = plant.cog_m()[0]
    plant.step(0.0, 0.0, hold_psi(plant), DT_S)
    v_after = (plant.cog_m()[0] - before) / DT_S
    # The free-rolling wheels take little horizontal force: the CoG's speed changes by J / M.
    assert BODY.total_mass_kg * (v_after - v_before) == pytest.approx(impulse_ns, rel=0.1)


def _run(plant: StepperMujoco) -> np.ndarray:
    plant.reset(x_m=0.1, psi_rad=-0.1)
    rows = []
    for k in range(500):
        if k == 200:
            plant.apply_impulse(-3.0)
        plant.step(0.8 * math.sin(k * 0.01), 0.5, hold_psi(plant, -0.2), DT_S)
        rows.append(plant.data.qpos.copy())
    return np.array(rows)


def test_runs_are_deterministic() -> None:
    plant = StepperMujoco()
    first = _run(plant)
    assert np.array_equal(_run(plant), first)  # the same plant, reset
    assert np.array_equal(_run(StepperMujoco()), first)  # a fresh one


def test_reset_places_the_robot_and_refuses_an_impossible_shear() -> None:
    plant = StepperMujoco(terrain=FLAT)
    plant.reset(x_m=0.5, psi_rad=0.2)
    assert plant.axle_midpoint_x_m() == pytest.approx(0.5, abs=1e-9)
    assert plant.state().psi_rad == pytest.approx(0.2, abs=1e-3)
    assert plant.time_s == 0.0
    with pytest.raises(ValueError):
        plant.reset(psi_rad=1.2)


def test_step_must_be_whole_physics_steps() -> None:
    plant = StepperMujoco(terrain=FLAT, physics_dt_s=0.0005)
    with pytest.raises(AssertionError):
        plant.step(0.0, 0.0, 0.0, 0.00075)
