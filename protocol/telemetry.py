"""Firmware telemetry on zenoh: key expressions, the versioned payload schema, and Rerun entity paths.

Any zenoh client can read it with ``struct`` alone; this docstring is the reference.

Keys (schema version :data:`SCHEMA_VERSION`)::

    vsbot/<robot-id>/telemetry/<stream>       e.g. vsbot/wmr-1/telemetry/pose
    vsbot/<robot-id>/telemetry/*              every stream of one robot
    vsbot/*/telemetry/*                       every robot

``<robot-id>`` is ``<vehicle>-<MAVLink sysid>`` by default (``wmr-1``; the stepper will be ``stepper-N``),
or whatever ``vsbot firmware --robot-id`` says (one zenoh key chunk: letters, digits, ``_ . -``). The
firmware joins the same zenoh mesh as the CAN bus (peer sessions, meeting at ``tcp/127.0.0.1:7447`` unless
told otherwise, see :mod:`protocol.zenoh_keys`). Samples are published with congestion control DROP: a
slow subscriber loses samples, it never slows the control loop.

Rate: every ``N``-th control tick, ``N = round(control rate / telemetry rate)`` (``vsbot firmware
--telemetry-rate HZ``, default 50, at most the control rate; 0 turns telemetry off). The rate is in ticks,
so a lockstep run (faster than real time) publishes the same ticks as a real-time one. Each due tick
publishes one sample on every stream.

Payload: little-endian, a 12-byte header and a fixed body per stream::

    offset size field
    0      1    schema version (uint8, 1); a reader refuses other versions
    1      1    stream id (uint8, the table below)
    2      2    control period in microseconds (uint16); sim time = tick x period
    4      4    boot id (uint32): random per firmware start; a new one means the firmware restarted
    8      4    tick (uint32): the plant's tick counter this sample belongs to
    12     ..   body

Streams (id, key chunk, body as ``struct`` format after the header, fields with units). World frame ENU
(x east, y north, theta counter-clockwise from east); errors in the robot's frame, paper 1 eq. (3);
``v_e = v_c - v_r``, ``w_e = w_r - w_c`` (README "The VSC convention"); torques positive driving forward:

==  ==========  ===========  =====================================================================
id  stream      body         fields
==  ==========  ===========  =====================================================================
1   pose        ``<6d2f``    x_m, y_m, theta_rad (estimated pose, float64); x_r_m, y_r_m, theta_r_rad
                             (reference pose, float64); v_r_mps, w_r_radps (reference velocities)
2   errors      ``<7f``      x_ec_m, y_ec_m, theta_ec_rad (posture error p_ec); v_e_mps, w_e_radps
                             (velocity error q_e); s1, s2 (sliding surface, 1/s-scaled; NaN under Kanayama)
3   torques     ``<2f``      tau_r_nm, tau_l_nm (commanded wheel torques, after saturation)
4   estimator   ``<3f``      beta_rad (caster angle), v_mps (forward speed), w_radps (yaw rate)
5   state       ``<4BI2HB3x``  controller_state (:data:`CONTROLLER_STATES`), armed (0/1), failsafe (0/1),
                             sensors_ok (0/1), custom_mode (uint32, protocol.modes: the HEARTBEAT's),
                             mission_seq, mission_total (uint16), mission_state (uint8, MISSION_STATE_*)
6   timing      ``<4f3I``    control_step_us (this tick's control step), control_step_max_us (longest since
                             the previous sample), publish_us (the previous sample's publishing cost),
                             tick_rate_hz (ticks handled per wall second since the previous sample);
                             ticks_skipped (plant ticks never answered: the tick counter jumped),
                             overruns (control steps longer than the period), ticks_handled (all cumulative)
7   bus         ``<f3I``     bus_load (fraction of the CAN bitrate, nominal frame lengths at the measured
                             tick rate); e2e_errors (CRC, DLC, range), counter_jumps,
                             missing_sensor_ticks (ticks without fresh encoders and gyro) (cumulative)
==  ==========  ===========  =====================================================================

Deadline misses are ``ticks_skipped + overruns``. Ids 1..31 are common or wmr streams; 32..63 are kept
for the stepper's own (balance: pitch, pitch rate, gyro; structure: pantograph angle and torque; running
mode), with the same header, so a reader skips a stream id it does not know. A new field or a changed
layout is a new schema version; streams are never renumbered and retired ids stay listed here.
"""

from __future__ import annotations

import struct
from typing import NamedTuple

from protocol.zenoh_keys import check_chunk

