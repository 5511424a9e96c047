"""The wmr's named cases: paper 1's simulations (Figs. 5-8) and the ones beyond the paper.

A case is plain data (:class:`WmrCase`) that turns into a plant configuration (what the robot really is:
payload, disturbance, seed) and a firmware configuration (what the firmware believes and how it tracks).
The firmware never learns the plant's payload or disturbance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from firmware.common.core.tracking_error import Posture
from firmware.wmr.core.controller import WmrControllerConfig
from firmware.wmr.core.vsc import VscGains
from firmware.wmr.node import FirmwareTiming
from plant_sim.wmr.disturbance import TorqueNoise
from plant_sim.wmr.physics import WmrBody, WmrState
from plant_sim.wmr.plant import WmrPlantConfig

PERIOD_S = 0.001
BOUNDARY_LAYER = 0.05  # phi for the *_bl cases: |s| stays within ~phi, the switching becomes a slope
# The payload's model error exceeds k1 = 1 in the turns (Lemma 2 needs k1 > alpha): with k1 = 1 the
# sliding mode is lost there (|s_2| up to 3) and the errors grow to 16 mm. k1 = 10 holds it; k1 = 20
# chatters unstably at the 1 ms period (the switching step k1 dt against C's 100 1/s).
PAYLOAD_K1 = 10.0
# Noise of the disturbance_heavy_* cases [N m, N^2 m^2], per wheel and control period (see BEYOND_CASES).
HEAVY_NOISE_MEAN_NM = 0.5
HEAVY_NOISE_VARIANCE_NM2 = 1.0


@dataclass(frozen=True)
class WmrCase:
    name: str
    description: str
    controller: str = "vsc"  # vsc | kanayama
    plant: str = "wmr"  # wmr | wmr-mj
    k: float = 0.0
    k1: float = 1.0
    boundary_layer: float = 0.0
    noise_mean_nm: float = 0.0
    noise_variance_nm2: float = 0.0
    payload: bool = False  # +50 % of M and the CoG offset doubled, unknown to the firmware
    initial_error: float = 0.0  # x(0), y(0), theta(0) of the robot, as Fig. 8
    wheel_radius_error: float = 0.0  # true radius = nominal * (1 + this); the firmware keeps the nominal
    friction_viscous_nm_per_radps: float = 0.0  # at each wheel, unknown to the firmware
    friction_coulomb_nm: float = 0.0
    seed: int = 1

    def __post_init__(self) -> None:
        values = (self.wheel_radius_error, self.friction_viscous_nm_per_radps, self.friction_coulomb_nm)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f"case {self.name}: the plant's mismatch must be finite numbers")
        if not -0.5 < self.wheel_radius_error < 0.5:
            raise ValueError(f"wheel radius error {self.wheel_radius_error} must lie within (-0.5, 0.5)")
        if self.friction_viscous_nm_per_radps < 0 or self.friction_coulomb_nm < 0:
            raise ValueError("friction coefficients must not be negative")


PAPER_CASES: tuple[WmrCase, ...] = (
    WmrCase("no_disturbance", "Fig. 5, solid: k = 0, k1 = 1, no disturbance"),
    WmrCase(
        "disturbance_small",
        "Fig. 5, dotted: noise mean 0.005, variance 0.005",
        noise_mean_nm=0.005,
        noise_variance_nm2=0.005,
    ),
    WmrCase(
        "disturbance_large_k1_1",
        "noise mean 0.01, variance 0.01 with k1 = 1",
        noise_mean_nm=0.01,
        noise_variance_nm2=0.01,
    ),
    WmrCase(
        "disturbance_large_k1_10",
        "Fig. 7: noise mean 0.01, variance 0.01 with k1 = 10",
        k1=10.0,
        noise_mean_nm=0.01,
        noise_variance_nm2=0.01,
    ),
    WmrCase("initial_error", "Fig. 8: initial posture errors 1e-4", initial_error=1e-4),
)
BEYOND_CASES: tuple[WmrCase, ...] = (
    WmrCase(
        "payload_vsc", "payload +50 % of M, CoG offset doubled (unknown to the firmware)", k1=PAYLOAD_K1, payload=True
    ),
    WmrCase(
        "payload_vsc_bl",
        "the payload, VSC with a boundary layer",
        k1=PAYLOAD_K1,
        payload=True,
        boundary_layer=BOUNDARY_LAYER,
    ),
    WmrCase(
        "payload_kanayama", "the payload, Kanayama baseline with computed torque", controller="kanayama", payload=True
    ),
    WmrCase(
        "disturbance_small_vsc_bl",
        "small disturbance, VSC with a boundary layer",
        boundary_layer=BOUNDARY_LAYER,
        noise_mean_nm=0.005,
        noise_variance_nm2=0.005,
    ),
    WmrCase("mujoco_vsc", "the MuJoCo plant (contacts, slip, caster) with the VSC", plant="wmr-mj"),
    # The paper's point behind Fig. 7 ("if the bound of disturbance becomes larger, the system with k1 = 1
    # becomes unstable"), which its own noise (mean 0.01, variance 0.01 N m) does not show on this robot:
    # there eta = H^-1 nu passes k1 = 1 in only 16 % of the periods, in the turning row, and a single period
    # moves s by a few mrad/s (tests/unit/test_matched_disturbance.py). Fifty times the mean and a hundred
    # times the variance push eta past 1 in most periods (89 % in the turning row): k1 = 1 loses the
    # sliding mode; k1 = 10 keeps it.
    WmrCase(
        "disturbance_heavy_k1_1",
        "noise mean 0.5, variance 1.0 (beyond k1 = 1's bound) with k1 = 1",
        noise_mean_nm=HEAVY_NOISE_MEAN_NM,
        noise_variance_nm2=HEAVY_NOISE_VARIANCE_NM2,
    ),
    WmrCase(
        "disturbance_heavy_k1_10",
        "noise mean 0.5, variance 1.0 with k1 = 10",
        k1=10.0,
        noise_mean_nm=HEAVY_NOISE_MEAN_NM,
        noise_variance_nm2=HEAVY_NOISE_VARIANCE_NM2,
    ),
)
CASES = {case.name: case for case in (*PAPER_CASES, *BEYOND_CASES)}


class UnknownCaseError(ValueError):
    pass


def case(name: str) -> WmrCase:
    try:
        return CASES[name]
    except KeyError:
        raise UnknownCaseError(f"unknown case {name!r}: choose from {', '.join(CASES)}") from None


def plant_config(case_: WmrCase, *, lockstep: bool = True) -> WmrPlantConfig:
    body = WmrBody()
    if case_.payload:
        body = body.with_payload(0.5, 2.0)
    body = replace(
        body,
        wheel_radius_m=body.wheel_radius_m * (1.0 + case_.wheel_radius_error),
        wheel_viscous_nm_per_radps=case_.friction_viscous_nm_per_radps,
        wheel_coulomb_nm=case_.friction_coulomb_nm,
    )
    e = case_.initial_error
    return WmrPlantConfig(
        body=body,
        noise=TorqueNoise(case_.noise_mean_nm, case_.noise_variance_nm2),
        initial=WmrState(x_m=e, y_m=e, theta_rad=e),
        period_s=PERIOD_S,
        seed=case_.seed,
        lockstep=lockstep,
    )


def firmware_config(case_: WmrCase) -> WmrControllerConfig:
    from firmware.wmr.core.kanayama import KanayamaGains

    e = case_.initial_error
    return WmrControllerConfig(
        controller=case_.controller,
        vsc=VscGains(k=case_.k, k1=case_.k1, boundary_layer=case_.boundary_layer),
        kanayama=KanayamaGains() if case_.controller == "kanayama" else None,
        start_pose=Posture(e, e, e),
    )


def firmware_timing() -> FirmwareTiming:
    return FirmwareTiming(period_s=PERIOD_S)


def with_seed(case_: WmrCase, seed: int) -> WmrCase:
    return replace(case_, seed=seed)
