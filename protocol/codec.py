"""Frames encoded and decoded from vsbot.dbc, with the E2E checks.

Compiled once from the cantools database, and tested against cantools bit for bit
(``tests/protocol/test_codec_vs_cantools.py``); code names frames and signals, never bit offsets. The hot
path is generated: per frame, ``Codec.__init__`` writes and ``exec``s an encode, message and decode function
with every bit position, scale and bound a literal, since a loop over records cost too much of a 1 kHz tick
in Python. Whatever is not a plain valid frame falls back to the generic loops, which raise the errors.
The DBC stays the single source: the generated source comes from it at run time (``Codec._sources``).

Three layers: :class:`Codec` (stateless encode and decode with DLC, CRC and range checks),
:class:`FrameEncoder` (one rolling counter per frame, or the caller's), :class:`FrameDecoder` (also checks
that each frame's counter advanced by one). Details: docs/protocol.md, "The codec".
"""

from __future__ import annotations

import functools
import math
import re
import sys
import types
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import NamedTuple, NoReturn

import can
import cantools

from protocol.dbc import load_database
from protocol.e2e import COUNTER_MODULO, CRC_NAMESPACE, frame_crc, frame_crc_expression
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

    def representable(self, value: float) -> float:
        """``value`` as this signal can carry it: on its LSB grid and within [minimum, maximum] (a sender that
        reports a measured quantity saturates it rather than failing to encode)."""
        raw = round((value - self.offset) / self.scale)
        return max(self.minimum, min(self.maximum, raw * self.scale + self.offset))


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
    retired: bool = False  # kept so that its identifier and name are never reused; on no bus, never sent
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
                retired=bool(_attribute(message, "VsbotRetired", db)),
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
        # Compiled records, per frame: (spec, identifier, DLC, signals), each signal a flat tuple in the order
        # the generic loops below unpack it. The loops are the reference and the error path.
        self._enc = {f.name: (f, f.frame_id, f.dlc, self._compile_encode(f)) for f in self.frames}
        self._dec = {f.frame_id: (f, f.name, f.dlc, self._compile_decode(f)) for f in self.frames}
        # The hot path: per frame, functions generated from those records (see the module docstring).
        self._encoders: dict[str, Callable[[Mapping[str, float | int], int], bytes]] = {}
        self._messages: dict[str, Callable[[Mapping[str, float | int], int], WireMessage]] = {}
        self._decoders: dict[int, Callable[[bytes | bytearray], DecodedFrame]] = {}
        self._sources: dict[str, str] = {}  # the generated source of each frame, to read when debugging
        namespace = {
            **CRC_NAMESPACE,
            "_INF": math.inf,
            "_from_bytes": int.from_bytes,
            "_tuple_new": tuple.__new__,
            "_DecodedFrame": DecodedFrame,
            "_classic": WireMessage.classic,
            "_encode_generic": self._encode_generic,
            "_decode_generic": self._decode_generic,
        }
        for frame in self.frames:
            source = _generated_source(frame)
            names = _generated_names(frame)
            exec(_compiled(source, f"<generated codec of {frame.name}>"), namespace)
            self._encoders[frame.name] = namespace.pop(names[0])
            self._messages[frame.name] = namespace.pop(names[1])
            self._decoders[frame.frame_id] = namespace.pop(names[2])
            self._sources[frame.name] = source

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
            encode = self._encoders[name]
        except KeyError:
            raise UnknownFrameError(repr(name), None, "not a frame of vsbot.dbc") from None
        return encode(values, counter)

    def decode(self, frame_id: int, data: bytes | bytearray) -> DecodedFrame:
        """Check and decode one frame: DLC, then CRC, then every signal's range.

        Raises :class:`UnknownFrameError`, :class:`DlcError`, :class:`CrcError` or :class:`RangeError`.
        The rolling counter is returned, not checked (that needs state: :class:`FrameDecoder`).
        """
        try:
            decode = self._decoders[frame_id]
        except KeyError:
            raise UnknownFrameError(f"0x{frame_id:03X}", None, "identifier not in vsbot.dbc") from None
        return decode(data)

    def decoder(self, frame_id: int) -> Callable[[bytes | bytearray], DecodedFrame]:
        """The function that :meth:`decode` calls for ``frame_id`` (the frame's generated decoder): for a hot
        loop that knows the identifier already. Raises :class:`UnknownFrameError` for an unknown one."""
        try:
            return self._decoders[frame_id]
        except KeyError:
            raise UnknownFrameError(f"0x{frame_id:03X}", None, "identifier not in vsbot.dbc") from None

    def _encode_generic(self, name: str, values: Mapping[str, float | int], counter: int) -> bytes:
        """:meth:`encode` as a loop over the compiled records: what the generated functions fall back to
        for every frame they do not build themselves, so that each error is raised here and only here."""
        frame, frame_id, dlc, compiled = self._enc[name]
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

    def _decode_generic(self, frame_id: int, data: bytes | bytearray) -> DecodedFrame:
        """:meth:`decode` as a loop over the compiled records (the generated functions' fallback, as above)."""
        frame, name, dlc, compiled = self._dec[frame_id]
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


