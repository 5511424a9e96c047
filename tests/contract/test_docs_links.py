"""The README and docs/ link only to what the repository holds, and every link and anchor resolves."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.conftest import REPO_ROOT

PAGES = [REPO_ROOT / "README.md", *sorted((REPO_ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
HEADING = re.compile(r"^#+ (.+)$", re.M)
OUTSIDE = re.compile(r"DESIGN\.md|\.\./shared|checklist §")


def slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def anchors(page: Path) -> set[str]:
    text = re.sub(r"```.*?```", "", page.read_text(), flags=re.S)
    return {slug(h) for h in HEADING.findall(text)}


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_link_resolves(page: Path) -> None:
    for target in LINK.findall(page.read_text()):
        if re.match(r"[a-z]+:", target):
            continue
        path, _, anchor = target.partition("#")
        linked = (page.parent / path).resolve() if path else page
        assert linked.exists(), f"{page.name}: {target} does not exist"
        assert linked.is_relative_to(REPO_ROOT), f"{page.name}: {target} is outside the repository"
        if anchor and linked.suffix == ".md":
            assert anchor in anchors(linked), f"{page.name}: no heading for #{anchor} in {linked.name}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_no_reference_to_documents_outside_the_repository(page: Path) -> None:
    assert not OUTSIDE.findall(page.read_text()), f"{page.name} cites a document the repository does not hold"


def test_the_readme_stays_short() -> None:
    lines = (REPO_ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 200
    first_screen = "\n".join(lines[:60])
    assert "<!-- run-command -->" in first_screen and "<!-- test-command -->" in first_screen


def test_code_cites_no_document_outside_the_repository() -> None:
    packages = ("firmware", "plant_sim", "protocol", "groundstation", "vsbot", "tools", "tests")
    sources = [path for package in packages for path in (REPO_ROOT / package).rglob("*.py")]
    here = Path(__file__).resolve()
    cited = [f"{p.relative_to(REPO_ROOT)}" for p in sources if p.resolve() != here and OUTSIDE.search(p.read_text())]
    assert not cited, f"cite the docs/ page instead: {cited}"
