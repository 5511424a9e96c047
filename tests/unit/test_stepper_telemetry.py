"""The stepper's telemetry on the firmware side: the side view's link points, one record's stream values."""

from __future__ import annotations

import math

import pytest

from firmware.stepper.core.controller import StepperTelemetry
from firmware.stepper.core.geometry import believed_side_links, rear_axle_z_m, side_links
from firmware.stepper.core.modes import StepperMode
from firmware.stepper.core.params import NOMINAL, parts_in_axle_frame
from firmware.stepper.core.traverse import TraversePhase
from firmware.stepper.telemetry import stepper_bodies, stepper_payloads, stepper_rows
from protocol import telemetry as tm

R, B, L = NOMINAL.wheel_radius_m, NOMINAL.wheelbase_m, NOMINAL.leg_length_m
LINK_UP = L - NOMINAL.link_below_pivot_m


def test_level_and_unsheared_the_axles_are_a_wheelbase_apart_at_wheel_radius_height():
    links = side_links(0.5, 0.0, 0.0)
    assert links.rear_axle == pytest.approx((0.5, 0.10))
    assert links.front_axle == pytest.approx((0.8, 0.10))
    assert links.rear_pivot == pytest.approx((0.5, 0.45))  # the legs stand upright, L = 0.35
    assert links.front_pivot == pytest.approx((0.8, 0.45))
    assert links.rear_link == pytest.approx((0.5, 0.10 + LINK_UP))
    assert links.front_link == pytest.approx((0.8, 0.10 + LINK_UP))


def test_a_forward_shear_moves_the_beam_forward_over_the_axles_and_down():
    psi = math.radians(30.0)
    links = side_links(0.0, 0.0, psi)
    assert links.front_axle == pytest.approx((B, R))  # the axles stay where they are
    assert links.rear_pivot == pytest.approx((L * 0.5, R + L * math.cos(psi)))
    assert links.front_pivot.x_m - links.rear_pivot.x_m == pytest.approx(B)  # a parallelogram
    assert links.front_pivot.z_m == pytest.approx(links.rear_pivot.z_m)


def test_the_links_match_the_firmware_models_parts_at_any_shear():
    """The beam's CoG sits midway between the pivots, beam_cog_above_pivots_m above them, in the beam frame."""
    for psi in (-0.6, 0.0, 0.4):
        links = side_links(0.0, 0.0, psi)
        beam = parts_in_axle_frame(NOMINAL, psi)[0]  # relative to the middle of the axles
        mid_pivots_x = (links.rear_pivot.x_m + links.front_pivot.x_m) / 2 - B / 2
        assert mid_pivots_x == pytest.approx(beam.x_m)
        assert links.rear_pivot.z_m - R + NOMINAL.beam_cog_above_pivots_m == pytest.approx(beam.z_m)
        link = parts_in_axle_frame(NOMINAL, psi)[3]
        assert (links.rear_link.x_m + links.front_link.x_m) / 2 - B / 2 == pytest.approx(link.x_m)


def test_pitch_turns_the_robot_about_the_rear_axle_front_up():
    pitch = math.radians(20.0)
    links = side_links(0.0, pitch, 0.0)
    assert links.rear_axle == pytest.approx((0.0, R))
    assert links.front_axle == pytest.approx((B * math.cos(pitch), R + B * math.sin(pitch)))
    assert links.rear_pivot == pytest.approx((-L * math.sin(pitch), R + L * math.cos(pitch)))  # leans back
    assert math.dist(links.rear_axle, links.front_axle) == pytest.approx(B)


def test_before_the_height_is_known_the_rear_axle_is_on_the_floor_after_it_the_front_on_the_step():
    assert rear_axle_z_m(0.3, math.nan) == R
    h = 0.12
    astride = math.asin(h / B)
    assert rear_axle_z_m(astride, h) == pytest.approx(R)  # the rear still on the floor
    assert rear_axle_z_m(0.0, h) == pytest.approx(R + h)  # level on top
    links = believed_side_links(1.0, astride, 0.0, h)
    assert links.front_axle.z_m == pytest.approx(R + h) and links.rear_axle.z_m == pytest.approx(R)


def record(**changes) -> StepperTelemetry:
    base = StepperTelemetry(
        tick=40, mode=StepperMode.TWO_WHEEL, phase=TraversePhase.DRIVE, pitch_rad=0.25, pitch_rate_radps=-0.5,
        psi_rad=0.125, gyro_bias_radps=0.01, four_wheels_down=False, rear_x_m=0.75, front_nm=1.5, rear_nm=-2.0,
        struct_nm=4.0, height_m=math.nan, step_face_x_m=1.15,
    )  # fmt: skip
    return base._replace(**changes)


def test_one_record_to_the_documented_streams():
    t = record()
    bodies = dict(stepper_bodies(t, sensors_ok=False))
    assert tuple(bodies) == tm.STEPPER_OWN_STREAMS
    assert bodies["balance"] == (0.25, -0.5, 0.01)
    assert bodies["structure"] == (0.125, 4.0)
    assert bodies["stepper_state"] == (2, 2, 0, 0)
    assert bodies["stepper_torques"] == (1.5, -2.0)
    side = bodies["side"]
    assert side[:12] == pytest.approx(believed_side_links(0.75, 0.25, 0.125, math.nan).flat())
    assert side[12] == 1.15 and math.isnan(side[13])
    assert dict(stepper_bodies(record(phase=None, mode=StepperMode.FOUR_WHEEL)))["stepper_state"] == (0, 255, 0, 1)


def test_payloads_decode_to_the_record():
    payloads = stepper_payloads(record(), period_us=1000, boot_id=3)
    side = tm.decode(payloads["side"])
    assert (side.stream, side.tick, side.boot_id) == ("side", 40, 3)
    assert side.values["rear_axle_x_m"] == pytest.approx(0.75) and side.values["rear_axle_z_m"] == pytest.approx(R)
    assert tm.decode(payloads["balance"]).values["pitch_rad"] == pytest.approx(0.25)


def test_rows_have_the_documented_columns():
    rows = stepper_rows([record(), record(tick=41, phase=None)], sensors_ok=[True, False])
    assert rows.shape == (2, len(tm.STEPPER_COLUMNS))
    col = {name: rows[:, i] for i, name in enumerate(tm.STEPPER_COLUMNS)}
    assert list(col["tick"]) == [40, 41] and list(col["phase"]) == [2, 255] and list(col["sensors_ok"]) == [1, 0]
    assert col["rear_axle_x_m"][0] == 0.75 and col["front_nm"][1] == 1.5