def _float_literal(value: float) -> str:
    # repr of a finite float reads back as the same float; the infinities (a bound the DBC leaves open) have no
    # literal, so the generated code names them.
    if math.isinf(value):
        return "_INF" if value > 0 else "-_INF"
    return repr(value)


def _bound_literal(spec: SignalSpec, bound: float) -> str:
    # Python compares an int with a float exactly, so an integral bound may be written as an int: identity
    # signals are given ints, and int against int is the cheaper comparison.
    if spec.is_identity and math.isfinite(bound) and bound.is_integer():
        return str(int(bound))
    return _float_literal(bound)


def _indented(lines: list[str]) -> list[str]:
    return [f"    {line}" for line in lines]


def _guarded(conditions: list[str], lines: list[str]) -> list[str]:
    """``lines`` under ``if`` all of ``conditions`` (none: as they are)."""
    return [f"if {' and '.join(conditions)}:", *_indented(lines)] if conditions else lines


def _encode_lines(frame: FrameSpec, counter: str, result: str) -> list[str]:
    """Lines that return ``result`` (an expression of ``data``, the frame's bytes) when ``values`` hold exactly
    the payload signals, each in range, and fall through otherwise: ``Codec._encode_generic``'s loop unrolled,
    each signal's record written into it as literals. ``counter`` is the source of the counter's 4 bits."""
    reads, checks, fields = [], [], []
    for i, s in enumerate(frame.payload):
        v, mask = f"v{i}", (1 << s.length) - 1
        reads.append(f"{v} = values[{s.name!r}]")
        checks.append(f"{_bound_literal(s, s.minimum)} <= {v} <= {_bound_literal(s, s.maximum)}")
        if s.is_identity:
            # round() of an int is the int: skipping the builtin call for ints saves ~90 ns a signal.
            raw = f"({v} if {v}.__class__ is int else round({v}))"
            if not s.is_signed and s.minimum >= 0 and s.maximum <= mask:
                # The range check keeps the rounded value inside the field: the mask would change nothing.
                fields.append(f"{raw} << {s.start}")
                continue
        elif s.offset == 0:
            # (v - 0.0) / scale is v / scale for every number (-0.0 too; an int becomes a float either way).
            raw = f"round({v} / {s.scale!r})"
        else:
            raw = f"round(({v} - {s.offset!r}) / {s.scale!r})"
        fields.append(f"({raw} & {mask}) << {s.start}")
    word = " | ".join([f"{counter} << {_COUNTER_SHIFT}", *fields])
    crc = frame_crc_expression(frame.frame_id, frame.dlc, "word")
    build = [
        f"word = {word}",
        f"data = (word | ({crc})).to_bytes({frame.dlc}, 'little')",
        f"return {result}",
    ]
    return _guarded([f"len(values) == {len(frame.payload)}"], [*reads, *_guarded(checks, build)])


