"""Physics of the wmr (plant_sim.wmr.physics): the checks that catch a wrong derivation of eq. (5).

Energy: with no torque and no friction the constraint forces do no work, so T is constant; with torques
dT/dt is the wheel power; friction only takes energy out. Structure: J H = K (the q-space mass matrix is
the Hessian of T), q^T J G = beta_dot q^T K'(beta) q / 2 (power balance, pointwise), K at beta = pi by hand.
Kinematics: the caster equation of eq. (5) and its trailing equilibrium. Symmetry: b = 0 mirrors.
"""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant_sim.wmr.model_generated import coriolis_vector, inertia_matrix, kinetic_energy_matrix
from plant_sim.wmr.physics import (
    WmrBody,
    WmrState,
    accelerations,
    derivative,
    friction_torques_nm,
    kinetic_energy_j,
    rk4_step,
    wheel_power_w,
    wheel_rates_radps,
)
from tests.conftest import REPO_ROOT

BODY = WmrBody()
DT = 1e-3
_BETA = st.floats(-math.pi, math.pi)
_V = st.floats(-1.0, 1.0)
_W = st.floats(-3.0, 3.0)


def _torque_map(body: WmrBody) -> np.ndarray:
    """J: generalized forces on q = (v, w) per wheel torque: power = q^T J tau."""
    r, half = body.wheel_radius_m, body.half_track_m
    return np.array([[1.0 / r, 1.0 / r], [half / r, -half / r]])


# -- energy ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("v", "w", "beta"),
    [(0.3, 0.0, 2.0), (0.3, 0.5, 1.0), (-0.2, 1.0, 0.3), (0.0, 2.0, math.pi), (0.5, -0.8, -2.5)],
)
def test_kinetic_energy_is_constant_without_torque_or_friction(v, w, beta):
    state = WmrState(v_mps=v, w_radps=w, beta_rad=beta)
    t0 = kinetic_energy_j(state, BODY)
    assert t0 > 0.0
    drift = swing = 0.0
    for _ in range(10_000):  # 10 s
        state = rk4_step(state, 0.0, 0.0, DT, BODY)
        drift = max(drift, abs(kinetic_energy_j(state, BODY) / t0 - 1.0))
        swing = max(swing, abs(math.remainder(state.beta_rad - beta, math.tau)))
    assert drift < 1e-9
    # The caster swung on the way (and traded energy between v and w): not a static case.
    assert swing > 0.1


@pytest.mark.parametrize(("v", "w", "beta"), [(0.0, 0.0, math.pi), (0.3, 0.5, 1.0), (-0.2, 1.0, 0.3)])
def test_energy_change_is_the_integral_of_wheel_power(v, w, beta):
    state = WmrState(v_mps=v, w_radps=w, beta_rad=beta)
    t_start = kinetic_energy_j(state, BODY)
    work = 0.0
    for i in range(3000):  # 3 s of torques that vary from step to step (held within each step)
        t = i * DT
        tau_r, tau_l = 0.5 * math.sin(2.0 * t) + 0.2, 0.3 * math.cos(3.0 * t)
        p0 = wheel_power_w(state, tau_r, tau_l, BODY)
        state = rk4_step(state, tau_r, tau_l, DT, BODY)
        work += 0.5 * DT * (p0 + wheel_power_w(state, tau_r, tau_l, BODY))  # trapezoid per step
    delta = kinetic_energy_j(state, BODY) - t_start
    assert abs(delta) > 1.0  # the torques did change T substantially
    assert delta == pytest.approx(work, rel=1e-5)


def test_friction_only_takes_energy_out():
    body = replace(BODY, wheel_viscous_nm_per_radps=0.01, wheel_coulomb_nm=0.02)
    state = WmrState(v_mps=0.4, w_radps=-1.0, beta_rad=1.5)
    energies = [kinetic_energy_j(state, body)]
    for _ in range(3000):
        state = rk4_step(state, 0.0, 0.0, DT, body)
        energies.append(kinetic_energy_j(state, body))
    assert np.all(np.diff(energies) < 0.0)
    assert energies[-1] < 0.5 * energies[0]


