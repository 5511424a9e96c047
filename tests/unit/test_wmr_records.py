"""A wmr run's records read back a block of rows at a time: the .npz reader, the tick join, and the metrics
computed from the files giving the figures of the arrays."""

from __future__ import annotations

import numpy as np
import pytest

from vsbot import npz_stream, wmr_cases, wmr_records, wmr_run


@pytest.fixture(scope="module")
def run():
    return wmr_run.run_inprocess(wmr_cases.case("disturbance_small"), ticks=3000)


@pytest.mark.parametrize("save", [np.savez, np.savez_compressed, None], ids=["savez", "compressed", "streamed"])
def test_rows_come_back_in_blocks_from_any_npz(tmp_path, save) -> None:
    array = np.arange(7 * 5, dtype="<f8").reshape(7, 5)
    path = tmp_path / "a.npz"
    if save is None:
        wmr_records.save(path, array, tuple("abcde"))
    else:
        save(path, data=array)
    shape, blocks = npz_stream.read_rows(path, "data", rows_at_a_time=3)
    got = list(blocks)
    assert shape == (7, 5) and [len(b) for b in got] == [3, 3, 1]
    assert np.array_equal(np.concatenate(got), array)


def test_a_missing_member_is_named(tmp_path) -> None:
    np.savez(tmp_path / "a.npz", other=np.zeros(3))
    with pytest.raises(ValueError, match="has no 'data' array"):
        npz_stream.read_rows(tmp_path / "a.npz", "data")


def test_metrics_of_the_files_are_those_of_the_arrays(tmp_path, run) -> None:
    wmr_records.save(tmp_path / "truth.npz", run.truth, wmr_records.TRUTH_COLUMNS)
    wmr_records.save(tmp_path / "telemetry.npz", run.telemetry, wmr_records.TELEMETRY_COLUMNS)
    assert wmr_records.metrics_of_files(tmp_path / "truth.npz", tmp_path / "telemetry.npz") == run.metrics
    # Blocks that split differently on the two sides: the same figures to the last bit or two.
    truth_blocks = wmr_records.read_blocks(tmp_path / "truth.npz", 211)
    small = wmr_records.metrics_of_blocks(
        wmr_records.joined_blocks(truth_blocks, wmr_records.read_blocks(tmp_path / "telemetry.npz", 97))
    )
    assert small["ticks"] == run.metrics["ticks"] == 3000
    for name, value in run.metrics.items():
        assert small[name] == pytest.approx(value, rel=1e-12, abs=0.0), name


def test_the_join_keeps_only_the_ticks_both_sides_have(run) -> None:
    truth = np.delete(run.truth, [*range(0, 40), *range(1000, 1500)], axis=0)  # the plant's first rows and a gap
    telemetry = run.telemetry[20:2990]
    blocks = wmr_records.joined_blocks(
        (truth[i : i + 128] for i in range(0, len(truth), 128)),
        (telemetry[i : i + 300] for i in range(0, len(telemetry), 300)),
    )
    got = wmr_records.metrics_of_blocks(blocks)
    expected = wmr_records.metrics(truth, telemetry)
    assert got["ticks"] == expected["ticks"] == 2950 - 500
    for name, value in expected.items():
        assert got[name] == pytest.approx(value, rel=1e-12, abs=0.0), name


def test_rows_out_of_tick_order_are_refused(run) -> None:
    backwards = [run.telemetry[100:200], run.telemetry[0:100]]
    with pytest.raises(ValueError, match="not in tick order"):
        list(wmr_records.joined_blocks([run.truth], backwards))


def test_a_run_folder_is_summarized_from_its_files_and_a_truncated_record_is_a_clear_error(tmp_path, run) -> None:
    from vsbot.wmr_summary import RecordsError, summarize_records

    wmr_records.save(tmp_path / "truth.npz", run.truth, wmr_records.TRUTH_COLUMNS)
    wmr_records.save(tmp_path / "telemetry.npz", run.telemetry, wmr_records.TELEMETRY_COLUMNS)
    for name in ("plant.json", "firmware.json"):
        (tmp_path / name).write_text('{"ticks": 3000}')
    summary = summarize_records(tmp_path, {"scenario": "unit"}, started_monotonic=0.0)
    assert summary["metrics"] == run.metrics and summary["plant"] == {"ticks": 3000}
    assert (tmp_path / "metrics.json").is_file() and (tmp_path / "telemetry.rrd").stat().st_size > 0
    data = (tmp_path / "telemetry.npz").read_bytes()
    (tmp_path / "telemetry.npz").write_bytes(data[: len(data) // 2])  # a process killed while writing it
    with pytest.raises(RecordsError, match="could not summarize the records in"):
        summarize_records(tmp_path, {"scenario": "unit"}, started_monotonic=0.0)
