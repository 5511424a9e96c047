"""The wmr plant (plant_sim.wmr.plant.WmrPlant) and its sensor and disturbance models.

Frames are decoded with protocol.codec.Codec (names, values, E2E counter), never by bit offsets.
Per tick the plant is driven the way its loops drive it: sensor_frames(), take_command(...), advance().
"""

from __future__ import annotations

import math
from dataclasses import replace

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant_sim.common.sensors import ENCODER_MODULO, EncoderModel, GyroModel
from plant_sim.wmr.disturbance import TorqueNoise
from plant_sim.wmr.physics import WmrBody, WmrState, rk4_step
from plant_sim.wmr.plant import DRV_DISABLED, DRV_ENABLED, DRV_FAULT, MotorDriver, WmrPlant, WmrPlantConfig
from protocol.codec import Codec

CODEC = Codec()
PER_TICK = ["WMR_WHEEL_ENC", "GYRO", "PLANT_TICK"]
HEARTBEATS = ["HB_DRV", "HB_IMU", "HB_SIM"]


def command(
    tick: int, tau_r: float = 0.0, tau_l: float = 0.0, enable: bool = True, brake: bool = False
) -> can.Message:
    """The firmware's WMR_DRIVE_CMD answering ``tick``."""
    values = {
        "Enable": int(enable), "Brake": int(brake), "TorqueRight_Nm": tau_r, "TorqueLeft_Nm": tau_l,
        "SampleTick": tick % 65536,
    }  # fmt: skip
    data = CODEC.encode("WMR_DRIVE_CMD", values, tick % 16)
    return can.Message(arbitration_id=CODEC.frame("WMR_DRIVE_CMD").frame_id, data=data, is_extended_id=False)


def decode(message: can.Message):
    return CODEC.decode(message.arbitration_id, bytes(message.data))


def run(plant: WmrPlant, ticks: int, tau=(0.5, 0.5), *, answer=lambda tick: True) -> list[list[can.Message]]:
    """``ticks`` ticks of the lockstep cycle; a valid command on every tick where ``answer(tick)``."""
    frames = []
    for _ in range(ticks):
        frames.append(plant.sensor_frames())
        if answer(plant.tick):
            assert plant.take_command(command(plant.tick, *tau))
        plant.advance()
    return frames


# -- frames --------------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def frames_201() -> tuple[WmrPlant, list[list[can.Message]]]:
    plant = WmrPlant(WmrPlantConfig())
    return plant, run(plant, 201)


def test_per_tick_frames_in_order_with_the_tick_counter(frames_201):
    _, frames = frames_201
    for k, tick_frames in enumerate(frames):
        decoded = [decode(m) for m in tick_frames[:3]]
        assert [f.name for f in decoded] == PER_TICK
        assert [f.counter for f in decoded] == [k % 16] * 3
        assert decoded[2].values["Tick"] == k
        assert decoded[2].values["Lockstep"] == 1


def test_cyclic_frames_every_20_and_100_ticks(frames_201):
    _, frames = frames_201
    for k, tick_frames in enumerate(frames):
        names = [decode(m).name for m in tick_frames]
        expected = PER_TICK + (["WMR_DRV_STATUS"] if k % 20 == 0 else []) + (HEARTBEATS if k % 100 == 0 else [])
        assert names == expected, k
        assert all(not m.is_extended_id for m in tick_frames)


def test_cyclic_frames_count_their_own_counters(frames_201):
    _, frames = frames_201
    status = [decode(m).counter for f in frames for m in f if decode(m).name == "WMR_DRV_STATUS"]
    assert status == [i % 16 for i in range(len(status))]  # 11 frames: 0..10
    hb_sim = [decode(m) for f in frames for m in f if decode(m).name == "HB_SIM"]
    assert [f.counter for f in hb_sim] == [0, 1, 2]
    assert [f.values["Period_us"] for f in hb_sim] == [1000] * 3
    assert [f.values["Uptime_s"] for f in hb_sim] == [0, 0, 0]  # ticks 0, 100, 200: under one second


