"""Physics of the wmr (paper 1, eq. 5): pure functions of state, wheel torques and step size.

tau = H(beta) q_dot + G(beta, q), with H and G derived from the Lagrangian (tools/derive_wmr_dynamics.py,
generated into :mod:`plant_sim.wmr.model_generated`; the firmware's copy is the same code on purpose, see
firmware.wmr.core.model), and the kinematics

    x_dot = v cos(theta),  y_dot = v sin(theta),  theta_dot = w,
    beta_dot = (sin(beta) v - (d + l cos(beta)) w) / d,
    phi_R_dot = (v + B w) / r,  phi_L_dot = (v - B w) / r     (B = D / 2, the half track).

Conventions (as in protocol/): x forward, y left, theta and w counter-clockwise seen from above; wheel
torques and wheel angles positive when that wheel drives the robot forward; beta from the body x axis to
the caster rod (a trailing caster in forward motion sits at beta = pi).

Friction the firmware does not know acts at each wheel against its spin: viscous c_v phi_dot and
Coulomb tau_c tanh(phi_dot / 0.01 rad/s) (smoothed so that the fixed-step integrator stays accurate).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, replace
from typing import NamedTuple

from plant_sim.wmr.model_generated import (
    coriolis_vector,
    coriolis_vector_constants,
    coriolis_vector_with,
    inertia_matrix,
    inertia_matrix_constants,
    inertia_matrix_with,
    kinetic_energy_matrix,
)

COULOMB_SMOOTHING_RADPS = 0.01


@dataclass(frozen=True)
class WmrBody:
    """The robot's physical parameters: Table 1 of paper 1, and what the paper leaves open (see module doc)."""

    mass_kg: float = 20.0  # M, body
    diameter_m: float = 0.5  # D, body disc; also the track width (wheels at the rim)
    cog_x_m: float = 0.05  # a, centre of mass ahead of the axle midpoint C
    cog_y_m: float = 0.05  # b, centre of mass left of C
    wheel_radius_m: float = 0.07  # r
    wheel_mass_kg: float = 0.2  # m
    caster_offset_m: float = 0.25  # l, caster pivot ahead of C
    caster_rod_m: float = 0.05  # d
    caster_radius_m: float = 0.02  # r_A
    caster_mass_kg: float = 0.1  # m_A
    wheel_viscous_nm_per_radps: float = 0.0
    wheel_coulomb_nm: float = 0.0

    @property
    def half_track_m(self) -> float:
        return self.diameter_m / 2.0

    @functools.cached_property
    def model_params(self) -> tuple[float, ...]:
        """(M, D, a, b, r, m, l, d, r_A, m_A), the argument order of the generated model."""
        return (
            self.mass_kg,
            self.diameter_m,
            self.cog_x_m,
            self.cog_y_m,
            self.wheel_radius_m,
            self.wheel_mass_kg,
            self.caster_offset_m,
            self.caster_rod_m,
            self.caster_radius_m,
            self.caster_mass_kg,
        )

    @functools.cached_property
    def rates_constants(self) -> tuple:
        """What the integrator's inner loop reads of the body, gathered once (it runs four times a step):
        (r, B, has friction, d, l, H's constants, G's constants) (plant_sim.wmr.model_generated)."""
        params = self.model_params
        return (
            self.wheel_radius_m,
            self.half_track_m,
            bool(self.wheel_viscous_nm_per_radps or self.wheel_coulomb_nm),
            self.caster_rod_m,
            self.caster_offset_m,
            inertia_matrix_constants(params),
            coriolis_vector_constants(params),
        )

    def with_payload(self, extra_mass_fraction: float, cog_scale: float) -> WmrBody:
        """The same robot carrying a payload: body mass times (1 + fraction), CoG offsets times ``cog_scale``."""
        return replace(
            self,
            mass_kg=self.mass_kg * (1.0 + extra_mass_fraction),
            cog_x_m=self.cog_x_m * cog_scale,
            cog_y_m=self.cog_y_m * cog_scale,
        )


class WmrState(NamedTuple):
    """Full state of the plant (ground truth; never on the bus)."""

    x_m: float = 0.0
    y_m: float = 0.0
    theta_rad: float = 0.0
    v_mps: float = 0.0
    w_radps: float = 0.0
    beta_rad: float = math.pi  # trailing caster
    phi_r_rad: float = 0.0
    phi_l_rad: float = 0.0


def wheel_rates_radps(v_mps: float, w_radps: float, body: WmrBody) -> tuple[float, float]:
    """(phi_R_dot, phi_L_dot) for body velocity (v, w)."""
    r, half = body.wheel_radius_m, body.half_track_m
    return (v_mps + half * w_radps) / r, (v_mps - half * w_radps) / r


def friction_torques_nm(phi_r_dot: float, phi_l_dot: float, body: WmrBody) -> tuple[float, float]:
    """Friction torque at each wheel, opposing its spin (positive values drive forward)."""
    c_v, tau_c = body.wheel_viscous_nm_per_radps, body.wheel_coulomb_nm
    if c_v == 0.0 and tau_c == 0.0:
        return 0.0, 0.0
    return (
        -c_v * phi_r_dot - tau_c * math.tanh(phi_r_dot / COULOMB_SMOOTHING_RADPS),
        -c_v * phi_l_dot - tau_c * math.tanh(phi_l_dot / COULOMB_SMOOTHING_RADPS),
    )


