"""The firmware's nominal model of the wmr: eq. (5) with the parameters the firmware believes.

The plant may differ (payload, CoG shift, wheel radius error, friction): the firmware does not know.
H and G come from the same derivation as the plant's (tools/derive_wmr_dynamics.py), generated into
:mod:`firmware.wmr.core.model_generated`. The plant has its own copy on purpose, as a real robot's firmware
would: firmware and plant may not import each other (tests/unit/test_wmr_physics.py keeps both the script's output).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from firmware.wmr.core.model_generated import (
    coriolis_vector_constants,
    coriolis_vector_with,
    inertia_matrix_constants,
    inertia_matrix_with,
)


@dataclass(frozen=True)
class NominalWmr:
    """Table 1 of paper 1, as the firmware knows it (names as in the paper)."""

    M: float = 20.0  # body mass [kg]
    D: float = 0.5  # body diameter = track width [m]
    a: float = 0.05  # CoG ahead of C [m]
    b: float = 0.05  # CoG left of C [m]
    r: float = 0.07  # drive wheel radius [m]
    m: float = 0.2  # drive wheel mass [kg]
    l: float = 0.25  # caster pivot ahead of C [m]
    d: float = 0.05  # caster rod length [m]
    r_A: float = 0.02  # caster wheel radius [m]
    m_A: float = 0.1  # caster wheel mass [kg]

    @property
    def params(self) -> tuple[float, ...]:
        return (self.M, self.D, self.a, self.b, self.r, self.m, self.l, self.d, self.r_A, self.m_A)

    @property
    def half_track_m(self) -> float:
        return self.D / 2.0

    @functools.cached_property
    def _constants(self) -> tuple[tuple, tuple]:
        """What H and G need of the parameters (firmware.wmr.core.model_generated), computed once."""
        return inertia_matrix_constants(self.params), coriolis_vector_constants(self.params)

    def h(self, beta_rad: float) -> tuple[tuple[float, float], tuple[float, float]]:
        """H(beta): wheel torques (tau_R, tau_L) [N m] per unit (v_dot, w_dot)."""
        return inertia_matrix_with(beta_rad, self._constants[0])

    def g(self, beta_rad: float, v_mps: float, w_radps: float) -> tuple[float, float]:
        """G(beta, q) [N m]: the torques that hold q against Coriolis and centripetal effects."""
        (g1,), (g2,) = coriolis_vector_with(beta_rad, v_mps, w_radps, self._constants[1])
        return g1, g2

    def torques(self, beta_rad: float, v_mps: float, w_radps: float, v_dot: float, w_dot: float) -> tuple[float, float]:
        """tau = H(beta) q_dot + G(beta, q): the wheel torques for acceleration (v_dot, w_dot) at q."""
        return apply_terms(self.h(beta_rad), self.g(beta_rad, v_mps, w_radps), v_dot, w_dot)

    def terms(self, beta_rad: float, v_mps: float, w_radps: float) -> tuple:
        """(H(beta), G(beta, q)) evaluated once, for :func:`apply_terms` and :func:`accelerations`."""
        return self.h(beta_rad), self.g(beta_rad, v_mps, w_radps)

    def beta_rate_radps(self, beta_rad: float, v_mps: float, w_radps: float) -> float:
        """Caster kinematics of eq. (5): beta_dot = (sin(beta) v - (d + l cos(beta)) w) / d."""
        return (math.sin(beta_rad) * v_mps - (self.d + self.l * math.cos(beta_rad)) * w_radps) / self.d


def apply_terms(h, g, v_dot: float, w_dot: float) -> tuple[float, float]:
    """tau = H q_dot + G with H and G already evaluated."""
    (h11, h12), (h21, h22) = h
    return h11 * v_dot + h12 * w_dot + g[0], h21 * v_dot + h22 * w_dot + g[1]


def accelerations(h, g, tau_r_nm: float, tau_l_nm: float) -> tuple[float, float]:
    """q_dot = H^-1 (tau - G) with H and G already evaluated."""
    (h11, h12), (h21, h22) = h
    f1, f2 = tau_r_nm - g[0], tau_l_nm - g[1]
    det = h11 * h22 - h12 * h21
    return (h22 * f1 - h12 * f2) / det, (h11 * f2 - h21 * f1) / det
