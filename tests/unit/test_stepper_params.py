"""The stepper firmware's nominal model (firmware.stepper.core.params) equals the plant's nominal robot.

The firmware must not import plant_sim; this test may, and catches one side changing without the other.
"""

from __future__ import annotations

import math

import pytest

from firmware.stepper.core import params as sp
from plant_sim.stepper import model as sm
from plant_sim.stepper.plant import StepperPlantConfig

BODY = sm.DEFAULT_BODY
P = sp.NOMINAL

SAME_NAME = (
    "wheel_radius_m",
    "wheel_pair_mass_kg",
    "wheel_armature_kgm2",
    "wheel_viscous_nm_per_radps",
    "wheelbase_m",
    "leg_length_m",
    "struct_range_rad",
    "struct_limit_switch_rad",
    "leg_mass_kg",
    "leg_cog_above_axle_m",
    "leg_inertia_kgm2",
    "beam_mass_kg",
    "beam_length_m",
    "beam_height_m",
    "beam_cog_above_pivots_m",
    "link_mass_kg",
    "link_below_pivot_m",
    "struct_armature_kgm2",
    "struct_viscous_nm_per_radps",
)


@pytest.mark.parametrize("name", SAME_NAME)
def test_every_nominal_value_equals_the_plants(name: str) -> None:
    assert getattr(P, name) == getattr(BODY, name)


def test_motors_encoders_and_derived_values_equal_the_plants() -> None:
    config = StepperPlantConfig()
    assert P.wheel_peak_torque_nm == BODY.wheel_motor.peak_torque_nm
    assert P.wheel_no_load_speed_radps == BODY.wheel_motor.no_load_speed_radps
    assert P.struct_peak_torque_nm == BODY.struct_motor.peak_torque_nm
    assert P.struct_no_load_speed_radps == BODY.struct_motor.no_load_speed_radps
    assert P.wheel_counts_per_rev == config.wheel_encoder.counts_per_rev
    assert P.struct_counts_per_rev == config.struct_encoder.counts_per_rev
    assert P.total_mass_kg == pytest.approx(BODY.total_mass_kg)
    assert P.static_wheel_load_n == pytest.approx(BODY.static_wheel_load_n)  # 66.71 N


@pytest.mark.parametrize("psi_rad", [-0.9, -0.4, 0.0, 0.2, 0.9])
def test_the_cog_geometry_equals_the_plants(psi_rad: float) -> None:
    assert sp.cog_in_axle_frame_m(P, psi_rad) == pytest.approx(sm.cog_in_axle_frame_m(BODY, psi_rad), abs=1e-12)


@pytest.mark.parametrize("pitch_deg", [0.0, 10.0, 27.0, 40.0])
def test_balance_shear_on_the_rear_wheels_equals_the_plants(pitch_deg: float) -> None:
    pitch = math.radians(pitch_deg)
    psi = sp.balance_psi_rad(P, pitch, "rear")
    assert psi == pytest.approx(sm.balance_structure_angle_rad(BODY, pitch, "rear"), abs=1e-9)
    assert sp.balance_pitch_rad(P, psi, "rear") == pytest.approx(pitch, abs=1e-9)


@pytest.mark.parametrize("pitch_deg", [-3.8, -20.0])
def test_balance_shear_on_the_front_wheels_equals_the_plants(pitch_deg: float) -> None:
    pitch = math.radians(pitch_deg)
    psi = sp.balance_psi_rad(P, pitch, "front")
    assert psi == pytest.approx(sm.balance_structure_angle_rad(BODY, pitch, "front"), abs=1e-9)


def test_no_shear_balances_an_impossible_pitch() -> None:
    assert math.isnan(sp.balance_psi_rad(P, math.radians(70.0), "rear"))


def test_holding_the_shear_at_45_deg_on_four_wheels_takes_21_nm() -> None:
    """The number stepper_model states for the structure motor's gravity load."""
    torque = sp.struct_gravity_torque_nm(P, math.radians(45.0), 0.0, "rear")
    assert torque == pytest.approx(-20.7, abs=0.1)  # negative: gravity pulls the beam further forward
    assert sp.struct_gravity_torque_nm(P, 0.0, 0.0, "rear") == pytest.approx(0.0, abs=1e-9)
