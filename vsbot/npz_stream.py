"""An .npz archive written a chunk at a time: what ``np.savez_compressed`` writes, without the whole arrays.

A process that ran for hours has its records in temporary spools (vsbot.frame_spool), larger than it should
hold in memory at once when it stops. Each member here is either an array, written as numpy writes it, or
a :class:`Streamed` array: its dtype and shape known up front, its data coming as chunks (in C order), so
the .npy header is written first and the chunks after it. ``np.load`` reads the result as any .npz.
"""

from __future__ import annotations

import zipfile
from collections.abc import Callable, Iterable, Iterator, Mapping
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


ROWS_AT_A_TIME = 65_536  # 12 MiB of 23 float64 columns


def read_rows(
    path: Path, name: str, rows_at_a_time: int = ROWS_AT_A_TIME
) -> tuple[tuple[int, ...], Iterator[np.ndarray]]:
    """The member ``name`` of the .npz ``path`` (any numpy wrote, or :func:`write_npz`) a block of rows at a
    time: (its shape, an iterator of arrays of at most ``rows_at_a_time`` rows, in order), without the whole
    array in memory. ValueError for a member missing, of an object dtype or in Fortran order."""
    archive = zipfile.ZipFile(path)
    try:
        member = archive.open(f"{name}.npy")
    except KeyError:
        archive.close()
        raise ValueError(f"{path.name} has no {name!r} array") from None
    read_header = {(1, 0): np.lib.format.read_array_header_1_0, (2, 0): np.lib.format.read_array_header_2_0}
    version = np.lib.format.read_magic(member)
    if version not in read_header:
        archive.close()
        raise ValueError(f"{path.name}: {name} is in .npy format {version}, not 1.0 or 2.0")
    shape, fortran_order, dtype = read_header[version](member)
    if fortran_order or dtype.hasobject:
        archive.close()
        raise ValueError(f"{path.name}: {name} is not a plain C-order array")
    row_values = int(np.prod(shape[1:])) if len(shape) > 1 else 1

    def blocks() -> Iterator[np.ndarray]:
        with archive, member:
            remaining = shape[0] if shape else 1
            while remaining > 0:
                rows = min(rows_at_a_time, remaining)
                data = member.read(rows * row_values * dtype.itemsize)
                if len(data) != rows * row_values * dtype.itemsize:
                    raise ValueError(f"{path.name}: {name} ends before its {shape[0]} rows")
                yield np.frombuffer(data, dtype).reshape((rows, *shape[1:]))
                remaining -= rows

    return tuple(shape), blocks()
