"""The docs are reference: README.md and docs/*.md say what calib does and the command that reproduces a result, with no
dates or old commits; each measured result lives beside its data (docs/data/<bench>/README.md), linked from them."""
from __future__ import annotations

import glob
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md")])
DATED = re.compile(r"(19|20)[0-9]{2}-[01][0-9]-[0-3][0-9]")
OLD_COMMIT = re.compile(r"git show [0-9a-f]{7}")
DATA_LINK = re.compile(r"docs/data/[A-Za-z0-9_./*-]+")
BEING_REWRITTEN: set[str] = set()  # a page named here is xfail while it is rewritten


def dated_lines(text: str) -> list[str]:
    return [f"{n}: {line.strip()}" for n, line in enumerate(text.splitlines(), 1)
            if DATED.search(line) or OLD_COMMIT.search(line)]


@pytest.mark.parametrize("page", [
    pytest.param(p, marks=pytest.mark.xfail(reason="being rewritten", strict=False)) if p.name in BEING_REWRITTEN
    else p for p in PAGES], ids=lambda p: p.name)
def test_page_has_no_dates_or_old_commits(page):
    assert dated_lines(page.read_text()) == []


def test_the_check_sees_dates_and_old_commits():
    text = "Run on 2026-12-22 here.\nas it was then (`git show b93539c:campaigns/x.toml`)\nsee 2026-13-40 and 1.2e-3\n"
    assert [ln.split(":")[0] for ln in dated_lines(text)] == ["1", "2"]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.name)
def test_every_data_link_exists(page):
    links = {m.rstrip(".,;:)") for m in DATA_LINK.findall(page.read_text())}
    assert sorted(p for p in links if not glob.glob(str(ROOT / p))) == []


def test_every_data_readme_is_linked_from_a_page():
    text = "\n".join(p.read_text() for p in PAGES)
    readmes = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "docs" / "data").rglob("README.md"))
    assert readmes and [r for r in readmes if r not in text] == []
