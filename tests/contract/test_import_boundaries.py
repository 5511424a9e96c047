"""docs/architecture.md: firmware, plant and ground station never import each other; protocol imports none of them.

The contracts live in pyproject.toml ([tool.importlinter]); this test runs import-linter on them, and
proves the check bites by linting a scratch copy of the layout with one forbidden import added.
"""

from __future__ import annotations

import pkgutil
import re
import shutil
import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import firmware
from tests.conftest import REPO_ROOT

PACKAGES = ("firmware", "plant_sim", "groundstation", "protocol", "vsbot")


def _lint_imports(cwd: Path) -> subprocess.CompletedProcess:
    # lint-imports reads [tool.importlinter] from pyproject.toml in cwd and imports packages from sys.path.
    code = "import sys; from importlinter.cli import lint_imports_command; sys.exit(lint_imports_command())"
    return subprocess.run(
        [sys.executable, "-c", code],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": str(cwd), "PATH": "/usr/bin:/bin"},
    )


def test_import_contracts_hold() -> None:
    result = _lint_imports(REPO_ROOT)
    assert result.returncode == 0, result.stdout + result.stderr
    contracts = _contracts()
    assert f"{len(contracts)} kept, 0 broken" in result.stdout


def _contracts() -> list[dict]:
    return tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]["contracts"]


def _copy_layout(tmp_path: Path) -> None:
    for package in PACKAGES:
        shutil.copytree(REPO_ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO_ROOT / "pyproject.toml", tmp_path / "pyproject.toml")


def test_import_contracts_catch_a_firmware_importing_the_plant(tmp_path: Path) -> None:
    _copy_layout(tmp_path)
    (tmp_path / "firmware" / "cheat.py").write_text(
        textwrap.dedent(
            """
            import plant_sim  # reads the plant's ground truth: exactly what docs/architecture.md forbids
            """
        )
    )
    result = _lint_imports(tmp_path)
    assert result.returncode != 0
    assert "firmware.cheat -> plant_sim" in result.stdout


CORES = ("firmware.common.core", "firmware.wmr.core", "firmware.stepper.core")


def test_the_core_contract_names_every_shell_module() -> None:
    """A new shell module cannot slip past the core contract: every firmware module outside core/ is listed."""
    (contract,) = [c for c in _contracts() if c.get("source_modules") == list(CORES)]
    modules = {m.name for m in pkgutil.walk_packages(firmware.__path__, "firmware.") if not m.ispkg}
    shell = {m for m in modules if not m.startswith(CORES)}
    listed = {m for m in contract["forbidden_modules"] if m.startswith("firmware.")}
    assert {m for m in shell if not any(m == f or m.startswith(f + ".") for f in listed)} == set()
    assert {f for f in listed if not any(m == f or m.startswith(f + ".") for m in shell)} == set()


def test_import_contracts_catch_a_core_importing_the_shell_or_a_clock(tmp_path: Path) -> None:
    _copy_layout(tmp_path)
    (tmp_path / "firmware" / "wmr" / "core" / "cheat.py").write_text("import time\nfrom firmware.wmr import node\n")
    result = _lint_imports(tmp_path)
    assert result.returncode != 0
    assert re.search(r"firmware\.wmr\.core\.cheat -> firmware\.wmr\.node", result.stdout), result.stdout
    assert "firmware.wmr.core.cheat -> time" in result.stdout


def _scratch_copy(tmp_path: Path) -> None:
    for package in PACKAGES:
        shutil.copytree(REPO_ROOT / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy(REPO_ROOT / "pyproject.toml", tmp_path / "pyproject.toml")


def test_import_contracts_catch_a_command_importing_another(tmp_path: Path) -> None:
    _scratch_copy(tmp_path)
    stepper = tmp_path / "vsbot" / "commands" / "stepper.py"
    stepper.write_text(stepper.read_text() + "\nfrom vsbot.commands import wmr  # the circle that was\n")
    result = _lint_imports(tmp_path)
    assert result.returncode != 0
    assert "vsbot.commands.stepper -> vsbot.commands.wmr" in result.stdout


def test_import_contracts_catch_the_library_importing_a_command(tmp_path: Path) -> None:
    _scratch_copy(tmp_path)
    launch = tmp_path / "vsbot" / "launch.py"
    launch.write_text(launch.read_text() + "\nfrom vsbot.commands import wmr  # a layer climbed back up\n")
    result = _lint_imports(tmp_path)
    assert result.returncode != 0
    assert "vsbot.launch -> vsbot.commands.wmr" in result.stdout
