"""The wmr cases: what the plant is told and what the firmware is told (and is not)."""

from __future__ import annotations

import dataclasses

import pytest

from vsbot import wmr_cases


def test_every_paper_case_is_there() -> None:
    expected = {
        "no_disturbance", "disturbance_small", "disturbance_large_k1_1", "disturbance_large_k1_10", "initial_error",
        "payload_vsc", "payload_vsc_bl", "payload_kanayama", "disturbance_small_vsc_bl", "mujoco_vsc",
        "disturbance_heavy_k1_1", "disturbance_heavy_k1_10",
    }  # fmt: skip
    assert set(wmr_cases.CASES) == expected


def test_the_papers_noise_and_gains() -> None:
    small, large1, large10 = (
        wmr_cases.case(n) for n in ("disturbance_small", "disturbance_large_k1_1", "disturbance_large_k1_10")
    )
    assert (small.noise_mean_nm, small.noise_variance_nm2, small.k, small.k1) == (0.005, 0.005, 0.0, 1.0)
    assert (large1.noise_mean_nm, large1.noise_variance_nm2, large1.k1) == (0.01, 0.01, 1.0)
    assert large10.k1 == 10.0
    assert wmr_cases.plant_config(small).noise.variance_nm2 == 0.005


def test_the_payload_reaches_the_plant_but_not_the_firmware() -> None:
    payload = wmr_cases.case("payload_vsc")
    body = wmr_cases.plant_config(payload).body
    assert body.mass_kg == pytest.approx(30.0)
    assert (body.cog_x_m, body.cog_y_m) == pytest.approx((0.1, 0.1))
    nominal = wmr_cases.firmware_config(payload).model
    assert (nominal.M, nominal.a, nominal.b) == (20.0, 0.05, 0.05)


def test_wheel_radius_error_and_friction_reach_the_plant_only() -> None:
    case = dataclasses.replace(
        wmr_cases.case("no_disturbance"),
        wheel_radius_error=0.01,
        friction_viscous_nm_per_radps=0.02,
        friction_coulomb_nm=0.03,
    )
    body = wmr_cases.plant_config(case).body
    assert body.wheel_radius_m == pytest.approx(0.0707)
    assert (body.wheel_viscous_nm_per_radps, body.wheel_coulomb_nm) == (0.02, 0.03)
    assert wmr_cases.firmware_config(case).model.r == 0.07


def test_initial_error_is_known_to_both_as_fig_8() -> None:
    case = wmr_cases.case("initial_error")
    start = wmr_cases.plant_config(case).initial
    assert (start.x_m, start.y_m, start.theta_rad) == (1e-4, 1e-4, 1e-4)
    assert tuple(wmr_cases.firmware_config(case).start_pose) == (1e-4, 1e-4, 1e-4)


@pytest.mark.parametrize(
    "changes",
    [{"wheel_radius_error": 0.6}, {"friction_coulomb_nm": -0.1}, {"friction_viscous_nm_per_radps": float("nan")}],
)
def test_impossible_mismatch_is_refused(changes: dict) -> None:
    with pytest.raises(ValueError):
        dataclasses.replace(wmr_cases.case("no_disturbance"), **changes)