SCHEMA_VERSION = 1
TELEMETRY_ROOT = "vsbot"
DEFAULT_RATE_HZ = 50.0

HEADER = struct.Struct("<BBHII")
assert HEADER.size == 12
HEADER_FIELDS = 5


class StreamSpec(NamedTuple):
    stream_id: int
    name: str  # the key's last chunk
    body: str  # struct format of the body, little-endian
    fields: tuple[str, ...]


STREAMS: tuple[StreamSpec, ...] = (
    StreamSpec(
        1, "pose", "<6d2f", ("x_m", "y_m", "theta_rad", "x_r_m", "y_r_m", "theta_r_rad", "v_r_mps", "w_r_radps")
    ),
    StreamSpec(2, "errors", "<7f", ("x_ec_m", "y_ec_m", "theta_ec_rad", "v_e_mps", "w_e_radps", "s1", "s2")),
    StreamSpec(3, "torques", "<2f", ("tau_r_nm", "tau_l_nm")),
    StreamSpec(4, "estimator", "<3f", ("beta_rad", "v_mps", "w_radps")),
    StreamSpec(
        5,
        "state",
        "<4BI2HB3x",
        (
            "controller_state",
            "armed",
            "failsafe",
            "sensors_ok",
            "custom_mode",
            "mission_seq",
            "mission_total",
            "mission_state",
        ),
    ),
    StreamSpec(
        6,
        "timing",
        "<4f3I",
        (
            "control_step_us",
            "control_step_max_us",
            "publish_us",
            "tick_rate_hz",
            "ticks_skipped",
            "overruns",
            "ticks_handled",
        ),
    ),
    StreamSpec(7, "bus", "<f3I", ("bus_load", "e2e_errors", "counter_jumps", "missing_sensor_ticks")),
)
STREAM_BY_NAME = {s.name: s for s in STREAMS}
STREAM_BY_ID = {s.stream_id: s for s in STREAMS}
# The wmr's control state machine (firmware.core.wmr_controller.WmrMode; a test keeps them equal).
CONTROLLER_STATES = {0: "IDLE", 1: "TRACKING", 2: "HOLDING", 3: "FAILSAFE"}
# Paper 1, Table 1: the body's diameter (= track width) [m], for drawing the robot's outline.
WMR_BODY_DIAMETER_M = 0.5

# header + body in one struct per stream: one pack call per sample on the firmware's side.
_PACKERS = {s.stream_id: struct.Struct("<BBHII" + s.body[1:]) for s in STREAMS}


class TelemetryError(ValueError):
    """A payload this reader cannot decode (malformed, or an unknown stream)."""


class SchemaVersionError(TelemetryError):
    """A payload of a schema version this reader does not know."""

    def __init__(self, version: int) -> None:
        super().__init__(f"telemetry schema version {version}; this vsbot reads version {SCHEMA_VERSION}")
        self.version = version


class TelemetrySample(NamedTuple):
    stream: str
    tick: int
    period_us: int
    boot_id: int
    values: dict[str, float]

    @property
    def sim_time_s(self) -> float:
        """Tick x period: the firmware's clock [s]."""
        return self.tick * self.period_us * 1e-6


def robot_key(robot_id: str) -> str:
    """Key expression matching every telemetry stream of ``robot_id``."""
    return f"{TELEMETRY_ROOT}/{check_chunk(robot_id, 'robot id')}/telemetry/*"


def all_robots_key() -> str:
    """Key expression matching every robot's telemetry."""
    return f"{TELEMETRY_ROOT}/*/telemetry/*"


def stream_key(robot_id: str, stream: str) -> str:
    """The key ``robot_id`` publishes ``stream`` on (``stream``: a name of :data:`STREAMS`)."""
    if stream not in STREAM_BY_NAME:
        raise ValueError(f"unknown telemetry stream {stream!r}; known: {', '.join(STREAM_BY_NAME)}")
    return f"{TELEMETRY_ROOT}/{check_chunk(robot_id, 'robot id')}/telemetry/{stream}"


def robot_of_key(key: str) -> str | None:
    """The robot id in a telemetry key, None if ``key`` is not one."""
    parts = key.split("/")
    if len(parts) == 4 and parts[0] == TELEMETRY_ROOT and parts[2] == "telemetry":
        return parts[1]
    return None


def encode(stream: str, tick: int, values, *, period_us: int, boot_id: int) -> bytes:
    """One sample's payload; ``values``: the stream's fields in the documented order (a sequence)."""
    spec = STREAM_BY_NAME[stream]
    return _PACKERS[spec.stream_id].pack(
        SCHEMA_VERSION, spec.stream_id, period_us, boot_id & 0xFFFFFFFF, tick & 0xFFFFFFFF, *values
    )


