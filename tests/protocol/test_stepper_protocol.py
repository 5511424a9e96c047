"""The stepper's rows of the mode table and its traverse command (protocol.modes, protocol.stepper_commands)."""

from __future__ import annotations

import math

import pytest

from firmware.stepper.core.modes import StepperMode
from protocol import modes
from protocol.stepper_commands import MAV_CMD_STEP_TRAVERSE, decode_step_traverse


def test_the_running_modes_carry_the_state_machines_numbers_as_sub_modes() -> None:
    for name, state in (("FourWheel", "FOUR_WHEEL"), ("SwingUp", "SWING_UP"), ("TwoWheel", "TWO_WHEEL"),
                        ("Landing", "LANDING")):  # fmt: skip
        mode = modes.mode_by_name(name)
        assert mode.custom_mode == modes.custom_mode_of(modes.VSBOT_MAIN_STEPPER_TRAVERSE, StepperMode[state].value)
        assert mode.vehicles == ("stepper",) and not mode.user_selectable
        assert modes.mode_by_custom_mode(mode.custom_mode) is mode


def test_the_safe_mode_is_the_state_machines_safe_state_and_selectable_to_abort() -> None:
    safe = modes.mode_by_name("Safe")
    assert safe is modes.STEPPER_SAFE
    assert safe.custom_mode == modes.custom_mode_of(modes.VSBOT_MAIN_STEPPER_TRAVERSE, StepperMode.SAFE.value)
    assert safe.vehicles == ("stepper",) and safe.user_selectable and not safe.allows_arming
    assert modes.decode_set_mode(1, safe.custom_mode, 0) is safe


def test_each_vehicle_selects_only_its_own_modes() -> None:
    assert modes.selectable_names("stepper") == ["Hold", "Safe"]
    assert modes.selectable_names("wmr") == ["Hold", "Mission", "Return"]
    assert len({m.custom_mode for m in modes.MODES}) == len(modes.MODES)


def test_the_traverse_command_is_mavlinks_first_user_command() -> None:
    assert MAV_CMD_STEP_TRAVERSE == 31010  # MAV_CMD_USER_1


def test_height_minus_one_means_detect_and_bad_values_are_refused_naming_the_parameter() -> None:
    assert decode_step_traverse(0.75, -1.0) == (0.75, None)
    assert decode_step_traverse(0.75, 0.12) == (0.75, 0.12)
    for p1, p2, name in ((0.75, 0.0, "param2"), (0.75, math.nan, "param2"), (0.75, -0.5, "param2"),
                         (math.nan, 0.12, "param1"), (-1.0, 0.12, "param1"), (math.inf, 0.12, "param1")):  # fmt: skip
        with pytest.raises(ValueError, match=name):
            decode_step_traverse(p1, p2)