@settings(max_examples=200, deadline=None)
@given(phi_r_dot=st.floats(-100.0, 100.0), phi_l_dot=st.floats(-100.0, 100.0))
def test_friction_opposes_each_wheels_spin(phi_r_dot, phi_l_dot):
    body = replace(BODY, wheel_viscous_nm_per_radps=0.01, wheel_coulomb_nm=0.02)
    fric_r, fric_l = friction_torques_nm(phi_r_dot, phi_l_dot, body)
    assert fric_r * phi_r_dot <= 0.0
    assert fric_l * phi_l_dot <= 0.0
    assert abs(fric_r) <= 0.01 * abs(phi_r_dot) + 0.02


# -- structure of H, G and K ---------------------------------------------------------------------------


def test_kinetic_energy_matrix_by_hand_at_trailing_caster():
    # beta = pi: rod straight back, caster wheel at (l - d, 0).
    M, D, a, b, r, m, l, d, r_A, m_A = BODY.model_params  # noqa: E741 (Table 1's symbols)
    half = D / 2
    # Pure translation v: body, two wheels and caster translate (M + 2m + m_A), wheel spin 2 (m r^2/2)/r^2 = m,
    # caster spin (m_A r_A^2 / 2) / r_A^2 = m_A / 2, no caster swing (beta_dot = 0 at beta = pi, w = 0).
    k11 = M + 2 * m + m_A + m + m_A / 2  # = 20.75
    # Pure rotation w: body disc about its CoG + parallel axis, wheels translating at +-B, their
    # diameter inertia, their spin (B w / r), and the caster: beta_dot = (l - d) w / d, so the wheel
    # centre at (l - d, 0) stands still and spins about the vertical at w + beta_dot = (l / d) w.
    k22 = (
        M * D**2 / 8
        + M * (a**2 + b**2)
        + 2 * m * half**2
        + 2 * m * r**2 / 4
        + 2 * (m * r**2 / 2) * (half / r) ** 2
        + (m_A * r_A**2 / 4) * (l / d) ** 2
    )  # = 0.76324
    # Cross term: T_body = M |v_C + w x r_G|^2 / 2 with r_G = (a, b): -M b v w. The caster adds nothing here.
    k12 = -M * b  # = -1
    assert (k11, k22) == pytest.approx((20.75, 0.76324), rel=1e-12)
    np.testing.assert_allclose(kinetic_energy_matrix(math.pi, BODY.model_params), [[k11, k12], [k12, k22]], rtol=1e-12)


@settings(max_examples=200, deadline=None)
@given(beta=_BETA)
def test_inertia_is_the_hessian_of_kinetic_energy(beta):
    # Maggi's equations: Hq = S^T M S = K, and H = J^-1 Hq, so J H = K; K symmetric positive definite.
    h = np.array(inertia_matrix(beta, BODY.model_params))
    k = np.array(kinetic_energy_matrix(beta, BODY.model_params))
    np.testing.assert_allclose(_torque_map(BODY) @ h, k, rtol=1e-12, atol=1e-12)
    assert k[0, 1] == k[1, 0]
    assert np.all(np.linalg.eigvalsh(k) > 0.5)


def _dk_dbeta(beta: float, params: tuple[float, ...]) -> np.ndarray:
    """dK/dbeta by central differences with one Richardson step (error ~ h^4, rounding ~ 1e-14 / h)."""

    def central(h: float) -> np.ndarray:
        plus, minus = kinetic_energy_matrix(beta + h, params), kinetic_energy_matrix(beta - h, params)
        return (np.array(plus) - np.array(minus)) / (2.0 * h)

    return (4.0 * central(5e-4) - central(1e-3)) / 3.0


