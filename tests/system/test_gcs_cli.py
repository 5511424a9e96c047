"""``vsbot gcs`` as a user runs it (a subprocess): errors, help, mode map, and a fake vehicle over TCP.

The fake vehicle (tests/system/fake_vehicle.py) stands in for the firmware until its MAVLink side lands;
end-to-end tests against the real firmware belong next to the firmware's.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import REPO_ROOT, run_vsbot
from tests.system.fake_vehicle import FakeVehicle


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(home: Path) -> dict[str, str]:
    # HOME decides where pymavlink looks for its custom mode map: never the developer's own.
    return {**os.environ, "HOME": str(home)}


@pytest.fixture
def home(tmp_path: Path) -> Path:
    path = tmp_path / "home"
    path.mkdir()
    return path


def gcs(*args: str, home: Path, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return run_vsbot("gcs", *args, timeout=timeout, env=_env(home))


def _one_line_error(result: subprocess.CompletedProcess, code: int) -> str:
    assert result.returncode == code, (result.returncode, result.stdout, result.stderr)
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    # "vsbot: error: ..." from the command, "vsbot gcs ...: error: ..." from argparse (vsbot.cli._Parser).
    assert lines[0].startswith("vsbot") and ": error: " in lines[0]
    assert "Traceback" not in result.stderr
    return lines[0]


# -- no vehicle ------------------------------------------------------------------------------------------


def test_status_without_a_vehicle_fails_fast_with_one_line(home: Path) -> None:
    port = _free_port()
    started = time.monotonic()
    result = gcs("--connect", f"tcp:127.0.0.1:{port}", "--timeout", "1", "status", home=home)
    elapsed = time.monotonic() - started
    line = _one_line_error(result, 1)
    assert f"no vehicle heartbeat on tcp:127.0.0.1:{port} within 1 s" in line
    assert "vsbot up --vehicle wmr" in line
    assert elapsed < 6.0


def test_udp_listen_without_a_vehicle(home: Path) -> None:
    port = _free_port()
    result = gcs("--connect", f"udpin:127.0.0.1:{port}", "--timeout", "1", "status", home=home)
    assert "no vehicle heartbeat on udpin:" in _one_line_error(result, 1)


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--connect", "serial:/dev/null", "status"], "is not supported"),
        (["--connect", "tcp:localhost", "status"], "expected HOST:PORT"),
        (["--timeout", "0", "status"], "must be a positive finite number"),
        (["mode", "Warp"], "no mode 'Warp'"),
        (["mode", "Failsafe"], "cannot be selected"),
        (["param", "set", "VSC_K1", "1e6"], "out of range"),
        (["param", "set", "VSC_K1", "abc"], "is not a number"),
        (["wait"], "one of the arguments"),
        (["mission", "download", "out.txt"], "unknown mission file type"),
    ],
)
def test_usage_errors_exit_2_before_connecting(home: Path, args: list[str], expected: str) -> None:
    # No vehicle listens on the port: these must fail on their input, not on the link.
    port = _free_port()
    result = gcs("--connect", f"tcp:127.0.0.1:{port}", "--timeout", "1", *args, home=home)
    assert expected in _one_line_error(result, 2)


def test_bad_mission_files_exit_2_naming_file_and_place(home: Path, tmp_path: Path) -> None:
    plan = (REPO_ROOT / "missions" / "square.plan").read_text()
    cases = {
        "truncated.plan": (plan[:200], "not valid JSON"),
        "fence.plan": (plan.replace('"fileType": "Plan"', '"fileType": "Fence"'), "fileType is 'Fence'"),
        "bad.waypoints": ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47\t8\t0\t1\n1\t0\t3\t16\tx\n", "line 3"),
    }
    for name, (text, expected) in cases.items():
        path = tmp_path / name
        path.write_text(text)
        result = gcs("--timeout", "1", "mission", "upload", str(path), home=home)
        line = _one_line_error(result, 2)
        assert str(path) in line and expected in line


# -- help ------------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "args",
    [
        [],
        ["status"],
        ["mission"],
        ["mission", "upload"],
        ["mission", "download"],
        ["arm"],
        ["mode"],
        ["start"],
        ["param", "set"],
        ["wait"],
        ["watch"],
        ["mode-map"],
    ],
)
def test_help_texts(home: Path, args: list[str]) -> None:
    result = gcs(*args, "--help", home=home)
    assert result.returncode == 0
    assert "usage: vsbot gcs" in result.stdout
    assert len(result.stdout.splitlines()) > 4


def test_gcs_is_listed_in_vsbot_help(home: Path) -> None:
    result = run_vsbot("--help", env=_env(home))
    assert "gcs" in result.stdout


# -- mode map --------------------------------------------------------------------------------------------


def test_mode_map_install_merges_and_pymavlink_uses_it(home: Path) -> None:
    target = home / ".pymavlink" / "custom_mode_map.json"
    target.parent.mkdir()
    target.write_text(json.dumps({"1": {"0": "MANUAL"}, "10": {"123": "OLD"}}))
    result = gcs("mode-map", "--install", home=home)
    assert result.returncode == 0, result.stderr
    written = json.loads(target.read_text())
    assert written["1"] == {"0": "MANUAL"}  # other vehicle types kept
    assert written["10"]["123"] == "OLD"  # other entries kept
    assert written["10"][str(0x03040000)] == "HOLD"
    assert not list(target.parent.glob("*.tmp"))
    # A fresh pymavlink reads the map from $HOME at import.
    probe = (
        "from pymavlink import mavutil; m = mavutil.mode_mapping_bynumber(10); "
        "print(m[0x03040000], m[0x04040000], mavutil.mode_mapping_byname(10)['RETURN'])"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, env=_env(home), timeout=60, check=True
    )
    assert out.stdout.split() == ["HOLD", "MISSION", str(0x05040000)]


def test_mode_map_path_and_bad_existing_file(home: Path, tmp_path: Path) -> None:
    path = tmp_path / "maps" / "map.json"
    assert gcs("mode-map", "--install", "--path", str(path), home=home).returncode == 0
    assert json.loads(path.read_text())["10"][str(0x04040000)] == "MISSION"
    assert not (home / ".pymavlink").exists()
    path.write_text("{broken")
    assert "not readable JSON" in _one_line_error(gcs("mode-map", "--install", "--path", str(path), home=home), 2)


def test_mode_map_without_install_prints_it(home: Path) -> None:
    result = gcs("mode-map", home=home)
    assert result.returncode == 0
    assert json.loads(result.stdout)["10"][str(0x03040000)] == "HOLD"
    assert not (home / ".pymavlink").exists()


# -- against the fake vehicle ---------------------------------------------------------------------------


@pytest.fixture
def vehicle():
    fake = FakeVehicle().start()
    yield fake
    fake.stop()


def test_status_json(vehicle: FakeVehicle, home: Path) -> None:
    result = gcs("--connect", vehicle.url, "status", "--json", home=home)
    assert result.returncode == 0, result.stderr
    snap = json.loads(result.stdout)
    assert (snap["sysid"], snap["compid"], snap["mode"], snap["armed"]) == (1, 1, "Hold", False)
    assert snap["autopilot"] == "GENERIC" and snap["type"] == "GROUND_ROVER"
    assert snap["pose"]["x_east_m"] == pytest.approx(1.5) and snap["pose"]["y_north_m"] == pytest.approx(0.25)
    assert snap["pose"]["theta_rad"] == pytest.approx(0.0, abs=1e-6)
    assert snap["home"]["lat_deg"] == pytest.approx(47.3977432)
    text = gcs("--connect", vehicle.url, "status", home=home)
    assert text.returncode == 0 and "mode      Hold" in text.stdout


def test_arm_refused_with_the_vehicles_reason(vehicle: FakeVehicle, home: Path) -> None:
    line = _one_line_error(gcs("--connect", vehicle.url, "arm", home=home), 1)
    assert "vehicle refused arming: DENIED: PreArm: no mission stored" in line


@pytest.mark.parametrize("suffix", [".plan", ".waypoints"])
def test_upload_download_round_trip_is_identical(vehicle: FakeVehicle, home: Path, tmp_path: Path, suffix: str) -> None:
    for shape in ("paper", "square", "figure_eight"):
        source = REPO_ROOT / "missions" / f"{shape}{suffix}"
        up = gcs("--connect", vehicle.url, "mission", "upload", str(source), home=home)
        assert up.returncode == 0, up.stderr
        assert "uploaded" in up.stdout
        target = tmp_path / f"{shape}{suffix}"
        down = gcs("--connect", vehicle.url, "mission", "download", str(target), home=home)
        assert down.returncode == 0, down.stderr
        assert target.read_text() == source.read_text()
    # Seq 0 on the vehicle is the first real item (DO_CHANGE_SPEED), not home.
    assert vehicle.mission[0].command == 178


def test_mission_flow_arm_start_wait(vehicle: FakeVehicle, home: Path) -> None:
    url = vehicle.url
    assert (
        gcs("--connect", url, "mission", "upload", str(REPO_ROOT / "missions" / "square.plan"), home=home).returncode
        == 0
    )
    listing = gcs("--connect", url, "mission", "download", home=home)
    assert listing.returncode == 0 and len(listing.stdout.splitlines()) == 1 + 5
    assert gcs("--connect", url, "arm", home=home).returncode == 0
    assert vehicle.armed
    assert gcs("--connect", url, "start", home=home).returncode == 0
    result = gcs("--connect", url, "wait", "--mission-complete", "--timeout", "10", home=home)
    assert result.returncode == 0, result.stderr
    assert "mission complete" in result.stdout
    assert gcs("--connect", url, "wait", "--mode", "hold", "--timeout", "5", home=home).returncode == 0
    assert gcs("--connect", url, "disarm", home=home).returncode == 0
    assert not vehicle.armed
    assert gcs("--connect", url, "mission", "clear", home=home).returncode == 0
    assert vehicle.mission == []


def test_mode_change_sends_the_full_custom_mode(vehicle: FakeVehicle, home: Path) -> None:
    refused = gcs("--connect", vehicle.url, "mode", "mission", home=home)
    assert "vehicle refused mode Mission: DENIED: Mission mode needs a mission" in _one_line_error(refused, 1)
    assert gcs("--connect", vehicle.url, "mode", "RETURN", home=home).returncode == 0
    command = [m for m in vehicle.received if m.get_type() == "COMMAND_LONG" and m.command == 176][-1]
    assert (command.param1, command.param2) == (1, 0x05040000)
    assert (command.get_srcSystem(), command.get_srcComponent()) == (255, 190)


def test_wait_times_out_with_exit_1(vehicle: FakeVehicle, home: Path) -> None:
    result = gcs("--connect", vehicle.url, "wait", "--armed", "--timeout", "0.5", home=home)
    assert "timed out after 0.5 s waiting for armed" in _one_line_error(result, 1)


def test_wait_ready_times_out_on_a_vehicle_whose_pre_arm_check_fails(vehicle: FakeVehicle, home: Path) -> None:
    result = gcs("--connect", vehicle.url, "wait", "--ready", "--timeout", "0.5", home=home)  # its health bits: 0
    assert "waiting for the vehicle to be ready to arm" in _one_line_error(result, 1)


def test_wait_mission_complete_without_a_mission(vehicle: FakeVehicle, home: Path) -> None:
    result = gcs("--connect", vehicle.url, "wait", "--mission-complete", "--timeout", "5", home=home)
    assert "the vehicle has no mission" in _one_line_error(result, 1)


def test_params(vehicle: FakeVehicle, home: Path) -> None:
    url = vehicle.url
    listing = gcs("--connect", url, "param", "list", "--json", home=home)
    assert listing.returncode == 0, listing.stderr
    values = json.loads(listing.stdout)
    assert list(values) == list(vehicle.params)
    assert values["VSC_K1"] == 1.0
    assert gcs("--connect", url, "param", "get", "NAV_V_MAX", home=home).stdout.strip() == "NAV_V_MAX = 0.5"
    result = gcs("--connect", url, "param", "set", "NAV_V_MAX", "0.3", home=home)
    assert result.returncode == 0 and result.stdout.strip() == "NAV_V_MAX = 0.3"
    assert vehicle.params["NAV_V_MAX"] == pytest.approx(0.3)
    missing = gcs("--connect", url, "param", "get", "NO_SUCH", home=home)
    assert "vehicle has no parameter NO_SUCH: DOES_NOT_EXIST" in _one_line_error(missing, 1)


def test_watch_once(vehicle: FakeVehicle, home: Path) -> None:
    result = gcs("--connect", vehicle.url, "watch", "--once", home=home)
    assert result.returncode == 0, result.stderr
    for expected in ("Hold", "cross-track 0.012 m", "torque left +50 %", "right -25 %", "1550/1475"):
        assert expected in result.stdout


def test_watch_once_waits_for_a_request_the_vehicle_accepted_and_answers_last(home: Path) -> None:
    # A vehicle that streams nothing and answers the request for NAV_CONTROLLER_OUTPUT 0.3 s after all the
    # others: its ACK said it would send it, so the one-shot view waits for it (the tracking row).
    fake = FakeVehicle(streams=False, late_replies_s={"NAV_CONTROLLER_OUTPUT": 0.3}).start()
    try:
        result = gcs("--connect", fake.url, "watch", "--once", home=home)
    finally:
        fake.stop()
    assert result.returncode == 0, result.stderr
    for expected in ("Hold", "cross-track 0.012 m", "torque left +50 %", "1550/1475"):
        assert expected in result.stdout