def accelerations(beta: float, v: float, w: float, tau_r: float, tau_l: float, params: tuple) -> tuple[float, float]:
    """q_dot = H(beta)^-1 (tau - G(beta, q)) for wheel torques (tau_R, tau_L) [N m]."""
    return _accelerations(inertia_matrix(beta, params), coriolis_vector(beta, v, w, params), tau_r, tau_l)


def _accelerations(h: tuple, g: tuple, tau_r: float, tau_l: float) -> tuple[float, float]:
    (h11, h12), (h21, h22) = h
    (g1,), (g2,) = g
    f1, f2 = tau_r - g1, tau_l - g2
    det = h11 * h22 - h12 * h21
    return (h22 * f1 - h12 * f2) / det, (h11 * f2 - h21 * f1) / det


def derivative(state: WmrState, tau_r_nm: float, tau_l_nm: float, body: WmrBody) -> tuple[float, ...]:
    """d(state)/dt for motor torques (tau_R, tau_L); friction is added here."""
    return _rates(
        state.theta_rad, state.v_mps, state.w_radps, state.beta_rad, tau_r_nm, tau_l_nm, body, body.rates_constants
    )


def _rates(
    theta: float, v: float, w: float, beta: float, tau_r: float, tau_l: float, body: WmrBody, constants: tuple
) -> tuple[float, float, float, float, float, float, float, float]:
    """d(state)/dt on plain floats: the integrator's inner loop, and what :func:`derivative` returns.

    ``constants``: ``body.rates_constants``, passed in so that the loop does not look it up four times.
    """
    r, half, has_friction, d, l_caster, h_constants, g_constants = constants
    phi_r_dot, phi_l_dot = (v + half * w) / r, (v - half * w) / r
    if has_friction:
        fric_r, fric_l = friction_torques_nm(phi_r_dot, phi_l_dot, body)
        tau_r, tau_l = tau_r + fric_r, tau_l + fric_l
    h = inertia_matrix_with(beta, h_constants)
    g = coriolis_vector_with(beta, v, w, g_constants)
    v_dot, w_dot = _accelerations(h, g, tau_r, tau_l)
    beta_dot = (math.sin(beta) * v - (d + l_caster * math.cos(beta)) * w) / d
    return v * math.cos(theta), v * math.sin(theta), w, v_dot, w_dot, beta_dot, phi_r_dot, phi_l_dot


def rk4_step(state: WmrState, tau_r_nm: float, tau_l_nm: float, dt_s: float, body: WmrBody) -> WmrState:
    """One classic Runge-Kutta step of length ``dt_s`` with the torques held constant over it."""
    constants = body.rates_constants
    x, y, th, v, w, be, pr, pl = state
    h = 0.5 * dt_s
    a = _rates(th, v, w, be, tau_r_nm, tau_l_nm, body, constants)
    b = _rates(th + h * a[2], v + h * a[3], w + h * a[4], be + h * a[5], tau_r_nm, tau_l_nm, body, constants)
    c = _rates(th + h * b[2], v + h * b[3], w + h * b[4], be + h * b[5], tau_r_nm, tau_l_nm, body, constants)
    e = _rates(
        th + dt_s * c[2], v + dt_s * c[3], w + dt_s * c[4], be + dt_s * c[5], tau_r_nm, tau_l_nm, body, constants
    )
    k = dt_s / 6.0
    return WmrState(
        x + k * (a[0] + 2.0 * b[0] + 2.0 * c[0] + e[0]),
        y + k * (a[1] + 2.0 * b[1] + 2.0 * c[1] + e[1]),
        th + k * (a[2] + 2.0 * b[2] + 2.0 * c[2] + e[2]),
        v + k * (a[3] + 2.0 * b[3] + 2.0 * c[3] + e[3]),
        w + k * (a[4] + 2.0 * b[4] + 2.0 * c[4] + e[4]),
        be + k * (a[5] + 2.0 * b[5] + 2.0 * c[5] + e[5]),
        pr + k * (a[6] + 2.0 * b[6] + 2.0 * c[6] + e[6]),
        pl + k * (a[7] + 2.0 * b[7] + 2.0 * c[7] + e[7]),
    )


def kinetic_energy_j(state: WmrState, body: WmrBody) -> float:
    """T = q^T K(beta) q / 2: body, wheels and caster, translation and rotation."""
    (k11, k12), (k21, k22) = kinetic_energy_matrix(state.beta_rad, body.model_params)
    v, w = state.v_mps, state.w_radps
    return 0.5 * (k11 * v * v + (k12 + k21) * v * w + k22 * w * w)


def wheel_power_w(state: WmrState, tau_r_nm: float, tau_l_nm: float, body: WmrBody) -> float:
    """Mechanical power the wheel torques put in: tau_R phi_R_dot + tau_L phi_L_dot."""
    phi_r_dot, phi_l_dot = wheel_rates_radps(state.v_mps, state.w_radps, body)
    return tau_r_nm * phi_r_dot + tau_l_nm * phi_l_dot
