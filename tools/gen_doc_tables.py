"""Writes the tables of docs/ that have a source in the code: the parameters, the modes and the CAN frames.

    .venv/bin/python tools/gen_doc_tables.py           # rewrite every table between its markers
    .venv/bin/python tools/gen_doc_tables.py --check   # exit 1 if a doc's table is stale (writes nothing)

Each table sits between ``<!-- NAME:start -->`` and ``<!-- NAME:end -->`` in its page; the rest of the page
is hand-written. ``params-table`` and ``modes-table`` in docs/mavlink.md come from protocol/params.py and
protocol/modes.py, ``frames-table`` in docs/protocol.md from protocol/vsbot.dbc.
tests/contract/test_doc_tables.py runs the check.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from protocol.dbc import load_database  # noqa: E402
from protocol.modes import MODES  # noqa: E402
from protocol.params import PARAMS, ParamSpec  # noqa: E402


def _param_row(spec: ParamSpec) -> str:
    kind = "integer" if spec.integer else "float"
    return (
        f"| `{spec.name}` | {spec.default:g} | {spec.minimum:g} … {spec.maximum:g} | {spec.unit or '–'} | {kind} "
        f"| {', '.join(spec.vehicles)} | {spec.description} |"
    )


def params_table() -> str:
    """Every parameter in force (retired ones are not listed), in table order: the MAVLink param_index."""
    head = ["| name | default | range | unit | values | vehicles | what |", "|---|---|---|---|---|---|---|"]
    return "\n".join(head + [_param_row(spec) for spec in PARAMS if not spec.retired])


def frames_table() -> str:
    """Every frame of the DBC by identifier: sender, DLC, schedule, vehicles and signals (E2E ones left out)."""
    head = ["| id | frame | sender | DLC | schedule | vehicles | signals |", "|---|---|---|---|---|---|---|"]
    rows = []
    for message in sorted(load_database().messages, key=lambda m: m.frame_id):
        attributes = {name: attribute.value for name, attribute in message.dbc.attributes.items()}
        per_tick = attributes.get("VsbotSchedule", 0) == 0
        schedule = "per tick" if per_tick else f"{message.cycle_time} ms"
        vehicles = ", ".join(attributes.get("VsbotVehicles", "").split()) or "–"
        signals = ", ".join(s.name for s in message.signals if not s.name.startswith("E2E_"))
        name = f"`{message.name}`" + (" (retired)" if attributes.get("VsbotRetired") else "")
        rows.append(
            f"| 0x{message.frame_id:03X} | {name} | {', '.join(message.senders)} | {message.length} | {schedule} "
            f"| {vehicles} | {signals} |"
        )
    return "\n".join(head + rows)


def modes_table() -> str:
    """Every mode in force: its HEARTBEAT custom_mode (PX4's layout), vehicles, what it does, arming."""
    head = ["| mode | custom_mode | vehicles | what the robot does | arming | selectable |", "|---" * 6 + "|"]
    rows = [
        f"| {m.name} | 0x{m.custom_mode:08X} | {', '.join(m.vehicles)} | {m.description} "
        f"| {'yes' if m.allows_arming else 'no'}{' (needs a mission)' if m.requires_mission else ''} "
        f"| {'yes' if m.user_selectable else 'no'} |"
        for m in MODES
        if not m.retired
    ]
    return "\n".join(head + rows)


TABLES: dict[str, tuple[Path, Callable[[], str]]] = {
    "params-table": (REPO / "docs" / "mavlink.md", params_table),
    "modes-table": (REPO / "docs" / "mavlink.md", modes_table),
    "frames-table": (REPO / "docs" / "protocol.md", frames_table),
}


def render(doc: str, name: str, table: str) -> str:
    """``doc`` with the text between ``name``'s markers replaced by ``table``."""
    start, end = f"<!-- {name}:start -->", f"<!-- {name}:end -->"
    before, sep, rest = doc.partition(start)
    if not sep or end not in rest:
        raise SystemExit(f"markers {start} ... {end} not found")
    _, _, after = rest.partition(end)
    return f"{before}{start}\n{table}\n{end}{after}"


def stale() -> list[Path]:
    """The pages whose generated tables differ from what the sources give now."""
    return [path for name, (path, make) in TABLES.items() if path.read_text() != render(path.read_text(), name, make())]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if a doc is stale; write nothing")
    args = parser.parse_args(argv)
    if args.check:
        for path in stale():
            sys.stderr.write(f"{path.relative_to(REPO)} is stale: run tools/gen_doc_tables.py\n")
        return 1 if stale() else 0
    for name, (path, make) in TABLES.items():
        path.write_text(render(path.read_text(), name, make()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
