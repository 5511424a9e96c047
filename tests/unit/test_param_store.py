"""ParamStore: defaults from protocol.params, range checks, index order, atomic JSON persistence."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from firmware.common.mavlink.param_store import ParamError, ParamFileError, ParamSaveError, ParamStore
from protocol.params import defaults, float32, params_for


def test_defaults_in_table_order(tmp_path: Path) -> None:
    store = ParamStore("wmr", tmp_path / "params.json")
    assert store.values() == defaults("wmr")
    assert [s.name for s in store.specs] == [s.name for s in params_for("wmr")]
    assert list(store.values()) == [s.name for s in params_for("wmr")]
    assert store.index_of(params_for("wmr")[3].name) == 3 and store.name_at(3) == params_for("wmr")[3].name
    assert len(store) == len(params_for("wmr"))
    assert not (tmp_path / "params.json").exists()  # nothing written until something is set


def test_stepper_has_its_own_rows() -> None:
    store = ParamStore("stepper", None)
    # only what the stepper uses: its failsafe timing, the map origin and the distance limit (no tracker,
    # path generator, torque cap)
    assert sorted(store.values()) == sorted(
        [
            *("FS_SENSOR_TO", "FS_LOCK_TO", "FS_SENSOR_TICKS", "FS_LAG_TICKS"),
            *("ORIG_LAT", "ORIG_LON", "ORIG_ALT", "NAV_MAX_DIST"),
        ]
    )
    for name in ("VSC_K", "NAV_V_MAX", "CTL_TRQ_MAX"):
        with pytest.raises(ParamError, match="stepper"):
            store.set(name, 1.0)


def test_set_returns_the_float32_in_force_and_persists_only_changes(tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    store = ParamStore("wmr", path)
    assert store.set("NAV_V_MAX", 0.3) == float32(0.3)
    assert store.get("NAV_V_MAX") == float32(0.3)
    assert json.loads(path.read_text()) == {"NAV_V_MAX": float32(0.3)}
    again = ParamStore("wmr", path)  # a restart
    assert again.get("NAV_V_MAX") == float32(0.3)
    assert again.values() == {**defaults("wmr"), "NAV_V_MAX": float32(0.3)}
    again.set("NAV_V_MAX", 0.5)  # back to the default: no longer in the file
    assert json.loads(path.read_text()) == {}


def test_out_of_range_unknown_and_non_finite_values_change_nothing(tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    store = ParamStore("wmr", path)
    with pytest.raises(ParamError, match=r"CTL_TRQ_MAX=20 is out of range \[0.1, 10\]"):
        store.set("CTL_TRQ_MAX", 20.0)
    with pytest.raises(ParamError, match="no parameter 'NOPE'"):
        store.set("NOPE", 1.0)
    with pytest.raises(ParamError, match="finite"):
        store.set("NAV_V_MAX", float("nan"))
    with pytest.raises(ParamError, match="whole numbers"):
        store.set("CTL_TRACKER", 0.5)
    assert store.values() == defaults("wmr")
    assert not path.exists()


@pytest.mark.parametrize(
    ("text", "complaint"),
    [
        ("{not json", "unreadable"),
        ("[1, 2]", "JSON object"),
        ('{"NAV_V_MAX": "fast"}', "finite number"),
        ('{"NAV_V_MAX": 7.0}', "out of range"),
        ('{"NO_SUCH_PARAM": 1.0}', "unknown parameter 'NO_SUCH_PARAM'"),
    ],
)
def test_a_bad_file_is_a_one_line_error_naming_it(tmp_path: Path, text: str, complaint: str) -> None:
    path = tmp_path / "params.json"
    path.write_text(text)
    with pytest.raises(ParamFileError) as error:
        ParamStore("wmr", path)
    message = str(error.value)
    assert "\n" not in message and str(path) in message and complaint in message
    chained = error.value.__cause__ or (None if error.value.__suppress_context__ else error.value.__context__)
    assert chained is None  # no second traceback behind the one-line message


def test_entries_of_the_other_vehicle_are_kept_but_not_in_force(tmp_path: Path) -> None:
    path = tmp_path / "params.json"
    path.write_text(json.dumps({"VSC_K": 2.0}))  # a wmr file opened for the stepper
    store = ParamStore("stepper", path)
    assert "VSC_K" not in store.values()
    store.set("FS_SENSOR_TO", 0.5)
    assert json.loads(path.read_text()) == {"VSC_K": 2.0, "FS_SENSOR_TO": 0.5}


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path: Path, monkeypatch) -> None:
    path = tmp_path / "params.json"
    store = ParamStore("wmr", path)
    store.set("NAV_V_MAX", 0.3)
    before = path.read_bytes()

    def failing_fsync(fd: int) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fsync", failing_fsync)
    with pytest.raises(ParamSaveError, match="No space left on device"):
        store.set("NAV_A_MAX", 1.0)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.json"]
    assert store.get("NAV_A_MAX") == float32(0.5)  # not in force either

    def failing_replace(src: str, dst: str) -> None:
        raise OSError(13, "Permission denied")

    monkeypatch.undo()
    monkeypatch.setattr(os, "replace", failing_replace)
    with pytest.raises(ParamSaveError):
        store.set("NAV_A_MAX", 1.0)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["params.json"]


def test_a_store_without_a_file_keeps_values_in_memory() -> None:
    store = ParamStore("wmr", None)
    assert store.set("VSC_K1", 2.0) == 2.0
    assert store.get("VSC_K1") == 2.0


# -- temporary files left by killed writers ----------------------------------------------------------------


def _dead_pid() -> int:
    import subprocess
    import sys

    child = subprocess.Popen([sys.executable, "-c", "pass"])
    child.wait()
    return child.pid  # reaped: no process has it (until the kernel reuses it, far later)


def _temp(folder: Path, name: str, age_s: float = 0.0) -> Path:
    path = folder / name
    path.write_text("{}")
    if age_s:
        stamp = path.stat().st_mtime - age_s
        os.utime(path, (stamp, stamp))
    return path


def test_opening_the_store_removes_only_the_temporary_files_no_live_writer_owns(tmp_path: Path) -> None:
    from firmware.common.mavlink import param_store
    host, me = param_store._HOST, os.getpid()
    dead = _temp(tmp_path, f".params.json.{host}-{_dead_pid()}-abcd1234.tmp")
    mine = _temp(tmp_path, f".params.json.{host}-{me}-abcd1234.tmp")  # a previous process that had this pid
    old_name_old = _temp(tmp_path, ".params.json.k3j_x9qa.tmp", age_s=2 * param_store.STALE_TEMP_AGE_S)
    kept = [
        _temp(tmp_path, f".params.json.{host}-1-abcd1234.tmp"),  # pid 1 is alive: another writer, maybe
        _temp(tmp_path, f".params.json.0badc0de-{_dead_pid()}-abcd1234.tmp"),  # another machine's, recent
        _temp(tmp_path, ".params.json.k3j_x9qb.tmp"),  # the old naming, recent: a writer may be at it
        _temp(tmp_path, f".other.json.{host}-{_dead_pid()}-abcd1234.tmp"),  # another file's
        _temp(tmp_path, ".params.json.bak", age_s=2 * param_store.STALE_TEMP_AGE_S),  # not a temp file at all
        _temp(tmp_path, "params.json.tmp", age_s=2 * param_store.STALE_TEMP_AGE_S),
    ]
    ParamStore("wmr", tmp_path / "params.json")
    assert not dead.exists() and not mine.exists() and not old_name_old.exists()
    assert all(path.exists() for path in kept)


def test_a_save_names_its_temporary_file_after_its_writer(tmp_path: Path, monkeypatch) -> None:
    from firmware.common.mavlink import param_store
    seen = []
    real_replace = os.replace
    monkeypatch.setattr(os, "replace", lambda src, dst: (seen.append(Path(src).name), real_replace(src, dst)))
    ParamStore("wmr", tmp_path / "params.json").set("NAV_V_MAX", 0.3)
    assert len(seen) == 1 and seen[0].startswith(f".params.json.{param_store._HOST}-{os.getpid()}-")
    assert [p.name for p in tmp_path.iterdir()] == ["params.json"]
