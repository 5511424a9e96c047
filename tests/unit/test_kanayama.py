"""Baseline Kanayama tracker: the law by hand, G-torques at zero error, analytic d(q_cmd)/dt, closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

from firmware.common.core.tracking_error import Posture, posture_error
from firmware.common.core.trajectory import ReferenceSample, Trajectory, paper_trajectory
from firmware.wmr.core.kanayama import KanayamaGains, kanayama_command, kanayama_torques
from firmware.wmr.core.model import NominalWmr

GAINS = KanayamaGains()
MODEL = NominalWmr()


@pytest.fixture(scope="module")
def paper() -> Trajectory:
    return paper_trajectory()


def test_published_gains_are_the_defaults() -> None:
    assert (GAINS.k_x_per_s, GAINS.k_y_per_m2, GAINS.k_theta_per_m, GAINS.k_v_per_s) == (10.0, 64.0, 16.0, 50.0)
    # Critical damping of the lateral/heading loop: K_y = K_theta^2 / 4.
    assert GAINS.k_y_per_m2 == GAINS.k_theta_per_m**2 / 4.0


@pytest.mark.parametrize("field", ["k_x_per_s", "k_y_per_m2", "k_theta_per_m", "k_v_per_s"])
def test_gains_must_be_positive(field: str) -> None:
    with pytest.raises(ValueError, match=f"KanayamaGains.{field}"):
        KanayamaGains(**{field: 0.0})


def test_hand_computed_case() -> None:
    # Robot at the origin heading +x, reference 0.1 m ahead, 0.05 m left, heading 30 degrees:
    #   p_ec = (0.1, 0.05, pi/6) (eq. 3 with theta_c = 0 is just p_r - p_c); cos 30 = 0.8660254038, sin 30 = 0.5.
    # q_r = (0.5, 0.2), dq_r/dt = (0.2, -0.1); q_c = (0.4, 0.1); K = (10, 64, 16), K_v = 50.
    #   v_cmd = 0.5 * 0.8660254038 + 10 * 0.1                              = 1.4330127019
    #   steer = K_y y_e + K_theta sin(theta_e) = 64 * 0.05 + 16 * 0.5        = 11.2
    #   w_cmd = 0.2 + 0.5 * 11.2                                           = 5.8
    # eq. (4): x_e' = y_e w_c - v_c + v_r cos = 0.005 - 0.4 + 0.4330127019  = 0.0380127019
    #          y_e' = -x_e w_c + v_r sin      = -0.01 + 0.25                = 0.24
    #          theta_e' = w_r - w_c           = 0.2 - 0.1                   = 0.1
    #   v_cmd' = 0.2 * 0.8660254038 - 0.5 * 0.5 * 0.1 + 10 * 0.0380127019   = 0.5283320998
    #   w_cmd' = -0.1 + 0.2 * 11.2 + 0.5 * (64 * 0.24 + 16 * 0.8660254038 * 0.1)
    #          = -0.1 + 2.24 + 0.5 * (15.36 + 1.3856406461)                 = 10.5128203230
    #   q_dot_d = q_cmd' + K_v (q_cmd - q_c)
    #           = (0.5283320998 + 50 * 1.0330127019, 10.5128203230 + 50 * 5.7) = (52.1789671948, 295.5128203230)
    reference = ReferenceSample(0.1, 0.05, math.pi / 6.0, 0.5, 0.2, 0.2, -0.1)
    posture, beta = Posture(0.0, 0.0, 0.0), 0.3
    cmd = kanayama_command(reference, posture_error(reference.posture, posture), 0.4, 0.1, GAINS)
    assert cmd == pytest.approx((1.4330127019, 5.8, 0.5283320998, 10.5128203230), abs=1e-9)

    out = kanayama_torques(reference, posture, 0.4, 0.1, beta, GAINS, MODEL)
    assert out.p_ec == pytest.approx((0.1, 0.05, math.pi / 6.0), abs=1e-15)
    assert (out.v_cmd_mps, out.w_cmd_radps) == pytest.approx((1.4330127019, 5.8), abs=1e-9)
    (h11, h12), (h21, h22) = MODEL.h(beta)
    g1, g2 = MODEL.g(beta, 0.4, 0.1)
    v_dot_d, w_dot_d = 52.1789671948, 295.5128203230
    assert out.tau_r_nm == pytest.approx(h11 * v_dot_d + h12 * w_dot_d + g1, abs=1e-8)
    assert out.tau_l_nm == pytest.approx(h21 * v_dot_d + h22 * w_dot_d + g2, abs=1e-8)


@pytest.mark.parametrize(
    ("v_r", "w_r", "theta_r", "beta"),
    [(0.4, 0.0, 0.0, 0.0), (0.3, 0.5, 1.2, 0.4), (0.5, -0.8, -2.9, -1.1), (0.0, 0.0, 0.7, 2.0)],
)
def test_zero_error_and_zero_reference_acceleration_gives_exactly_g(v_r, w_r, theta_r, beta) -> None:
    reference = ReferenceSample(1.5, -0.7, theta_r, v_r, w_r, 0.0, 0.0)
    out = kanayama_torques(reference, reference.posture, v_r, w_r, beta, GAINS, MODEL)
    assert tuple(out.p_ec) == (0.0, 0.0, 0.0)
    assert (out.v_cmd_mps, out.w_cmd_radps) == (v_r, w_r)
    assert (out.tau_r_nm, out.tau_l_nm) == MODEL.g(beta, v_r, w_r)


def q_c_of(t: float) -> tuple[float, float]:
    """A measured velocity that is not the command: smooth, so the posture it drives is smooth too."""
    return 0.35 + 0.05 * math.sin(3.0 * t), 0.3 * math.cos(2.0 * t)


def posture_rate(t: float, p: np.ndarray) -> np.ndarray:
    v, w = q_c_of(t)
    return np.array([v * math.cos(p[2]), v * math.sin(p[2]), w])


def test_torques_use_the_analytic_derivative_of_the_command(paper: Trajectory) -> None:
    # Along 0.4 s inside the first (left) curve, with an offset robot moving at q_c(t): the analytic
    # d(q_cmd)/dt agrees with central differences of q_cmd, and the torques are model.torques with it.
    h, t0, n = 1e-3, 5.6, 400
    p = np.array(paper.sample(t0).posture) + np.array([-0.03, 0.04, -0.1])
    ts, postures = [t0], [p.copy()]
    for k in range(n):  # RK4 on eq. (2) at q_c(t)
        t = t0 + k * h
        k1 = posture_rate(t, p)
        k2 = posture_rate(t + h / 2, p + h / 2 * k1)
        k3 = posture_rate(t + h / 2, p + h / 2 * k2)
        k4 = posture_rate(t + h, p + h * k3)
        p = p + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        ts.append(t + h)
        postures.append(p.copy())

    def command(i: int):
        ref, v_c, w_c = paper.sample(ts[i]), *q_c_of(ts[i])
        return kanayama_command(ref, posture_error(ref.posture, Posture(*postures[i])), v_c, w_c, GAINS)

    commands = [command(i) for i in range(n + 1)]
    worst = 0.0
    for i in range(1, n, 7):
        fd_v = (commands[i + 1].v_cmd_mps - commands[i - 1].v_cmd_mps) / (2 * h)
        fd_w = (commands[i + 1].w_cmd_radps - commands[i - 1].w_cmd_radps) / (2 * h)
        assert (commands[i].v_cmd_dot_mps2, commands[i].w_cmd_dot_radps2) == pytest.approx((fd_v, fd_w), abs=2e-4)
        worst = max(worst, abs(fd_w))

        ref, (v_c, w_c), beta = paper.sample(ts[i]), q_c_of(ts[i]), 0.2 + ts[i]
        out = kanayama_torques(ref, Posture(*postures[i]), v_c, w_c, beta, GAINS, MODEL)
        v_dot_d = fd_v + GAINS.k_v_per_s * (out.v_cmd_mps - v_c)
        w_dot_d = fd_w + GAINS.k_v_per_s * (out.w_cmd_radps - w_c)
        expected = MODEL.torques(beta, v_c, w_c, v_dot_d, w_dot_d)
        assert (out.tau_r_nm, out.tau_l_nm) == pytest.approx(expected, abs=1e-3)
    assert worst > 0.1  # the segment exercises the derivative


def simulate_kinematic_loop(
    paper: Trajectory, p0: Posture, dt_s: float = 0.005, extra_s: float = 2.0
) -> tuple[np.ndarray, np.ndarray]:
    """Eq. (2) with a velocity loop that lags q_cmd by 1/K_v: q_c_dot = K_v (q_cmd - q_c); RK4 at dt_s.

    Returns times and |p_ec| components (x_e, y_e, theta_e) at every step.
    """

    def rate(t: float, s: np.ndarray) -> np.ndarray:
        ref = paper.sample(t)
        p_ec = posture_error(ref.posture, Posture(s[0], s[1], s[2]))
        cmd = kanayama_command(ref, p_ec, s[3], s[4], GAINS)
        k_v = GAINS.k_v_per_s
        return np.array(
            [
                s[3] * math.cos(s[2]),
                s[3] * math.sin(s[2]),
                s[4],
                k_v * (cmd.v_cmd_mps - s[3]),
                k_v * (cmd.w_cmd_radps - s[4]),
            ]
        )

    state = np.array([*p0, 0.0, 0.0])
    n = round((paper.duration_s + extra_s) / dt_s)
    times, errors = [], []
    for k in range(n + 1):
        t = k * dt_s
        ref = paper.sample(t)
        times.append(t)
        errors.append(posture_error(ref.posture, Posture(*state[:3])))
        k1 = rate(t, state)
        k2 = rate(t + dt_s / 2, state + dt_s / 2 * k1)
        k3 = rate(t + dt_s / 2, state + dt_s / 2 * k2)
        k4 = rate(t + dt_s, state + dt_s * k3)
        state = state + dt_s / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(times), np.abs(np.array(errors))


def test_closed_loop_error_shrinks_along_the_paper_trajectory(paper: Trajectory) -> None:
    # Start 5 cm behind, 8 cm to the right, 0.15 rad off, at rest.
    times, err = simulate_kinematic_loop(paper, Posture(-0.05, -0.08, 0.15))
    position = np.hypot(err[:, 0], err[:, 1])
    assert position[0] == pytest.approx(math.hypot(0.05, 0.08))

    def worst_after(t_s: float) -> tuple[float, float]:
        later = times >= t_s
        return float(position[later].max()), float(err[later, 2].max())

    # Kanayama corrects lateral and heading errors only while v_r > 0: once the reference has moved for a
    # few time constants (1 / (8 v_r) = 0.3 s at 0.4 m/s, 1 / K_x = 0.1 s) the start error is gone ...
    assert worst_after(2.5)[0] < 0.1 * position[0]
    assert worst_after(2.5)[1] < 0.1 * 0.15
    # ... and through both curves and the stop what remains is the velocity loop's lag (1 / K_v = 20 ms
    # behind q_cmd, with no feedforward in this idealised loop): under a millimetre and 5 mrad ...
    assert worst_after(3.0) < (1e-3, 5e-3)
    # ... which decays to nothing once the reference is at rest.
    assert position[-1] < 1e-6 and err[-1, 2] < 1e-6


def test_pure_same_inputs_same_torques(paper: Trajectory) -> None:
    ref = paper.sample(7.3)
    args = (ref, Posture(ref.x_m + 0.02, ref.y_m - 0.01, ref.theta_rad + 0.05), 0.38, 0.4, -0.3, GAINS, MODEL)
    assert kanayama_torques(*args) == kanayama_torques(*args)
