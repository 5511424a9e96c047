"""The README's test command is exactly what CI runs, so a newcomer and CI run the same thing."""

from __future__ import annotations

import re

from tests.conftest import REPO_ROOT

MARKER = re.compile(r"<!-- (run|test)-command -->\s*```(?:sh|bash|console)?\n(.+?)\n```", re.S)


def readme_commands() -> dict[str, str]:
    text = (REPO_ROOT / "README.md").read_text()
    commands = {kind: body.strip() for kind, body in MARKER.findall(text)}
    assert set(commands) == {"run", "test"}, "README must mark its run and test commands"
    for kind, command in commands.items():
        assert "\n" not in command, f"the README's {kind} command must be one line"
    return commands


def ci_command() -> str:
    lines = [
        line.strip()
        for line in (REPO_ROOT / ".ci" / "run").read_text().splitlines()
        if line.strip() and not line.lstrip().startswith("#")
    ]
    commands = [line for line in lines if not line.startswith(("set ", "cd ", "export "))]
    assert len(commands) == 1, f".ci/run should run exactly one command, found {commands}"
    return commands[0]


def test_ci_runs_exactly_the_readme_test_command() -> None:
    assert ci_command() == readme_commands()["test"]


def test_test_command_runs_ruff_and_pytest() -> None:
    command = readme_commands()["test"]
    assert "ruff check" in command
    assert "pytest" in command
    # ruff before pytest, joined by &&: a lint failure fails the run, and pytest's exit 5 (no tests) fails it too.
    assert command.index("ruff check") < command.index("pytest")
    assert "||" not in command and ";" not in command
