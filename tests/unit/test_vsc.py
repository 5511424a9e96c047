"""The VSC of paper 1 (firmware.wmr.core.vsc): hand-computed torques per scenario, the reaching law on the
nominal model, the eigenvalues of the sliding dynamics (17) for the paper's C, and gain validation.

Convention under test (module docstring): p_ec = Rot(theta_c)^T (p_r - p_c), q_e = (v_c - v_r, w_r - w_c),
s = q_e + C p_ec, u = -k s - k1 sgn(s) - C f, tau = H(beta) (q_r_dot + E u) + G(beta, q_c), E = diag(1, -1).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware.common.core.tracking_error import Posture, posture_error, posture_error_rate, wrap_angle_rad
from firmware.wmr.core.model import NominalWmr
from firmware.wmr.core.vsc import (
    PAPER_C,
    Reference,
    VscError,
    VscGains,
    sliding_dynamics_jacobian,
    velocity_error,
    velocity_from_error,
    vsc_torques,
)
from plant_sim.wmr.physics import WmrBody, WmrState, accelerations, rk4_step

MODEL = NominalWmr()
GAINS = VscGains(C=PAPER_C, k=0.5, k1=1.0)
BETA = 3.0  # caster near trailing, but sin(beta) != 0 so that every term of H and G is non-zero
# MODEL.h(3.0), evaluated once: rows (tau_R, tau_L) per unit (v_dot, w_dot).
H = ((0.5854343284844935, 0.07170056457992752), (0.8668621416802901, -0.14205751787887666))
# The paper's C, row by row: s_1 = v_e + c1 x + c2 y + c3 theta, s_2 = w_e + c4 x + c5 y + c6 theta.
C1, C2, C3, C4, C5, C6 = -100.0, -100.0, -100.0, -100.0, 100.0, 100.0


def torque_by_hand(v_dot: float, w_dot: float, g: tuple[float, float]) -> tuple[float, float]:
    """tau = H (v_dot, w_dot) + G with the literal H above (v_dot, w_dot = q_r_dot + E u)."""
    return H[0][0] * v_dot + H[0][1] * w_dot + g[0], H[1][0] * v_dot + H[1][1] * w_dot + g[1]


def assert_torques(out, expected: tuple[float, float]) -> None:
    assert (out.tau_r_nm, out.tau_l_nm) == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_the_literals_are_the_models_values():
    np.testing.assert_allclose(MODEL.h(BETA), H, rtol=1e-15)
    assert PAPER_C == ((C1, C2, C3), (C4, C5, C6))


# -- hand-computed scenarios ------------------------------------------------------------------------


def test_on_the_surface_with_zero_error_tau_is_the_feedforward_exactly():
    reference = Reference(1.0, 2.0, 0.5, 0.2, 0.3, 0.1, -0.2)
    # p_ec = 0, q_e = 0 -> s = 0, sgn(0) = 0, f = 0 -> u = 0: tau = H q_r_dot + G(beta, q_c), bit for bit.
    out = vsc_torques(reference, Posture(1.0, 2.0, 0.5), 0.2, 0.3, BETA, GAINS, MODEL)
    assert (out.tau_r_nm, out.tau_l_nm) == MODEL.torques(BETA, 0.2, 0.3, 0.1, -0.2)
    assert out.s == (0.0, 0.0)
    assert tuple(out.p_ec) == (0.0, 0.0, 0.0)
    # The same from the literal H and the model's G(3.0, 0.2, 0.3).
    assert_torques(out, torque_by_hand(0.1, -0.2, MODEL.g(BETA, 0.2, 0.3)))


def test_pure_lateral_error():
    # Robot at (1, 1) facing +y (theta = pi/2); reference 1 cm to its left, i.e. at x = 0.99, same heading.
    reference = Reference(0.99, 1.0, math.pi / 2, 0.2, 0.0, 0.0, 0.0)
    out = vsc_torques(reference, Posture(1.0, 1.0, math.pi / 2), 0.2, 0.0, BETA, GAINS, MODEL)
    # p_ec = Rot(pi/2)^T (-0.01, 0) = (0, 0.01, 0): purely lateral, to the left.
    assert tuple(out.p_ec) == pytest.approx((0.0, 0.01, 0.0), abs=1e-15)
    # q_e = (0.2 - 0.2, 0 - 0) = 0; s = C p_ec = (c2 * 0.01, c5 * 0.01) = (-1, 1).
    assert out.s == pytest.approx((-1.0, 1.0), rel=1e-12)
    # f = (y w_c - v_c + v_r cos 0, -x w_c + v_r sin 0, w_r - w_c) = (0, 0, 0): C f = 0.
    # u1 = -0.5 (-1) - 1 sgn(-1) = 1.5;  u2 = -0.5 (1) - 1 sgn(1) = -1.5.
    # q_c_dot = q_r_dot + E u = (0 + 1.5, 0 - (-1.5)) = (1.5, 1.5): speed up and turn left, towards p_r.
    assert_torques(out, torque_by_hand(1.5, 1.5, MODEL.g(BETA, 0.2, 0.0)))


def test_heading_error():
    reference = Reference(0.0, 0.0, 0.1, 0.2, 0.0, 0.0, 0.0)
    out = vsc_torques(reference, Posture(0.0, 0.0, 0.0), 0.2, 0.0, BETA, GAINS, MODEL)
    # p_ec = (0, 0, 0.1); q_e = 0; s = (c3 0.1, c6 0.1) = (-10, 10).
    assert tuple(out.p_ec) == (0.0, 0.0, 0.1)
    assert out.s == pytest.approx((-10.0, 10.0), rel=1e-12)
    # f = (0 - 0.2 + 0.2 cos 0.1, 0 + 0.2 sin 0.1, 0 - 0)
    f1 = -0.2 + 0.2 * 0.9950041652780258  # = -9.99166944e-4
    f2 = 0.2 * 0.09983341664682815  # = 1.99666833e-2
    cf1 = C1 * f1 + C2 * f2  # = 0.0999167 - 1.9966683 = -1.8967516
    cf2 = C4 * f1 + C5 * f2  # = 0.0999167 + 1.9966683 = 2.0965850
    u1 = -0.5 * -10.0 - 1.0 * -1.0 - cf1  # = 5 + 1 + 1.8967516 = 7.8967516
    u2 = -0.5 * 10.0 - 1.0 * 1.0 - cf2  # = -5 - 1 - 2.0965850 = -8.0965850
    assert (u1, u2) == pytest.approx((7.896751638497079, -8.096585027376047), rel=1e-12)
    # q_c_dot = (0 + u1, 0 - u2): a positive yaw acceleration, towards theta_r = 0.1.
    assert_torques(out, torque_by_hand(u1, -u2, MODEL.g(BETA, 0.2, 0.0)))


def test_velocity_error():
    reference = Reference(0.0, 0.0, 0.0, 0.2, 0.3, 0.0, 0.0)
    out = vsc_torques(reference, Posture(0.0, 0.0, 0.0), 0.25, 0.1, BETA, GAINS, MODEL)
    # q_e = (v_c - v_r, w_r - w_c) = (0.05, 0.2); p_ec = 0 -> s = q_e.
    assert (out.v_e_mps, out.w_e_radps) == pytest.approx((0.05, 0.2), rel=1e-12)
    assert out.s == pytest.approx((0.05, 0.2), rel=1e-12)
    # f = (0 - 0.25 + 0.2, 0, 0.3 - 0.1) = (-0.05, 0, 0.2)
    # C f = (-100 (-0.05) - 100 (0.2), -100 (-0.05) + 100 (0.2)) = (-15, 25)
    # u1 = -0.5 (0.05) - 1 + 15 = 13.975;  u2 = -0.5 (0.2) - 1 - 25 = -26.1
    # q_c_dot = (13.975, +26.1)
    assert_torques(out, torque_by_hand(13.975, 26.1, MODEL.g(BETA, 0.25, 0.1)))


def test_sign_function_is_zero_at_s_exactly_zero():
    # Dyadic numbers so that s cancels exactly: y_ec = 2^-8, c2 y_ec = -0.390625 = -v_e, c5 y_ec = -w_e.
    reference = Reference(0.0, 0.00390625, 0.0, 0.25, 0.125, 0.0, 0.0)
    v_c, w_c = 0.640625, 0.515625  # v_e = 0.390625, w_e = 0.125 - 0.515625 = -0.390625
    out = vsc_torques(reference, Posture(0.0, 0.0, 0.0), v_c, w_c, BETA, GAINS, MODEL)
    assert out.s == (0.0, 0.0)
    # u = -C f only: f = (y w_c - v_c + v_r, 0, w_r - w_c)
    f1 = 0.00390625 * 0.515625 - 0.640625 + 0.25  # = -0.38861083984375
    f3 = 0.125 - 0.515625  # = -0.390625
    u1 = -(C1 * f1 + C3 * f3)  # = -(38.861083984375 + 39.0625) = -77.923583984375
    u2 = -(C4 * f1 + C6 * f3)  # = -(38.861083984375 - 39.0625) = 0.201416015625
    assert (u1, u2) == (-77.923583984375, 0.201416015625)
    assert_torques(out, torque_by_hand(u1, -u2, MODEL.g(BETA, v_c, w_c)))
    # sgn(0) = 0: the switching gain k1 has no effect on the surface.
    other = vsc_torques(reference, Posture(0.0, 0.0, 0.0), v_c, w_c, BETA, VscGains(k=0.5, k1=7.0), MODEL)
    assert (other.tau_r_nm, other.tau_l_nm) == (out.tau_r_nm, out.tau_l_nm)


# Boundary-layer cases: p_ec = 0, q_e = (0.375 - 0.25, 0.5 - 0.75) = (0.125, -0.25) = s.
# f = (-0.375 + 0.25, 0, 0.5 - 0.75) = (-0.125, 0, -0.25); C f = (12.5 + 25, 12.5 - 25) = (37.5, -12.5).
_LAYER_REFERENCE = Reference(0.0, 0.0, 0.0, 0.25, 0.5, 0.0, 0.0)
_G_LAYER = MODEL.g(BETA, 0.375, 0.75)  # G from the model: the literals here are the law's, not its terms


def test_boundary_layer_inside_is_linear():
    gains = VscGains(k=0.5, k1=1.0, boundary_layer=0.5)
    out = vsc_torques(_LAYER_REFERENCE, Posture(0.0, 0.0, 0.0), 0.375, 0.75, BETA, gains, MODEL)
    assert out.s == (0.125, -0.25)
    # |s| < phi: sat(s / phi) = (0.25, -0.5)
    u1 = -0.5 * 0.125 - 1.0 * 0.25 - 37.5  # = -37.8125
    u2 = -0.5 * -0.25 - 1.0 * -0.5 + 12.5  # = 13.125
    assert_torques(out, torque_by_hand(u1, -u2, _G_LAYER))


def test_boundary_layer_outside_saturates_to_the_sign():
    gains = VscGains(k=0.5, k1=1.0, boundary_layer=0.1)
    out = vsc_torques(_LAYER_REFERENCE, Posture(0.0, 0.0, 0.0), 0.375, 0.75, BETA, gains, MODEL)
    # |s| > phi: sat(s / phi) = (1, -1), the same as sgn(s)
    u1 = -0.5 * 0.125 - 1.0 - 37.5  # = -38.5625
    u2 = -0.5 * -0.25 + 1.0 + 12.5  # = 13.625
    assert_torques(out, torque_by_hand(u1, -u2, _G_LAYER))
    sign = vsc_torques(_LAYER_REFERENCE, Posture(0.0, 0.0, 0.0), 0.375, 0.75, BETA, GAINS, MODEL)
    assert (sign.tau_r_nm, sign.tau_l_nm) == pytest.approx((out.tau_r_nm, out.tau_l_nm), rel=1e-15)


def test_velocity_error_convention_and_its_inverse():
    assert velocity_error(0.25, 0.1, 0.2, 0.3) == pytest.approx((0.05, 0.2))
    assert velocity_from_error(*velocity_error(0.25, 0.1, 0.2, 0.3), 0.2, 0.3) == pytest.approx((0.25, 0.1))


def test_heading_error_is_wrapped():
    # theta_r = 3.1, theta_c = -3.1: the short way round is -(2 pi - 6.2), not 6.2.
    p_ec = posture_error(Posture(0.0, 0.0, 3.1), Posture(0.0, 0.0, -3.1))
    assert p_ec.theta_rad == pytest.approx(6.2 - math.tau)
    assert wrap_angle_rad(-math.pi) == math.pi
    assert wrap_angle_rad(math.pi) == math.pi


# -- the reaching law on the nominal model -------------------------------------------------------------

_S = st.floats(-1.0, 1.0)


@settings(max_examples=200, deadline=None)
@given(
    p_ec=st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(-1.0, 1.0)),
    q_r=st.tuples(st.floats(0.0, 0.5), st.floats(-1.0, 1.0)),
    q_r_dot=st.tuples(_S, _S),
    q_c=st.tuples(st.floats(-0.5, 0.8), st.floats(-1.5, 1.5)),
    beta=st.floats(-math.pi, math.pi),
    k=st.floats(0.0, 10.0),
    k1=st.floats(0.0, 10.0),
    phi=st.sampled_from([0.0, 0.05]),
)
def test_on_the_nominal_model_s_dot_is_the_reaching_law(p_ec, q_r, q_r_dot, q_c, beta, k, k1, phi):
    # Eq. (12) with eta = 0: whatever the state, s_dot = -k s - k1 sgn(s) (sat(s / phi) with a layer).
    gains = VscGains(k=k, k1=k1, boundary_layer=phi)
    # Place the robot at the origin; the reference where p_ec says (p_ec is in the robot frame).
    reference = Reference(p_ec[0], p_ec[1], p_ec[2], *q_r, *q_r_dot)
    out = vsc_torques(reference, Posture(0.0, 0.0, 0.0), *q_c, beta, gains, MODEL)
    v_c_dot, w_c_dot = accelerations(beta, *q_c, out.tau_r_nm, out.tau_l_nm, MODEL.params)
    f = posture_error_rate(out.p_ec, *q_r, *q_c)
    c = np.array(PAPER_C)
    # s = (v_c - v_r, w_r - w_c) + C p_ec  ->  s_dot = (v_c_dot - v_r_dot, w_r_dot - w_c_dot) + C f
    s_dot = np.array([v_c_dot - q_r_dot[0], q_r_dot[1] - w_c_dot]) + c @ np.array(f)
    s = np.array(out.s)
    switch = np.sign(s) if phi == 0.0 else np.clip(s / phi, -1.0, 1.0)
    expected = -k * s - k1 * switch
    scale = 1.0 + np.abs(c @ np.array(f)).max() + np.abs(expected).max()
    np.testing.assert_allclose(s_dot, expected, atol=1e-9 * scale)


def _circle(v_r: float, w_r: float):
    """p_r(t) of the constant (v_r, w_r) reference starting at the origin facing +x."""

    def sample(t_s: float) -> Reference:
        theta = w_r * t_s
        radius = v_r / w_r
        return Reference(radius * math.sin(theta), radius * (1.0 - math.cos(theta)), theta, v_r, w_r, 0.0, 0.0)

    return sample


def _run_vsc(gains: VscGains, dt_s: float, duration_s: float) -> np.ndarray:
    """Closed loop VSC + nominal physics (no estimator), torques held per step: rows (t, s1, s2)."""
    body = WmrBody()
    assert body.model_params == MODEL.params  # the nominal body is the firmware's model
    reference = _circle(0.2, 0.3)
    # Off the surface: 0.3 m/s too fast, 0.3 rad/s too slow in yaw, 1 mm to the right of p_r.
    state = WmrState(y_m=-0.001, v_mps=0.5, w_radps=0.0)
    rows = []
    for i in range(round(duration_s / dt_s)):
        t = i * dt_s
        out = vsc_torques(
            reference(t),
            Posture(state.x_m, state.y_m, state.theta_rad),
            state.v_mps,
            state.w_radps,
            state.beta_rad,
            gains,
            MODEL,
        )
        rows.append((t, *out.s))
        state = rk4_step(state, out.tau_r_nm, out.tau_l_nm, dt_s, body)
    return np.array(rows)


def _reaching_law(s0: float, k: float, k1: float, t: np.ndarray) -> np.ndarray:
    """|s(t)| of s_dot = -k s - k1 sgn(s) from |s0|: (|s0| + k1/k) e^(-k t) - k1/k, then 0."""
    return np.maximum(0.0, (abs(s0) + k1 / k) * np.exp(-k * t) - k1 / k)


def test_reaching_follows_the_reaching_law():
    # Torques held over 0.1 ms: the zero-order hold's error is O(dt) (1 ms: ~0.03, 0.1 ms: ~0.003).
    rows = _run_vsc(GAINS, 1e-4, 0.5)
    t = rows[:, 0]
    s0 = rows[0, 1:]
    # q_e = (0.5 - 0.2, 0.3 - 0) = (0.3, 0.3), p_ec = (0, 0.001, 0): s0 = (0.3 + c2 0.001, 0.3 + c5 0.001)
    assert s0 == pytest.approx((0.2, 0.4), rel=1e-9)
    for j in (0, 1):
        predicted = _reaching_law(s0[j], GAINS.k, GAINS.k1, t)
        assert np.abs(np.abs(rows[:, 1 + j]) - predicted).max() < 5e-3


def test_the_surface_is_reached_at_the_firmware_rate():
    rows = _run_vsc(GAINS, 1e-3, 1.0)
    t, s = rows[:, 0], rows[:, 1:]
    norm = np.linalg.norm(s, axis=1)
    # ||s|| decreases while far from the surface ...
    far = norm > 0.01
    assert np.all(np.diff(norm[far]) < 0)
    # ... and is ~0 (chattering of amplitude ~ k1 dt) from ||s0|| / k1 plus a few ms on.
    reached = t >= norm[0] / GAINS.k1 + 0.005
    assert np.abs(s[reached]).max() < 2e-3
    # Not much before the reaching law allows it: the slower component needs ln(1 + k |s0| / k1) / k
    # (0.365 s); the 1 ms zero-order hold brings it ~30 ms forward (0.1 ms: ~4 ms).
    t_reach = math.log(1.0 + GAINS.k * np.abs(s[0]).max() / GAINS.k1) / GAINS.k
    assert norm[t < t_reach - 0.05].min() > 0.01


# -- the sliding dynamics (17) -----------------------------------------------------------------------

_V_GRID = np.linspace(0.02, 0.5, 25)
_W_GRID = np.linspace(-1.0, 1.0, 21)


def _jac(v_r: float, w_r: float, *, literal: bool = False) -> np.ndarray:
    return np.array(sliding_dynamics_jacobian(PAPER_C, v_r, w_r, literal=literal))


@pytest.mark.parametrize("v_r", [0.0, 0.02, 0.3])
@pytest.mark.parametrize("w_r", [-1.0, 0.0, 0.7])
def test_jacobian_is_the_linearization_of_eq_4_on_the_surface(v_r, w_r):
    # f = (y w_c - v_c + v_r cos th, -x w_c + v_r sin th, w_r - w_c), v_c = v_r - C_1 p, w_c = w_r + C_2 p:
    expected = np.array([[C1, w_r + C2, C3], [-w_r, 0.0, v_r], [-C4, -C5, -C6]])
    np.testing.assert_allclose(_jac(v_r, w_r), expected, atol=1e-6)
    # literal (q_e = q_c - q_r in both rows): w_c = w_r - C_2 p, third row + C_2
    literal = np.array([[C1, w_r + C2, C3], [-w_r, 0.0, v_r], [C4, C5, C6]])
    np.testing.assert_allclose(_jac(v_r, w_r, literal=True), literal, atol=1e-6)


def test_sliding_dynamics_are_stable_over_the_trajectory_range():
    worst = -math.inf
    for v_r in _V_GRID:
        for w_r in _W_GRID:
            eigenvalues = np.linalg.eigvals(_jac(v_r, w_r))
            worst = max(worst, eigenvalues.real.max() / v_r)
            assert eigenvalues.real.max() < 0.0, (v_r, w_r, eigenvalues)
    # The slowest mode stays at about -v_r or faster: a margin, not just a sign.
    assert worst < -0.5


@pytest.mark.parametrize("v_r", [0.02, 0.05, 0.2, 0.5])
def test_slow_eigenvalue_is_about_minus_v_r(v_r):
    eigenvalues = np.linalg.eigvals(_jac(v_r, 0.0))
    slow = eigenvalues[np.argmin(np.abs(eigenvalues))]
    assert slow.real == pytest.approx(-v_r, rel=1e-2)
    assert slow.imag == 0.0


def test_literal_reading_has_an_unstable_eigenvalue_near_141_at_rest():
    eigenvalues = np.linalg.eigvals(_jac(0.0, 0.0, literal=True))
    assert eigenvalues.real.max() == pytest.approx(math.sqrt(20000.0), rel=1e-6)  # ~ +141.4 1/s
    # ... and along the whole trajectory range too.
    for v_r in _V_GRID[::4]:
        for w_r in _W_GRID[::4]:
            assert np.linalg.eigvals(_jac(v_r, w_r, literal=True)).real.max() > 100.0


@pytest.mark.parametrize("v_r", [0.02, 0.1, 0.25, 0.5])
def test_characteristic_polynomial_at_w_r_zero(v_r):
    expected = [1.0, 200.0, 20000.0 + 100.0 * v_r, 20000.0 * v_r]
    np.testing.assert_allclose(np.poly(_jac(v_r, 0.0)), expected, rtol=1e-6)


# -- gains ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["k", "k1", "boundary_layer"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf, -1e-9, -1.0])
def test_gains_reject_nan_inf_and_negative(name, value):
    with pytest.raises(VscError, match=rf"^{name} = "):
        VscGains(**{name: value})


def test_vsc_error_is_a_value_error():
    assert issubclass(VscError, ValueError)


@pytest.mark.parametrize(
    "c",
    [
        ((-100.0, -100.0), (-100.0, 100.0)),
        ((-100.0, -100.0, -100.0),),
        ((-100.0, -100.0, -100.0), (-100.0, 100.0, 100.0), (0.0, 0.0, 0.0)),
        ((-100.0, -100.0, -100.0), (-100.0, 100.0)),
    ],
    ids=["2x2", "1x3", "3x3", "ragged"],
)
def test_gains_reject_a_malformed_c(c):
    with pytest.raises(VscError, match=r"\bC\b"):
        VscGains(C=c)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_gains_reject_a_non_finite_c(bad):
    with pytest.raises(VscError, match=r"^C = "):
        VscGains(C=((-100.0, bad, -100.0), (-100.0, 100.0, 100.0)))


@settings(max_examples=100, deadline=None)
@given(
    k=st.floats(0.0, 1e6),
    k1=st.floats(0.0, 1e6),
    phi=st.floats(0.0, 1e3),
    c=st.lists(st.floats(-1e4, 1e4), min_size=6, max_size=6),
)
def test_gains_accept_every_finite_non_negative_value(k, k1, phi, c):
    gains = VscGains(C=(tuple(c[:3]), tuple(c[3:])), k=k, k1=k1, boundary_layer=phi)
    assert (gains.k, gains.k1, gains.boundary_layer) == (k, k1, phi)


def test_default_gains_are_the_papers():
    gains = VscGains()
    assert (gains.C, gains.k, gains.k1, gains.boundary_layer) == (PAPER_C, 0.0, 1.0, 0.0)
