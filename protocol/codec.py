"""Frames encoded and decoded from vsbot.dbc, with the E2E checks.

The codec is compiled once from the cantools database: every signal becomes a (start bit, length,
sign, scale, offset, raw range) record, and a frame is packed into one little-endian integer. It is a
few times faster than calling cantools per frame, which matters at 1 kHz in Python, and it is tested
against cantools bit for bit (``tests/protocol/test_codec_vs_cantools.py``). Code names frames and
signals; no bit offsets or identifiers appear outside the DBC.

Three layers:

- :class:`Codec` — stateless: ``encode(name, values, counter) -> bytes``,
  ``decode(frame_id, data) -> DecodedFrame`` (DLC, CRC and range checks).
- :class:`FrameEncoder` — keeps one rolling counter per frame (or takes the caller's, e.g. tick mod 16).
- :class:`FrameDecoder` — additionally checks that each frame's counter advanced by one.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple

import can
import cantools

from protocol.dbc import load_database
from protocol.e2e import COUNTER_MODULO, frame_crc
from protocol.errors import (
    CounterJumpError,
    CrcError,
    DlcError,
    RangeError,
    SignalError,
    UnknownFrameError,
)
from protocol.wire_message import WireMessage

VEHICLES = ("wmr", "stepper")
CRC_SIGNAL = "E2E_CRC"
COUNTER_SIGNAL = "E2E_Counter"
E2E_SIGNALS = (CRC_SIGNAL, COUNTER_SIGNAL)
_COUNTER_SHIFT = 8  # E2E_Counter is bits 8..11 in every frame (checked against the DBC below)

# Slack when turning the DBC's decimal [minimum, maximum] into raw integers: 15 / 0.0005 is
# 29999.999999999996 in floating point, and must still admit raw 30000.
_RAW_BOUND_SLACK = 1e-6


@dataclass(frozen=True)
class SignalSpec:
    """One signal, as the codec uses it. Physical value = raw * scale + offset."""

    name: str
    start: int
    length: int
    is_signed: bool
    scale: float
    offset: float
    minimum: float
    maximum: float
    unit: str
    choices: Mapping[int, str] | None
    raw_min: int
    raw_max: int

    @property
    def is_identity(self) -> bool:
        """Scale 1 and offset 0: raw and physical values are the same integers."""
        return self.scale == 1 and self.offset == 0


@dataclass(frozen=True)
class FrameSpec:
    """One frame of vsbot.dbc and how it is scheduled."""

    name: str
    frame_id: int
    dlc: int
    senders: tuple[str, ...]
    cycle_time_ms: int
    per_tick: bool
    vehicles: tuple[str, ...]
    signals: tuple[SignalSpec, ...]
    comment: str = ""
    payload: tuple[SignalSpec, ...] = field(init=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "payload", tuple(s for s in self.signals if s.name not in E2E_SIGNALS))

    def signal(self, name: str) -> SignalSpec:
        for spec in self.signals:
            if spec.name == name:
                return spec
        raise SignalError(self.name, self.frame_id, f"no signal {name!r}")


class DecodedFrame(NamedTuple):
    """A frame that passed the checks: its name, identifier, physical signal values and E2E counter."""

    name: str
    frame_id: int
    values: dict[str, float | int]
    counter: int


def _signal_spec(signal: cantools.database.can.Signal) -> SignalSpec:
    scale = float(signal.conversion.scale)
    offset = float(signal.conversion.offset)
    minimum = float(signal.minimum) if signal.minimum is not None else -math.inf
    maximum = float(signal.maximum) if signal.maximum is not None else math.inf
    if signal.is_signed:
        bits_min, bits_max = -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    else:
        bits_min, bits_max = 0, (1 << signal.length) - 1
    low, high = sorted(((minimum - offset) / scale, (maximum - offset) / scale))
    raw_min = bits_min if math.isinf(low) else max(bits_min, math.ceil(low - _RAW_BOUND_SLACK))
    raw_max = bits_max if math.isinf(high) else min(bits_max, math.floor(high + _RAW_BOUND_SLACK))
    choices = {int(k): str(v) for k, v in signal.choices.items()} if signal.choices else None
    if signal.byte_order != "little_endian":
        raise ValueError(f"signal {signal.name}: vsbot frames are little-endian only")
    return SignalSpec(
        name=signal.name,
        start=signal.start,
        length=signal.length,
        is_signed=signal.is_signed,
        scale=scale,
        offset=offset,
        minimum=minimum,
        maximum=maximum,
        unit=signal.unit or "",
        choices=choices,
        raw_min=raw_min,
        raw_max=raw_max,
    )


def _attribute(message: cantools.database.can.Message, name: str, db: cantools.database.can.Database):
    attribute = message.dbc.attributes.get(name) if message.dbc else None
    definition = db.dbc.attribute_definitions[name]
    value = attribute.value if attribute is not None else definition.default_value
    if definition.type_name == "ENUM" and isinstance(value, int):
        value = definition.choices[value]
    return value


def frame_specs(db: cantools.database.can.Database) -> tuple[FrameSpec, ...]:
    """Every frame of ``db`` as a :class:`FrameSpec`, in identifier order."""
    specs = []
    for message in sorted(db.messages, key=lambda m: m.frame_id):
        vehicles = tuple(str(_attribute(message, "VsbotVehicles", db)).split())
        specs.append(
            FrameSpec(
                name=message.name,
                frame_id=message.frame_id,
                dlc=message.length,
                senders=tuple(message.senders),
                cycle_time_ms=int(message.cycle_time or 0),
                per_tick=_attribute(message, "VsbotSchedule", db) == "PerTick",
                vehicles=vehicles,
                signals=tuple(_signal_spec(s) for s in message.signals),
                comment=message.comment or "",
            )
        )
    return tuple(specs)


class Codec:
    """Stateless encoder/decoder for the frames of vsbot.dbc (or another DBC of the same E2E layout)."""

    def __init__(self, db: cantools.database.can.Database | None = None) -> None:
        self.db = db if db is not None else load_database()
        self.frames = frame_specs(self.db)
        self._by_name = {f.name: f for f in self.frames}
        self._by_id = {f.frame_id: f for f in self.frames}
        for frame in self.frames:
            crc, counter = frame.signal(CRC_SIGNAL), frame.signal(COUNTER_SIGNAL)
            if (crc.start, crc.length, counter.start, counter.length) != (0, 8, _COUNTER_SHIFT, 4):
                raise ValueError(f"{frame.name}: E2E_CRC must be bits 0..7 and E2E_Counter bits 8..11")
        # Compiled records for the hot path, per frame: (spec, identifier, DLC, signals), each signal a
        # flat tuple in the order the loops below unpack it.
        self._enc = {f.name: (f, f.frame_id, f.dlc, self._compile_encode(f)) for f in self.frames}
        self._dec = {f.frame_id: (f, f.name, f.dlc, self._compile_decode(f)) for f in self.frames}

    @staticmethod
    def _compile_encode(frame: FrameSpec) -> tuple[tuple, ...]:
        # (name, start, mask, scale, offset, minimum, maximum, identity)
        return tuple(
            (s.name, s.start, (1 << s.length) - 1, s.scale, s.offset, s.minimum, s.maximum, s.is_identity)
            for s in frame.payload
        )

    @staticmethod
    def _compile_decode(frame: FrameSpec) -> tuple[tuple, ...]:
        # (name, start, mask, sign bit (0: unsigned), 1 << length, scale, offset, raw_min, raw_max, identity)
        return tuple(
            (
                s.name,
                s.start,
                (1 << s.length) - 1,
                1 << (s.length - 1) if s.is_signed else 0,
                1 << s.length,
                s.scale,
                s.offset,
                s.raw_min,
                s.raw_max,
                s.is_identity,
            )
            for s in frame.payload
        )

    def frame(self, name_or_id: str | int) -> FrameSpec:
        """The frame named ``name_or_id`` (or with that identifier)."""
        try:
            if isinstance(name_or_id, int):
                return self._by_id[name_or_id]
            return self._by_name[name_or_id]
        except KeyError:
            label = f"0x{name_or_id:03X}" if isinstance(name_or_id, int) else repr(name_or_id)
            raise UnknownFrameError(str(label), None, "not a frame of vsbot.dbc") from None

    def frames_for(self, vehicle: str) -> tuple[FrameSpec, ...]:
        """The frames that ``vehicle`` puts on its bus."""
        if vehicle not in VEHICLES:
            raise ValueError(f"unknown vehicle {vehicle!r}: choose one of {', '.join(VEHICLES)}")
        return tuple(f for f in self.frames if vehicle in f.vehicles)

    def encode(self, name: str, values: Mapping[str, float | int], counter: int) -> bytes:
        """Bytes of frame ``name`` with physical ``values`` (E2E signals are filled in here).

        Raises :class:`SignalError` for a missing or unknown signal, :class:`RangeError` for a value
        outside the DBC's [minimum, maximum], NaN or infinite.
        """
        try:
            frame, frame_id, dlc, compiled = self._enc[name]
        except KeyError:
            raise UnknownFrameError(repr(name), None, "not a frame of vsbot.dbc") from None
        if len(values) != len(compiled):
            unknown = sorted(set(values) - {c[0] for c in compiled})
            if unknown:
                raise SignalError(frame.name, frame_id, f"unknown signal(s) {', '.join(unknown)}")
        word = (counter % COUNTER_MODULO) << _COUNTER_SHIFT
        for sig_name, start, mask, scale, offset, minimum, maximum, identity in compiled:
            try:
                value = values[sig_name]
            except KeyError:
                unknown = sorted(set(values) - {c[0] for c in compiled})
                also = f" (given unknown {', '.join(unknown)})" if unknown else ""
                raise SignalError(frame.name, frame_id, f"signal {sig_name} missing{also}") from None
            if not minimum <= value <= maximum:  # also False for NaN
                raise RangeError(
                    frame.name,
                    frame_id,
                    sig_name,
                    f"cannot encode {sig_name} = {value!r}: outside [{minimum:g}, {maximum:g}]",
                )
            raw = round(value) if identity else round((value - offset) / scale)
            word |= (raw & mask) << start
        # Byte 0 (the CRC) is still zero here, and the CRC does not cover it.
        return (word | frame_crc(frame_id, word.to_bytes(dlc, "little"))).to_bytes(dlc, "little")

    def decode(self, frame_id: int, data: bytes | bytearray) -> DecodedFrame:
        """Check and decode one frame: DLC, then CRC, then every signal's range.

        Raises :class:`UnknownFrameError`, :class:`DlcError`, :class:`CrcError` or :class:`RangeError`.
        The rolling counter is returned, not checked (that needs state: :class:`FrameDecoder`).
        """
        try:
            frame, name, dlc, compiled = self._dec[frame_id]
        except KeyError:
            raise UnknownFrameError(f"0x{frame_id:03X}", None, "identifier not in vsbot.dbc") from None
        if len(data) != dlc:
            raise DlcError(name, frame_id, f"DLC {len(data)}, the DBC says {dlc}")
        expected = frame_crc(frame_id, data)
        if data[0] != expected:
            raise CrcError(name, frame_id, f"CRC mismatch: received 0x{data[0]:02X}, computed 0x{expected:02X}")
        word = int.from_bytes(data, "little")
        values: dict[str, float | int] = {}
        for sig_name, start, mask, sign_bit, span, scale, offset, raw_min, raw_max, identity in compiled:
            raw = (word >> start) & mask
            if raw & sign_bit:
                raw -= span
            if not raw_min <= raw <= raw_max:
                signal = frame.signal(sig_name)
                raise RangeError(
                    name,
                    frame_id,
                    sig_name,
                    f"{sig_name} = {raw * scale + offset:g} out of range [{signal.minimum:g}, {signal.maximum:g}]",
                )
            values[sig_name] = raw if identity else raw * scale + offset
        return DecodedFrame(name, frame_id, values, data[1] & 0x0F)


class FrameEncoder:
    """Encodes frames into python-can messages, keeping one E2E rolling counter per frame."""

    def __init__(self, codec: Codec | None = None) -> None:
        self.codec = codec if codec is not None else Codec()
        self._counters: dict[str, int] = {}
        self._ids = {frame.name: frame.frame_id for frame in self.codec.frames}

    def encode(self, name: str, values: Mapping[str, float | int], *, counter: int | None = None) -> bytes:
        """Bytes of the next transmission of ``name``. ``counter`` overrides the rolling counter
        (PerTick frames pass ``tick % 16``); either way the next automatic value follows it."""
        if counter is None:
            counter = self._counters.get(name, -1) + 1
        counter %= COUNTER_MODULO
        data = self.codec.encode(name, values, counter)
        self._counters[name] = counter
        return data

    def message(self, name: str, values: Mapping[str, float | int], *, counter: int | None = None) -> can.Message:
        """A python-can message for the next transmission of ``name`` (classic CAN, 11-bit identifier)."""
        data = self.encode(name, values, counter=counter)  # raises UnknownFrameError for a name not in the DBC
        return WireMessage.classic(self._ids[name], data)


class FrameDecoder:
    """Decodes received frames with every E2E check, counters included.

    The first frame of each identifier sets its counter. After that each must advance by one to
    ``max_counter_delta`` (AUTOSAR's MaxDeltaCounter; 1 means no frame may be lost). A jump or a repeat
    raises :class:`CounterJumpError` once and resynchronises on the frame that raised it, so the
    frame after it is accepted again: a receiver counts the jump and carries on.
    """

    def __init__(self, codec: Codec | None = None, *, max_counter_delta: int = 1) -> None:
        if not 1 <= max_counter_delta < COUNTER_MODULO:
            raise ValueError("max_counter_delta must be in 1..15")
        self.codec = codec if codec is not None else Codec()
        self.max_counter_delta = max_counter_delta
        self._last: dict[int, int] = {}

    def reset(self, frame_ids: Iterable[int] | None = None) -> None:
        """Forget the counters (of ``frame_ids``, or all): the next frame of each is accepted as is."""
        if frame_ids is None:
            self._last.clear()
        else:
            for frame_id in frame_ids:
                self._last.pop(frame_id, None)

    def decode(self, frame_id: int, data: bytes | bytearray) -> DecodedFrame:
        decoded = self.codec.decode(frame_id, data)
        previous = self._last.get(frame_id)
        self._last[frame_id] = decoded.counter
        if previous is not None:
            delta = (decoded.counter - previous) % COUNTER_MODULO
            if delta == 0 or delta > self.max_counter_delta:
                reason = (
                    f"counter repeated ({previous}): frame received twice"
                    if delta == 0
                    else f"counter jumped {previous} -> {decoded.counter} "
                    f"({delta - 1} frame(s) lost, or the sender restarted)"
                )
                raise CounterJumpError(decoded.name, frame_id, previous, decoded.counter, reason)
        return decoded

    def decode_message(self, message: can.Message) -> DecodedFrame:
        """:meth:`decode` for a python-can message; extended, remote and error frames are refused."""
        if message.is_extended_id or message.is_remote_frame or message.is_error_frame or message.is_fd:
            kind = (
                "an extended identifier"
                if message.is_extended_id
                else "a remote frame"
                if message.is_remote_frame
                else "an error frame"
                if message.is_error_frame
                else "CAN FD"
            )
            raise UnknownFrameError(f"0x{message.arbitration_id:03X}", None, f"{kind}: vsbot uses classic CAN 2.0A")
        return self.decode(message.arbitration_id, message.data)
