"""``vsbot stepper-trials`` as a user runs it: one trial end to end, its records, and bad input."""

from __future__ import annotations

import json

import pytest

from tests.conftest import run_vsbot


@pytest.mark.slow
def test_one_trial_passes_the_step_and_reports_every_figure(tmp_path) -> None:
    result = run_vsbot("stepper-trials", "--runs", "1", "--seed", "0", "--json", "--out", str(tmp_path), timeout=300)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    summary = report["summary"]
    assert set(summary) >= {
        "runs", "successes", "max_traverse_time_s", "max_touchdown_ratio", "max_height_error_m", "wheel_radius_m",
        "step_height_m",
    }  # fmt: skip
    assert (summary["runs"], summary["successes"], summary["step_height_m"]) == (1, 1, 0.12)
    (run,) = report["runs"]
    assert run["success"] and not run["body_contact"] and not run["tipped"]
    assert 0.0 < run["traverse_time_s"] < 6.0  # measured 4.63 s (4.63-4.92 s over 20 trials; the target 4 s is not met)
    assert 0.0 < run["touchdown_ratio"] <= 2.0  # measured 1.49
    assert abs(run["height_error_m"]) <= 0.005  # measured -1.1 mm
    assert run["energy_j"] > 0.0 and 0.0 < run["max_pitch_deg"] < 45.0
    assert json.loads((tmp_path / "trials.json").read_text()) == report
    assert (tmp_path / "traverse.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "run00" / "can.blf").stat().st_size > 0
    assert (tmp_path / "run00" / "telemetry.rrd").stat().st_size > 0
    assert json.loads((tmp_path / "run.json").read_text())["vehicle"] == "stepper"


@pytest.mark.parametrize("height", ["0", "nan", "-0.05", "0.3"])
def test_a_step_the_robot_cannot_pass_is_refused_in_one_line(height: str, tmp_path) -> None:
    result = run_vsbot("stepper-trials", "--height", height, "--out", str(tmp_path))
    assert result.returncode == 2
    assert "the traverse passes steps from 0.110 up to 0.120 m (height detected" in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())  # refused before anything ran
