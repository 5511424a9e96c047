"""The stepper's parameters, geometry and MJCF (plant_sim.stepper.model).

The geometry checks are what the issue asks of the design: the centre of gravity can be sheared beyond
either axle, a step of 1.2 x the wheel radius is passable (the balance angles it needs lie inside the shear
range), and the compiled MuJoCo model has the stated masses and puts its CoG where the formula says.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from plant_sim.stepper.model import (
    ACTUATORS,
    DEFAULT_BODY,
    DEFAULT_TERRAIN,
    MotorLimits,
    StepperBody,
    Terrain,
    balance_structure_angle_rad,
    cog_in_axle_frame_m,
    front_lift_pitch_rad,
    max_step_height_m,
    rear_lift_structure_angle_rad,
    stepper_mjcf,
)

BODY = DEFAULT_BODY
CLEARANCE_M = 0.02  # under a wheel passing over the step's edge


def _model(body: StepperBody = BODY, terrain: Terrain = DEFAULT_TERRAIN) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(stepper_mjcf(body, terrain))


def test_mjcf_compiles_with_the_stated_masses_and_actuators() -> None:
    model = _model()
    assert float(np.sum(model.body_mass)) == pytest.approx(BODY.total_mass_kg, rel=1e-12)
    assert 10.0 <= BODY.total_mass_kg <= 20.0
    assert [model.actuator(i).name for i in range(model.nu)] == list(ACTUATORS)
    # Planar root (x, z, pitch), two legs, the lower link, two wheels.
    assert model.nq == model.nv == 8
    assert model.neq == 3


@pytest.mark.parametrize("scale", [0.9, 1.1])
def test_mass_scaling_scales_every_mass(scale: float) -> None:
    model = _model(BODY.scaled(scale))
    assert float(np.sum(model.body_mass)) == pytest.approx(scale * BODY.total_mass_kg, rel=1e-12)
    # Same geometry and same mass ratios: the CoG does not move.
    assert cog_in_axle_frame_m(BODY.scaled(scale), 0.4) == pytest.approx(cog_in_axle_frame_m(BODY, 0.4))


def test_no_step_means_no_step_geom() -> None:
    flat = _model(terrain=Terrain(step_height_m=0.0))
    assert mujoco.mj_name2id(flat, mujoco.mjtObj.mjOBJ_GEOM, "step") == -1
    assert mujoco.mj_name2id(_model(), mujoco.mjtObj.mjOBJ_GEOM, "step") >= 0


@pytest.mark.parametrize(
    "terrain",
    [Terrain(step_height_m=-0.1), Terrain(step_height_m=math.nan), Terrain(step_depth_m=0.0), Terrain(friction=0.0)],
)
def test_bad_terrain_is_refused(terrain: Terrain) -> None:
    with pytest.raises(ValueError):
        stepper_mjcf(BODY, terrain)


def test_bad_body_is_refused() -> None:
    with pytest.raises(ValueError):
        StepperBody(wheel_radius_m=-0.1)
    with pytest.raises(ValueError):
        StepperBody(wheelbase_m=0.15)  # the wheels would overlap
    with pytest.raises(ValueError):
        BODY.scaled(math.nan)


def test_the_default_step_is_1_2_wheel_radii() -> None:
    assert DEFAULT_TERRAIN.step_height_m == pytest.approx(1.2 * BODY.wheel_radius_m)


def test_static_wheel_load_is_half_the_weight() -> None:
    assert BODY.static_wheel_load_n == pytest.approx(BODY.total_mass_kg * 9.81 / 2.0)
    assert cog_in_axle_frame_m(BODY, 0.0)[0] == 0.0  # symmetric: the CoG over the axles' middle


def test_the_cog_can_be_sheared_beyond_either_axle() -> None:
    half = BODY.wheelbase_m / 2.0
    limit = BODY.struct_range_rad - BODY.struct_limit_switch_rad
    ahead, _ = cog_in_axle_frame_m(BODY, limit)
    behind, _ = cog_in_axle_frame_m(BODY, -limit)
    assert ahead > half + 0.02 and behind < -half - 0.02  # 2 cm beyond, before the limit switch


def test_a_step_of_1_2_wheel_radii_is_passable_by_the_geometry() -> None:
    height = 1.2 * BODY.wheel_radius_m
    margin = BODY.struct_range_rad - BODY.struct_limit_switch_rad
    # Lift the front: balanced on the rear wheels with the front wheel's bottom above the step plus clearance.
    pitch = front_lift_pitch_rad(BODY, height + CLEARANCE_M)
    psi_front_up = balance_structure_angle_rad(BODY, pitch, "rear")
    assert -margin < psi_front_up < margin
    # Lift the rear: balanced on the front wheels (on top) with the rear wheel above the top.
    psi_rear_up = rear_lift_structure_angle_rad(BODY, CLEARANCE_M)
    assert -margin < psi_rear_up < margin
    assert max_step_height_m(BODY, CLEARANCE_M) > height + 0.05  # margin to spare for controller overshoot


def test_balance_angle_puts_the_cog_over_the_axle() -> None:
    for on, sign in (("rear", 1.0), ("front", -1.0)):
        for pitch in (-0.2, 0.0, 0.3, 0.45):
            psi = balance_structure_angle_rad(BODY, pitch, on)
            if math.isnan(psi):
                continue
            x, z = cog_in_axle_frame_m(BODY, psi)
            offset = (x + sign * BODY.wheelbase_m / 2.0) * math.cos(pitch) - z * math.sin(pitch)
            assert abs(offset) < 1e-9
    assert math.isnan(balance_structure_angle_rad(BODY, 1.3, "rear"))  # 75 deg nose-up: out of reach


@pytest.mark.parametrize("psi", [-0.9, -0.4, 0.0, 0.3, 0.9])
def test_compiled_cog_matches_the_formula(psi: float) -> None:
    """The MJCF's masses, CoGs and couplings give the CoG of cog_in_axle_frame_m (level beam)."""
    model = _model()
    data = mujoco.MjData(model)

    def qadr(name: str) -> int:
        return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)])

    data.qpos[qadr("leg_rear")] = data.qpos[qadr("leg_front")] = psi
    data.qpos[qadr("link")] = -psi
    mujoco.mj_forward(model, data)
    beam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "beam")
    wheels = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"wheel_{w}") for w in ("front", "rear")]
    axle_mid = 0.5 * (data.xpos[wheels[0]] + data.xpos[wheels[1]])
    x, z = cog_in_axle_frame_m(BODY, psi)
    com = data.subtree_com[beam]
    assert com[0] - axle_mid[0] == pytest.approx(x, abs=1e-12)
    assert com[2] - axle_mid[2] == pytest.approx(z, abs=1e-12)
    # Parallelogram: the axle line stays parallel to the beam and B long.
    assert data.xpos[wheels[0]][2] == pytest.approx(data.xpos[wheels[1]][2], abs=1e-12)
    assert data.xpos[wheels[0]][0] - data.xpos[wheels[1]][0] == pytest.approx(BODY.wheelbase_m, abs=1e-12)


