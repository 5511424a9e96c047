"""No function of the firmware, the plants, the protocol or the ground station is longer than ~80 lines.

A longer one does several things: split it (one function a phase or a mode, as the stepper's traverse and
supervisor are, or one a part, as the MJCF builders). Generated code is exempt.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("firmware", "plant_sim", "protocol", "groundstation")
MAX_LINES = 80  # def line to last line, docstring and comments included


def test_no_function_is_longer_than_the_limit() -> None:
    long = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            if "generated" in path.name:
                continue
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_LINES:
                        long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name}: {lines} lines")
    assert long == []
