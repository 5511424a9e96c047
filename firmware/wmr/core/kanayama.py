"""Baseline tracker: Kanayama's kinematic law with a computed-torque velocity loop on the nominal model.

Kanayama, Kimura, Miyazaki, Noguchi (1990), "A stable tracking control method for an autonomous mobile
robot", eq. (3)-(4) there, on the error posture p_e = p_ec of paper 1, eq. (3):

    v_cmd = v_r cos(theta_e) + K_x x_e
    w_cmd = w_r + v_r (K_y y_e + K_theta sin(theta_e))

Kanayama assumes the robot follows q_cmd at once ("perfect velocity tracking"). The wmr has dynamics,
eq. (5), so a velocity loop on the nominal model turns q_cmd into torques:

    q_dot_d = d(q_cmd)/dt + K_v (q_cmd - q_c)
    tau     = H(beta) q_dot_d + G(beta, q_c)           (= NominalWmr.torques(beta, v_c, w_c, *q_dot_d))

d(q_cmd)/dt is analytic: the chain rule through the reference accelerations dq_r/dt and the error rate of
eq. (4) (Lemma 1), evaluated at the measured velocity q_c. On the nominal model this makes the velocity
error e = q_cmd - q_c obey e_dot = -K_v e exactly, so the loop adds a first-order lag 1/K_v behind
Kanayama's law. Same inputs and torque outputs as the VSC of eq. (7)-(8), for side-by-side runs. No state,
no clock, no saturation (the shell's torque limits apply downstream).

Frame: x forward, y left, theta CCW; q = (v [m/s], w [rad/s]); torques (tau_R, tau_L) [N m] positive driving
forward.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import NamedTuple

from firmware.common.core.tracking_error import Posture, posture_error, posture_error_rate
from firmware.common.core.trajectory import ReferenceSample
from firmware.wmr.core.model import NominalWmr


@dataclass(frozen=True)
class KanayamaGains:
    """Gains of Kanayama et al. (1990) and of the velocity loop.

    K_x, K_y, K_theta are Kanayama's published values. Linearised about zero error at constant v_r, the
    lateral and heading errors obey y_e'' + K_theta v_r y_e' + K_y v_r^2 y_e = 0: natural frequency
    v_r sqrt(K_y) = 8 v_r rad/s and damping K_theta / (2 sqrt(K_y)) = 1, critically damped for every v_r
    (K_y = K_theta^2 / 4; Kanayama quotes it for v_r = 1 m/s) — at the paper trajectory's 0.4 m/s a double
    pole at -3.2 1/s; the longitudinal error decays at K_x = 10 1/s.

    K_v = 50 1/s puts the velocity loop's pole (-50 1/s) 5x faster than the fastest kinematic pole (K_x),
    so the kinematic law sees near-perfect velocity tracking, which is Kanayama's stability assumption. It
    is also at least as fast as the VSC's reaching phase with k1 = 1 (paper 1, Fig. 5): s_dot = -k1 sgn(s)
    cuts a velocity error at 1 m/s^2 whatever its size, the linear loop at K_v |e|, which is faster for every
    error above k1 / K_v = 0.02 m/s, and within that band the lag settles in 1 / K_v = 20 ms. Much higher
    K_v would amplify velocity-measurement noise into torque (tau ~ H K_v e) at a 1 kHz loop.
    """

    k_x_per_s: float = 10.0
    k_y_per_m2: float = 64.0
    k_theta_per_m: float = 16.0
    k_v_per_s: float = 50.0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"KanayamaGains.{f.name} must be a positive finite number, not {value!r}")


class KanayamaCommand(NamedTuple):
    """Kanayama's velocity command q_cmd and its analytic time derivative."""

    v_cmd_mps: float
    w_cmd_radps: float
    v_cmd_dot_mps2: float
    w_cmd_dot_radps2: float


class KanayamaOutput(NamedTuple):
    tau_r_nm: float
    tau_l_nm: float
    p_ec: Posture  # error posture, eq. (3): the reference seen from the robot [m, m, rad]
    v_cmd_mps: float
    w_cmd_radps: float


def kanayama_command(
    reference: ReferenceSample, p_ec: Posture, v_c_mps: float, w_c_radps: float, gains: KanayamaGains
) -> KanayamaCommand:
    """q_cmd of Kanayama's law at error posture ``p_ec`` and its derivative along the motion at q_c.

    d/dt v_cmd = v_r_dot cos(theta_e) - v_r sin(theta_e) theta_e_dot + K_x x_e_dot
    d/dt w_cmd = w_r_dot + v_r_dot (K_y y_e + K_theta sin(theta_e))
                 + v_r (K_y y_e_dot + K_theta cos(theta_e) theta_e_dot)
    with (x_e_dot, y_e_dot, theta_e_dot) from eq. (4) at (q_r, q_c).
    """
    x_e, y_e, th_e = p_ec
    v_r, w_r = reference.v_mps, reference.w_radps
    c, s = math.cos(th_e), math.sin(th_e)
    k_x, k_y, k_th = gains.k_x_per_s, gains.k_y_per_m2, gains.k_theta_per_m
    steer = k_y * y_e + k_th * s
    x_e_dot, y_e_dot, th_e_dot = posture_error_rate(p_ec, v_r, w_r, v_c_mps, w_c_radps)
    return KanayamaCommand(
        v_r * c + k_x * x_e,
        w_r + v_r * steer,
        reference.v_dot_mps2 * c - v_r * s * th_e_dot + k_x * x_e_dot,
        reference.w_dot_radps2 + reference.v_dot_mps2 * steer + v_r * (k_y * y_e_dot + k_th * c * th_e_dot),
    )


def kanayama_torques(
    reference: ReferenceSample,
    posture: Posture,
    v_c_mps: float,
    w_c_radps: float,
    beta_rad: float,
    gains: KanayamaGains,
    model: NominalWmr,
) -> KanayamaOutput:
    """Wheel torques that track ``reference`` from the current ``posture`` and velocity (v_c, w_c).

    ``beta_rad``: caster angle of eq. (5). Pure: the same numbers give the same torques.
    """
    p_ec = posture_error(reference.posture, posture)
    cmd = kanayama_command(reference, p_ec, v_c_mps, w_c_radps, gains)
    v_dot_d = cmd.v_cmd_dot_mps2 + gains.k_v_per_s * (cmd.v_cmd_mps - v_c_mps)
    w_dot_d = cmd.w_cmd_dot_radps2 + gains.k_v_per_s * (cmd.w_cmd_radps - w_c_radps)
    tau_r, tau_l = model.torques(beta_rad, v_c_mps, w_c_radps, v_dot_d, w_dot_d)
    return KanayamaOutput(tau_r, tau_l, p_ec, cmd.v_cmd_mps, cmd.w_cmd_radps)