MOTOR = MotorLimits(peak_torque_nm=15.0, no_load_speed_radps=30.0)


def test_motor_limits_peak_and_back_emf() -> None:
    assert MOTOR.limit(20.0, 0.0) == 15.0 and MOTOR.limit(-20.0, 0.0) == -15.0
    assert MOTOR.limit(20.0, 15.0) == pytest.approx(7.5)  # half the no-load speed: half the torque
    assert MOTOR.limit(-20.0, 15.0) == -15.0  # braking: the current limit only
    assert MOTOR.limit(5.0, 30.0) == 0.0  # at no-load speed nothing is left to drive with
    assert MOTOR.limit(5.0, 36.0) == pytest.approx(-3.0)  # beyond it full forward voltage brakes


@given(
    torque=st.floats(-100.0, 100.0, allow_nan=False),
    speed=st.floats(-60.0, 60.0, allow_nan=False),
)
def test_motor_limits_stay_inside_the_peak_and_the_back_emf_line(torque: float, speed: float) -> None:
    applied = MOTOR.limit(torque, speed)
    assert abs(applied) <= MOTOR.peak_torque_nm
    # Power into the motion is bounded by the back-EMF line.
    assert applied * speed <= max(0.0, MOTOR.peak_torque_nm * (1.0 - abs(speed) / 30.0)) * abs(speed) + 1e-9
