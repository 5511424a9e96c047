"""The stepper's gyro balancer for 2-wheeled mode, on the rear or on the front wheels, driving while balancing.

With the structure motor holding the shear psi, the robot on two wheels is a wheeled inverted pendulum.
:func:`linear_model` linearizes it about its equilibrium, :func:`lqr` designs a state feedback on it (numpy
only), scheduled on psi, and :func:`balancer_step` runs it each tick:

    tau_wheel = -K(psi) . [pitch - pitch0(psi), pitch rate, x - x_ref, v - v_ref]

with the pitch from the gyro, x and v from the rolling wheel's encoder, x_ref and v_ref following the
velocity command (so it drives while balancing), saturation with anti-windup, and the structure motor
holding psi with gravity and reaction feedforwards. Details: docs/stepper.md, "The gyro balancer".

Signs as in protocol/vsbot.dbc: pitch positive front up; torques positive drive forward / shear forward.
Units: rad, rad/s, m, m/s, N m, s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from firmware.stepper.core.params import (
    GRAVITY_MPS2,
    NOMINAL,
    StepperParams,
    WheelPair,
    axle_x_m,
    balance_pitch_rad,
    parts_in_axle_frame,
    struct_gravity_torque_nm,
)

# -- the linear model ----------------------------------------------------------------------------------------


class Pendulum(NamedTuple):
    """The robot on one wheel pair at a fixed shear, as a wheeled inverted pendulum [SI units]."""

    body_mass_kg: float  # everything but the rolling wheel pair
    cog_distance_m: float  # from the rolling axle to the body's CoG
    body_inertia_kgm2: float  # about the body's CoG
    wheel_mass_kg: float
    wheel_inertia_kgm2: float  # spin inertia of the rolling pair
    armature_kgm2: float  # the wheel motor's rotor through its gearbox (turns with wheel minus leg)
    viscous_nm_per_radps: float
    wheel_radius_m: float
    pitch0_rad: float  # equilibrium pitch: CoG above the axle


def pendulum(params: StepperParams, psi_rad: float, on: WheelPair) -> Pendulum:
    """The pendulum the robot is on the ``on`` wheels with the shear held at ``psi_rad``."""
    parts = parts_in_axle_frame(params, psi_rad)
    rolling = 4 if on == "rear" else 5  # index of the rolling wheel pair
    body = [part for i, part in enumerate(parts) if i != rolling]
    x_axle = axle_x_m(params, on)
    mass = sum(part.mass_kg for part in body)
    cx = sum(part.mass_kg * (part.x_m - x_axle) for part in body) / mass
    cz = sum(part.mass_kg * part.z_m for part in body) / mass
    # Inertia about the body's own CoG: own inertias plus the parallel-axis terms.
    inertia = sum(
        part.inertia_kgm2 + part.mass_kg * ((part.x_m - x_axle - cx) ** 2 + (part.z_m - cz) ** 2) for part in body
    )
    r = params.wheel_radius_m
    return Pendulum(
        body_mass_kg=mass,
        cog_distance_m=math.hypot(cx, cz),
        body_inertia_kgm2=inertia,
        wheel_mass_kg=params.wheel_pair_mass_kg,
        wheel_inertia_kgm2=params.wheel_pair_mass_kg * r**2 / 2.0,  # two solid discs
        armature_kgm2=params.wheel_armature_kgm2,
        viscous_nm_per_radps=params.wheel_viscous_nm_per_radps,
        wheel_radius_m=r,
        pitch0_rad=balance_pitch_rad(params, psi_rad, on),
    )


def linear_model(p: Pendulum) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of the pendulum linearized about its equilibrium, state [pitch - pitch0, pitch rate, x, v]
    (x the axle's position [m], v its speed [m/s]), input the wheel torque [N m].

    Derived with the body's forward lean beta = pitch0 - pitch and the wheel's rolling angle x / r:
    kinetic energy (m_w + I_w / r^2) v^2 / 2 + J_a (v / r - beta')^2 / 2 + m_b |v_cog|^2 / 2 + I_b beta'^2 / 2,
    potential m_b g l cos(beta) (l is ``arm`` below); the motor torque works on the wheel-minus-leg angle
    x / r - beta.
    """
    m, arm, r, ja = p.body_mass_kg, p.cog_distance_m, p.wheel_radius_m, p.armature_kgm2
    mass = np.array(
        [
            [p.wheel_mass_kg + (p.wheel_inertia_kgm2 + ja) / r**2 + m, m * arm - ja / r],
            [m * arm - ja / r, p.body_inertia_kgm2 + m * arm**2 + ja],
        ]
    )
    inv = np.linalg.inv(mass)
    b = p.viscous_nm_per_radps
    # Generalized forces on (x, beta), linear in (x, beta, v, beta') and tau:
    #   Q_x = tau / r - b (v / r - beta') / r,   Q_beta = -tau + b (v / r - beta') + m g l beta
    stiffness = np.array([[0.0, 0.0], [0.0, m * GRAVITY_MPS2 * arm]])  # on (x, beta)
    damping = np.array([[-b / r**2, b / r], [b / r, -b]])  # on (v, beta')
    drive = np.array([1.0 / r, -1.0])
    # Second-order form in q = (x, beta): q'' = inv (stiffness q + damping q' + drive tau).
    a_q, a_qd, b_q = inv @ stiffness, inv @ damping, inv @ drive
    # To the state z = [e, e', x, v] with e = pitch - pitch0 = -beta (so beta = -e, beta' = -e').
    a = np.zeros((4, 4))
    a[0, 1] = 1.0
    a[2, 3] = 1.0
    # e'' = -beta''
    a[1] = [a_q[1, 1], a_qd[1, 1], -a_q[1, 0], -a_qd[1, 0]]
    # v' = x''
    a[3] = [-a_q[0, 1], -a_qd[0, 1], a_q[0, 0], a_qd[0, 0]]
    bvec = np.array([0.0, -b_q[1], 0.0, b_q[0]])
    return a, bvec.reshape(4, 1)