def decode(payload: bytes) -> TelemetrySample:
    """A sample from its payload; :class:`SchemaVersionError` or :class:`TelemetryError` if it cannot."""
    if len(payload) < HEADER.size:
        raise TelemetryError(f"telemetry payload of {len(payload)} bytes is shorter than its {HEADER.size}-byte header")
    version, stream_id, period_us, boot_id, tick = HEADER.unpack_from(payload)
    if version != SCHEMA_VERSION:
        raise SchemaVersionError(version)
    spec = STREAM_BY_ID.get(stream_id)
    if spec is None:
        raise TelemetryError(f"telemetry stream id {stream_id} is not in schema version {SCHEMA_VERSION}")
    packer = _PACKERS[stream_id]
    if len(payload) != packer.size:
        raise TelemetryError(f"telemetry stream {spec.name}: {len(payload)} bytes, expected {packer.size}")
    fields = packer.unpack(payload)[HEADER_FIELDS:]
    return TelemetrySample(spec.name, tick, period_us, boot_id, dict(zip(spec.fields, fields, strict=True)))


# -- Rerun entity paths (the live viewer and the run folders' .rrd files use the same) -----------------
# Timeline ``sim_time`` (tick x period, a duration). Units are in the names.
RERUN_TIMELINE = "sim_time"
ENTITY_MAP = "map"
ENTITY_REFERENCE_PATH = "map/reference_path"
ENTITY_ACTUAL_PATH = "map/actual_path"
ENTITY_ROBOT = "map/robot"  # outline and heading, latest only
ENTITY_REFERENCE_ROBOT = "map/reference_pose"
ENTITY_POSTURE_ERRORS = "errors/posture"  # x_ec_m, y_ec_m, theta_ec_rad (paper 1 Fig. 5)
ENTITY_VELOCITY_ERRORS = "errors/velocity"  # v_e_mps, w_e_radps (Fig. 6)
ENTITY_SLIDING = "sliding"  # s1, s2
ENTITY_TORQUES = "torques"  # tau_r_nm, tau_l_nm (Fig. 7)
ENTITY_ESTIMATOR = "estimator"  # beta_rad, v_mps, w_radps
ENTITY_TIMING = "timing"
ENTITY_BUS = "bus"
ENTITY_STATE = "state"  # state/summary (text), state/log (transitions), state/controller_state
SERIES_ENTITIES = {
    "x_ec_m": f"{ENTITY_POSTURE_ERRORS}/x_ec_m",
    "y_ec_m": f"{ENTITY_POSTURE_ERRORS}/y_ec_m",
    "theta_ec_rad": f"{ENTITY_POSTURE_ERRORS}/theta_ec_rad",
    "v_e_mps": f"{ENTITY_VELOCITY_ERRORS}/v_e_mps",
    "w_e_radps": f"{ENTITY_VELOCITY_ERRORS}/w_e_radps",
    "s1": f"{ENTITY_SLIDING}/s1",
    "s2": f"{ENTITY_SLIDING}/s2",
    "tau_r_nm": f"{ENTITY_TORQUES}/tau_r_nm",
    "tau_l_nm": f"{ENTITY_TORQUES}/tau_l_nm",
    "beta_rad": f"{ENTITY_ESTIMATOR}/beta_rad",
    "v_mps": f"{ENTITY_ESTIMATOR}/v_mps",
    "w_radps": f"{ENTITY_ESTIMATOR}/w_radps",
    "control_step_us": f"{ENTITY_TIMING}/control_step_us",
    "control_step_max_us": f"{ENTITY_TIMING}/control_step_max_us",
    "publish_us": f"{ENTITY_TIMING}/publish_us",
    "tick_rate_hz": f"{ENTITY_TIMING}/tick_rate_hz",
    "deadline_misses": f"{ENTITY_TIMING}/deadline_misses",
    "bus_load": f"{ENTITY_BUS}/load",
    "e2e_errors": f"{ENTITY_BUS}/e2e_errors",
    "counter_jumps": f"{ENTITY_BUS}/counter_jumps",
    "missing_sensor_ticks": f"{ENTITY_BUS}/missing_sensor_ticks",
}
ENTITY_STATE_SUMMARY = f"{ENTITY_STATE}/summary"
ENTITY_STATE_LOG = f"{ENTITY_STATE}/log"
ENTITY_CONTROLLER_STATE = f"{ENTITY_STATE}/controller_state"