def _decode_lines(frame: FrameSpec) -> list[str]:
    """Lines that return the frame's :class:`DecodedFrame` when ``data`` passes every check and fall through
    otherwise: ``Codec._decode_generic`` unrolled, as above."""
    unpack, checks, values = [], [], []
    top = 8 * frame.dlc  # word < 1 << top: a signal ending there needs no mask
    for i, s in enumerate(frame.payload):
        r, mask = f"r{i}", (1 << s.length) - 1
        field = f"word >> {s.start}" if s.start + s.length == top else f"(word >> {s.start}) & {mask}"
        if s.is_signed:
            # Two's complement: XOR with the sign bit, then subtracting it, is the generic "if raw & sign_bit:
            # raw -= span".
            sign_bit = 1 << (s.length - 1)
            field = f"(({field}) ^ {sign_bit}) - {sign_bit}"
            bits_min, bits_max = -sign_bit, sign_bit - 1
        else:
            bits_min, bits_max = 0, mask
        unpack.append(f"{r} = {field}")
        # A bound that the field's width enforces already needs no check (a 16-bit count over 0..65535).
        if s.raw_min > bits_min:
            checks.append(f"{r} >= {s.raw_min}")
        if s.raw_max < bits_max:
            checks.append(f"{r} <= {s.raw_max}")
        if s.is_identity:
            value = r
        elif s.offset == 0 and s.scale >= sys.float_info.min:
            # raw * scale is never -0.0 for a positive normal scale (raw 0 gives +0.0, any other raw a product
            # far from zero), so the generic "+ 0.0" would change nothing.
            value = f"{r} * {s.scale!r}"
        else:
            value = f"{r} * {s.scale!r} + {s.offset!r}"
        values.append(f"{s.name!r}: {value}")
    fields = f"({frame.name!r}, {frame.frame_id}, {{{', '.join(values)}}}, (word >> {_COUNTER_SHIFT}) & 15)"
    crc = frame_crc_expression(frame.frame_id, frame.dlc, "word")
    checked = [*unpack, *_guarded(checks, [f"return _tuple_new(_DecodedFrame, {fields})"])]
    return _guarded(
        [f"len(data) == {frame.dlc}"],
        ["word = _from_bytes(data, 'little')", *_guarded([f"word & 255 == {crc}"], checked)],
    )


@functools.cache
def _compiled(source: str, filename: str) -> types.CodeType:
    # Compiling is ~1 ms a frame, ten times the rest of Codec(); every Codec of the same DBC has the same source
    # (the plant, the firmware, each FrameEncoder() made without a codec).
    return compile(source, filename, "exec")


def _generated_names(frame: FrameSpec) -> tuple[str, str, str]:
    """The names of the generated encode, message and decode functions of ``frame`` (as profiles show them)."""
    stem = re.sub(r"\W", "_", frame.name)
    return f"encode_{stem}", f"message_{stem}", f"decode_{stem}"


def _generated_source(frame: FrameSpec) -> str:
    """Source of the three functions of ``frame`` (see the module docstring).

    Each does what the generic code does for a frame that passes every check, and for anything else (a
    missing, unknown or out-of-range signal, NaN, a wrong DLC or CRC, a value of an odd type: whatever
    leaves the result unset or raises) returns what the generic code returns, or lets it raise its error.
    """
    encode_name, message_name, decode_name = _generated_names(frame)

    def body(lines: list[str]) -> str:
        return "\n".join(f"        {line}" for line in lines)

    # message_ is called by FrameEncoder.message only, with a counter already reduced mod 16.
    return f"""\
def {encode_name}(values, counter):
    try:
{body(_encode_lines(frame, f"(counter % {COUNTER_MODULO})", "data"))}
    except Exception:
        pass
    return _encode_generic({frame.name!r}, values, counter)


def {message_name}(values, counter):
    try:
{body(_encode_lines(frame, "counter", f"_classic({frame.frame_id}, data)"))}
    except Exception:
        pass
    return _classic({frame.frame_id}, _encode_generic({frame.name!r}, values, counter))


def {decode_name}(data):
    try:
{body(_decode_lines(frame))}
    except Exception:
        pass
    return _decode_generic({frame.frame_id}, data)
"""


class FrameEncoder:
    """Encodes frames into python-can messages, keeping one E2E rolling counter per frame."""

    def __init__(self, codec: Codec | None = None) -> None:
        self.codec = codec if codec is not None else Codec()
        self._counters: dict[str, int] = {}
        # The generated functions (values and counter to a message) of the frames that may be sent: a retired
        # frame is kept in the DBC only so that its identifier is never reused.
        self._messages = {n: build for n, build in self.codec._messages.items() if not self.codec.frame(n).retired}

    def encode(self, name: str, values: Mapping[str, float | int], *, counter: int | None = None) -> bytes:
        """Bytes of the next transmission of ``name``. ``counter`` overrides the rolling counter
        (PerTick frames pass ``tick % 16``); either way the next automatic value follows it."""
        if name not in self._messages:
            self._refuse(name)
        if counter is None:
            counter = self._counters.get(name, -1) + 1
        counter %= COUNTER_MODULO
        data = self.codec.encode(name, values, counter)
        self._counters[name] = counter
        return data

    def message(self, name: str, values: Mapping[str, float | int], *, counter: int | None = None) -> can.Message:
        """A python-can message for the next transmission of ``name`` (classic CAN, 11-bit identifier).

        What ``WireMessage.classic(frame_id, self.encode(...))`` builds, in one call to the frame's
        generated function (4 frames a tick each way in the lockstep loop)."""
        if counter is None:
            counter = self._counters.get(name, -1) + 1
        counter %= COUNTER_MODULO
        try:
            build = self._messages[name]
        except KeyError:
            self._refuse(name)
        message = build(values, counter)
        self._counters[name] = counter
        return message

    def _refuse(self, name: str) -> NoReturn:
        frame = self.codec.frame(name)  # UnknownFrameError for a name the DBC does not have
        reason = "retired: kept in vsbot.dbc only so that its identifier is never reused"
        raise UnknownFrameError(frame.name, frame.frame_id, reason)


