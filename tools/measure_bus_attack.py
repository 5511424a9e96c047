"""The bus attacks of tests/integration/test_wmr_bus_attack.py, measured: reaction, foreign torques, speed.

Usage: ``.venv/bin/python tools/measure_bus_attack.py [RUNS] [KIND ...]`` (default 3 runs of each kind:
impostor_commands, replayed_commands, spoofed_encoders, can_flood). Each run is two ``vsbot`` processes in
lockstep on a private zenoh bus and the attacker of the test, which starts at cruising speed. Prints one JSON
object per run: the first forged tick, the firmware's FAILSAFE after that many plant ticks and that many of
the ticks it handled, the ticks on which the plant applied a torque that was not the firmware's answer to that
tick (nor the brake, nor zero), the top speed against the bound, and the firmware's skipped ticks.
"""

from __future__ import annotations

import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np

from tests.integration import test_wmr_bus_attack as attack
from tests.integration.conftest import free_port
from vsbot import wmr_records

KINDS = ("impostor_commands", "replayed_commands", "spoofed_encoders", "can_flood")


def measure(kind: str, index: int) -> dict:
    with tempfile.TemporaryDirectory() as folder:
        run = attack._run(Path(folder), f"tcp/127.0.0.1:{free_port()}", f"measure-{index}-bus", kind)
    truth, telemetry, first = run["truth"], run["telemetry"], run["first_tick"]
    failsafe = attack._failsafe_from(telemetry)
    handled = telemetry[:, wmr_records.TELEMETRY_COLUMNS.index("tick")].astype(int)
    speed = np.abs(truth[:, wmr_records.TRUTH_COLUMNS.index("v_mps")])
    return {
        "kind": kind,
        "first_forged_tick": first,
        "failsafe_after_plant_ticks": None if failsafe is None else failsafe - first,
        "failsafe_after_handled_ticks": None
        if failsafe is None
        else int(np.searchsorted(handled, failsafe) - np.searchsorted(handled, first)),
        "foreign_torque_ticks": len(attack._foreign_torque_ticks(run)),
        "v_at_attack_mps": round(float(speed[first]), 4) if first >= 0 else None,
        "v_max_mps": round(float(speed.max()), 4),
        "v_bound_mps": round(attack._speed_bound(telemetry), 4),
        "firmware_skipped_ticks": run["firmware"]["skipped_ticks"],
        "firmware_foreign_frames": run["firmware"]["foreign_frames"],
        "plant_refused_commands": run["plant"]["bad_commands"] + run["plant"]["stale_commands"],
    }


def main(argv: list[str]) -> int:
    runs = int(argv[0]) if argv and argv[0].isdigit() else 3
    kinds = [a for a in argv if not a.isdigit()] or list(KINDS)
    for kind in kinds:
        for index in range(runs):
            sys.stdout.write(json.dumps(measure(kind, index)) + "\n")
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
