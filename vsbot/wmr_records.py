"""Per-tick records of a wmr run as arrays, their files, and the tracking metrics computed from them.

The plant records ground truth, the firmware its reference, estimate, errors and torques; each process
writes its own ``.npz`` into the run folder and the metrics join them by tick. Errors are computed from
the ground truth (what the robot really did), not from the firmware's estimate.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np

from firmware.common.core.tracking_error import Posture, posture_error
from vsbot import npz_stream

TRUTH_COLUMNS = (
    "tick", "x_m", "y_m", "theta_rad", "v_mps", "w_radps", "beta_rad", "tau_r_nm", "tau_l_nm", "nu_r_nm", "nu_l_nm",
)  # fmt: skip
TELEMETRY_COLUMNS = (
    "tick", "mode", "t_s",
    "x_r_m", "y_r_m", "theta_r_rad", "v_r_mps", "w_r_radps",
    "x_m", "y_m", "theta_rad", "v_mps", "w_radps", "beta_rad",
    "x_ec_m", "y_ec_m", "theta_ec_rad", "v_e_mps", "w_e_radps", "s1", "s2",
    "tau_r_nm", "tau_l_nm",
)  # fmt: skip
DIVERGED_POSITION_M = 1.0


def truth_array(truth) -> np.ndarray:
    """The plant's truth (its list of rows, in one process) as TRUTH_COLUMNS; a process's spool goes to save."""
    return np.array(truth, dtype=float).reshape(-1, len(TRUTH_COLUMNS))


def telemetry_row(t) -> tuple:
    """One tick's firmware Telemetry as a row of TELEMETRY_COLUMNS."""
    # fmt: off
    return (
        t.tick, t.mode.value, t.t_s,
        t.reference.x_m, t.reference.y_m, t.reference.theta_rad, t.reference.v_mps, t.reference.w_radps,
        t.posture.x_m, t.posture.y_m, t.posture.theta_rad, t.v_mps, t.w_radps, t.beta_rad,
        t.p_ec.x_m, t.p_ec.y_m, t.p_ec.theta_rad, t.v_e_mps, t.w_e_radps, t.s[0], t.s[1],
        t.tau_r_nm, t.tau_l_nm,
    )
    # fmt: on


def telemetry_array(telemetry) -> np.ndarray:
    """The firmware's telemetry (its list of Telemetry, in one process); a process's spool goes to save."""
    return np.array([telemetry_row(t) for t in telemetry], dtype=float).reshape(-1, len(TELEMETRY_COLUMNS))


def save(path: Path, rows, columns: tuple[str, ...]) -> None:
    """Write ``rows`` (an array, or a vsbot.frame_spool.RowSpool) with its column names as ``data`` and
    ``columns`` of an .npz; atomically, so a reader never sees half a file.

    A spool is streamed into the archive a MiB at a time (vsbot.npz_stream): an hour of real time is 0.7 GB
    of telemetry rows (23 floats a tick), which the process need not hold at once when it stops."""
    tmp = path.with_suffix(".tmp.npz")
    if hasattr(rows, "chunks"):
        if rows.width != len(columns):
            raise ValueError(f"{path.name}: rows of {rows.width} values, but {len(columns)} columns")
        rows = npz_stream.Streamed(np.dtype("<f8"), (rows.rows, len(columns)), rows.chunks)
    npz_stream.write_npz(tmp, {"data": rows, "columns": np.array(columns)})
    tmp.replace(path)


def load(path: Path) -> np.ndarray:
    with np.load(path) as archive:
        return archive["data"]


def column(array: np.ndarray, columns: tuple[str, ...], name: str) -> np.ndarray:
    return array[:, columns.index(name)]


def true_errors(truth: np.ndarray, telemetry: np.ndarray) -> dict[str, np.ndarray]:
    """p_ec and q_e of the real robot against the firmware's reference, per tick both have."""
    ticks_truth = column(truth, TRUTH_COLUMNS, "tick").astype(int)
    ticks_tel = column(telemetry, TELEMETRY_COLUMNS, "tick").astype(int)
    common, i_truth, i_tel = np.intersect1d(ticks_truth, ticks_tel, return_indices=True)
    tr, te = truth[i_truth], telemetry[i_tel]

    def tcol(name: str) -> np.ndarray:
        return column(te, TELEMETRY_COLUMNS, name)

    x, y, theta = (column(tr, TRUTH_COLUMNS, n) for n in ("x_m", "y_m", "theta_rad"))
    errors = np.array(
        [
            posture_error(Posture(a, b, c), Posture(d, e, f))
            for a, b, c, d, e, f in zip(tcol("x_r_m"), tcol("y_r_m"), tcol("theta_r_rad"), x, y, theta, strict=True)
        ]
    ).reshape(-1, 3)
    return {
        "tick": common,
        "t_s": tcol("t_s"),
        "x_ec_m": errors[:, 0],
        "y_ec_m": errors[:, 1],
        "theta_ec_rad": errors[:, 2],
        "v_e_mps": column(tr, TRUTH_COLUMNS, "v_mps") - tcol("v_r_mps"),
        "w_e_radps": tcol("w_r_radps") - column(tr, TRUTH_COLUMNS, "w_radps"),
        "tau_r_nm": tcol("tau_r_nm"),
        "tau_l_nm": tcol("tau_l_nm"),
    }