def care(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The stabilizing solution P of A'P + PA - P B R^-1 B' P + Q = 0 (continuous algebraic Riccati).

    From the Hamiltonian [[A, -B R^-1 B'], [-Q, -A']]: its n eigenvectors with negative real part span
    [U1; U2], and P = U2 U1^-1 (Laub's method; adequate for this 4-state model, well conditioned).
    """
    n = a.shape[0]
    hamiltonian = np.block([[a, -b @ np.linalg.solve(r, b.T)], [-q, -a.T]])
    values, vectors = np.linalg.eig(hamiltonian)
    stable = vectors[:, values.real < 0.0]
    if stable.shape[1] != n:
        raise ValueError("the Hamiltonian has eigenvalues on the imaginary axis: (A, B) not stabilizable")
    p = np.real(stable[n:, :] @ np.linalg.inv(stable[:n, :]))
    return (p + p.T) / 2.0


def lqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """State-feedback gain K (u = -K z) minimizing the integral of z'Qz + u'Ru."""
    return np.linalg.solve(r, b.T @ care(a, b, q, r))


@dataclass(frozen=True)
class LqrWeights:
    """Bryson's rule: each state's error [its unit] that costs as much as ``torque_nm`` of torque."""

    pitch_rad: float = 0.03
    pitch_rate_radps: float = 0.3
    # Position and speed weighted so that the drive loop settles in ~2 s (poles -1.4 +- 0.5j) and a 3 N s
    # push is driven back to within millimetres; looser (0.15 m, 0.2 m/s) leaves poles near -1 and a
    # 15 % overshoot in speed after a ramp, tighter (0.05 m) costs another 1.5 deg of pitch in a push.
    position_m: float = 0.08
    speed_mps: float = 0.1
    torque_nm: float = 3.0

    def matrices(self) -> tuple[np.ndarray, np.ndarray]:
        q = np.diag(
            [1.0 / self.pitch_rad**2, 1.0 / self.pitch_rate_radps**2, 1.0 / self.position_m**2, 1.0 / self.speed_mps**2]
        )
        return q, np.array([[1.0 / self.torque_nm**2]])


@dataclass(frozen=True)
class BalancerGains:
    """K on a grid of shear angles (linear interpolation between, held beyond the ends)."""

    psi_grid_rad: tuple[float, ...]
    gains: tuple[tuple[float, float, float, float], ...]  # per grid point: (pitch, rate, position, speed)

    def at(self, psi_rad: float) -> tuple[float, float, float, float]:
        grid = self.psi_grid_rad
        if psi_rad <= grid[0]:
            return self.gains[0]
        if psi_rad >= grid[-1]:
            return self.gains[-1]
        i = min(int((psi_rad - grid[0]) / (grid[1] - grid[0])), len(grid) - 2)
        w = (psi_rad - grid[i]) / (grid[i + 1] - grid[i])
        low, high = self.gains[i], self.gains[i + 1]
        return tuple((1.0 - w) * lo + w * hi for lo, hi in zip(low, high, strict=True))  # type: ignore[return-value]


def design_gains(
    params: StepperParams, on: WheelPair, weights: LqrWeights = LqrWeights(), points: int = 23
) -> BalancerGains:
    """LQR gains on ``points`` shear angles evenly across the full shear range."""
    q, r = weights.matrices()
    limit = params.struct_range_rad
    grid = tuple(-limit + 2.0 * limit * i / (points - 1) for i in range(points))
    gains = []
    for psi in grid:
        a, b = linear_model(pendulum(params, psi, on))
        k = lqr(a, b, q, r)[0]
        gains.append((float(k[0]), float(k[1]), float(k[2]), float(k[3])))
    return BalancerGains(grid, tuple(gains))


# -- the balancer step ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class BalancerParams:
    """The balancer for one wheel pair: :func:`balancer_params` designs its gains."""

    on: WheelPair
    gains: BalancerGains
    model: StepperParams = NOMINAL
    max_accel_mps2: float = 0.5  # ramp of the speed reference: accelerating needs a lean first
    max_position_error_m: float = 0.3  # a push farther than this is not driven all the way back
    speed_filter_s: float = 0.005  # low-pass of the encoder-differenced rates (0.1 rad/s per count at 1 kHz)
    # The shear's PD: ~1 kg m2 of beam and legs on the shear joint; 400 N m/rad and 40 N m s/rad give
    # about 20 rad/s, critically damped; the gravity feedforward keeps the PD's share small.
    psi_kp_nm_per_rad: float = 400.0
    psi_kd_nm_per_radps: float = 40.0
    reaction_feedforward: bool = True


def balancer_params(
    on: WheelPair, model: StepperParams = NOMINAL, weights: LqrWeights = LqrWeights(), **kwargs: float
) -> BalancerParams:
    """Design the gains for balancing on ``on`` and wrap them with the defaults (``kwargs`` override)."""
    return BalancerParams(on=on, gains=design_gains(model, on, weights), model=model, **kwargs)  # type: ignore[arg-type]


class BalancerInputs(NamedTuple):
    """One tick's measurements and commands."""

    pitch_rad: float  # attitude estimate, positive front up
    pitch_rate_radps: float  # gyro minus its bias estimate
    wheel_rad: float  # unwrapped encoder angle of the rolling wheel pair (against its leg), positive forward
    psi_rad: float  # unwrapped structure encoder: the shear
    psi_ref_rad: float  # the shear to hold (it sets the balance pitch)
    speed_cmd_mps: float = 0.0  # velocity command, positive forward
    # The pitch to hold [rad]; NaN (default): the balance pitch of the measured shear. Set when another
    # support holds the pitch (the other wheel pair landed on a step): the balancer then holds it there
    # against the shear's reaction while the shear moves the CoG off the rolling axle.
    pitch0_rad: float = math.nan


class BalancerState(NamedTuple):
    initialized: bool = False
    last_wheel_rad: float = 0.0
    last_psi_rad: float = 0.0
    wheel_rate_radps: float = 0.0  # filtered, against the leg
    psi_rate_radps: float = 0.0  # filtered
    x_m: float = 0.0  # the rolling axle's position (odometry), forward
    speed_mps: float = 0.0
    x_ref_m: float = 0.0
    speed_ref_mps: float = 0.0
    pitch0_rad: float = 0.0  # the equilibrium pitch in use


class BalancerOutput(NamedTuple):
    front_nm: float
    rear_nm: float
    struct_nm: float
    wheel_saturated: bool  # the wheel torque hit its limit this tick


def initial_balancer() -> BalancerState:
    return BalancerState()


def wheel_torque_bounds_nm(model: StepperParams, speed_radps: float) -> tuple[float, float]:
    """(low, high) [N m] the wheel motor can deliver at output speed ``speed_radps`` (current limit and
    back-EMF: full torque against the motion, less and less with it)."""
    return _bounds(model.wheel_peak_torque_nm, speed_radps / model.wheel_no_load_speed_radps)


def struct_torque_bounds_nm(model: StepperParams, psi_rate_radps: float) -> tuple[float, float]:
    """(low, high) torque [N m] the structure motor can give at this shear rate (the same DC-motor law)."""
    return _bounds(model.struct_peak_torque_nm, psi_rate_radps / model.struct_no_load_speed_radps)


def _bounds(peak: float, ratio: float) -> tuple[float, float]:
    return max(-peak, -peak * (1.0 + ratio)), min(peak, peak * (1.0 - ratio))


def balancer_step(
    state: BalancerState, inputs: BalancerInputs, params: BalancerParams, dt_s: float
) -> tuple[BalancerState, BalancerOutput]:
    """One tick of the balancer: the new state and the three motor torques [N m]."""
    model = params.model
    r = model.wheel_radius_m
    if not state.initialized:
        # First sample: the rates are unknown (zero), the reference is where the robot stands.
        x = r * (inputs.wheel_rad + inputs.psi_rad - inputs.pitch_rad)
        state = BalancerState(True, inputs.wheel_rad, inputs.psi_rad, 0.0, 0.0, x, 0.0, x, 0.0)
    alpha = dt_s / (params.speed_filter_s + dt_s)
    wheel_rate = state.wheel_rate_radps + alpha * (
        (inputs.wheel_rad - state.last_wheel_rad) / dt_s - state.wheel_rate_radps
    )
    psi_rate = state.psi_rate_radps + alpha * ((inputs.psi_rad - state.last_psi_rad) / dt_s - state.psi_rate_radps)
    x = r * (inputs.wheel_rad + inputs.psi_rad - inputs.pitch_rad)
    speed = r * (wheel_rate + psi_rate - inputs.pitch_rate_radps)

    step = params.max_accel_mps2 * dt_s
    speed_ref = state.speed_ref_mps + max(-step, min(step, inputs.speed_cmd_mps - state.speed_ref_mps))
    bound = params.max_position_error_m
    x_ref = x + max(-bound, min(bound, state.x_ref_m + speed_ref * dt_s - x))

    # The CoG is where the measured shear puts it, so the equilibrium follows the measured psi.
    pitch0 = inputs.pitch0_rad
    if not math.isfinite(pitch0):
        pitch0 = balance_pitch_rad(model, inputs.psi_rad, params.on)
    k_pitch, k_rate, k_x, k_v = params.gains.at(inputs.psi_rad)
    error = (inputs.pitch_rad - pitch0, inputs.pitch_rate_radps, x - x_ref, speed - speed_ref)
    wanted = -(k_pitch * error[0] + k_rate * error[1] + k_x * error[2] + k_v * error[3])
    low, high = wheel_torque_bounds_nm(model, wheel_rate)
    torque = max(low, min(high, wanted))
    saturated = torque != wanted
    if saturated and k_x != 0.0:
        # Back-calculation: move x_ref so that the position term alone accounts for the excess (within
        # the position error's bound), so the reference cannot run away while the torque is at its limit.
        x_ref = x + max(-bound, min(bound, x_ref - (wanted - torque) / k_x - x))

    front, rear = (0.0, torque) if params.on == "rear" else (torque, 0.0)
    struct = struct_gravity_torque_nm(model, inputs.psi_rad, inputs.pitch_rad, params.on)
    if params.reaction_feedforward:
        struct += front + rear
    struct += params.psi_kp_nm_per_rad * (inputs.psi_ref_rad - inputs.psi_rad) - params.psi_kd_nm_per_radps * psi_rate
    s_low, s_high = struct_torque_bounds_nm(model, psi_rate)
    struct = max(s_low, min(s_high, struct))
    new_state = BalancerState(
        True, inputs.wheel_rad, inputs.psi_rad, wheel_rate, psi_rate, x, speed, x_ref, speed_ref, pitch0
    )
    return new_state, BalancerOutput(front, rear, struct, saturated)
