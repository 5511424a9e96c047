"""Fakes of the firmware's seams, for tests: a vehicle behind :class:`firmware.common.core.vehicle_api.VehicleApi` and a
mission service with the interface of ``firmware.common.core.mission_transfer.MissionTransfer``.

They record every call, so a test can assert what the MAVLink shell asked of the vehicle.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from firmware.common.core.vehicle_api import (
    MISSION_STATE_NO_MISSION,
    MISSION_STATE_NOT_STARTED,
    VehicleApi,
    VehicleEvent,
    VehicleStatus,
)
from protocol.modes import HOLD, Mode


class FakeVehicle(VehicleApi):
    """A wmr standing still at (x_m, y_m), heading theta_rad; refuses what the test tells it to refuse."""

    vehicle = "wmr"

    def __init__(self) -> None:
        self.mode: Mode = HOLD
        self.armed = False
        self.failsafe = False
        self.sensors_ok = True
        self.calibrating = False
        self.x_m, self.y_m, self.theta_rad = 3.0, 4.0, 0.5
        self.v_mps, self.w_radps = 0.25, 0.1
        self.tau_l_nm, self.tau_r_nm, self.torque_limit_nm = -5.0, 10.0, 10.0
        self.home: tuple[float, float] | None = (0.0, 0.0)
        self.mission_items: tuple = ()
        self.mission_seq = 0
        self.arm_refusal: str | None = None  # the reason arm() gives, None = arms
        self.mode_refusal: str | None = None
        self.calls: list[tuple[str, tuple]] = []
        self.params: dict[str, float] | None = None  # last params_changed()
        self.events: list[VehicleEvent] = []

    def status(self) -> VehicleStatus:
        total = len(self.mission_items)
        return VehicleStatus(
            tick=100,
            time_s=1.5,
            mode=self.mode,
            armed=self.armed,
            failsafe=self.failsafe,
            sensors_ok=self.sensors_ok,
            x_m=self.x_m,
            y_m=self.y_m,
            theta_rad=self.theta_rad,
            v_mps=self.v_mps,
            w_radps=self.w_radps,
            ref_x_m=self.x_m,
            ref_y_m=self.y_m,
            ref_theta_rad=self.theta_rad,
            x_ec_m=0.0,
            y_ec_m=0.01,
            theta_ec_rad=0.0,
            v_e_mps=0.0,
            w_e_radps=0.0,
            tau_r_nm=self.tau_r_nm,
            tau_l_nm=self.tau_l_nm,
            torque_limit_nm=self.torque_limit_nm,
            home_x_m=None if self.home is None else self.home[0],
            home_y_m=None if self.home is None else self.home[1],
            mission_seq=self.mission_seq,
            mission_total=total,
            mission_state=MISSION_STATE_NOT_STARTED if total else MISSION_STATE_NO_MISSION,
            target_x_m=self.x_m + 3.0,
            target_y_m=self.y_m + 4.0,
            calibrating=self.calibrating,
        )

    def arm(self, force: bool) -> str | None:
        self.calls.append(("arm", (force,)))
        if self.arm_refusal and not force:
            return self.arm_refusal
        self.armed = True
        return None

    def disarm(self, force: bool) -> str | None:
        self.calls.append(("disarm", (force,)))
        self.armed = False
        return None

    def set_mode(self, mode: Mode) -> str | None:
        self.calls.append(("set_mode", (mode.name,)))
        if self.mode_refusal:
            return self.mode_refusal
        self.mode = mode
        return None

    def mission_start(self, first_seq: int, last_seq: int | None) -> str | None:
        self.calls.append(("mission_start", (first_seq, last_seq)))
        if not self.mission_items:
            return "Mission: no mission stored"
        self.mission_seq = first_seq
        return None

    def set_mission_current(self, seq: int) -> str | None:
        self.calls.append(("set_mission_current", (seq,)))
        if seq >= len(self.mission_items):
            return f"Mission: no item {seq}"
        self.mission_seq = seq
        return None

    def set_home(self, x_m: float | None, y_m: float | None) -> str | None:
        self.calls.append(("set_home", (x_m, y_m)))
        self.home = (self.x_m, self.y_m) if x_m is None or y_m is None else (x_m, y_m)
        return None

    def mission_replaced(self, items: Sequence) -> None:
        self.calls.append(("mission_replaced", (tuple(items),)))
        self.mission_items = tuple(items)

    def params_changed(self, values: dict[str, float]) -> None:
        self.calls.append(("params_changed", ()))
        self.params = dict(values)

    def drain_events(self) -> list[VehicleEvent]:
        events, self.events = self.events, []
        return events

    def called(self, name: str) -> list[tuple]:
        return [args for call, args in self.calls if call == name]


@dataclass
class FakeMissionOutput:
    messages: list[tuple[Any, tuple[int, int]]] = field(default_factory=list)
    stored: tuple | None = None
    texts: list[tuple[int, str]] = field(default_factory=list)


class FakeMissions:
    """Records what it is handed; ``next_output`` is what the next ``handle`` returns (then reset)."""

    def __init__(self) -> None:
        self.handled: list[Any] = []
        self.polls = 0
        self.next_output: FakeMissionOutput | None = None

    def handle(self, msg: Any, now_s: float) -> FakeMissionOutput:
        self.handled.append(msg)
        out, self.next_output = self.next_output or FakeMissionOutput(), None
        return out

    def poll(self, now_s: float) -> FakeMissionOutput:
        self.polls += 1
        return FakeMissionOutput()
