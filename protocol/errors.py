"""Why a CAN frame was refused: one exception type per reason, each naming the frame.

All derive from :class:`FrameError` (a ``ValueError``), so a receiver that only wants to count
bad frames catches one type, while tests and failsafes can tell the reasons apart.
"""

from __future__ import annotations


class FrameError(ValueError):
    """A frame that cannot be encoded or was refused on decoding.

    Attributes: ``frame`` (frame name, or the hex identifier when unknown), ``frame_id``,
    ``reason`` (one line, without the frame name).
    """

    def __init__(self, frame: str, frame_id: int | None, reason: str) -> None:
        self.frame = frame
        self.frame_id = frame_id
        self.reason = reason
        where = frame if frame_id is None else f"{frame} (0x{frame_id:03X})"
        super().__init__(f"{where}: {reason}")


class UnknownFrameError(FrameError):
    """The identifier is not in vsbot.dbc, or the frame is extended, remote or an error frame."""


class DlcError(FrameError):
    """The data length differs from the DBC's."""


class CrcError(FrameError):
    """The E2E CRC-8 does not match the data (corrupted, or sent under another identifier)."""


class RangeError(FrameError):
    """A signal lies outside the DBC's [minimum, maximum] (or is NaN / infinite on encoding)."""

    def __init__(self, frame: str, frame_id: int | None, signal: str, reason: str) -> None:
        self.signal = signal
        super().__init__(frame, frame_id, reason)


class CounterJumpError(FrameError):
    """The E2E rolling counter did not advance by one: frames were lost, repeated or the sender restarted."""

    def __init__(self, frame: str, frame_id: int, previous: int, received: int, reason: str) -> None:
        self.previous = previous
        self.received = received
        super().__init__(frame, frame_id, reason)


class SignalError(FrameError):
    """Encoding was given a missing or unknown signal name."""
