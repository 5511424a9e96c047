"""print is banned outside CLI code (ruff T20): the core returns events, the shell logs them."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

from tests.conftest import REPO_ROOT


def _ruff(path: Path, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "ruff", "check", "--no-cache", str(path)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=cwd,
    )


def test_ruff_flags_print_in_core_code_but_not_in_the_cli(tmp_path: Path) -> None:
    # A scratch project with the repository's ruff configuration: per-file ignores resolve against it.
    shutil.copy(REPO_ROOT / "pyproject.toml", tmp_path / "pyproject.toml")
    for package in ("protocol", "vsbot"):
        (tmp_path / package).mkdir()
        (tmp_path / package / "__init__.py").write_text("")
    (tmp_path / "protocol" / "codec.py").write_text('"""Scratch."""\n\nprint("debugging on the bus")\n')
    (tmp_path / "vsbot" / "cli.py").write_text('"""Scratch."""\n\nprint("a user-facing line")\n')
    core = _ruff(tmp_path / "protocol", tmp_path)
    assert core.returncode != 0
    assert "T201" in core.stdout
    cli = _ruff(tmp_path / "vsbot", tmp_path)
    assert cli.returncode == 0, cli.stdout


def test_ruff_is_clean_on_the_repository() -> None:
    result = _ruff(REPO_ROOT, REPO_ROOT)
    assert result.returncode == 0, result.stdout
