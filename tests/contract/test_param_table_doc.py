"""docs/mavlink.md's parameter table is the one tools/gen_param_table.py generates from protocol/params.py."""

from __future__ import annotations

import importlib.util

from protocol.params import PARAMS
from tests.conftest import REPO_ROOT


def _tool():
    spec = importlib.util.spec_from_file_location("gen_param_table", REPO_ROOT / "tools" / "gen_param_table.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_doc_holds_the_generated_table() -> None:
    tool = _tool()
    doc = (REPO_ROOT / "docs" / "mavlink.md").read_text()
    assert doc == tool.render(doc), "docs/mavlink.md is stale: run .venv/bin/python tools/gen_param_table.py"


def test_every_parameter_in_force_has_a_row() -> None:
    rows = _tool().table()
    for spec in PARAMS:
        assert (f"| `{spec.name}` |" in rows) != spec.retired