def metrics(truth: np.ndarray, telemetry: np.ndarray) -> dict:
    """The tracking figures `vsbot paper --json` reports (SI units)."""
    return metrics_of_blocks([(truth, telemetry)])


def metrics_of_files(truth_path: Path, telemetry_path: Path) -> dict:
    """:func:`metrics` of the run folder's truth.npz and telemetry.npz, read a block of rows at a time (an
    hour of a run is 0.7 GB of telemetry and 0.3 GB of truth); the same figures as of the arrays."""
    return metrics_of_blocks(joined_blocks(read_blocks(truth_path), read_blocks(telemetry_path)))


def read_blocks(path: Path, rows_at_a_time: int = npz_stream.ROWS_AT_A_TIME) -> Iterator[np.ndarray]:
    """The rows of a records file (:func:`save`) a block at a time."""
    _, blocks = npz_stream.read_rows(path, "data", rows_at_a_time)
    return blocks


def joined_blocks(
    truth_blocks: Iterable[np.ndarray], telemetry_blocks: Iterable[np.ndarray]
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(truth, telemetry) blocks that hold every tick both have, each tick in one pair; both sides in tick
    order, as the processes record them (ValueError otherwise)."""
    truth_iter = iter(truth_blocks)
    pending = np.empty((0, len(TRUTH_COLUMNS)))
    truth_done = False
    last_tick = -math.inf
    for tel in telemetry_blocks:
        if len(tel) == 0:
            continue
        ticks = tel[:, 0]
        if ticks[0] <= last_tick or (len(ticks) > 1 and not (np.diff(ticks) > 0).all()):
            raise ValueError("the telemetry's rows are not in tick order")
        last_tick = ticks[-1]
        while not truth_done and (len(pending) == 0 or pending[-1, 0] < last_tick):
            block = next(truth_iter, None)
            if block is None:
                truth_done = True
            elif len(block):
                if len(pending) and block[0, 0] <= pending[-1, 0]:
                    raise ValueError("the truth's rows are not in tick order")
                pending = np.concatenate([pending, block]) if len(pending) else block
        upto = int(np.searchsorted(pending[:, 0], last_tick, side="right"))
        yield pending[:upto], tel
        pending = pending[upto:]


_PEAK_NAMES = ("x_ec_m", "y_ec_m", "theta_ec_rad", "v_e_mps", "w_e_radps")
_RMS_NAMES = _PEAK_NAMES[:3]


def metrics_of_blocks(blocks: Iterable[tuple[np.ndarray, np.ndarray]]) -> dict:
    """:func:`metrics` over (truth, telemetry) blocks as :func:`joined_blocks` makes them. Each block's sums
    are exact (math.fsum), so the figures agree to the last bit or two wherever the blocks split."""
    peak = dict.fromkeys(_PEAK_NAMES, 0.0)
    squares: dict[str, list[float]] = {n: [] for n in _RMS_NAMES}
    variation: list[float] = []
    previous_tau: tuple[float, float] | None = None
    count, finite = 0, True
    for truth, telemetry in blocks:
        e = true_errors(truth, telemetry)
        n = len(e["tick"])
        if n == 0:
            continue
        count += n
        finite = finite and all(bool(np.isfinite(e[name]).all()) for name in _PEAK_NAMES)
        for name in _PEAK_NAMES:
            peak[name] = max(peak[name], float(np.abs(e[name]).max()))
        for name in _RMS_NAMES:
            squares[name].append(math.fsum((e[name] ** 2).tolist()))
        tau_r, tau_l = e["tau_r_nm"], e["tau_l_nm"]
        if previous_tau is not None:
            variation += [abs(tau_r[0] - previous_tau[0]), abs(tau_l[0] - previous_tau[1])]
        variation += [math.fsum(np.abs(np.diff(tau_r)).tolist()), math.fsum(np.abs(np.diff(tau_l)).tolist())]
        previous_tau = (float(tau_r[-1]), float(tau_l[-1]))
    if count == 0:
        return {"diverged": True, "ticks": 0}
    rms = {name: math.sqrt(math.fsum(squares[name]) / count) for name in _RMS_NAMES}
    return {
        "max_abs_x_ec": peak["x_ec_m"],
        "max_abs_y_ec": peak["y_ec_m"],
        "max_abs_theta_ec": peak["theta_ec_rad"],
        "max_abs_v_e": peak["v_e_mps"],
        "max_abs_w_e": peak["w_e_radps"],
        "rms_x_ec": rms["x_ec_m"],
        "rms_y_ec": rms["y_ec_m"],
        "rms_theta_ec": rms["theta_ec_rad"],
        "torque_tv": math.fsum(variation),
        "diverged": (not finite) or math.hypot(peak["x_ec_m"], peak["y_ec_m"]) > DIVERGED_POSITION_M,
        "ticks": count,
    }
