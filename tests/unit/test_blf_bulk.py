"""vsbot.blf_bulk: a run's BLF log, written through python-can's public BLFWriter with one refilled message, is
the file the writer makes of a new message a frame, byte for byte."""

from __future__ import annotations

import contextlib
import random
from pathlib import Path

import can
import pytest

from vsbot.frame_spool import FrameSpool
from vsbot.run_folder import LoggedFrame, write_can_log


def frames_like_a_run(count: int, seed: int = 3, start_s: float = 1_781_000_123.4567) -> list[LoggedFrame]:
    """A firmware's log as a process records it: wall-clock stamps ~0.2 ms apart, both directions, DLC 0-8."""
    rng = random.Random(seed)
    frames, t = [], start_s
    for _ in range(count):
        t += rng.uniform(0.0, 0.0004)
        dlc = rng.randint(0, 8)
        data = bytes(rng.randrange(256) for _ in range(dlc))
        frames.append(LoggedFrame(t, rng.randrange(0x800), data, rng.random() < 0.6))
    return frames


def written_frame_by_frame(path: Path, frames: list[LoggedFrame], channel: str) -> bytes:
    """What python-can's own writer makes of the frames (as write_can_log wrote every format before)."""
    with can.BLFWriter(path) as writer:
        for f in frames:
            message = can.Message(
                timestamp=f.timestamp_s,
                arbitration_id=f.arbitration_id,
                is_extended_id=False,
                data=f.data,
                is_rx=f.is_rx,
                channel=channel,
            )
            writer.on_message_received(message)
    return path.read_bytes()


# 0 frames, 1, a container's worth and a frame (131,072 bytes hold 2730.7 objects), several containers
@pytest.mark.parametrize("count", [0, 1, 2731, 12_345])
@pytest.mark.parametrize("channel", ["vsbot", "vcan3"])
def test_the_bulk_file_is_python_cans_byte_for_byte(tmp_path: Path, count: int, channel: str) -> None:
    frames = frames_like_a_run(count)
    expected = written_frame_by_frame(tmp_path / "reference.blf", frames, channel)
    assert write_can_log(tmp_path / "bulk.blf", frames, channel=channel) == count
    assert (tmp_path / "bulk.blf").read_bytes() == expected


@contextlib.contextmanager
def spooled(frames: list[LoggedFrame]):
    """A FrameSpool holding ``frames``, as a process's RecordingBus leaves it."""
    spool = FrameSpool()
    for f in frames:
        spool.add(f.timestamp_s, f.arbitration_id, f.data, f.is_rx)
    try:
        yield spool
    finally:
        spool.close()


def test_a_spool_is_written_in_bulk_as_its_frames_are(tmp_path: Path) -> None:
    # More frames than the spool keeps in memory: its records come back in chunks from its file.
    frames = frames_like_a_run(60_000, seed=5)
    with spooled(frames) as spool:
        assert write_can_log(tmp_path / "spool.blf", spool) == len(frames)
    assert (tmp_path / "spool.blf").read_bytes() == written_frame_by_frame(tmp_path / "ref.blf", frames, "vsbot")
    with can.BLFReader(tmp_path / "spool.blf") as reader:
        back = [(m.arbitration_id, bytes(m.data), m.is_rx) for m in reader]
    assert back == [(f.arbitration_id, f.data, f.is_rx) for f in frames]


def test_a_spool_still_writes_the_text_formats(tmp_path: Path) -> None:
    frames = frames_like_a_run(500, seed=7)
    with spooled(frames) as spool:
        assert write_can_log(tmp_path / "spool.asc", spool) == len(frames)
    write_can_log(tmp_path / "list.asc", frames)
    strip = [line for line in (tmp_path / "spool.asc").read_text().splitlines() if not line.startswith("date")]
    assert strip == [line for line in (tmp_path / "list.asc").read_text().splitlines() if not line.startswith("date")]


def test_the_writer_uses_only_python_cans_public_api() -> None:
    # can.io.blf's structs and BLFWriter's private methods may change in any release: no private name and no
    # python-can submodule here, so that python-can's version pin need not follow its internals.
    import ast

    from vsbot import blf_bulk

    tree = ast.parse(Path(blf_bulk.__file__).read_text(encoding="utf-8"))
    private = [n.attr for n in ast.walk(tree) if isinstance(n, ast.Attribute) and n.attr.startswith("_")]
    submodules = [
        n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and (n.module or "").startswith("can.")
    ]
    assert (private, submodules) == ([], [])