def test_encoder_and_gyro_frames_report_the_true_state():
    plant = WmrPlant(WmrPlantConfig())
    cfg = plant.config
    first = plant.sensor_frames()
    assert (decode(first[0]).values["EncRight_cnt"], decode(first[0]).values["EncLeft_cnt"]) == (0, 0)
    plant.take_command(command(0, 0.5, 0.2))
    plant.advance()
    run(plant, 300, tau=(0.5, 0.2))
    state = plant.state  # the state at t_301, which the frames of tick 301 report
    assert state.v_mps > 0.0 and state.w_radps != 0.0
    enc, gyro = (decode(m).values for m in plant.sensor_frames()[:2])
    assert enc["EncRight_cnt"] == cfg.encoder.counts(state.phi_r_rad) > 0
    assert enc["EncLeft_cnt"] == cfg.encoder.counts(state.phi_l_rad) > 0
    assert gyro["GyroValid"] == 1 and gyro["GyroSaturated"] == 0
    expected = state.w_radps + cfg.gyro.bias_radps
    assert gyro["GyroRate_radps"] == pytest.approx(expected, abs=5 * cfg.gyro.noise_std_radps + cfg.gyro.lsb_radps)


# -- commands ---------------------------------------------------------------------------------------------


def test_take_command_accepts_the_command_naming_this_tick():
    plant = WmrPlant(WmrPlantConfig())
    run(plant, 37, answer=lambda tick: False)
    plant.sensor_frames()
    assert plant.take_command(command(37, 1.5, -2.0))
    assert plant.command == (True, 1.5, -2.0)
    assert plant.applied_torques() == (1.5, -2.0)
    assert (plant.stale_commands, plant.bad_commands) == (0, 0)


@pytest.mark.parametrize("age", [1, 2, 16, 32])
def test_take_command_refuses_a_late_command_even_when_its_counter_aliases(age):
    # Issue 17: "counter == tick % 16" let a command 16 n ticks old through.
    plant = WmrPlant(WmrPlantConfig())
    run(plant, 40, answer=lambda tick: tick < 5)  # commands (0.5, 0.5) on ticks 0..4; now at tick 40
    assert not plant.take_command(command(40 - age, 3.0, 3.0))  # a tick that got no answer in time
    assert plant.stale_commands == 1
    assert plant.command == (True, 0.5, 0.5)  # unchanged
    assert not plant.fault_cmd_e2e


def test_take_command_refuses_a_repeated_command_as_an_e2e_error():
    plant = WmrPlant(WmrPlantConfig())
    run(plant, 5)
    assert not plant.take_command(command(4, 3.0, 3.0))  # tick 4 was answered already
    assert plant.bad_commands == 1 and plant.stale_commands == 0


def test_take_command_refuses_a_corrupted_frame_and_three_in_the_window_flag_e2e():
    plant = WmrPlant(WmrPlantConfig())
    run(plant, 19)
    for _ in range(3):
        good = command(plant.tick, 3.0, 3.0)
        corrupted = bytearray(good.data)
        corrupted[3] ^= 0x01  # one bit of TorqueLeft: the CRC no longer matches
        assert not plant.take_command(can.Message(arbitration_id=good.arbitration_id, data=corrupted))
        assert plant.take_command(command(plant.tick, 0.5, 0.5))  # the genuine frame after it still applies
        plant.advance()
        plant.sensor_frames()
    assert plant.bad_commands == 3 and plant.fault_cmd_e2e
    assert plant.applied_torques() != (0.5, 0.5)  # the driver is in its fault
    frames = run(plant, 21 - plant.tick % 20)  # to the next status frame (every 20 ticks)
    status = next(decode(m) for m in frames[-1] if decode(m).name == "WMR_DRV_STATUS")
    assert (status.values["FaultCmdE2E"], status.values["DrvState"]) == (1, DRV_FAULT)


def test_take_command_refuses_a_frame_of_the_wrong_length():
    plant = WmrPlant(WmrPlantConfig())
    plant.sensor_frames()
    good = command(0)
    assert not plant.take_command(can.Message(arbitration_id=good.arbitration_id, data=good.data[:5]))
    assert plant.bad_commands == 1 and not plant.fault_cmd_e2e  # one error is within the E2E window's tolerance


def test_is_command_recognises_only_the_drive_command():
    plant = WmrPlant(WmrPlantConfig())
    assert plant.is_command(command(0))
    assert not plant.is_command(plant.sensor_frames()[0])
    extended = command(0)
    extended.is_extended_id = True
    assert not plant.is_command(extended)


