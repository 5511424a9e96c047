"""``ZenohTelemetry``: the firmware's telemetry publisher on zenoh (keys and schema in protocol.telemetry).

The shell calls :meth:`ZenohTelemetry.publish` once per handled tick, after that tick's command went out
(``firmware.common.process_loop.run_firmware``'s ``after_tick``), so publishing never delays a control step. On a
tick that is not due it only updates a few counters; on a due tick it packs one sample per stream and puts
them with congestion control DROP (a slow or absent subscriber never blocks the loop). Its own cost is
measured per due tick (:attr:`publish_time`) and reported in the next ``timing`` sample.

The stepper's: :class:`StepperZenohTelemetry` (the same, with the stepper's streams, fed a
firmware.stepper.core.controller.StepperTelemetry), :func:`stepper_after_tick_hook` for a
firmware.stepper.node.StepperFirmwareNode, and the pure :func:`stepper_bodies` / :func:`stepper_rows` (one
record to the streams' values; a run's records to the flat array groundstation.rerun_view writes a .rrd of).
"""

from __future__ import annotations

import math
import secrets
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import zenoh

from firmware.common.duration_stats import DurationStats
from firmware.stepper.core.geometry import believed_side_links
from firmware.stepper.core.params import NOMINAL, StepperParams
from protocol import modes
from protocol import telemetry as schema
from protocol.busload import vehicle_bus_load
from protocol.zenoh_session import open_session

if TYPE_CHECKING:
    from firmware.common.core.vehicle_api import VehicleStatus
    from firmware.stepper.core.controller import StepperTelemetry
    from firmware.stepper.node import StepperFirmwareNode
    from firmware.wmr.core.controller import Telemetry
    from firmware.wmr.node import WmrFirmwareNode


class FirmwareCounters(NamedTuple):
    """The CAN node's cumulative error counters at a tick."""

    e2e_errors: int
    counter_jumps: int
    missing_sensor_ticks: int


def telemetry_decimation(rate_hz: float, period_s: float) -> int:
    """Publish every N-th tick for ``rate_hz``; ValueError when the rate is not in (0, control rate]."""
    control_hz = 1.0 / period_s
    if not (math.isfinite(rate_hz) and 0 < rate_hz <= control_hz * (1 + 1e-9)):
        raise ValueError(f"telemetry rate {rate_hz:g} Hz must be above 0 and at most the control rate {control_hz:g}")
    return max(1, round(control_hz / rate_hz))


