"""Sensor models: true state -> what the robot's sensors report (quantized, wrapping, noisy, biased).

Randomness comes only from the ``numpy.random.Generator`` passed in (seeded by the plant), so a run
with the same seed gives the same measurements.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ENCODER_MODULO = 1 << 16  # the DBC's 16-bit free-running counters


@dataclass(frozen=True)
class EncoderModel:
    """Quadrature encoder on a wheel: ``counts_per_rev`` counts per wheel revolution, 16-bit wrapping."""

    counts_per_rev: int = 16384  # e.g. a 4096-line encoder read in quadrature, on the wheel shaft

    def counts(self, angle_rad: float) -> int:
        """The counter value for wheel angle ``angle_rad`` (floor: a real counter ticks at edges)."""
        return math.floor(angle_rad * self.counts_per_rev / math.tau) % ENCODER_MODULO


@dataclass(frozen=True)
class GyroModel:
    """Rate gyro: true rate + bias (+ drift) + white noise, quantized and clipped like the DBC signal."""

    noise_std_radps: float = 0.002
    bias_radps: float = 0.004
    bias_drift_radps_per_sqrt_s: float = 0.0  # random walk of the bias
    lsb_radps: float = 0.001
    full_scale_radps: float = 32.767

    def measure(self, rate_radps: float, bias_radps: float, rng: np.random.Generator) -> tuple[float, bool]:
        """(reported rate, saturated) for the true rate and the current bias."""
        noise = self.noise_std_radps * rng.standard_normal() if self.noise_std_radps else 0.0
        value = rate_radps + bias_radps + noise
        saturated = abs(value) > self.full_scale_radps
        value = max(-self.full_scale_radps, min(self.full_scale_radps, value))
        return round(value / self.lsb_radps) * self.lsb_radps, saturated

    def next_bias(self, bias_radps: float, dt_s: float, rng: np.random.Generator) -> float:
        if self.bias_drift_radps_per_sqrt_s == 0.0:
            return bias_radps
        return bias_radps + self.bias_drift_radps_per_sqrt_s * math.sqrt(dt_s) * rng.standard_normal()
