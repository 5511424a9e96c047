"""``vsbot runs``: the recent run folders, newest first, with what ran and how it ended."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from vsbot import run_folder
from vsbot.commands.wmr import RUNS_DIR


def cmd_runs(args: argparse.Namespace) -> int:
    runs = run_folder.list_runs(args.root)[: args.limit]
    if args.json:
        print(json.dumps([{**run._asdict(), "path": str(run.path)} for run in runs], indent=1))
        return 0
    if not runs:
        print(f"no runs under {args.root} (every 'vsbot up', 'vsbot demo' and 'vsbot paper' leaves one)")
        return 0
    print(f"{'started (UTC)':<20} {'vehicle':<7} {'scenario':<10} {'case':<24} {'duration':>9}  {'result':<10} path")
    for run in runs:
        duration = f"{run.duration_s:.1f} s" if isinstance(run.duration_s, int | float) else "-"
        started = run.started_utc[:19].replace("T", " ")
        print(
            f"{started:<20} {run.vehicle:<7} {run.scenario:<10} {run.case:<24} {duration:>9}  {run.result:<10} "
            f"{run.path}"
        )
    return 0


def register(commands) -> None:
    runs = commands.add_parser(
        "runs",
        help="list recent run folders, newest first (path, vehicle, scenario, duration, result)",
        description="Lists the run folders under --root (default runs/), newest first, from each one's run.json.",
    )
    runs.add_argument("--root", type=Path, default=RUNS_DIR, metavar="DIR", help="where run folders are (runs/)")
    runs.add_argument("--limit", type=int, default=20, metavar="N", help="at most this many (default 20)")
    runs.add_argument("--json", action="store_true", help='a list of objects with at least "path"')
    runs.set_defaults(handler=cmd_runs)
