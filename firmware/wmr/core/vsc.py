"""The variable structure (sliding-mode) tracker of paper 1: eqs. (3), (4), (6)-(8), as a pure function.

Sign convention (the one under which the paper's printed C is stable; see docs/wmr.md, "The VSC convention"):

- posture error p_ec = Rot(theta_c)^T (p_r - p_c), eq. (3), reference minus current;
- velocity error q_e = (v_e, w_e) with v_e = v_c - v_r (as printed) and w_e = w_r - w_c, which is
  d(theta_ec)/dt, exactly as the paper's own example in Section 4.3 uses it (s_2 = theta_ec_dot +
  c_6 theta_ec). Written with E = diag(1, -1): q_e = E (q_c - q_r).

Taken literally (q_e = q_c - q_r in both rows), the printed C = [[-100, -100, -100], [-100, 100, 100]]
gives sliding dynamics (17) whose linearization has an eigenvalue near +141 1/s at rest. With the
convention above the same C gives, along the trajectory (v_r > 0), the characteristic polynomial
lambda^3 + 200 lambda^2 + (20000 + 100 v_r) lambda + 20000 v_r (w_r = 0), all roots in the left half
plane (tests/unit/test_vsc.py computes the eigenvalues over the trajectory's (v_r, w_r) range).

Control law, eq. (6)-(8) in this convention:

    s = q_e + C p_ec
    u = -k s - k1 sgn(s) - C f(p_ec, q_r, q_c)              (f: eq. 4)
    tau = H(beta) (q_r_dot + E u) + G(beta, q_c)             (eq. 7; E maps u back to q_c's axes)

so that s_dot = u + C p_ec_dot = -k s - k1 sgn(s) on the nominal model. ``boundary_layer`` phi > 0
replaces sgn(s) by sat(s / phi) (each component), trading chattering for a band |s| <= phi.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

from firmware.common.core.tracking_error import Posture, posture_error, posture_error_rate
from firmware.common.core.trajectory import ReferenceSample
from firmware.wmr.core.model import NominalWmr, apply_terms

PAPER_C = ((-100.0, -100.0, -100.0), (-100.0, 100.0, 100.0))


class VscError(ValueError):
    """Gains the VSC cannot run with."""


@dataclass(frozen=True)
class VscGains:
    """C (2x3) [1/s, 1/s, 1/s ; 1/(m s)... per row: v_e and w_e per unit posture error], k [1/s], k1 [m/s^2, rad/s^2].

    ``boundary_layer`` 0 is the paper's sign function; phi > 0 the saturation sat(s / phi).
    """

    C: tuple[tuple[float, float, float], tuple[float, float, float]] = PAPER_C
    k: float = 0.0
    k1: float = 1.0
    boundary_layer: float = 0.0

    def __post_init__(self) -> None:
        rows = self.C
        try:
            shape_ok = len(rows) == 2 and all(len(row) == 3 for row in rows)
            numbers_ok = shape_ok and all(isinstance(c, int | float) for row in rows for c in row)
        except TypeError:
            shape_ok = numbers_ok = False
        if not shape_ok:
            raise VscError(f"C must be 2 rows of 3 gains, not {rows!r}")
        if not numbers_ok:
            raise VscError(f"C must hold numbers, not {rows!r}")
        for name, value in (("k", self.k), ("k1", self.k1), ("boundary_layer", self.boundary_layer)):
            if not math.isfinite(value):
                raise VscError(f"{name} = {value} is not a finite number")
            if value < 0:
                raise VscError(f"{name} = {value} must not be negative")
        if any(not math.isfinite(c) for row in rows for c in row):
            raise VscError(f"C = {rows} holds a NaN or infinite gain")


# What the path generator hands the tracker each tick: p_r, q_r and dq_r/dt.
Reference = ReferenceSample


class VscOutput(NamedTuple):
    tau_r_nm: float
    tau_l_nm: float
    p_ec: Posture
    v_e_mps: float  # v_c - v_r
    w_e_radps: float  # w_r - w_c
    s: tuple[float, float]


def velocity_error(v_c_mps: float, w_c_radps: float, v_r_mps: float, w_r_radps: float) -> tuple[float, float]:
    """q_e in this module's convention: (v_c - v_r, w_r - w_c)."""
    return v_c_mps - v_r_mps, w_r_radps - w_c_radps


