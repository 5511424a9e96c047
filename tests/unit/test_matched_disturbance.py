"""How often the paper's torque noise breaks Lemma 2's bound k1 > alpha on this robot (docs/wmr.md, results).

The matched disturbance is eta = H^-1 nu (eq. 10-11): what the plant's noise nu does to the accelerations
(v_dot, w_dot) that the sliding variable s integrates. It is computed here from the firmware's nominal model
and the plant's noise model, per 1 ms period as the plant draws it. docs/wmr.md's claims about
``disturbance_large_*`` and ``disturbance_heavy_*`` rest on these fractions.
"""

from __future__ import annotations

import numpy as np
import pytest

from firmware.wmr.core.model import NominalWmr, accelerations
from plant_sim.wmr.disturbance import TorqueNoise
from vsbot import wmr_cases

PERIODS = 20_000  # 20 s of 1 ms periods, as long as the paper run


def _eta(noise: TorqueNoise, beta_rad: float) -> np.ndarray:
    """(v_dot, w_dot) caused by ``noise`` in each of PERIODS periods, at caster angle ``beta_rad``."""
    h, _g = NominalWmr().terms(beta_rad, 0.4, 0.0)
    rng = np.random.default_rng(0)
    zero = accelerations(h, (0.0, 0.0), 0.0, 0.0)
    rows = [accelerations(h, (0.0, 0.0), *noise.sample(rng)) for _ in range(PERIODS)]
    return np.asarray(rows) - np.asarray(zero)


def _noise(case_name: str) -> TorqueNoise:
    case = wmr_cases.case(case_name)
    return TorqueNoise(case.noise_mean_nm, case.noise_variance_nm2)


@pytest.mark.parametrize("beta_rad", [0.0, 1.5])
def test_the_papers_large_noise_exceeds_k1_1_in_the_turning_row_only_now_and_then(beta_rad: float) -> None:
    eta = _eta(_noise("disturbance_large_k1_1"), beta_rad)
    over_v, over_w = (np.abs(eta) > 1.0).mean(axis=0)
    assert over_v == 0.0  # the speed row: |eta_v| < 0.6 m/s^2 always
    assert 0.10 < over_w < 0.25  # the turning row: |eta_w| > 1 rad/s^2 in about one period of six
    assert np.abs(eta[:, 1]).max() < 10.0  # never beyond k1 = 10
    # one period over the bound moves s_2 by at most (|eta_w| - k1) dt: a few mrad/s, of random sign
    assert (np.abs(eta[:, 1]).max() - 1.0) * 1e-3 < 0.005


def test_the_heavy_noise_exceeds_k1_1_most_of_the_time_and_k1_10_now_and_then() -> None:
    eta = _eta(_noise("disturbance_heavy_k1_1"), 0.0)
    over_1 = (np.abs(eta) > 1.0).mean(axis=0)
    over_10 = (np.abs(eta) > 10.0).mean(axis=0)
    assert over_1[1] > 0.8 and over_1[0] > 0.3
    assert 0.05 < over_10[1] < 0.3 and over_10[0] == 0.0


def test_the_small_noise_exceeds_k1_1_rarely() -> None:
    eta = _eta(_noise("disturbance_small"), 0.0)
    assert 0.02 < (np.abs(eta[:, 1]) > 1.0).mean() < 0.10
