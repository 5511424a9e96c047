"""The motor driver's command intake (plant_sim/common/can_node.py CommandInput) with frames built from the DBC.

Issue 17: a command was applied whenever its 4-bit counter equalled the tick mod 16, so a command 16 n ticks
old passed, and a second sender's command was applied on a quarter of the ticks.
"""

from __future__ import annotations

import pytest

from plant_sim.common.can_node import REARM_LOW_TICKS, CommandInput, ticks_behind
from protocol.codec import Codec, FrameEncoder
from protocol.e2e_state import E2EState

CODEC = Codec()
ENCODER = FrameEncoder(CODEC)


def _command(tick: int, enable: int = 1, left: float = 1.0) -> object:
    values = {"Enable": enable, "Brake": 0, "TorqueLeft_Nm": left, "TorqueRight_Nm": 0.0, "SampleTick": tick % 65536}
    return ENCODER.message("WMR_DRIVE_CMD", values, counter=tick % 16)


def _driver(rearm: bool = False) -> CommandInput:
    return CommandInput(CODEC, "WMR_DRIVE_CMD", "Enable", 20, rearm_after_timeout=rearm)


def test_a_command_naming_the_tick_in_force_is_applied():
    driver = _driver()
    assert driver.offer(_command(100), 100)
    assert driver.enabled and driver.values["TorqueLeft_Nm"] == 1.0 and driver.applied == 1


@pytest.mark.parametrize("age", [1, 16, 32, 160, 4096])
def test_a_late_command_is_never_applied_whatever_its_age(age):
    driver = _driver()
    assert not driver.offer(_command(5000 - age), 5000)
    assert driver.stale == 1 and driver.values is None


def test_a_second_command_for_an_answered_tick_is_repeated_and_the_e2e_fault_at_once():
    driver = _driver()
    assert driver.offer(_command(0), 0)
    driver.close_tick(0)
    assert driver.offer(_command(1), 1)
    assert not driver.offer(_command(1, left=9.0), 1)  # an impostor's, after the genuine one
    driver.close_tick(1)
    assert driver.repeated == 1 and driver.fault_e2e and not driver.enabled


def test_a_late_answer_to_a_tick_an_impostor_answered_first_is_repeated():
    """In lockstep the plant steps on once a tick is answered: the genuine answer comes a tick later."""
    driver = _driver()
    assert driver.offer(_command(5, left=9.0), 5)  # the impostor, first
    driver.close_tick(5)
    assert not driver.offer(_command(5), 6)  # the firmware's answer to 5, during 6
    driver.close_tick(6)
    assert (driver.repeated, driver.stale) == (1, 0) and driver.fault_e2e


def test_corrupted_frames_fault_the_driver_only_at_three_within_the_window():
    driver = _driver()
    for tick in range(40):
        driver.offer(_command(tick), tick)
        if tick in (5, 20):
            bad = _command(tick)
            bad.data[3] ^= 0x40
            driver.offer(bad, tick)
        driver.close_tick(tick)
    assert driver.bad == 2 and not driver.fault_e2e and driver.enabled


def test_the_e2e_fault_clears_with_a_clean_window_and_torque_needs_enable_low_then_high():
    driver = _driver()
    for tick in range(3):
        driver.offer(_command(tick), tick)
        driver.offer(_command(tick), tick)
        driver.close_tick(tick)
    tick = 3
    for tick in range(3, 30):
        driver.offer(_command(tick), tick)
        driver.close_tick(tick)
    assert driver.monitor.state is E2EState.VALID and not driver.enabled  # Enable never fell
    for tick in range(30, 30 + REARM_LOW_TICKS):
        assert not driver.enabled
        driver.offer(_command(tick, enable=0), tick)
        driver.close_tick(tick)
    driver.offer(_command(tick + 1), tick + 1)
    assert driver.enabled


def _faulted_driver() -> CommandInput:
    driver = _driver()
    for tick in range(3):
        driver.offer(_command(tick), tick)
        driver.offer(_command(tick, left=9.0), tick)
        driver.close_tick(tick)
    assert driver.fault_e2e
    return driver


def test_an_impostor_holding_enable_high_never_rearms_a_faulted_driver():
    """The genuine controller (in failsafe: Enable low) wins some ticks, the impostor (Enable high) the rest,
    at times alone for longer than the E2E window: the driver never gives torque again."""
    driver = _faulted_driver()
    for tick in range(3, 2000):
        genuine_first = tick % 7 == 0
        impostor_alone = (tick // 100) % 2 == 1  # the controller lags for 100 ticks at a time
        if genuine_first and not impostor_alone:
            driver.offer(_command(tick, enable=0, left=0.0), tick)
        driver.offer(_command(tick, left=9.0), tick)
        if not genuine_first and not impostor_alone:
            driver.offer(_command(tick, enable=0, left=0.0), tick)
        driver.close_tick(tick)
        assert not driver.enabled, tick


def test_an_error_breaks_the_rearming_run_of_enable_low():
    driver = _faulted_driver()
    for tick in range(3, 15 + REARM_LOW_TICKS):
        driver.offer(_command(tick, enable=0), tick)
        if tick == 15:
            driver.offer(_command(tick, enable=0), tick)  # a second sender again
        driver.close_tick(tick)
        assert driver.awaiting_enable_edge, tick  # 16 -> 34 is one tick short of the run
    tick = 15 + REARM_LOW_TICKS
    driver.offer(_command(tick, enable=0), tick)
    driver.close_tick(tick)
    assert not driver.awaiting_enable_edge


def test_a_command_for_a_future_tick_or_with_a_counter_off_its_tick_is_an_error():
    driver = _driver()
    assert not driver.offer(_command(101), 100)
    forged = ENCODER.message(
        "WMR_DRIVE_CMD", {"Enable": 1, "Brake": 0, "TorqueLeft_Nm": 1, "TorqueRight_Nm": 0, "SampleTick": 100},
        counter=3,
    )
    assert not driver.offer(forged, 100)
    assert (driver.ahead, driver.bad) == (1, 1)


def test_a_corrupted_frame_is_bad_and_the_genuine_one_after_it_still_applies():
    driver = _driver()
    message = _command(7)
    message.data[3] ^= 0x40  # a flipped bit: the CRC fails
    assert not driver.offer(message, 7)
    assert driver.offer(_command(7), 7) and driver.bad == 1


def test_the_watchdog_trips_after_its_ticks_without_a_command():
    driver = _driver()
    driver.offer(_command(0), 0)
    for tick in range(0, 21):
        driver.close_tick(tick)
    assert not driver.fault_timeout
    driver.close_tick(21)
    assert driver.fault_timeout and not driver.enabled
    assert driver.offer(_command(22), 22) and driver.enabled  # the wmr's driver resumes at once


def test_a_driver_that_rearms_after_a_timeout_waits_for_enable_to_rise():
    driver = _driver(rearm=True)
    driver.close_tick(25)
    assert driver.fault_timeout
    assert driver.offer(_command(26), 26) and not driver.enabled
    driver.close_tick(26)
    driver.offer(_command(27, enable=0), 27)
    driver.close_tick(27)
    driver.offer(_command(28), 28)
    assert driver.enabled


def test_ticks_behind_wraps_at_sixteen_bits():
    assert ticks_behind(65536 + 3, 65535) == 4
    assert ticks_behind(10, 12) == -2