class FrameDecoder:
    """Decodes received frames with every E2E check, the rolling counter included.

    The first frame of each identifier sets its counter. After that each must advance by one to
    ``max_counter_delta`` (AUTOSAR's MaxDeltaCounter; 1 means no frame may be lost), or it raises
    :class:`CounterJumpError`. A refused frame does not move the expected counter, so a frame injected
    between two genuine ones costs only itself: the next genuine frame still follows the last accepted one.
    A sender that restarted (or a sequence that really jumped) is taken up again once ``resync_frames``
    frames in a row follow the refused one with no frame of the old sequence between (AUTOSAR's
    SyncCounter): two interleaved senders of one identifier therefore keep raising errors.
    """

    def __init__(self, codec: Codec | None = None, *, max_counter_delta: int = 1, resync_frames: int = 2) -> None:
        if not 1 <= max_counter_delta < COUNTER_MODULO:
            raise ValueError("max_counter_delta must be in 1..15")
        if resync_frames < 1:
            raise ValueError("resync_frames must be at least 1")
        self.codec = codec if codec is not None else Codec()
        self.max_counter_delta = max_counter_delta
        self.resync_frames = resync_frames
        self._last: dict[int, int] = {}
        # Per identifier, the refused sequence that may be the sender's new one: (its last counter, frames in it).
        self._candidate: dict[int, tuple[int, int]] = {}
        self._decoders = self.codec._decoders  # the generated functions, called without Codec.decode between

    def reset(self, frame_ids: Iterable[int] | None = None) -> None:
        """Forget the counters (of ``frame_ids``, or all): the next frame of each is accepted as is."""
        if frame_ids is None:
            self._last.clear()
            self._candidate.clear()
        else:
            for frame_id in frame_ids:
                self._last.pop(frame_id, None)
                self._candidate.pop(frame_id, None)

    def decode(self, frame_id: int, data: bytes | bytearray) -> DecodedFrame:
        decode = self._decoders.get(frame_id)
        # Codec.decode raises the UnknownFrameError of an identifier without a generated function.
        decoded = decode(data) if decode is not None else self.codec.decode(frame_id, data)
        previous = self._last.get(frame_id)
        counter = decoded.counter
        if previous is None or 0 < (counter - previous) % COUNTER_MODULO <= self.max_counter_delta:
            self._last[frame_id] = counter
            self._candidate.pop(frame_id, None)
            return decoded
        return self._refused(decoded, previous)

    def _refused(self, decoded: DecodedFrame, previous: int) -> DecodedFrame:
        """A frame off the expected sequence: refused, unless it completes a resynchronisation."""
        frame_id, counter = decoded.frame_id, decoded.counter
        candidate = self._candidate.get(frame_id)
        if candidate is not None and 0 < (counter - candidate[0]) % COUNTER_MODULO <= self.max_counter_delta:
            run = candidate[1] + 1
        else:
            run = 1
        if run > self.resync_frames:
            self._last[frame_id] = counter
            self._candidate.pop(frame_id, None)
            return decoded
        self._candidate[frame_id] = (counter, run)
        raise _counter_jump(decoded, previous)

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


def _counter_jump(decoded: DecodedFrame, previous: int) -> CounterJumpError:
    """The error for ``decoded``, whose counter did not follow ``previous`` as the decoder allows."""
    delta = (decoded.counter - previous) % COUNTER_MODULO
    reason = (
        f"counter repeated ({previous}): frame received twice"
        if delta == 0
        else f"counter jumped {previous} -> {decoded.counter} ({delta - 1} frame(s) lost, or the sender restarted)"
    )
    return CounterJumpError(decoded.name, decoded.frame_id, previous, decoded.counter, reason)
