"""The firmware's per-tick intake (firmware/common/core/sample_intake.py) with plain identifiers and counters.

Issue 17: stale, replayed, duplicated and spoofed frames were used or cost genuine ones; each case here is a
status the intake must give, and the E2E state it must reach within the thresholds of its configuration.
"""

from __future__ import annotations

from firmware.common.core.sample_intake import OWN_FRAMES, IntakeConfig, SampleIntake
from protocol.e2e_state import E2EConfig, E2EState, E2EStatus

ENC, GYRO, TICK, CMD = 0x100, 0x110, 0x120, 0x82
E2E = E2EConfig(window_size=20, min_ok_init=1, max_error_init=0, min_ok_valid=1, max_error_valid=2,
                min_ok_invalid=10, max_error_invalid=0)  # fmt: skip
CONFIG = IntakeConfig(sensors=((ENC, "ENC"), (GYRO, "GYRO")), tick=(TICK, "PLANT_TICK"), own=((CMD, "CMD"),), e2e=E2E)


def _tick(intake: SampleIntake, tick: int, *, enc=True, gyro=True, extra=()):
    """One genuine tick (the sensor frames with counter tick % 16), ``extra`` frames before its PLANT_TICK."""
    if enc:
        intake.frame(ENC, tick % 16, {"v": tick})
    if gyro:
        intake.frame(GYRO, tick % 16, {"g": tick})
    for frame_id, counter in extra:
        intake.frame(frame_id, counter, {"v": -1})
    return intake.close(tick)


def test_a_clean_tick_gives_its_values_and_every_source_ok():
    intake = SampleIntake(CONFIG)
    sample = _tick(intake, 0)
    assert sample.values == ({"v": 0}, {"g": 0}) and sample.step == 0
    assert set(sample.statuses) == {E2EStatus.OK} and sample.fault == "" and sample.sensors_trusted
    assert intake.states() == {"ENC": E2EState.VALID, "GYRO": E2EState.VALID, "PLANT_TICK": E2EState.VALID,
                               OWN_FRAMES: E2EState.VALID}  # fmt: skip


def test_a_duplicate_in_one_tick_is_repeated_and_its_values_are_not_used():
    intake = SampleIntake(CONFIG)
    _tick(intake, 0)
    sample = _tick(intake, 1, extra=[(ENC, 1)])  # a second sender reading PLANT_TICK: the right counter
    assert sample.statuses[0] is E2EStatus.REPEATED and sample.values[0] is None
    assert sample.values[1] == {"g": 1}  # the gyro is untouched


def test_a_stale_or_replayed_frame_is_wrong_sequence():
    intake = SampleIntake(CONFIG)
    _tick(intake, 20)
    intake.frame(ENC, 6, {"v": 6})  # a frame of tick 6, replayed
    intake.frame(GYRO, 21 % 16, {"g": 21})
    sample = intake.close(21)
    assert sample.statuses[0] is E2EStatus.WRONG_SEQUENCE and sample.values[0] is None


def test_a_replay_sixteen_ticks_old_beside_the_genuine_frame_is_a_duplicate():
    # The counter aliases every 16 ticks; the genuine frame is there too, so the tick holds two.
    intake = SampleIntake(CONFIG)
    _tick(intake, 20)
    sample = _tick(intake, 21, extra=[(ENC, 5)])  # tick 5's frame: counter 5 = 21 % 16
    assert sample.statuses[0] is E2EStatus.REPEATED and sample.values[0] is None


def test_three_integrity_errors_in_the_window_are_invalid_and_a_fault_within_three_ticks():
    intake = SampleIntake(CONFIG)
    for tick in range(5):
        _tick(intake, tick)
    faults = [_tick(intake, tick, extra=[(ENC, tick % 16)]).fault for tick in range(5, 8)]
    assert faults[:2] == ["", ""] and "ENC E2E invalid" in faults[2] and "duplicated" in faults[2]
    assert not _tick(intake, 8).sensors_trusted


def test_missing_frames_are_no_new_data_and_invalid_only_after_a_window_without_one():
    intake = SampleIntake(CONFIG)
    _tick(intake, 0)
    samples = [_tick(intake, tick, enc=False) for tick in range(1, 21)]
    assert all(s.statuses[0] is E2EStatus.NO_NEW_DATA for s in samples)
    assert [s.fault != "" for s in samples] == [False] * 19 + [True]
    assert "no valid frame in the last 20 ticks" in samples[-1].fault


def test_a_frame_of_our_own_identifier_is_a_second_sender_at_once():
    intake = SampleIntake(CONFIG)
    _tick(intake, 0)
    intake.own_frame()
    sample = _tick(intake, 1)  # the first one: noise cannot make a valid frame of our own identifier
    assert sample.statuses[-1] is E2EStatus.REPEATED and "own frames E2E invalid" in sample.fault
    assert sample.sensors_trusted  # the sensors are fine: only the commands have another sender
    assert intake.own_frames == 1


def test_a_repeated_or_old_plant_tick_is_refused_and_does_not_cost_the_next_genuine_one():
    intake = SampleIntake(CONFIG)
    _tick(intake, 10)
    assert intake.close(10) is None  # the same tick again
    assert intake.close(3) is None  # an old one
    sample = _tick(intake, 11)
    assert sample is not None and sample.step == 1 and sample.values[0] == {"v": 11}
    assert sample.statuses[2] is E2EStatus.WRONG_SEQUENCE  # the refused ticks show in the PLANT_TICK's status


def test_a_gap_in_the_ticks_is_ok_some_lost():
    intake = SampleIntake(CONFIG)
    _tick(intake, 10)
    sample = _tick(intake, 13)
    assert sample.step == 3 and sample.statuses[2] is E2EStatus.OK_SOME_LOST


def test_a_restarted_plants_ticks_are_taken_up_after_resync_ticks_or_at_once_after_a_reset():
    intake = SampleIntake(CONFIG)
    _tick(intake, 5000)
    assert _tick(intake, 0) is None and _tick(intake, 1) is None
    sample = _tick(intake, 2)  # the third consecutive tick of the new sequence (resync_ticks = 3)
    assert sample is not None and sample.step == 0
    intake.reset()
    again = _tick(intake, 0)
    assert again is not None and again.step == 0 and again.statuses[2] is E2EStatus.OK


def test_a_far_future_tick_is_out_of_sequence():
    intake = SampleIntake(CONFIG)
    _tick(intake, 10)
    assert intake.close(10 + CONFIG.max_tick_step + 1) is None
    assert _tick(intake, 11) is not None


def test_a_crc_failure_is_an_error_for_its_source():
    intake = SampleIntake(CONFIG)
    _tick(intake, 0)
    intake.bad_frame(GYRO)
    sample = _tick(intake, 1)
    assert sample.statuses[1] is E2EStatus.ERROR and sample.values[1] is None
    assert intake.rejected[E2EStatus.ERROR] == 1


def test_recovery_needs_a_clean_window():
    intake = SampleIntake(CONFIG)
    _tick(intake, 0)
    for tick in range(1, 4):
        _tick(intake, tick, extra=[(GYRO, tick % 16)])
    faults = [bool(_tick(intake, tick).fault) for tick in range(4, 30)]
    # The last duplicate (tick 3) leaves the 20-tick window after tick 22.
    assert faults.index(False) == 23 - 4