class ZenohTelemetry:
    """Publishes a robot's telemetry streams on zenoh every ``decimation`` ticks; see the module docstring."""

    def __init__(
        self,
        session: zenoh.Session,
        robot_id: str,
        *,
        rate_hz: float,
        period_s: float,
        vehicle: str = "wmr",
        owns_session: bool = False,
        boot_id: int | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.robot_id = robot_id
        self.decimation = telemetry_decimation(rate_hz, period_s)
        self.period_s = period_s
        self._period_us = round(period_s * 1e6)
        self._period_ns = round(period_s * 1e9)
        self.boot_id = secrets.randbits(32) if boot_id is None else boot_id
        self._session = session
        self._owns_session = owns_session
        self._clock = clock
        drop = zenoh.CongestionControl.DROP
        self.streams = schema.VEHICLE_STREAMS[vehicle]
        self._publishers = {
            name: session.declare_publisher(schema.stream_key(robot_id, name), congestion_control=drop)
            for name in self.streams
        }
        load = vehicle_bus_load(vehicle, rate_hz=1.0 / period_s)
        self._bits_per_tick = load.bits_per_tick_nominal
        self._bitrate = load.bitrate
        self.publish_time = DurationStats()  # cost of the due publishes
        self.samples_published = 0
        self._next_tick: int | None = None
        self._last_tick: int | None = None
        self._ticks_handled = 0
        self._ticks_skipped = 0
        self._overruns = 0
        self._step_max_ns = 0
        self._last_sample_tick: int | None = None
        self._last_sample_wall = 0.0
        self._ticks_since_sample = 0

    @classmethod
    def open(cls, endpoint: str | None, robot_id: str, *, rate_hz: float, period_s: float, **kwargs) -> ZenohTelemetry:
        """A publisher with its own zenoh session on the vsbot mesh (ZenohEndpointError if it cannot join)."""
        schema.stream_key(robot_id, "pose")  # a bad robot id fails before a session is opened
        telemetry_decimation(rate_hz, period_s)
        session, _info = open_session(endpoint)
        try:
            return cls(session, robot_id, rate_hz=rate_hz, period_s=period_s, owns_session=True, **kwargs)
        except BaseException:
            session.close()
            raise

    def publish(
        self,
        tick: int,
        telemetry: Telemetry,
        status: VehicleStatus | Callable[[], VehicleStatus | None] | None,
        stats: FirmwareCounters | Callable[[], FirmwareCounters],
        step_ns: int = 0,
    ) -> bool:
        """Account for tick ``tick`` and, if it is due, publish every stream; True when it published.

        ``status`` and ``stats`` may be callables, evaluated only on a due tick (the cheap path does not
        build them). ``step_ns``: this tick's control step, for the timing stream.
        """
        self._ticks_handled += 1
        self._ticks_since_sample += 1
        if self._last_tick is not None and tick > self._last_tick + 1:
            self._ticks_skipped += tick - self._last_tick - 1
        if self._last_tick is not None and tick < self._last_tick:
            self._next_tick = None  # the plant restarted its counter: publish at once, then every N again
        self._last_tick = tick
        if step_ns > self._period_ns:
            self._overruns += 1
        if step_ns > self._step_max_ns:
            self._step_max_ns = step_ns
        if self._next_tick is not None and tick < self._next_tick:
            return False
        started = time.perf_counter_ns()
        self._next_tick = tick + self.decimation
        self._publish_all(
            tick, telemetry, status() if callable(status) else status, stats() if callable(stats) else stats, step_ns
        )
        self.publish_time.append(time.perf_counter_ns() - started)
        return True

    def _publish_all(
        self, tick: int, t: Telemetry, status: VehicleStatus | None, stats: FirmwareCounters, step_ns: int
    ) -> None:
        now = self._clock()
        if self._last_sample_tick is None or now <= self._last_sample_wall:
            tick_rate_hz = 1.0 / self.period_s
        else:
            tick_rate_hz = self._ticks_since_sample / (now - self._last_sample_wall)
        self._last_sample_tick, self._last_sample_wall, self._ticks_since_sample = tick, now, 0
        last_publish_us = self.publish_time.last_ns / 1000.0
        bodies = (
            *self._vehicle_bodies(t, status),
            ("timing", (step_ns / 1000.0, self._step_max_ns / 1000.0, last_publish_us, tick_rate_hz,
                        self._ticks_skipped, self._overruns, self._ticks_handled)),
            ("bus", (self._bits_per_tick * tick_rate_hz / self._bitrate, stats.e2e_errors, stats.counter_jumps,
                     stats.missing_sensor_ticks)),
        )  # fmt: skip
        self._step_max_ns = 0
        for stream, values in bodies:
            payload = schema.encode(stream, tick, values, period_us=self._period_us, boot_id=self.boot_id)
            self._publishers[stream].put(payload)
        self.samples_published += 1

    def _vehicle_bodies(self, t: Telemetry, status: VehicleStatus | None) -> tuple[tuple[str, tuple], ...]:
        """The wmr's own streams (the common timing and bus follow in :meth:`_publish_all`)."""
        ref = t.reference
        if status is None:  # a scenario without MAVLink: armed at launch, in Scenario mode
            armed, failsafe, sensors_ok = 1, int(t.mode.name == "FAILSAFE"), 1
            custom = (modes.FAILSAFE if failsafe else modes.SCENARIO).custom_mode
            mission = (0, 0, 0)
        else:
            armed, failsafe, sensors_ok = int(status.armed), int(status.failsafe), int(status.sensors_ok)
            custom = status.mode.custom_mode
            mission = (status.mission_seq & 0xFFFF, status.mission_total & 0xFFFF, status.mission_state & 0xFF)
        return (
            ("pose", (t.posture.x_m, t.posture.y_m, t.posture.theta_rad, ref.x_m, ref.y_m, ref.theta_rad,
                      ref.v_mps, ref.w_radps)),
            ("errors", (t.p_ec.x_m, t.p_ec.y_m, t.p_ec.theta_rad, t.v_e_mps, t.w_e_radps, t.s[0], t.s[1])),
            ("torques", (t.tau_r_nm, t.tau_l_nm)),
            ("estimator", (t.beta_rad, t.v_mps, t.w_radps)),
            ("state", (t.mode.value, armed, failsafe, sensors_ok, custom, *mission)),
        )  # fmt: skip

    def summary(self) -> dict:
        """What the run's firmware.json records: samples, publishing cost p50/p99/max in microseconds."""
        costs = self.publish_time
        if not costs.count:
            return {"robot_id": self.robot_id, "decimation": self.decimation, "samples": 0}
        return {
            "robot_id": self.robot_id,
            "decimation": self.decimation,
            "samples": self.samples_published,
            "publish_p50_us": costs.quantile_ns(0.5) / 1000.0,
            "publish_p99_us": costs.quantile_ns(0.99) / 1000.0,
            "publish_max_us": costs.max_ns / 1000.0,
            "ticks_skipped": self._ticks_skipped,
            "overruns": self._overruns,
        }

    def close(self) -> None:
        for publisher in self._publishers.values():
            publisher.undeclare()
        self._publishers = {}
        if self._owns_session:
            self._session.close()


def after_tick_hook(publisher: ZenohTelemetry, node: WmrFirmwareNode) -> Callable[[], None]:
    """The ``after_tick`` callable for ``run_firmware``: the node's last tick to ``publisher``."""
    vehicle = node.vehicle
    status = vehicle.status if vehicle is not None else None

    def counters() -> FirmwareCounters:
        return FirmwareCounters(node.e2e_errors, node.counter_jumps, node.missing_sensor_ticks)

    def hook() -> None:
        t = node.telemetry[-1]
        publisher.publish(t.tick, t, status, counters, node.step_time.last_ns)

    return hook


# -- the stepper ---------------------------------------------------------------------------------------------


def stepper_bodies(
    t: StepperTelemetry, sensors_ok: bool = True, params: StepperParams = NOMINAL
) -> tuple[tuple[str, tuple], ...]:
    """The stepper streams' (name, values in the documented order) for one tick's record (timing and bus
    aside: they are the publisher's). ``sensors_ok``: this tick's sensor frames arrived valid (the record
    does not say). The side view's points: firmware.stepper.core.geometry.believed_side_links."""
    links = believed_side_links(t.rear_x_m, t.pitch_rad, t.psi_rad, t.height_m, params)
    phase = schema.NO_PHASE if t.phase is None else t.phase.value
    return (
        ("balance", (t.pitch_rad, t.pitch_rate_radps, t.gyro_bias_radps)),
        ("structure", (t.psi_rad, t.struct_nm)),
        ("stepper_state", (t.mode.value, phase, int(t.four_wheels_down), int(sensors_ok))),
        ("stepper_torques", (t.front_nm, t.rear_nm)),
        ("side", (*links.flat(), t.step_face_x_m, t.height_m)),
    )


def stepper_payloads(t: StepperTelemetry, sensors_ok: bool = True, *, period_us: int, boot_id: int) -> dict:
    """The stepper streams' payloads (stream name -> bytes) of one record, as the publisher puts them."""
    return {
        stream: schema.encode(stream, t.tick, values, period_us=period_us, boot_id=boot_id)
        for stream, values in stepper_bodies(t, sensors_ok)
    }


def stepper_rows(telemetry: Sequence[StepperTelemetry], sensors_ok: Sequence[bool] | None = None) -> np.ndarray:
    """A run's records as one float64 array, columns protocol.telemetry.STEPPER_COLUMNS (the tick, then
    the stepper streams' fields): what groundstation.rerun_view.write_stepper_rrd takes.

    ``sensors_ok``: per record (None: all 1; a StepperFirmwareNode's records do not say).
    """
    rows = np.empty((len(telemetry), len(schema.STEPPER_COLUMNS)), dtype=np.float64)
    for i, t in enumerate(telemetry):
        ok = True if sensors_ok is None else sensors_ok[i]
        rows[i, 0] = t.tick
        rows[i, 1:] = [v for _stream, values in stepper_bodies(t, ok) for v in values]
    return rows


class StepperZenohTelemetry(ZenohTelemetry):
    """The stepper's telemetry publisher: the streams of ``VEHICLE_STREAMS["stepper"]``.

    :meth:`publish` as the wmr's, with ``telemetry`` a StepperTelemetry and ``status`` the tick's
    ``sensors_ok`` (a bool, or a callable returning one; None: 1).
    """

    def __init__(self, session: zenoh.Session, robot_id: str, *, vehicle: str = "stepper", **kwargs) -> None:
        super().__init__(session, robot_id, vehicle=vehicle, **kwargs)

    def _vehicle_bodies(self, t, status) -> tuple[tuple[str, tuple], ...]:  # type: ignore[override]
        return stepper_bodies(t, True if status is None else bool(status))


def stepper_after_tick_hook(publisher: StepperZenohTelemetry, node: StepperFirmwareNode) -> Callable[[], None]:
    """The ``after_tick`` callable for a StepperFirmwareNode: its last record to ``publisher``.

    Reads only the node's public record (``telemetry``, ``step_time``, the error counters). A tick whose
    control step did not run (no valid sensor sample since boot) publishes nothing; ``sensors_ok`` is 0 on
    a tick that added to the node's ``missing_sensor_ticks``.
    """
    last = {"tick": None, "missing": node.missing_sensor_ticks}

    def counters() -> FirmwareCounters:
        return FirmwareCounters(node.e2e_errors, node.counter_jumps, node.missing_sensor_ticks)

    def hook() -> None:
        missing = node.missing_sensor_ticks
        sensors_ok = missing == last["missing"]
        last["missing"] = missing
        if not node.telemetry:
            return
        t = node.telemetry[-1]
        if t.tick == last["tick"]:  # the node answered a tick without running its control step
            return
        last["tick"] = t.tick
        publisher.publish(t.tick, t, sensors_ok, counters, node.step_time.last_ns)

    return hook
