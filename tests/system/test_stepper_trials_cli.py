"""``vsbot stepper-trials`` as a user runs it: one trial end to end, its records, and bad input."""

from __future__ import annotations

import json

import pytest

from tests import stepper_requirements as req
from tests.conftest import run_vsbot


@pytest.mark.slow
def test_two_trials_in_worker_processes_pass_the_step_and_report_every_figure(tmp_path) -> None:
    out = tmp_path / "trials"
    result = run_vsbot(
        "stepper-trials", "--runs", "2", "--jobs", "2", "--seed", "0", "--json", "--out", str(out), timeout=300
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    summary = report["summary"]
    assert set(summary) >= {
        "runs", "successes", "max_traverse_time_s", "max_touchdown_ratio", "max_height_error_m", "wheel_radius_m",
        "step_height_m",
    }  # fmt: skip
    assert (summary["runs"], summary["successes"], summary["step_height_m"]) == (2, 2, 0.12)
    # The same figures as the trial run in this process: they depend on the seed and the run, not on --jobs.
    from vsbot import stepper_trials as st
    from vsbot.stepper_records import record_trial as _record_trial

    (tmp_path / "here").mkdir()
    here = _record_trial(tmp_path / "here", st.trial_setups(2, 0, 0.12)[1], 0)
    assert report["runs"][1] == json.loads(json.dumps(here))
    assert (out / "run01" / "can.blf").read_bytes() == (tmp_path / "here" / "run01" / "can.blf").read_bytes()
    run = report["runs"][0]
    assert run["success"] and not run["body_contact"] and not run["tipped"]
    # The requirements (tests/stepper_requirements.py), not today's figures.
    assert 0.0 < run["traverse_time_s"] <= req.TRAVERSE_TIME_S + req.TRAVERSE_TIME_TOLERANCE_S
    assert 0.0 < run["touchdown_ratio"] <= req.MAX_TOUCHDOWN_RATIO
    assert abs(run["height_error_m"]) <= req.MAX_HEIGHT_ERROR_M
    assert run["energy_j"] > 0.0 and 0.0 < run["max_pitch_deg"] < 45.0
    assert json.loads((out / "trials.json").read_text()) == report
    assert (out / "traverse.png").read_bytes()[:4] == b"\x89PNG"
    assert (out / "run00" / "can.blf").stat().st_size > 0
    assert (out / "run00" / "telemetry.rrd").stat().st_size > 0
    assert json.loads((out / "run.json").read_text())["vehicle"] == "stepper"


PASSABLE = "the traverse passes steps from 0.110 up to 0.120 m (height detected"


@pytest.mark.parametrize(
    ("height", "expected"),
    [("0", PASSABLE), ("nan", "--height: 'nan' must be a finite number"), ("-0.05", PASSABLE), ("0.3", PASSABLE)],
)
def test_a_step_the_robot_cannot_pass_is_refused_in_one_line(height: str, expected: str, tmp_path) -> None:
    result = run_vsbot("stepper-trials", "--height", height, "--out", str(tmp_path))
    assert result.returncode == 2
    assert expected in result.stderr
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1
    assert not any(tmp_path.iterdir())  # refused before anything ran
