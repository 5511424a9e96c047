"""The MuJoCo wmr (plant_sim.wmr.mujoco_sim) against the analytic plant (plant_sim.wmr.physics).

Acceptance: the same 10 s torque profile (accelerate, cruise, left turn, right turn, brake) from the same
state at rest, MuJoCo at its own physics step, the analytic plant by RK4 at 1 ms, torques held over each
1 ms control step: point C stays within 5 cm and the heading within 3 degrees of each other at every
step. Also: the MJCF carries the robot's mass, only the wheels touch the ground, runs are deterministic.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from plant_sim.wmr.mujoco_sim import ROD_MASS_KG, WmrMujocoPlant, wmr_mjcf
from plant_sim.wmr.physics import WmrBody, WmrState, rk4_step

CONTROL_DT_S = 0.001
RUN_S = 10.0
MAX_POSITION_ERROR_M = 0.05
MAX_HEADING_ERROR_RAD = math.radians(3.0)

# (until [s], tau_R [N m], tau_L [N m])
PROFILE = (
    (2.0, 0.2, 0.2),  # accelerate (the CoG left of C makes equal torques turn the robot left)
    (3.0, 0.0, 0.0),  # coast: no friction in Table 1's robot
    (4.0, 0.15, -0.05),  # left turn in
    (6.0, -0.05, 0.15),  # left turn out, right turn in
    (7.0, 0.15, -0.05),  # right turn out
    (8.0, 0.0, 0.0),  # straight
    (RUN_S, -0.25, -0.25),  # brake
)


def torques_nm(t_s: float) -> tuple[float, float]:
    for until_s, tau_r, tau_l in PROFILE:
        if t_s < until_s:
            return tau_r, tau_l
    return 0.0, 0.0


def test_mjcf_loads_with_the_robots_mass() -> None:
    body = WmrBody()
    model = mujoco.MjModel.from_xml_string(wmr_mjcf(body))
    expected_kg = body.mass_kg + 2.0 * body.wheel_mass_kg + body.caster_mass_kg + ROD_MASS_KG
    assert ROD_MASS_KG / body.caster_mass_kg <= 1e-3  # the massless rod of the derivation, nearly
    assert float(np.sum(model.body_mass)) == pytest.approx(expected_kg, rel=1e-12)
    assert model.nu == 2
    assert [model.actuator(i).name for i in range(model.nu)] == ["tau_r", "tau_l"]


def test_mujoco_plant_follows_the_analytic_plant() -> None:
    body = WmrBody()
    plant = WmrMujocoPlant(body)
    start = WmrState()  # at rest, caster trailing (beta = pi)
    plant.reset(start)
    analytic = start
    steps = round(RUN_S / CONTROL_DT_S)
    max_position_m = max_heading_rad = 0.0
    speeds, yaw_rates = [], []
    for k in range(steps):
        tau_r, tau_l = torques_nm(k * CONTROL_DT_S)
        analytic = rk4_step(analytic, tau_r, tau_l, CONTROL_DT_S, body)
        plant.step(tau_r, tau_l, CONTROL_DT_S)
        sim = plant.state()
        max_position_m = max(max_position_m, math.hypot(sim.x_m - analytic.x_m, sim.y_m - analytic.y_m))
        max_heading_rad = max(max_heading_rad, abs(sim.theta_rad - analytic.theta_rad))
        speeds.append(analytic.v_mps)
        yaw_rates.append(analytic.w_radps)
        if k % 10 == 0:
            forces = plant.contact_forces()
            assert forces.chassis_n == 0.0, f"chassis touches the ground at t={k * CONTROL_DT_S:.3f} s"
            assert min(forces.right_n, forces.left_n, forces.caster_n) > 10.0, f"a wheel lifts: {forces}"
    final_position_m = math.hypot(sim.x_m - analytic.x_m, sim.y_m - analytic.y_m)
    final_heading_rad = abs(sim.theta_rad - analytic.theta_rad)

    # The profile is realistic for this 20 kg robot and really turns both ways.
    assert 0.2 <= max(speeds) <= 1.0 and min(speeds) > 0.0
    assert max(yaw_rates) > 0.3 and min(yaw_rates) < -0.3 and max(map(abs, yaw_rates)) <= 1.0
    assert math.hypot(analytic.x_m, analytic.y_m) > 3.0

    report = (
        f"MuJoCo vs analytic over {RUN_S} s: max |dC| {max_position_m * 100:.2f} cm, "
        f"max |dtheta| {math.degrees(max_heading_rad):.3f} deg; final {final_position_m * 100:.2f} cm, "
        f"{math.degrees(final_heading_rad):.3f} deg"
    )
    assert max_position_m <= MAX_POSITION_ERROR_M, report
    assert max_heading_rad <= MAX_HEADING_ERROR_RAD, report
    assert final_position_m <= MAX_POSITION_ERROR_M and final_heading_rad <= MAX_HEADING_ERROR_RAD, report


def _run(plant: WmrMujocoPlant, start: WmrState, duration_s: float) -> list[WmrState]:
    plant.reset(start)
    states = []
    for k in range(round(duration_s / CONTROL_DT_S)):
        plant.step(*torques_nm(k * CONTROL_DT_S + 2.5), CONTROL_DT_S)
        states.append(plant.state())
    return states


def test_runs_are_deterministic() -> None:
    start = WmrState(x_m=0.3, y_m=-0.2, theta_rad=0.5, v_mps=0.4, w_radps=0.2, beta_rad=math.pi + 0.1)
    plant = WmrMujocoPlant()
    first = _run(plant, start, 2.0)
    first_qpos = plant.data.qpos.copy()
    second = _run(plant, start, 2.0)  # the same plant, reset
    assert second == first
    assert np.array_equal(plant.data.qpos, first_qpos)
    third = _run(WmrMujocoPlant(), start, 2.0)  # a fresh plant
    assert third == first


def test_reset_reads_back_the_state() -> None:
    start = WmrState(x_m=1.0, y_m=-2.0, theta_rad=7.0, v_mps=0.5, w_radps=-0.4, beta_rad=2.9, phi_r_rad=1.0)
    plant = WmrMujocoPlant()
    plant.reset(start)
    assert plant.state() == pytest.approx(start, abs=1e-6)
    assert plant.time_s == 0.0


def test_flat_tyres_scrub_and_lock_the_yaw() -> None:
    """Why the contact geoms are crowned: a cylinder touches a plane at both rims, and that scrub stops turns."""
    body = WmrBody()
    crowned, flat = WmrMujocoPlant(body), WmrMujocoPlant(body, flat_tyres=True)
    assert crowned.data.ncon == 3 and flat.data.ncon == 6
    for _ in range(1000):
        crowned.step(0.15, -0.05, CONTROL_DT_S)
        flat.step(0.15, -0.05, CONTROL_DT_S)
    assert crowned.state().w_radps > 0.5
    assert abs(flat.state().w_radps) < 0.01


def test_step_must_be_whole_physics_steps() -> None:
    plant = WmrMujocoPlant(physics_dt_s=0.0005)
    with pytest.raises(AssertionError):
        plant.step(0.0, 0.0, 0.00075)
