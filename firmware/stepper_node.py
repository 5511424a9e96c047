"""The stepper firmware's CAN node: decodes the plant's frames, runs the control core per tick, sends commands.

The imperative shell around :func:`firmware.core.stepper_controller.control_step`, as
firmware.wmr_node is for the wmr: the E2E decoder (CRC, DLC, range, counter checks), each tick's sample
assembled from STP_MOTOR_ENC and GYRO whose counters equal PLANT_TICK's tick mod 16, and the answer,
STP_MOTOR_CMD with the same counter, plus HB_CTRL every 100 ms. ``sensor_fault_ticks`` ticks in a row
without a fresh, valid sample latch SAFE in the core; a traverse request, and the operator's abort or reset
for the core's mode-transfer supervisor (firmware.core.stepper_modes), are queued and handed to the core
at the next tick boundary (DESIGN.md: asynchronous inputs apply between ticks).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import can

from firmware.can_node import NODE_BOOT, NODE_FAULT, NODE_OPERATIONAL, controller_heartbeat, decode_counted
from firmware.core import stepper_controller as ctl
from firmware.core.stepper_modes import RequestKind, StepperMode
from firmware.core.stepper_traverse import TraverseState
from firmware.duration_stats import DurationStats
from protocol.codec import Codec, FrameDecoder, FrameEncoder
from protocol.dbc import protocol_hash16


@dataclass(frozen=True)
class StepperTiming:
    period_s: float = 0.001
    sensor_fault_ticks: int = 20  # ticks in a row without a valid sample before SAFE
    sensor_timeout_s: float = 0.25  # wall-clock silence before SAFE (process shell), as the wmr's
    lockstep_sensor_timeout_s: float = 0.5


class StepperFirmwareNode:
    def __init__(self, timing: StepperTiming | None = None) -> None:
        self.timing = timing or StepperTiming()
        self.codec = Codec()
        self.decoder = FrameDecoder(self.codec)
        self.encoder = FrameEncoder(self.codec)
        self.state = ctl.initial_controller()
        # The latest traverse as it last ran: SAFE (the operator's abort, a fault, the plant stopped first at the
        # end of a run) clears state.traverse, and the records should still say how far it got.
        self.last_traverse: TraverseState | None = None
        self.telemetry: list[ctl.StepperTelemetry] = []
        self.events: list[str] = []
        # Asynchronous inputs applied, (tick after which it applied, name, args): what a replay re-applies.
        self.inputs: list[tuple[int, str, tuple]] = []
        self.step_time = DurationStats()  # wall time of the control steps (the shell measures; the core has no clock)
        self.e2e_errors = 0
        self.counter_jumps = 0
        self.missing_sensor_ticks = 0
        self.last_tick = -1
        self.lockstep = False
        self.armed = True  # batch runs (trials, --traverse) start armed; a MAVLink vehicle boots disarmed
        self._missing_in_a_row = 0
        self._enc: tuple[int, int, int, int] | None = None  # (counter, front, rear, struct)
        self._gyro: tuple[int, float] | None = None
        self._last: tuple[int, int, int, float] | None = None
        self._pending: ctl.TraverseRequest | None = None
        self._operator = RequestKind.NONE  # the operator's ABORT or RESET for the next tick
        self._hb_every = max(1, round(self.codec.frame("HB_CTRL").cycle_time_ms * 1e-3 / self.timing.period_s))
        self._hash = protocol_hash16()
        ids = {n: self.codec.frame(n).frame_id for n in ("STP_MOTOR_ENC", "GYRO", "PLANT_TICK")}
        self._enc_id, self._gyro_id, self._tick_id = ids["STP_MOTOR_ENC"], ids["GYRO"], ids["PLANT_TICK"]

    @property
    def mode(self) -> StepperMode:
        return self.state.mode

    @property
    def sensor_timeout_s(self) -> float:
        return self.timing.lockstep_sensor_timeout_s if self.lockstep else self.timing.sensor_timeout_s

    def sensors_lost(self) -> list[can.Message]:
        """The process saw no valid frame for ``sensor_timeout_s``: SAFE latched, every motor disabled (the
        shear's encoder is silent too, so SAFE's gentle recentring has nothing to act on)."""
        if not self.state.safe:
            self.state, events = ctl.latch_safe(self.state, self.last_tick, "sensor frames lost")
            self.inputs.append((self.last_tick, "sensors_lost", ()))
            self.events.extend(events)
        stop = ctl.StepperCommand(False, False, 0.0, 0.0, 0.0)
        return [self._command(stop, (self.last_tick + 1) % 16), self.heartbeat()]

    def traverse_summary(self) -> dict:
        """The latest traverse for the run's records: the phase it reached and the step height it detected
        (None for either if no traverse has started, or no height was detected)."""
        last = self.last_traverse
        return {
            "phase": last.phase.name if last is not None else None,
            "detected_height_m": last.height_m if last is not None and math.isfinite(last.height_m) else None,
        }

    def request_traverse(self, request: ctl.TraverseRequest) -> str | None:
        """Queue a traverse for the next tick; returns the refusal (and queues nothing) if it cannot start."""
        refusal = ctl.traverse_refusal(self.state, request)
        if refusal is None:
            self._pending = request
        return refusal

    def request_abort(self) -> None:
        """The operator's abort: SAFE at the next tick (from any mode; nothing changes in SAFE)."""
        if not self.state.safe:
            self._operator = RequestKind.ABORT

    def request_reset(self) -> str | None:
        """The operator's reset out of SAFE, queued for the next tick; returns why it cannot leave SAFE (and
        queues nothing) when the supervisor's guard refuses it on the last tick's estimates."""
        refusal = ctl.reset_refusal(self.state)
        if refusal is None:
            self._operator = RequestKind.RESET
        return refusal

    def heartbeat(self, tick: int = 0) -> can.Message:
        state = NODE_FAULT if self.state.safe else NODE_OPERATIONAL if self.telemetry else NODE_BOOT
        return controller_heartbeat(self.encoder, state, tick, self.timing.period_s, self._hash)

    def handle(self, message: can.Message) -> list[can.Message]:
        """Process one received frame; returns the frames to send in answer (the tick's command)."""
        frame = decode_counted(self, message)
        if frame is None:
            return []
        if frame.frame_id == self._enc_id:
            v = frame.values
            self._enc = (frame.counter, v["EncFront_cnt"], v["EncRear_cnt"], v["EncStruct_cnt"])
        elif frame.frame_id == self._gyro_id:
            valid = frame.values["GyroValid"] and not frame.values["GyroSaturated"]
            self._gyro = (frame.counter, frame.values["GyroRate_radps"]) if valid else None
        elif frame.frame_id == self._tick_id:
            self.lockstep = bool(frame.values["Lockstep"])
            return self._on_tick(frame.values["Tick"])
        return []

    def _on_tick(self, tick: int) -> list[can.Message]:
        self.last_tick = tick
        counter = tick % 16
        enc, gyro = self._enc, self._gyro
        self._enc = self._gyro = None
        if enc is not None and enc[0] == counter and gyro is not None and gyro[0] == counter:
            self._last = (enc[1], enc[2], enc[3], gyro[1])
            self._missing_in_a_row = 0
        else:
            self.missing_sensor_ticks += 1
            self._missing_in_a_row += 1
        request, self._pending = self._pending, None
        if request is not None:
            self.inputs.append((tick - 1, "traverse", (request.face_ahead_m, request.height_m)))
        if self._last is None:  # nothing valid since boot: no odometry to start from
            return [self._command(ctl.StepperCommand(False, False, 0.0, 0.0, 0.0), counter)]
        operator, self._operator = self._operator, RequestKind.NONE
        if operator is not RequestKind.NONE:
            self.inputs.append((tick - 1, operator.name.lower(), ()))
        ok = self._missing_in_a_row < self.timing.sensor_fault_ticks
        inputs = ctl.StepperInputs(tick, *self._last, sensors_ok=ok)
        started = time.perf_counter_ns()
        self.state, command, telemetry, events = ctl.control_step(
            self.state, inputs, request, self.timing.period_s, armed=self.armed, operator=operator
        )
        self.step_time.append(time.perf_counter_ns() - started)
        if self.state.traverse is not None:
            self.last_traverse = self.state.traverse
        self.telemetry.append(telemetry)
        self.events.extend(events)
        out = [self._command(command, counter)]
        if tick % self._hb_every == 0:
            out.append(self.heartbeat(tick))
        return out

    def _command(self, command: ctl.StepperCommand, counter: int) -> can.Message:
        return self.encoder.message(
            "STP_MOTOR_CMD",
            {
                "EnableWheels": int(command.enable_wheels),
                "EnableStruct": int(command.enable_struct),
                "TorqueFront_Nm": command.front_nm,
                "TorqueRear_Nm": command.rear_nm,
                "TorqueStruct_Nm": command.struct_nm,
            },
            counter=counter,
        )
