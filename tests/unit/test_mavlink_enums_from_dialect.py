"""MAVLink enum values come from pymavlink's dialect, never typed by hand.

A module-level name that is a dialect enum's (``MAV_FRAME_GLOBAL``; also ``SEVERITY_INFO`` for
``MAV_SEVERITY_INFO``, ``FTP_OPCODE_NAK`` for ``MAV_FTP_OPCODE_NAK``) may not be bound to an integer
literal in the project's code: a typed copy can drift from the dialect, and a reader cannot tell it is a
MAVLink value. Values the dialect lacks (pymavlink 2.4.50 has no MAV_PARAM_ERROR) are not such names.
"""

from __future__ import annotations

import ast
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega, common

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("firmware", "plant_sim", "protocol", "groundstation", "vsbot", "tools")


def _key(name: str) -> str:
    """A name as compared: without underscores and the MAV prefix (FTP_ERR_FILE_NOT_FOUND is
    MAV_FTP_ERR_FILENOTFOUND)."""
    key = name.replace("_", "")
    return key.removeprefix("MAV")


DIALECT_NAMES = {
    _key(name)
    for dialect in (common, ardupilotmega)
    for name, value in vars(dialect).items()
    if name.isupper() and type(value) is int and not name.startswith("MAVLINK_MSG_ID")
}


def _typed_enums(path: Path) -> list[str]:
    found = []
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if not isinstance(node, ast.Assign):
            continue
        targets = node.targets[0].elts if isinstance(node.targets[0], ast.Tuple) else node.targets
        values = node.value.elts if isinstance(node.value, ast.Tuple) else [node.value]
        for target, value in zip(targets, values, strict=False):
            literal = isinstance(value, ast.Constant) and type(value.value) is int
            name = target.id.lstrip("_") if isinstance(target, ast.Name) else ""
            if literal and name and _key(name) in DIALECT_NAMES:
                found.append(f"{path.relative_to(ROOT)}:{node.lineno} {name} = {value.value}")
    return found


def test_no_module_types_a_dialect_enum_value_by_hand() -> None:
    files = [p for package in PACKAGES for p in sorted((ROOT / package).rglob("*.py"))]
    assert files
    assert [hit for path in files for hit in _typed_enums(path)] == []
