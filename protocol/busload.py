"""CAN bus load of a vehicle's frames, from ISO 11898-1 classic frame lengths.

A classic data frame with an 11-bit identifier and ``n`` data bytes has ``34 + 8n`` bits from the start
of frame to the end of the CRC sequence (SOF 1, identifier 11, RTR 1, IDE 1, r0 1, DLC 4, data 8n,
CRC 15), the part that bit stuffing applies to, and 13 bits after it that are never stuffed (CRC
delimiter 1, ACK slot and delimiter 2, end of frame 7, intermission 3). A stuff bit follows every five
equal bits; the worst case adds ``floor((34 + 8n - 1) / 4)`` of them (the stuffed stream can hold at
most one stuff bit per four bits after the first: Davis, Burns, Bril, Lukkien, "Controller Area
Network (CAN) schedulability analysis: refuted, revisited and revised", Real-Time Systems 35, 2007).
An 8-byte frame is thus 111 bits nominal and 135 bits worst case. Extended (29-bit) frames have
``54 + 8n`` stuffed bits.

The load of a vehicle counts its PerTick frames once per control tick and its Cyclic frames at their
DBC cycle time (GenMsgCycleTime), so the figure is what the bus carries, not only the control loop.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from protocol.codec import Codec, FrameSpec

_STUFFED_OVERHEAD_BITS = {False: 34, True: 54}  # SOF..CRC without data, standard / extended identifier
_UNSTUFFED_TAIL_BITS = 13  # CRC delimiter, ACK slot + delimiter, EOF, intermission


def frame_bits_nominal(dlc: int, *, extended: bool = False) -> int:
    """Bits on the wire of a classic data frame with ``dlc`` bytes, without stuff bits."""
    _check_dlc(dlc)
    return _STUFFED_OVERHEAD_BITS[extended] + 8 * dlc + _UNSTUFFED_TAIL_BITS


def frame_bits_worst(dlc: int, *, extended: bool = False) -> int:
    """Bits on the wire of a classic data frame with ``dlc`` bytes and the most stuff bits it can hold."""
    _check_dlc(dlc)
    stuffed = _STUFFED_OVERHEAD_BITS[extended] + 8 * dlc
    return stuffed + (stuffed - 1) // 4 + _UNSTUFFED_TAIL_BITS


def _check_dlc(dlc: int) -> None:
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN carries 0..8 data bytes, not {dlc}")


@dataclass(frozen=True)
class FrameLoad:
    """One frame's share of the bus."""

    name: str
    dlc: int
    schedule: str  # "per_tick" or "cyclic"
    per_s: float
    bits_nominal: int
    bits_worst: int


@dataclass(frozen=True)
class BusLoad:
    """The bus load of one vehicle at a control rate and bitrate; loads are fractions 0..1."""

    vehicle: str
    rate_hz: float
    bitrate: int
    frames_per_tick: float  # PerTick frames plus the cyclic ones averaged over ticks
    per_tick_frames: int  # PerTick frames only
    bits_per_tick_nominal: float
    bits_per_tick_worst: float
    bus_load_nominal: float
    bus_load_worst: float
    per_tick_bus_load_worst: float  # PerTick frames only
    frames: tuple[FrameLoad, ...]

    def as_dict(self) -> dict:
        return asdict(self)


def frame_rate_per_s(frame: FrameSpec, rate_hz: float) -> float:
    """How often ``frame`` is sent: every tick for PerTick frames, else every GenMsgCycleTime."""
    if frame.per_tick:
        return rate_hz
    if frame.cycle_time_ms <= 0:
        raise ValueError(f"{frame.name}: a Cyclic frame needs GenMsgCycleTime > 0 in the DBC")
    return 1000.0 / frame.cycle_time_ms


def vehicle_bus_load(
    vehicle: str, rate_hz: float = 1000.0, bitrate: int = 1_000_000, codec: Codec | None = None
) -> BusLoad:
    """Bus load of ``vehicle``'s frames at control rate ``rate_hz`` on a ``bitrate`` bit/s bus."""
    if not rate_hz > 0:
        raise ValueError(f"rate must be positive, not {rate_hz}")
    if not bitrate > 0:
        raise ValueError(f"bitrate must be positive, not {bitrate}")
    codec = codec if codec is not None else Codec()
    loads = tuple(
        FrameLoad(
            name=f.name,
            dlc=f.dlc,
            schedule="per_tick" if f.per_tick else "cyclic",
            per_s=frame_rate_per_s(f, rate_hz),
            bits_nominal=frame_bits_nominal(f.dlc),
            bits_worst=frame_bits_worst(f.dlc),
        )
        for f in codec.frames_for(vehicle)
    )
    bits_nominal_per_s = sum(f.per_s * f.bits_nominal for f in loads)
    bits_worst_per_s = sum(f.per_s * f.bits_worst for f in loads)
    per_tick_worst_per_s = sum(f.per_s * f.bits_worst for f in loads if f.schedule == "per_tick")
    return BusLoad(
        vehicle=vehicle,
        rate_hz=rate_hz,
        bitrate=bitrate,
        frames_per_tick=sum(f.per_s for f in loads) / rate_hz,
        per_tick_frames=sum(1 for f in loads if f.schedule == "per_tick"),
        bits_per_tick_nominal=bits_nominal_per_s / rate_hz,
        bits_per_tick_worst=bits_worst_per_s / rate_hz,
        bus_load_nominal=bits_nominal_per_s / bitrate,
        bus_load_worst=bits_worst_per_s / bitrate,
        per_tick_bus_load_worst=per_tick_worst_per_s / bitrate,
        frames=loads,
    )