@settings(max_examples=200, deadline=None)
@given(beta=_BETA, v=_V, w=_W)
def test_coriolis_does_exactly_the_work_of_the_changing_inertia(beta, v, w):
    # dT/dt = q^T K q_dot + beta_dot q^T K' q / 2 = q^T J tau  =>  q^T J G = beta_dot q^T K'(beta) q / 2.
    params, q = BODY.model_params, np.array([v, w])
    g = np.array(coriolis_vector(beta, v, w, params)).ravel()
    dk = _dk_dbeta(beta, params)
    beta_dot = derivative(WmrState(v_mps=v, w_radps=w, beta_rad=beta), 0.0, 0.0, BODY)[5]
    lhs = q @ _torque_map(BODY) @ g
    rhs = 0.5 * beta_dot * q @ dk @ q
    assert lhs == pytest.approx(rhs, rel=1e-6, abs=1e-9)


def test_equal_torques_from_rest_drive_forward_and_turn_towards_the_cog_side():
    # At rest, beta = pi: the yaw moment about C of the CoG's inertial force: K22 w_dot = M b v_dot.
    v_dot, w_dot = accelerations(math.pi, 0.0, 0.0, 1.0, 1.0, BODY.model_params)
    assert v_dot > 0.0
    assert w_dot / v_dot == pytest.approx(BODY.mass_kg * BODY.cog_y_m / 0.76324, rel=1e-9)


@settings(max_examples=200, deadline=None)
@given(x=_V, y=_V, theta=_BETA, v=_V, w=_W, beta=_BETA, tau_r=_V, tau_l=_V)
def test_kinematics_are_eq_5(x, y, theta, v, w, beta, tau_r, tau_l):
    state = WmrState(x, y, theta, v, w, beta, 0.0, 0.0)
    x_dot, y_dot, theta_dot, v_dot, w_dot, beta_dot, phi_r_dot, phi_l_dot = derivative(state, tau_r, tau_l, BODY)
    d, l_caster = BODY.caster_rod_m, BODY.caster_offset_m
    assert (x_dot, y_dot, theta_dot) == pytest.approx((v * math.cos(theta), v * math.sin(theta), w))
    assert beta_dot == pytest.approx((math.sin(beta) * v - (d + l_caster * math.cos(beta)) * w) / d)
    assert (phi_r_dot, phi_l_dot) == pytest.approx(((v + 0.25 * w) / 0.07, (v - 0.25 * w) / 0.07))
    assert (phi_r_dot, phi_l_dot) == wheel_rates_radps(v, w, BODY)
    assert (v_dot, w_dot) == accelerations(beta, v, w, tau_r, tau_l, BODY.model_params)


@pytest.mark.parametrize("beta0", [2.0, -2.0, 0.5])
def test_caster_converges_to_trailing_in_straight_forward_driving(beta0):
    state = WmrState(v_mps=0.3, beta_rad=beta0)
    for _ in range(3000):
        # Straight ahead at 0.3 m/s: differential torque against yaw rate, common torque on speed.
        common, differential = 5.0 * (0.3 - state.v_mps), -2.0 * state.w_radps
        state = rk4_step(state, common + differential, common - differential, DT, BODY)
    assert math.cos(state.beta_rad) == pytest.approx(-1.0, abs=1e-6)  # beta = +-pi: trailing
    assert state.v_mps == pytest.approx(0.3, abs=1e-3)
    assert abs(state.w_radps) < 1e-4


# -- symmetry ----------------------------------------------------------------------------------------


def _mirror(s: WmrState) -> WmrState:
    """Reflection in the body's x axis: y, theta, w, beta change sign; right and left wheels swap."""
    return WmrState(s.x_m, -s.y_m, -s.theta_rad, s.v_mps, -s.w_radps, -s.beta_rad, s.phi_l_rad, s.phi_r_rad)