# -- motor driver -----------------------------------------------------------------------------------------


def test_driver_clips_to_its_torque_limit():
    plant = WmrPlant(WmrPlantConfig(driver=MotorDriver(torque_limit_nm=2.0)))
    frames = run(plant, 21, tau=(15.0, -7.5))
    assert [row[7:9] for row in plant.truth] == [(2.0, -2.0)] * 21
    status = decode(frames[20][3]).values  # tick 20's status: the command in force since tick 19
    assert status["DrvState"] == DRV_ENABLED
    assert (status["AppliedTorqueRight_Nm"], status["AppliedTorqueLeft_Nm"]) == pytest.approx((2.0, -2.0))


def test_driver_applies_zero_when_disabled_without_brake():
    plant = WmrPlant(WmrPlantConfig())
    plant.sensor_frames()
    assert plant.take_command(command(0, 3.0, 3.0, enable=False))
    assert plant.applied_torques() == (0.0, 0.0)
    plant.advance()
    assert plant.truth[0][7:9] == (0.0, 0.0)
    assert plant.state == WmrState()  # nothing moved


def _rolling(speed_mps: float) -> WmrPlant:
    return WmrPlant(WmrPlantConfig(initial=WmrState(v_mps=speed_mps)))


def test_disabled_with_brake_the_driver_stops_a_rolling_robot_within_a_second():
    # Issue 17: after a disarm at 0.49 m/s the frictionless plant coasted for over 10 s.
    plant = _rolling(0.5)
    run(plant, 1000, answer=lambda tick: plant.take_command(command(tick, enable=False, brake=True)) and False)
    assert abs(plant.state.v_mps) < 0.01
    first = plant.truth[0]
    assert first[7] < 0 and first[8] < 0  # against the motion


def test_disabled_without_brake_a_rolling_robot_coasts():
    plant = _rolling(0.5)
    run(plant, 1000, answer=lambda tick: plant.take_command(command(tick, enable=False)) and False)
    assert plant.state.v_mps == pytest.approx(0.5, abs=1e-6)


def test_driver_status_states():
    plant = WmrPlant(WmrPlantConfig())
    status = decode(plant.sensor_frames()[3]).values
    assert status["DrvState"] == DRV_DISABLED  # nothing received yet
    assert plant.take_command(command(0))
    plant.advance()
    frames = run(plant, 20)
    assert decode(frames[-1][3]).values["DrvState"] == DRV_ENABLED  # tick 20


def test_watchdog_trips_on_the_first_tick_more_than_watchdog_s_after_the_last_command_and_brakes():
    plant = WmrPlant(WmrPlantConfig())  # 1 kHz, watchdog 0.02 s
    run(plant, 60, tau=(1.0, 1.0), answer=lambda tick: tick <= 10)  # last valid command on tick 10
    applied = [row[7] for row in plant.truth]
    # Ticks 10..30 are at most 20 ms after it: still driven; tick 31 is 21 ms after: the driver brakes.
    assert applied[:31] == [1.0] * 31
    assert all(torque < 0 for torque in applied[31:])  # against the spin the 1 N m gave the wheels
    trip = 31
    assert trip - 10 == round(plant.config.driver.watchdog_s / plant.config.period_s) + 1  # reaction: 21 ticks
    assert plant.fault_cmd_timeout
    status = decode(plant.sensor_frames()[3]).values  # tick 60
    assert (status["FaultCmdTimeout"], status["DrvState"]) == (1, DRV_FAULT)
    # A valid command clears the fault.
    assert plant.take_command(command(60, 1.0, 1.0))
    assert not plant.fault_cmd_timeout
    assert plant.applied_torques() == (1.0, 1.0)


def test_watchdog_with_a_slower_tick_and_a_longer_timeout():
    config = WmrPlantConfig(period_s=0.004, driver=MotorDriver(watchdog_s=0.05))
    plant = WmrPlant(config)
    run(plant, 30, tau=(1.0, 1.0), answer=lambda tick: tick == 0)
    applied = [row[7] for row in plant.truth]
    # 0.05 s / 4 ms = 12.5 ticks: tick 12 is 48 ms after the command, tick 13 is 52 ms.
    assert [torque == 1.0 for torque in applied].index(False) == 13


