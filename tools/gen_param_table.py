"""Writes the parameter table of docs/mavlink.md from protocol/params.py, the table's one source.

    .venv/bin/python tools/gen_param_table.py           # rewrite the table between its markers
    .venv/bin/python tools/gen_param_table.py --check   # exit 1 if the doc's table is stale (writes nothing)

The table sits between ``<!-- params-table:start -->`` and ``<!-- params-table:end -->``; the rest of the page
is hand-written. tests/contract/test_param_table_doc.py runs the check.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from protocol.params import PARAMS, ParamSpec  # noqa: E402

DOC = REPO / "docs" / "mavlink.md"
START, END = "<!-- params-table:start -->", "<!-- params-table:end -->"


def _row(spec: ParamSpec) -> str:
    kind = "integer" if spec.integer else "float"
    vehicles = ", ".join(spec.vehicles)
    return (
        f"| `{spec.name}` | {spec.default:g} | {spec.minimum:g} … {spec.maximum:g} | {spec.unit or '–'} | {kind} "
        f"| {vehicles} | {spec.description} |"
    )


def table() -> str:
    """The markdown table of every parameter in force (retired ones are not listed), in table order."""
    head = ["| name | default | range | unit | values | vehicles | what |", "|---|---|---|---|---|---|---|"]
    return "\n".join(head + [_row(spec) for spec in PARAMS if not spec.retired])


def render(doc: str) -> str:
    """``doc`` with the text between the markers replaced by the current table."""
    before, sep, rest = doc.partition(START)
    if not sep or END not in rest:
        raise SystemExit(f"{DOC}: markers {START} ... {END} not found")
    _, _, after = rest.partition(END)
    return f"{before}{START}\n{table()}\n{END}{after}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the doc is stale; write nothing")
    args = parser.parse_args(argv)
    current = DOC.read_text()
    wanted = render(current)
    if args.check:
        if current != wanted:
            sys.stderr.write(f"{DOC.relative_to(REPO)} is stale: run tools/gen_param_table.py\n")
            return 1
        return 0
    DOC.write_text(wanted)
    return 0


if __name__ == "__main__":
    sys.exit(main())
