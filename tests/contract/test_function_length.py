"""No function of vsbot/ or groundstation/ is longer than MAX_LINES (the project's standard: ~80 lines).

A long function mixes several things a reader must hold at once; ArduPilot's one class per mode and PX4's
free functions are the examples. This covers the bench's shell and the ground station, whose functions
were split to meet it; the firmware and the plants (firmware/, plant_sim/: the stepper's traverse sequencer
among them) are moved and split in their own work and join this test when they meet the bound. Generated
modules (``*_generated.py``) are not counted.
"""

from __future__ import annotations

import ast
from pathlib import Path

from tests.conftest import REPO_ROOT

MAX_LINES = 80
COVERED = ("vsbot", "groundstation")


def _long_functions(root: Path) -> list[str]:
    found = []
    for path in sorted(root.rglob("*.py")):
        if path.stem.endswith("_generated"):
            continue
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = node.end_lineno - node.lineno + 1
                if lines > MAX_LINES:
                    found.append(f"{path.relative_to(REPO_ROOT)}:{node.lineno} {node.name}: {lines} lines")
    return found


def test_no_function_is_longer_than_the_standard() -> None:
    long = [entry for package in COVERED for entry in _long_functions(REPO_ROOT / package)]
    assert not long, f"functions over {MAX_LINES} lines:\n" + "\n".join(long)


def test_the_check_sees_a_long_function(tmp_path: Path, monkeypatch) -> None:
    body = "\n".join(f"    x{i} = {i}" for i in range(MAX_LINES))
    (tmp_path / "long.py").write_text(f"def long():\n{body}\n")
    monkeypatch.setattr("tests.contract.test_function_length.REPO_ROOT", tmp_path)
    assert _long_functions(tmp_path) == [f"long.py:1 long: {MAX_LINES + 1} lines"]