def test_watchdog_flags_a_firmware_that_never_answers():
    plant = WmrPlant(WmrPlantConfig())
    run(plant, 25, answer=lambda tick: False)
    assert plant.fault_cmd_timeout  # after more than 20 ms without any command
    assert all(row[7:9] == (0.0, 0.0) for row in plant.truth)  # at rest: braking is no torque


# -- determinism -----------------------------------------------------------------------------------------------


def _recorded(seed: int, ticks: int = 500):
    config = WmrPlantConfig(seed=seed, noise=TorqueNoise(0.005, 0.005))
    plant = WmrPlant(config)
    frames = run(plant, ticks, tau=(0.4, 0.3))
    return [[(m.arbitration_id, bytes(m.data)) for m in f] for f in frames], plant.truth


def test_same_seed_gives_identical_frames_and_truth():
    frames_a, truth_a = _recorded(seed=42)
    frames_b, truth_b = _recorded(seed=42)
    assert frames_a == frames_b
    assert truth_a == truth_b
    assert len(truth_a) == 500


def test_a_different_seed_gives_different_gyro_samples():
    frames_a, truth_a = _recorded(seed=42, ticks=50)
    frames_b, truth_b = _recorded(seed=43, ticks=50)
    gyro_a = [CODEC.decode(*f[1]).values["GyroRate_radps"] for f in frames_a]
    gyro_b = [CODEC.decode(*f[1]).values["GyroRate_radps"] for f in frames_b]
    assert sum(a != b for a, b in zip(gyro_a, gyro_b, strict=True)) > 25
    assert [row[9] for row in truth_a] != [row[9] for row in truth_b]  # nu too


# -- disturbance -------------------------------------------------------------------------------------------


def test_torque_noise_has_the_papers_mean_and_variance():
    noise = TorqueNoise(mean_nm=0.005, variance_nm2=0.005)  # paper 1, Fig. 5: variance, not deviation
    rng = np.random.default_rng(1)
    draws = np.array([noise.sample(rng) for _ in range(40_000)])  # 80 000 values
    n = draws.size
    assert draws.mean() == pytest.approx(0.005, abs=5 * math.sqrt(0.005 / n))
    assert draws.var() == pytest.approx(0.005, abs=5 * 0.005 * math.sqrt(2 / n))
    # The two wheels draw independently.
    assert abs(np.corrcoef(draws[:, 0], draws[:, 1])[0, 1]) < 5 / math.sqrt(len(draws))


@settings(max_examples=20, deadline=None)
@given(mean=st.floats(-1.0, 1.0), variance=st.floats(1e-6, 4.0), seed=st.integers(0, 2**32 - 1))
def test_torque_noise_statistics_over_its_range(mean, variance, seed):
    rng = np.random.default_rng(seed)
    draws = np.array([TorqueNoise(mean, variance).sample(rng) for _ in range(5000)]).ravel()
    n = draws.size
    assert draws.mean() == pytest.approx(mean, abs=6 * math.sqrt(variance / n))
    assert draws.var() == pytest.approx(variance, abs=6 * variance * math.sqrt(2 / n))


def test_inactive_noise_draws_nothing():
    rng = np.random.default_rng(3)
    before = rng.bit_generator.state
    assert TorqueNoise().sample(rng) == (0.0, 0.0)
    assert rng.bit_generator.state == before


@pytest.mark.parametrize(("mean", "variance"), [(math.nan, 0.0), (0.0, math.inf), (0.0, -1e-6), (math.inf, 1.0)])
def test_torque_noise_rejects_bad_parameters(mean, variance):
    with pytest.raises(ValueError, match="finite mean and a variance >= 0"):
        TorqueNoise(mean, variance)


