"""The wmr firmware's CAN node: decodes the plant's frames, runs the control core per tick, sends commands.

The node is the imperative shell around :func:`firmware.core.wmr_controller.control_step`: it owns the
E2E decoder (CRC, DLC, range, counter checks), assembles each tick's measurements, detects missing or
bad sensor frames and feeds that to the core as a sensor fault, and keeps per-tick telemetry.

Failsafe: a tick without a fresh WMR_WHEEL_ENC and GYRO (counter = tick mod 16, passing every E2E
check) holds the last values; ``sensor_fault_ticks`` such ticks in a row put the core into FAILSAFE
(zero torque, driver disabled). When frames stop altogether the process shell calls
:meth:`WmrFirmwareNode.sensors_lost`, after ``sensor_timeout_s`` of silence.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

import can

from firmware.can_node import NODE_BOOT, NODE_FAULT, NODE_OPERATIONAL, controller_heartbeat, decode_counted
from firmware.core.wmr_controller import (
    ControlInputs,
    Telemetry,
    TrajectoryLike,
    WmrControllerConfig,
    WmrMode,
    control_step,
    initial_controller_state,
)
from firmware.duration_stats import DurationStats
from protocol.codec import Codec, FrameDecoder, FrameEncoder
from protocol.dbc import protocol_hash16

if TYPE_CHECKING:
    from firmware.wmr_vehicle import WmrVehicle


@dataclass(frozen=True)
class FirmwareTiming:
    period_s: float = 0.001
    sensor_fault_ticks: int = 20  # ticks in a row without valid sensor frames before FAILSAFE
    # Wall-clock silence before FAILSAFE (process shell), real time. A real ECU would trip sooner; on this
    # project's shared 2-core machine two Python processes see gaps of up to ~110 ms between frames in
    # healthy real-time runs (measured), so 0.25 s keeps false trips out and still stops a runaway quickly.
    sensor_timeout_s: float = 0.25
    # In lockstep the plant may pause (it is a simulation on a shared machine) without the sensors
    # failing; a killed plant is still noticed, a little later.
    lockstep_sensor_timeout_s: float = 0.5


class WmrFirmwareNode:
    def __init__(
        self,
        config: WmrControllerConfig,
        trajectory: TrajectoryLike,
        timing: FirmwareTiming,
        vehicle: WmrVehicle | None = None,
    ) -> None:
        """``vehicle``: the MAVLink-commanded vehicle whose control function runs each tick; without one,
        the node runs ``trajectory`` as a scenario from tick 0 (the lockstep cases)."""
        self.config = config
        self.vehicle = vehicle
        # The asynchronous inputs applied, (tick, request, args) after that tick's command (-1: before the
        # first tick): a vehicle's ground-station requests, and the shell's sensor losses; a replay applies
        # them at the same places.
        self.inputs: list[tuple[int, str, tuple]] = vehicle.inputs if vehicle is not None else []
        self.last_tick = -1
        self.trajectory = trajectory
        self.timing = timing
        self.codec = Codec()
        wire_limit = self.codec.frame("WMR_WHEEL_CMD").signal("TorqueLeft_Nm").maximum
        if config.torque_limit_nm > wire_limit:
            raise ValueError(
                f"torque limit {config.torque_limit_nm} N m exceeds what WMR_WHEEL_CMD carries ({wire_limit:g})"
            )
        self.decoder = FrameDecoder(self.codec)
        self.encoder = FrameEncoder(self.codec)
        self.state = initial_controller_state(config)
        self.telemetry: list[Telemetry] = []
        self.step_time = DurationStats()  # wall time of the control steps (the shell measures; the core has no clock)
        self.events: list[str] = []
        self.e2e_errors = 0
        self.counter_jumps = 0
        self.missing_sensor_ticks = 0
        self._missing_in_a_row = 0
        self._enc: tuple[int, int, int] | None = None  # (counter, right, left)
        self._gyro: tuple[int, float] | None = None
        self._last = (0, 0, 0.0)
        self._lost = False
        self.plant_period_us: int | None = None
        self.lockstep = False  # as the plant's PLANT_TICK says
        self._hb_every = max(1, round(0.1 / timing.period_s))
        self._hash = protocol_hash16()
        ids = {name: self.codec.frame(name).frame_id for name in ("WMR_WHEEL_ENC", "GYRO", "PLANT_TICK", "HB_SIM")}
        self._enc_id, self._gyro_id, self._tick_id, self._hb_sim_id = (
            ids["WMR_WHEEL_ENC"],
            ids["GYRO"],
            ids["PLANT_TICK"],
            ids["HB_SIM"],
        )

    @property
    def sensor_timeout_s(self) -> float:
        return self.timing.lockstep_sensor_timeout_s if self.lockstep else self.timing.sensor_timeout_s

    @property
    def mode(self) -> WmrMode:
        return self.state.mode

    def heartbeat(self, tick: int = 0) -> can.Message:
        state = NODE_FAULT if self.state.mode is WmrMode.FAILSAFE else NODE_OPERATIONAL if self.telemetry else NODE_BOOT
        return controller_heartbeat(self.encoder, state, tick, self.timing.period_s, self._hash)

    def handle(self, message: can.Message) -> list[can.Message]:
        """Process one received frame; returns the frames to send in answer (the tick's command)."""
        frame = decode_counted(self, message)
        if frame is None:
            return []
        frame_id = frame.frame_id
        if frame_id == self._enc_id:
            self._enc = (frame.counter, frame.values["EncRight_cnt"], frame.values["EncLeft_cnt"])
        elif frame_id == self._gyro_id:
            valid = frame.values["GyroValid"] and not frame.values["GyroSaturated"]
            self._gyro = (frame.counter, frame.values["GyroRate_radps"]) if valid else None
        elif frame_id == self._tick_id:
            self.lockstep = bool(frame.values["Lockstep"])
            return self._on_tick(frame.values["Tick"])
        elif frame_id == self._hb_sim_id:
            self.plant_period_us = frame.values["Period_us"]
        return []

    def _on_tick(self, tick: int) -> list[can.Message]:
        self.last_tick = tick
        counter = tick % 16
        enc, gyro = self._enc, self._gyro
        fresh = enc is not None and enc[0] == counter and gyro is not None and gyro[0] == counter
        if fresh:
            self._last = (enc[1], enc[2], gyro[1])
            self._missing_in_a_row = 0
            if self.vehicle is not None:
                self._lost = False  # the vehicle decides whether the loss latched (armed) or not
        else:
            self.missing_sensor_ticks += 1
            self._missing_in_a_row += 1
        self._enc = self._gyro = None
        fault = self._lost or self._missing_in_a_row >= self.timing.sensor_fault_ticks
        inputs = ControlInputs(tick, self._last[0], self._last[1], self._last[2], fault)
        started = time.perf_counter_ns()
        if self.vehicle is None:
            self.state, command, telemetry, events = control_step(
                self.state, inputs, self.trajectory, self.config, self.timing.period_s
            )
        else:
            self.state, command, telemetry, events = self.vehicle.control(self.state, inputs)
        self.step_time.append(time.perf_counter_ns() - started)
        self.telemetry.append(telemetry)
        self.events.extend(events)
        out = [
            self.encoder.message(
                "WMR_WHEEL_CMD",
                {"Enable": int(command.enable), "TorqueRight_Nm": command.tau_r_nm, "TorqueLeft_Nm": command.tau_l_nm},
                counter=counter,
            )
        ]
        if tick % self._hb_every == 0:
            out.append(self.heartbeat(tick))
        return out

    def sensors_lost(self) -> list[can.Message]:
        """The process saw no valid frame for ``sensor_timeout_s``: FAILSAFE, and a zero command to send."""
        if not self._lost:
            self._lost = True
            self.inputs.append((self.last_tick, "sensors_lost", ()))
            self.events.append("sensor frames lost: FAILSAFE")
            if self.vehicle is not None:
                self.vehicle.sensors_lost()
        if self.vehicle is not None and not self.vehicle.failsafe:
            return [self.heartbeat()]  # disarmed: the driver is off already; nothing latches
        self.state = self.state._replace(mode=WmrMode.FAILSAFE, tau_r_nm=0.0, tau_l_nm=0.0)
        return [
            self.encoder.message("WMR_WHEEL_CMD", {"Enable": 0, "TorqueRight_Nm": 0.0, "TorqueLeft_Nm": 0.0}),
            self.heartbeat(),
        ]