def velocity_from_error(v_e_mps: float, w_e_radps: float, v_r_mps: float, w_r_radps: float) -> tuple[float, float]:
    """q_c for a velocity error q_e: the inverse of :func:`velocity_error`."""
    return v_r_mps + v_e_mps, w_r_radps - w_e_radps


def _switch(value: float, boundary_layer: float) -> float:
    if boundary_layer > 0.0:
        return max(-1.0, min(1.0, value / boundary_layer))
    return (value > 0.0) - (value < 0.0)


def vsc_torques(
    reference: Sequence[float],
    posture: Posture,
    v_c_mps: float,
    w_c_radps: float,
    beta_rad: float,
    gains: VscGains,
    model: NominalWmr,
    terms: tuple | None = None,
) -> VscOutput:
    """Wheel torques (tau_R, tau_L) [N m] of the VSC for one tick; ``reference`` as :class:`Reference`.

    ``terms``: (H, G) of ``model`` at (beta, q_c) when the caller has them already.
    """
    x_r, y_r, theta_r, v_r, w_r, v_r_dot, w_r_dot = reference
    p_ec = posture_error(Posture(x_r, y_r, theta_r), posture)
    v_e, w_e = velocity_error(v_c_mps, w_c_radps, v_r, w_r)
    rate = posture_error_rate(p_ec, v_r, w_r, v_c_mps, w_c_radps)
    (c1, c2, c3), (c4, c5, c6) = gains.C
    s1 = v_e + c1 * p_ec[0] + c2 * p_ec[1] + c3 * p_ec[2]
    s2 = w_e + c4 * p_ec[0] + c5 * p_ec[1] + c6 * p_ec[2]
    cf1 = c1 * rate[0] + c2 * rate[1] + c3 * rate[2]
    cf2 = c4 * rate[0] + c5 * rate[1] + c6 * rate[2]
    u1 = -gains.k * s1 - gains.k1 * _switch(s1, gains.boundary_layer) - cf1
    u2 = -gains.k * s2 - gains.k1 * _switch(s2, gains.boundary_layer) - cf2
    # E u with E = diag(1, -1): the w row of q_e runs opposite to w_c.
    h, g = terms if terms is not None else model.terms(beta_rad, v_c_mps, w_c_radps)
    tau_r, tau_l = apply_terms(h, g, v_r_dot + u1, w_r_dot - u2)
    return VscOutput(tau_r, tau_l, p_ec, v_e, w_e, (s1, s2))


def sliding_dynamics_jacobian(
    C: Sequence[Sequence[float]], v_r_mps: float, w_r_radps: float, *, literal: bool = False
) -> tuple[tuple[float, ...], ...]:
    """Jacobian at p_ec = 0 of the sliding dynamics (17), p_ec_dot = f(p_ec, q_r, q_c) with s = 0.

    On the surface q_e = -C p_ec, so q_c follows from the velocity-error convention
    (:func:`velocity_from_error`, the inverse of what the controller uses); ``literal`` uses
    q_e = q_c - q_r in both rows instead (the reading docs/wmr.md warns about). Central differences of
    eq. (4).
    """

    def q_c_on_surface(p: Posture) -> tuple[float, float]:
        e1 = -(C[0][0] * p[0] + C[0][1] * p[1] + C[0][2] * p[2])
        e2 = -(C[1][0] * p[0] + C[1][1] * p[1] + C[1][2] * p[2])
        if literal:
            return v_r_mps + e1, w_r_radps + e2
        return velocity_from_error(e1, e2, v_r_mps, w_r_radps)

    def f(p: Posture) -> tuple[float, float, float]:
        v_c, w_c = q_c_on_surface(p)
        return posture_error_rate(p, v_r_mps, w_r_radps, v_c, w_c)

    h = 1e-7
    columns = []
    for j in range(3):
        plus = [0.0, 0.0, 0.0]
        minus = [0.0, 0.0, 0.0]
        plus[j], minus[j] = h, -h
        fp, fm = f(Posture(*plus)), f(Posture(*minus))
        columns.append([(a - b) / (2 * h) for a, b in zip(fp, fm, strict=True)])
    return tuple(tuple(columns[j][i] for j in range(3)) for i in range(3))
