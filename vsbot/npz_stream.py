"""An .npz archive written a chunk at a time: what ``np.savez_compressed`` writes, without the whole arrays.

A process that ran for hours has its records in temporary spools (vsbot.frame_spool), larger than it should
hold in memory at once when it stops. Each member here is either an array, written as numpy writes it, or
a :class:`Streamed` array: its dtype and shape known up front, its data coming as chunks (in C order), so
the .npy header is written first and the chunks after it. ``np.load`` reads the result as any .npz.
"""

from __future__ import annotations

import zipfile
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import NamedTuple

import numpy as np


class Streamed(NamedTuple):
    """A member whose data comes as ``chunks()``: arrays of ``dtype`` that fill ``shape`` in order."""

    dtype: np.dtype
    shape: tuple[int, ...]
    chunks: Callable[[], Iterable[np.ndarray]]


def write_npz(path: Path, members: Mapping[str, np.ndarray | Streamed]) -> None:
    """Write ``members`` (name: array or :class:`Streamed`) to the compressed .npz ``path`` (not atomically:
    the callers write a temporary name and rename it). ValueError when a stream's chunks do not fill its shape."""
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, allowZip64=True) as archive:
        for name, member in members.items():
            with archive.open(f"{name}.npy", "w", force_zip64=True) as out:
                if not isinstance(member, Streamed):
                    np.lib.format.write_array(out, np.asanyarray(member))
                    continue
                dtype = np.dtype(member.dtype)
                header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": member.shape}
                np.lib.format.write_array_header_2_0(out, header)
                written = 0
                for chunk in member.chunks():
                    data = np.ascontiguousarray(chunk, dtype)
                    out.write(data.tobytes())
                    written += data.size
                if written != int(np.prod(member.shape)):
                    raise ValueError(f"{path.name}: {name} got {written} values for shape {member.shape}")
