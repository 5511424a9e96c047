"""``vsbot replay``: feed a recorded CAN log into a fresh firmware and compare what it sends (vsbot/replay.py)."""

from __future__ import annotations

import argparse
import json

from vsbot import arguments as arg
from vsbot import replay as engine
from vsbot.errors import UserError

EXIT_DIVERGED = 1


def cmd_replay(args: argparse.Namespace) -> int:
    try:
        overrides = engine.parse_overrides(args.set)
        recording = engine.load_recording(args.source, case=args.case, scenario=args.scenario)
        report = engine.replay(recording, overrides)
    except engine.ReplayError as error:
        raise UserError(str(error)) from None
    if args.json:
        print(json.dumps(report.as_dict(), indent=2))
    else:
        print("\n".join(engine.format_report(report)))
    return 0 if report.ok else EXIT_DIVERGED


def _override(text: str) -> str:
    """``--set NAME=VALUE``: a wmr parameter of protocol/params.py and a value in its range."""
    try:
        engine.parse_overrides([text])
    except engine.ReplayError as error:
        raise argparse.ArgumentTypeError(str(error).removeprefix("--set ")) from None
    return text


def _scenario(text: str) -> str:
    """``--scenario``: paper, or waypoints:X,Y;X,Y;... (what a bare wmr log's firmware ran)."""
    if text == "paper":
        return text
    if text.startswith("waypoints:"):
        arg.waypoints(text.removeprefix("waypoints:"))
        return text
    raise argparse.ArgumentTypeError(f"unknown scenario {text!r}: use paper or waypoints:X,Y;X,Y;...")


def register(commands) -> None:
    parser = commands.add_parser(
        "replay",
        help="replay a run's CAN log into a fresh firmware and compare every frame it sends (exit 1 if one differs)",
        description=(
            "Feeds the recorded plant frames of a run folder (or of a bare BLF/ASC/candump log) into a fresh "
            "firmware - no plant, no network - applies the run's recorded inputs at their ticks, and compares "
            "every frame the firmware sends with the recorded one. Prints OK with the counts (exit 0), or the "
            "first divergence with tick, frame, signal, recorded and replayed value and the frames before it "
            "(exit 1). Either vehicle: the wmr, or the stepper (a run folder of 'vsbot up --vehicle stepper', "
            "or a runNN of 'vsbot stepper-trials'; its recorded traverse requests, aborts - DO_SET_MODE Safe - "
            "and resets - Hold in Safe - applied at their ticks). --set replays with a changed parameter (the "
            "stepper has only its failsafe timing FS_* and the origin ORIG_*), open loop on the "
            "recorded plant frames, and summarises how far each output moved. Never writes into the run "
            "folder. Bad input: exit 2."
        ),
    )
    parser.add_argument(
        "source",
        type=arg.input_path,
        metavar="RUN_OR_LOG",
        help="a run folder (wmr or stepper), or a .blf/.asc/.log file",
    )
    parser.add_argument(
        "--set", type=_override, action="append", default=[], metavar="NAME=VALUE",
        help="replay with this parameter (protocol/params.py names, e.g. VSC_K1=2; with a vehicle it overrides "
        "every recorded parameter set); repeatable",
    )  # fmt: skip
    parser.add_argument(
        "--case", type=arg.case_name, default=None, metavar="NAME",
        help=f"a bare wmr log's firmware case (default {engine.DEFAULT_CASE}; a run folder names its own; a "
        "bare stepper log, told by its STP_WHEEL_CMD frames, takes none)",
    )  # fmt: skip
    parser.add_argument(
        "--scenario", type=_scenario, default=None, metavar="S",
        help=f"a bare wmr log's scenario: paper or waypoints:X,Y;X,Y;... (default {engine.DEFAULT_SCENARIO})",
    )  # fmt: skip
    parser.add_argument(
        "--json", action="store_true",
        help='print {"ok", "frames_compared", "ticks", "first_divergence": null | {"tick", "frame", "signal", '
        '"recorded", "replayed", ...}, "drift", "notes", ...}',
    )  # fmt: skip
    parser.set_defaults(handler=cmd_replay)
