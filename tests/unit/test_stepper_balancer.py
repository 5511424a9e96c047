"""Stepper gyro balancer (firmware.stepper.core.balancer): the LQR, the linear model, the pure step.

Plain numbers; the closed loop against MuJoCo is tests/integration/test_stepper_balancer_closed_loop.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware.stepper.core import balancer as bal
from firmware.stepper.core.params import NOMINAL, balance_pitch_rad, struct_gravity_torque_nm

DT = 0.001
REAR = bal.balancer_params("rear")
FRONT = bal.balancer_params("front")


def test_care_solves_the_double_integrator_like_the_textbook():
    """x'' = u, Q = I, R = 1: P = [[sqrt 3, 1], [1, sqrt 3]], K = [1, sqrt 3]."""
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    p = bal.care(a, b, np.eye(2), np.eye(1))
    assert p == pytest.approx(np.array([[math.sqrt(3.0), 1.0], [1.0, math.sqrt(3.0)]]), abs=1e-9)
    assert bal.lqr(a, b, np.eye(2), np.eye(1)) == pytest.approx(np.array([[1.0, math.sqrt(3.0)]]), abs=1e-9)


@pytest.mark.parametrize("on", ["rear", "front"])
@pytest.mark.parametrize("psi_deg", [-55.0, -40.0, -20.0, -8.0, 0.0, 8.0, 20.0, 40.0, 55.0])
def test_the_gains_stabilize_the_linear_model(on: str, psi_deg: float):
    psi = math.radians(psi_deg)
    a, b = bal.linear_model(bal.pendulum(NOMINAL, psi, on))
    q, r = bal.LqrWeights().matrices()
    assert max(np.linalg.eigvals(a).real) > 3.0  # the pendulum alone falls (about 6 - 8 rad/s)
    p = bal.care(a, b, q, r)
    residual = a.T @ p + p @ a - p @ b @ np.linalg.solve(r, b.T) @ p + q
    assert np.abs(residual).max() < 1e-6 * np.abs(q).max()
    # The scheduled gains (interpolated between grid points) as the balancer uses them.
    gains = np.array([(REAR if on == "rear" else FRONT).gains.at(psi)])
    closed = np.linalg.eigvals(a - b @ gains)
    assert max(closed.real) < -0.5, closed


@pytest.mark.parametrize("psi_deg", [-47.5, -12.5, 2.5, 32.5])
def test_interpolated_gains_between_grid_points_still_stabilize(psi_deg: float):
    psi = math.radians(psi_deg)
    for params in (REAR, FRONT):
        a, b = bal.linear_model(bal.pendulum(NOMINAL, psi, params.on))
        assert max(np.linalg.eigvals(a - b @ np.array([params.gains.at(psi)])).real) < -0.5


def test_the_pendulum_on_the_rear_wheels_has_the_robots_mass_less_one_wheel_pair_above_the_axle():
    p = bal.pendulum(NOMINAL, 0.0, "rear")
    assert p.body_mass_kg == pytest.approx(NOMINAL.total_mass_kg - NOMINAL.wheel_pair_mass_kg)
    assert p.pitch0_rad == pytest.approx(balance_pitch_rad(NOMINAL, 0.0, "rear"))
    assert p.pitch0_rad == pytest.approx(math.radians(32.5), abs=math.radians(0.1))
    assert 0.2 < p.cog_distance_m < 0.4


def test_a_nose_up_error_drives_the_wheels_back_under_the_cog():
    """Pitch above the balance pitch: the CoG is behind the axle, the wheels must roll backward."""
    k = REAR.gains.at(-0.14)
    assert k[0] > 0.0 and k[1] > 0.0  # tau = -K z: positive pitch error -> negative torque
    assert k[2] < 0.0  # and the position term first drives away from the reference (lean before going)


def inputs(pitch_err=0.0, rate=0.0, wheel=0.0, psi=-0.14, psi_ref=-0.14, speed=0.0, on="rear"):
    pitch0 = balance_pitch_rad(NOMINAL, psi, on)
    return bal.BalancerInputs(pitch0 + pitch_err, rate, wheel, psi, psi_ref, speed)


def test_at_its_equilibrium_the_balancer_commands_only_the_structure_hold():
    state, out = bal.balancer_step(bal.initial_balancer(), inputs(), REAR, DT)
    assert out.rear_nm == pytest.approx(0.0, abs=1e-9) and out.front_nm == 0.0
    pitch = balance_pitch_rad(NOMINAL, -0.14, "rear")
    assert out.struct_nm == pytest.approx(struct_gravity_torque_nm(NOMINAL, -0.14, pitch, "rear"))
    assert state.initialized and not out.wheel_saturated


def test_balancing_on_the_front_drives_only_the_front_wheels():
    _, out = bal.balancer_step(
        bal.initial_balancer(), inputs(pitch_err=0.05, psi=0.3, psi_ref=0.3, on="front"), FRONT, DT
    )
    assert out.rear_nm == 0.0 and out.front_nm < -1.0


def test_the_wheel_torque_saturates_and_the_position_reference_does_not_wind_up():
    state = bal.initial_balancer()
    for _ in range(200):  # a large pitch error held: the torque stays at its limit
        state, out = bal.balancer_step(state, inputs(pitch_err=0.3), REAR, DT)
        assert out.wheel_saturated
        assert out.rear_nm == pytest.approx(-NOMINAL.wheel_peak_torque_nm)
    # Back-calculation dragged x_ref so that the position term alone explains the excess.
    assert abs(state.x_ref_m - state.x_m) <= REAR.max_position_error_m + 1e-12
    # Once the error is gone the command is back inside the limits at once, not held by a wound-up state.
    state, out = bal.balancer_step(state, inputs(), REAR, DT)
    assert not out.wheel_saturated and abs(out.rear_nm) < NOMINAL.wheel_peak_torque_nm


def test_the_back_emf_limits_the_torque_with_the_motion():
    low, high = bal.wheel_torque_bounds_nm(NOMINAL, 15.0)  # half the no-load speed forward
    assert (low, high) == pytest.approx((-15.0, 7.5))
    assert bal.wheel_torque_bounds_nm(NOMINAL, -30.0) == pytest.approx((0.0, 15.0))


def test_the_speed_reference_ramps_to_the_command():
    state = bal.initial_balancer()
    for _ in range(100):
        state, _ = bal.balancer_step(state, inputs(speed=0.2), REAR, DT)
    assert state.speed_ref_mps == pytest.approx(REAR.max_accel_mps2 * 0.1)
    for _ in range(500):
        state, _ = bal.balancer_step(state, inputs(speed=0.2), REAR, DT)
    assert state.speed_ref_mps == pytest.approx(0.2)


def test_the_structure_feedforward_cancels_the_wheel_torques_reaction():
    with_ff = bal.balancer_step(bal.initial_balancer(), inputs(pitch_err=0.02), REAR, DT)[1]
    without = bal.balancer_params("rear", reaction_feedforward=False)
    plain = bal.balancer_step(bal.initial_balancer(), inputs(pitch_err=0.02), without, DT)[1]
    assert with_ff.struct_nm - plain.struct_nm == pytest.approx(with_ff.rear_nm)


def test_the_structure_pd_pulls_psi_to_its_reference():
    out = bal.balancer_step(bal.initial_balancer(), inputs(psi=-0.14, psi_ref=-0.13), REAR, DT)[1]
    pitch = balance_pitch_rad(NOMINAL, -0.14, "rear")
    gravity = struct_gravity_torque_nm(NOMINAL, -0.14, pitch, "rear")
    assert out.struct_nm - gravity - out.rear_nm == pytest.approx(REAR.psi_kp_nm_per_rad * 0.01)


def test_the_step_is_pure():
    state = bal.initial_balancer()
    first = bal.balancer_step(state, inputs(pitch_err=0.01, wheel=0.5), REAR, DT)
    assert bal.balancer_step(state, inputs(pitch_err=0.01, wheel=0.5), REAR, DT) == first
