"""Input disturbance of paper 1, eq. (9): tau* = tau + nu(t), nu Gaussian, held over each control period."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TorqueNoise:
    """nu(t) per wheel [N m]: mean and variance as the paper states them (variance, not deviation)."""

    mean_nm: float = 0.0
    variance_nm2: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.mean_nm) and math.isfinite(self.variance_nm2)) or self.variance_nm2 < 0:
            raise ValueError(f"torque noise needs a finite mean and a variance >= 0, not {self}")

    @property
    def active(self) -> bool:
        return self.mean_nm != 0.0 or self.variance_nm2 != 0.0

    def sample(self, rng: np.random.Generator) -> tuple[float, float]:
        """nu for the next control period, one value per wheel (R, L)."""
        if not self.active:
            return 0.0, 0.0
        std = math.sqrt(self.variance_nm2)
        return self.mean_nm + std * rng.standard_normal(), self.mean_nm + std * rng.standard_normal()
