"""The repository stands alone: no test, README, Makefile, campaign or doc names a path outside it, and the paper's
tables it needs ship with the package (calib/data/paper)."""
import subprocess
import sys
from pathlib import Path

import pytest

from calib.data import PAPER_DIR, paper_table, paper_tables
from calib.errors import InputError

ROOT = Path(__file__).resolve().parents[1]
# built by concatenation so that this file does not match itself
OUTSIDE = ["shared" + "/paper", ".." + "/shared", "/work" + "/"]
SCOPES = ("tests/", "docs/", "campaigns/", "calib/", "bench/", "scripts/", "blades/")
TOP = ("README.md", "Makefile", "pyproject.toml")


def repo_files() -> list[str]:
    """Tracked files plus new, not ignored ones (the working tree: changes not yet committed count too)."""
    res = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=ROOT,
                         capture_output=True, text=True)
    if res.returncode != 0:
        pytest.skip(f"not a git checkout: {res.stderr.strip()}")
    return [f for f in res.stdout.splitlines() if (f in TOP or f.startswith(SCOPES)) and (ROOT / f).is_file()]


def test_no_file_names_a_path_outside_the_repository():
    files = repo_files()
    assert "README.md" in files and any(f.startswith("campaigns/") for f in files)
    hits = []
    for f in files:
        try:
            text = (ROOT / f).read_text(encoding="utf-8")
        except UnicodeDecodeError:  # binary (png, stl): no paths in there
            continue
        for n, line in enumerate(text.splitlines(), 1):
            if any(pat in line for pat in OUTSIDE):
                hits.append(f"{f}:{n}: {line.strip()[:120]}")
    assert not hits, "paths outside the repository:\n" + "\n".join(hits)


def test_paper_tables_ship_with_the_package():
    assert paper_tables() == ["table1_parameters.csv", "table3_steepest.csv", "table5_ccd.csv",
                              "table8_verification.csv"]
    assert paper_table("table5_ccd") == PAPER_DIR / "table5_ccd.csv"
    assert ROOT in PAPER_DIR.parents  # the editable install: inside this checkout
    with pytest.raises(InputError, match="table9"):
        paper_table("table9")
    pyproject = (ROOT / "pyproject.toml").read_text()
    assert '"calib.data" = ["paper/*.csv"]' in pyproject  # installed as package data, not only in the checkout


def test_python_m_calib_data_prints_the_path(tmp_path):
    res = subprocess.run([sys.executable, "-m", "calib.data", "table3_steepest.csv"], capture_output=True,
                         text=True, cwd=tmp_path)
    assert res.returncode == 0 and Path(res.stdout.strip()) == PAPER_DIR / "table3_steepest.csv"
    res = subprocess.run([sys.executable, "-m", "calib.data", "nope"], capture_output=True, text=True, cwd=tmp_path)
    assert res.returncode == 2 and "nope" in res.stderr and "Traceback" not in res.stderr


def test_campaign_paths_resolve_inside_the_repository(tmp_path, monkeypatch):
    """The campaigns' measured tables resolve relative to the campaign file, from any working folder."""
    from calib import loop
    from calib.model import campaign

    monkeypatch.chdir(tmp_path)
    camp, cfg = loop.load(ROOT / "campaigns" / "loop_paper.toml")
    p = camp.resolve(cfg.measured_path)
    assert p.is_file() and p.resolve() == (PAPER_DIR / "table8_verification.csv").resolve(), p
    z = campaign.load(ROOT / "campaigns" / "zheng2021_campaign.toml")
    v = z.resolve(z.stage("verify")["measured"])
    assert v.is_file() and v.resolve() == (PAPER_DIR / "table8_verification.csv").resolve()