def test_mirrored_torques_give_mirrored_motion_when_b_is_zero():
    body = replace(BODY, cog_y_m=0.0)
    start = WmrState(x_m=0.1, y_m=0.2, theta_rad=0.3, v_mps=0.2, w_radps=0.4, beta_rad=2.5)
    state, mirrored = start, _mirror(start)
    for i in range(2000):
        t = i * DT
        tau_r, tau_l = 0.6 * math.sin(3.0 * t), 0.4 + 0.2 * math.cos(t)
        state = rk4_step(state, tau_r, tau_l, DT, body)
        mirrored = rk4_step(mirrored, tau_l, tau_r, DT, body)
    assert abs(state.w_radps) > 0.1  # it did turn
    np.testing.assert_allclose(mirrored, _mirror(state), rtol=1e-9, atol=1e-9)


def test_equal_torques_drive_straight_only_when_b_is_zero():
    straight = WmrState()
    skewed = WmrState()
    for _ in range(500):
        straight = rk4_step(straight, 0.5, 0.5, DT, replace(BODY, cog_y_m=0.0))
        skewed = rk4_step(skewed, 0.5, 0.5, DT, BODY)
    assert straight.y_m == 0.0
    assert straight.theta_rad == 0.0
    assert skewed.theta_rad > 0.01  # CoG left of C: turns left


# -- the derivation and its generated copies -------------------------------------------------------------


def _check_stamp(root) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "tools/derive_wmr_dynamics.py", "--check-stamp"],
        cwd=root, capture_output=True, text=True, timeout=60,
    )  # fmt: skip


def test_generated_model_is_current():
    """The copies carry the stamp of the derivation script as it is now (the full re-derivation with sympy,
    ``tools/derive_wmr_dynamics.py --check``, takes half a minute; the script alone determines its output)."""
    result = _check_stamp(REPO_ROOT)
    assert result.returncode == 0, result.stderr


@pytest.mark.parametrize("edit", ["generated code", "derivation script", "stamp removed"])
def test_the_stamp_check_catches_a_hand_edit_and_a_changed_derivation(tmp_path, edit: str):
    for name in ("tools/derive_wmr_dynamics.py", *GENERATED_COPIES):
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text((REPO_ROOT / name).read_text())
    assert _check_stamp(tmp_path).returncode == 0
    target = tmp_path / ("tools/derive_wmr_dynamics.py" if edit == "derivation script" else GENERATED_COPIES[0])
    text = target.read_text()
    if edit == "stamp removed":
        text = text[: text.rindex("# stamp: ")]
    elif edit == "generated code":
        text = text.replace("from math import cos, sin", "from math import cos, sin  # edited", 1)
    else:
        text += "\n# a changed derivation\n"
    target.write_text(text)
    result = _check_stamp(tmp_path)
    assert result.returncode == 1
    expected = {
        "generated code": "was edited after it was generated",
        "derivation script": "generated by another version of tools/derive_wmr_dynamics.py",
        "stamp removed": "has no stamp line at its end",
    }[edit]
    assert expected in result.stderr and "run python tools/derive_wmr_dynamics.py" in result.stderr


GENERATED_COPIES = ("plant_sim/wmr/model_generated.py", "firmware/wmr/core/model_generated.py")


def test_plant_and_firmware_carry_the_same_generated_model():
    """Two copies on purpose: firmware and plant may not import each other (a real robot's firmware carries its
    own model), and the bench's model mismatch is in the parameters each evaluates it with, not in the code.
    Both are what tools/derive_wmr_dynamics.py writes: the same bytes here, its stamp in
    test_generated_model_is_current."""
    plant = (REPO_ROOT / "plant_sim" / "wmr" / "model_generated.py").read_bytes()
    firmware = (REPO_ROOT / "firmware" / "wmr" / "core" / "model_generated.py").read_bytes()
    assert plant == firmware
