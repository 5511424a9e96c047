"""A run's CAN log written as BLF from arrays of frames: the file python-can's BLFWriter writes, built in bulk.

A process writes its CAN log when it stops. Frame by frame (a ``can.Message`` each, then
``BLFWriter.on_message_received``) that took ~7 us a frame, and a real-time firmware logs about five
frames a tick: two minutes of writing after an hour's run, a quarter of an hour after a day's. For the
frames vsbot logs (classic CAN data frames, 11-bit identifiers) every BLF object is the same 48 bytes
(object header, its v1 header with a nanosecond timestamp, the CAN message), so here numpy builds a
whole array of them at once and python-can's own writer packs the stream into its compressed containers
and writes the file header. The result is the file python-can writes frame by frame, byte for byte
(tests/unit/test_blf_bulk.py compares them), so any BLF reader, python-can's included, reads it the same.

Frames come as arrays of :data:`FRAME_RECORD` (vsbot.frame_spool keeps its records so).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import can
import numpy as np
from can.io import blf

# A frame as the bulk writer takes it: wall or simulated time [s], identifier, received (1) or sent (0),
# DLC, the data bytes (zero-padded to 8).
FRAME_RECORD = np.dtype(
    [("timestamp_s", "<f8"), ("arbitration_id", "<u4"), ("is_rx", "u1"), ("dlc", "u1"), ("data", "S8")]
)

# One BLF CAN_MESSAGE object: blf.OBJ_HEADER_BASE_STRUCT, blf.OBJ_HEADER_V1_STRUCT, blf.CAN_MSG_STRUCT in a row.
_CAN_OBJECT = np.dtype(
    [
        ("signature", "S4"),
        ("header_size", "<u2"),
        ("header_version", "<u2"),
        ("object_size", "<u4"),
        ("object_type", "<u4"),
        ("flags", "<u4"),
        ("client_index", "<u2"),
        ("object_version", "<u2"),
        ("timestamp_ns", "<u8"),
        ("channel", "<u2"),
        ("message_flags", "u1"),
        ("dlc", "u1"),
        ("arbitration_id", "<u4"),
        ("data", "S8"),
    ]
)
_HEADER_SIZE = blf.OBJ_HEADER_BASE_STRUCT.size + blf.OBJ_HEADER_V1_STRUCT.size
assert _CAN_OBJECT.itemsize == _HEADER_SIZE + blf.CAN_MSG_STRUCT.size  # 48: no padding after the message


def blf_channel(channel: str | int | None) -> int:
    """The BLF channel number python-can's writer gives frames of ``channel`` ("vcan0" -> 1; "vsbot" -> 1)."""
    number = can.util.channel2int(channel)
    return 1 if number is None else number + 1


class _BulkBLFWriter(can.BLFWriter):
    """python-can's BLFWriter, fed whole arrays of CAN_MESSAGE objects instead of one message at a time.

    Its containers cut the object stream every ``max_container_size`` bytes whatever the objects' bounds (a
    frame at a time, it flushes the first ``max_container_size`` bytes as soon as it holds that many), so
    the stream is cut here at the same offsets and each piece goes through the writer's own ``_flush``.
    """

    def __init__(self, file: Path) -> None:
        super().__init__(file)
        self._pending = b""  # the object stream past the last full container

    def write_records(self, records: np.ndarray, channel: int) -> None:
        if len(records) == 0:
            return
        timestamps = records["timestamp_s"]
        if self.start_timestamp is None:
            # as BLFWriter._add_object: truncated to milliseconds, the precision of the file header's start
            self.start_timestamp = int(float(timestamps[0]) * 1000) / 1000
        self.stop_timestamp = float(timestamps[-1])
        objects = np.zeros(len(records), _CAN_OBJECT)
        objects["signature"] = b"LOBJ"
        objects["header_size"] = _HEADER_SIZE
        objects["header_version"] = 1
        objects["object_size"] = _CAN_OBJECT.itemsize
        objects["object_type"] = blf.CAN_MESSAGE
        objects["flags"] = blf.TIME_ONE_NANS
        # int((t - start) * 1e9), at least 0: the same float operations, truncated towards zero
        objects["timestamp_ns"] = np.maximum((timestamps - self.start_timestamp) * 1e9, 0.0).astype(np.uint64)
        objects["channel"] = channel
        objects["message_flags"] = np.where(records["is_rx"] != 0, 0, blf.DIR)
        objects["dlc"] = records["dlc"]
        objects["arbitration_id"] = records["arbitration_id"]
        objects["data"] = records["data"]
        self.object_count += len(records)
        stream = self._pending + objects.tobytes()
        size = self.max_container_size
        whole = len(stream) // size * size
        for start in range(0, whole, size):
            self._buffer, self._buffer_size = [stream[start : start + size]], size
            self._flush()
        self._pending = stream[whole:]

    def stop(self) -> None:
        self._buffer, self._buffer_size = [self._pending], len(self._pending)
        super().stop()


def write_blf(path: Path, chunks: Iterable[np.ndarray], channel: str | int | None = "vsbot") -> int:
    """Write the frames of ``chunks`` (arrays of :data:`FRAME_RECORD`, in order) to the BLF file ``path``, as
    python-can writes them on channel ``channel``; returns the number of frames."""
    number = blf_channel(channel)
    count = 0
    writer = _BulkBLFWriter(path)
    try:
        for chunk in chunks:
            writer.write_records(chunk, number)
            count += len(chunk)
    finally:
        writer.stop()
    return count
