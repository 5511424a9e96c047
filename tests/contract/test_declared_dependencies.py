"""Every third-party import of the packages is declared in pyproject.toml's [project].dependencies.

``pip install -e .`` installs only those: a module that imports anything else (``rich`` was brought in by the
test extras alone, and ``vsbot gcs watch`` failed after a plain install) breaks for a user and not in the
suite. The check reads each module's imports (ast, lazy ones inside functions too), maps each top-level name
to its distribution (importlib.metadata.packages_distributions: ``can`` -> python-can, ``zenoh`` ->
eclipse-zenoh, ``rerun`` -> rerun-sdk) and looks it up; and it imports every module, so none of them fails
to import.
"""

from __future__ import annotations

import ast
import importlib.metadata
import re
import subprocess
import sys
import tomllib
from pathlib import Path

from tests.conftest import REPO_ROOT

PACKAGES = ("vsbot", "firmware", "plant_sim", "groundstation", "protocol")
FIRST_PARTY = {*PACKAGES, "tests"}


def _normalized(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()  # PEP 503


def _declared() -> set[str]:
    project = tomllib.loads((REPO_ROOT / "pyproject.toml").read_text())["project"]
    return {_normalized(re.match(r"[A-Za-z0-9._-]+", spec).group()) for spec in project["dependencies"]}


def _sources() -> list[Path]:
    return sorted(path for package in PACKAGES for path in (REPO_ROOT / package).rglob("*.py"))


def _third_party_imports(path: Path) -> set[str]:
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return {name for name in names if name not in sys.stdlib_module_names and name not in FIRST_PARTY}


def test_every_third_party_import_is_a_declared_dependency() -> None:
    declared = _declared()
    distributions = importlib.metadata.packages_distributions()
    undeclared = []
    for path in _sources():
        for name in sorted(_third_party_imports(path)):
            owners = {_normalized(dist) for dist in distributions.get(name, [])}
            if not owners & declared:
                owner = ", ".join(sorted(owners)) or "no installed distribution"
                undeclared.append(f"{path.relative_to(REPO_ROOT)}: import {name} ({owner})")
    assert not undeclared, "not in [project].dependencies:\n" + "\n".join(undeclared)


def test_the_check_maps_import_names_to_their_distributions() -> None:
    distributions = importlib.metadata.packages_distributions()
    for name, dist in (("can", "python-can"), ("zenoh", "eclipse-zenoh"), ("rerun", "rerun-sdk"), ("rich", "rich")):
        assert dist in {_normalized(d) for d in distributions[name]}, name
        assert dist in _declared(), dist


def test_every_module_of_the_packages_imports() -> None:
    modules = [
        ".".join(path.relative_to(REPO_ROOT).with_suffix("").parts).removesuffix(".__init__")
        for path in _sources()
        if path.name != "__main__.py"  # runs the command line
    ]
    code = "import importlib, sys\nfor name in sys.argv[1:]:\n    importlib.import_module(name)\n"
    result = subprocess.run(
        [sys.executable, "-c", code, *modules], cwd=REPO_ROOT, capture_output=True, text=True, timeout=120
    )
    assert result.returncode == 0, result.stderr
