"""The docs' generated tables (parameters, CAN frames) are what tools/gen_doc_tables.py makes of their sources."""

from __future__ import annotations

import importlib.util

from protocol.dbc import load_database
from protocol.params import PARAMS
from tests.conftest import REPO_ROOT


def _tool():
    spec = importlib.util.spec_from_file_location("gen_doc_tables", REPO_ROOT / "tools" / "gen_doc_tables.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_docs_hold_the_generated_tables() -> None:
    assert _tool().stale() == [], "a generated table is stale: run .venv/bin/python tools/gen_doc_tables.py"


def test_every_parameter_in_force_has_a_row() -> None:
    rows = _tool().params_table()
    for spec in PARAMS:
        assert (f"| `{spec.name}` |" in rows) != spec.retired


def test_every_frame_of_the_dbc_has_a_row() -> None:
    rows = _tool().frames_table()
    for message in load_database().messages:
        assert f"| 0x{message.frame_id:03X} | `{message.name}`" in rows


def test_every_mode_in_force_has_a_row() -> None:
    from protocol.modes import MODES

    rows = _tool().modes_table()
    for mode in MODES:
        assert (f"| {mode.name} | 0x{mode.custom_mode:08X} |" in rows) != mode.retired