def test_noise_is_held_over_the_control_period():
    # Four physics sub-steps per tick: nu is drawn once per tick and applied to every sub-step.
    config = WmrPlantConfig(noise=TorqueNoise(0.0, 0.01), substeps=4)
    plant = WmrPlant(config)
    run(plant, 10, tau=(0.4, 0.3))
    replay = WmrState()
    for _, *_, tau_r, tau_l, nu_r, nu_l in plant.truth:
        assert (nu_r, nu_l) != (0.0, 0.0)
        for _ in range(4):
            replay = rk4_step(replay, tau_r + nu_r, tau_l + nu_l, config.period_s / 4, config.body)
    assert replay == plant.state
    assert len({row[9] for row in plant.truth}) == 10  # a new draw every tick


# -- sensor models ---------------------------------------------------------------------------------------------


def test_encoder_floors_to_whole_counts():
    enc = EncoderModel()
    count = math.tau / enc.counts_per_rev
    assert enc.counts(0.0) == 0
    assert enc.counts(0.999 * count) == 0
    assert enc.counts(1.001 * count) == 1
    assert enc.counts(-0.001 * count) == ENCODER_MODULO - 1  # floor, not truncation towards zero


def test_encoder_wraps_at_65536():
    enc = EncoderModel()
    per_wrap = ENCODER_MODULO / enc.counts_per_rev  # 4 revolutions
    assert enc.counts(per_wrap * math.tau + 0.5 * math.tau / enc.counts_per_rev) == 0
    assert enc.counts(per_wrap * math.tau - 0.5 * math.tau / enc.counts_per_rev) == ENCODER_MODULO - 1
    assert enc.counts(-per_wrap * math.tau + 0.5 * math.tau / enc.counts_per_rev) == 0


@given(angle=st.floats(-1e4, 1e4))
def test_encoder_counts_are_always_a_16_bit_value(angle):
    assert 0 <= EncoderModel().counts(angle) < ENCODER_MODULO


def test_gyro_quantizes_to_its_lsb():
    gyro = GyroModel(noise_std_radps=0.0, bias_radps=0.0)
    rng = np.random.default_rng(0)
    assert gyro.measure(0.0123456, 0.0, rng) == (pytest.approx(0.012), False)
    assert gyro.measure(-0.0127, 0.0, rng) == (pytest.approx(-0.013), False)
    assert gyro.measure(0.5, 0.004, rng) == (pytest.approx(0.504), False)  # the bias is added


@given(rate=st.floats(-30.0, 30.0))
def test_gyro_values_are_on_the_lsb_grid(rate):
    value, _ = GyroModel(noise_std_radps=0.0).measure(rate, 0.0, np.random.default_rng(0))
    assert value / 0.001 == pytest.approx(round(value / 0.001), abs=1e-6)
    assert abs(value - rate) <= 0.0005 + 1e-12


def test_gyro_flags_saturation_beyond_full_scale():
    gyro = GyroModel(noise_std_radps=0.0, bias_radps=0.0)
    rng = np.random.default_rng(0)
    assert gyro.measure(40.0, 0.0, rng) == (pytest.approx(32.767), True)
    assert gyro.measure(-40.0, 0.0, rng) == (pytest.approx(-32.767), True)
    assert gyro.measure(32.767, 0.0, rng) == (pytest.approx(32.767), False)
    assert gyro.measure(32.7, 0.1, rng) == (pytest.approx(32.767), True)  # rate + bias counts


def test_saturated_gyro_is_encoded_and_flagged_on_the_bus():
    body_state = WmrState(w_radps=40.0)
    plant = WmrPlant(WmrPlantConfig(initial=body_state, gyro=GyroModel(noise_std_radps=0.0)))
    gyro = decode(plant.sensor_frames()[1]).values
    assert gyro["GyroSaturated"] == 1
    assert gyro["GyroRate_radps"] == pytest.approx(32.767)


def test_gyro_noise_comes_from_the_generator_passed_in():
    gyro = GyroModel()
    a = [gyro.measure(0.1, 0.0, np.random.default_rng(5))[0] for _ in range(3)]
    assert a[0] == a[1] == a[2]
    rng = np.random.default_rng(5)
    b = [gyro.measure(0.1, 0.0, rng)[0] for _ in range(20)]
    assert len(set(b)) > 1


def test_body_default_is_table_1():
    body = WmrBody()
    assert body.model_params == (20.0, 0.5, 0.05, 0.05, 0.07, 0.2, 0.25, 0.05, 0.02, 0.1)
    assert replace(body, cog_y_m=0.0).model_params[3] == 0.0
