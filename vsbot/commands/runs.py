"""``vsbot runs``: the recent run folders, newest first, with what ran and how it ended.

Exit codes, as ``pip check`` reports broken requirements: 0 when every run folder's run.json is readable, 1
when some are corrupt (each listed, marked CORRUPT with what is wrong), 2 for bad usage.
"""

from __future__ import annotations

import argparse
import json
import sys

from vsbot import arguments as arg
from vsbot import run_folder

EXIT_CORRUPT = 1


def cmd_runs(args: argparse.Namespace) -> int:
    every = run_folder.list_runs(args.root)
    runs = every[: args.limit]
    corrupt = [run for run in every if run.corrupt is not None]
    if args.json:
        print(json.dumps([{**run._asdict(), "path": str(run.path)} for run in runs], indent=1))
    elif not runs:
        print(f"no runs under {args.root} (every 'vsbot up', 'vsbot demo' and 'vsbot paper' leaves one)")
    else:
        _print_table(runs)
    if not corrupt:
        return 0
    shown = sum(run.corrupt is not None for run in runs)
    beyond = f", {len(corrupt) - shown} of them beyond --limit {args.limit}" if shown < len(corrupt) else ""
    print(
        f"vsbot runs: {len(corrupt)} corrupt run folder(s) under {args.root}{beyond}: "
        f"{corrupt[0].path}: {corrupt[0].corrupt}",
        file=sys.stderr,
    )
    return EXIT_CORRUPT


def _print_table(runs: list[run_folder.RunInfo]) -> None:
    print(f"{'started (UTC)':<20} {'vehicle':<7} {'scenario':<10} {'case':<24} {'duration':>9}  {'result':<10} path")
    for run in runs:
        duration = f"{run.duration_s:.1f} s" if isinstance(run.duration_s, int | float) else "-"
        started = run.started_utc[:19].replace("T", " ") or "-"
        why = f"  ({run.corrupt})" if run.corrupt is not None else ""
        print(
            f"{started:<20} {run.vehicle:<7} {run.scenario:<10} {run.case:<24} {duration:>9}  {run.result:<10} "
            f"{run.path}{why}"
        )


def register(commands) -> None:
    runs = commands.add_parser(
        "runs",
        help="list recent run folders, newest first (path, vehicle, scenario, duration, result)",
        description="Lists the run folders under --root (default runs/), newest first, from each one's run.json. "
        "A folder whose run.json cannot be read is listed as CORRUPT with what is wrong. Exit codes: 0 every "
        "run.json readable; 1 some run folder is corrupt (as 'pip check' exits 1 on a broken requirement); "
        "2 bad usage.",
    )
    runs.add_argument(
        "--root", type=arg.folder_to_read, default=str(run_folder.RUNS_DIR), metavar="DIR",
        help="where run folders are (runs/)",
    )  # fmt: skip
    runs.add_argument("--limit", type=arg.positive_int, default=20, metavar="N", help="at most this many (default 20)")
    runs.add_argument(
        "--json", action="store_true",
        help='a list of objects with at least "path" and "corrupt" (null, or what is wrong with its run.json)',
    )  # fmt: skip
    runs.set_defaults(handler=cmd_runs)
