"""Golden outputs: what calib computes today on fixed inputs, recorded in tests/data/golden/, so that a change meant
to keep behaviour (a refactor, a moved module) is shown to keep it.

- the paper's Tables 3 and 5 through `calib steepest` / `calib ccd --optimize` (no engine): steepest.csv and
  ccd_model.json, every number to 1e-9 relative;
- a loop on the synthetic simulator of tests/test_loop_fakes.py (a moisture effect over three conditions): the chosen
  effect, the re-calibrated parameters and the errors before and after;
- the tiny straw (campaigns/tiny.toml, packing 1, its implicit shear dashpots) on the real engine: F_max and the
  displacement at F_max to 1e-9 relative, the bonds broken exactly, the cut complete. The engine is built with
  -march=native, but its 8-, 4- and 1-wide paths do the same IEEE operations (tests/test_bond_simd.py), so every
  CPU gives the same bits; a brittle cut would amplify any last-bit difference (one in 1/|d| moves the bonds broken
  from 418 to 600).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from typer.testing import CliRunner

from calib import loop
from calib.cli import app
from calib.data import PAPER_DIR
from calib.model.simulate import build_job
from calib.run import run_jobs
from calib.stages.run import load_with_overrides
from tests.test_loop_fakes import fake_f_max, fake_simulator, make_specimens

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "golden"


def same(a: Any, b: Any, where: str = "") -> list[str]:
    """Differences between two JSON values: numbers to 1e-9 relative, everything else exactly."""
    if isinstance(a, dict) and isinstance(b, dict):
        keys = sorted(set(a) | set(b))
        return [d for k in keys for d in (same(a.get(k), b.get(k), f"{where}.{k}") if k in a and k in b
                                          else [f"{where}.{k}: only on one side"])]
    if isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            return [f"{where}: length {len(a)} != {len(b)}"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in same(x, y, f"{where}[{i}]")]
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return [] if a == pytest.approx(b, rel=1e-9, abs=1e-12) else [f"{where}: {a!r} != {b!r}"]
    return [] if a == b else [f"{where}: {a!r} != {b!r}"]


def test_same_tells_numbers_and_keys_apart():
    assert same({"a": [1.0, {"b": "x"}]}, {"a": [1.0 + 1e-12, {"b": "x"}]}) == []
    assert same({"a": 1.0}, {"a": 1.0 + 1e-6}) and same({"a": 1}, {"b": 1}) and same([1], [1, 2])


def test_papers_tables_through_steepest_and_ccd(tmp_path):
    for args in (["steepest", "--results", str(PAPER_DIR / "table3_steepest.csv"), "--target", "199"],
                 ["ccd", "--results", str(PAPER_DIR / "table5_ccd.csv"), "--optimize", "--target", "199"]):
        res = CliRunner().invoke(app, [*args, "--out", str(tmp_path)])
        assert res.exit_code == 0, res.output
    got = json.loads((tmp_path / "ccd" / "ccd_model.json").read_text())
    assert same(got, json.loads((GOLDEN / "ccd_model.json").read_text())) == []
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "steepest" / "steepest.csv"),
                                  pd.read_csv(GOLDEN / "steepest.csv"), rtol=1e-9)


def loop_summary(out: Path) -> dict[str, Any]:
    j = json.loads((out / "loop" / "loop.json").read_text())
    return {"chosen": j["chosen"], "parameters": j["parameters"], "error_before": j["error_before"]["rmse"],
            "error_after": j["error_after"]["rmse"], "cv_after": j["error_after"]["cv"]["rmse"]}


def run_moisture_loop(tmp_path: Path) -> dict[str, Any]:
    camp, cfg = loop.load(ROOT / "campaigns" / "loop_tiny.toml")
    model = dict(camp.model.params)
    truth = lambda c: 1.1 * fake_f_max({**model, **c, "moisture_strength_slope": -0.07}, 7, noise=0)  # noqa: E731
    conds = [{"diameter_mm": 6.0, "moisture_pct": m} for m in (10.0, 17.0, 30.0)]
    d = make_specimens(tmp_path / "measured", conds, truth)
    loop.run_loop(camp, d, tmp_path / "out", cfg, simulate=fake_simulator(model))
    return loop_summary(tmp_path / "out")


def test_loop_on_the_synthetic_simulator(tmp_path):
    got = run_moisture_loop(tmp_path)
    assert got["chosen"] == "moisture"
    assert same(got, json.loads((GOLDEN / "loop_moisture.json").read_text())) == []


@pytest.mark.engine
def test_tiny_straw_on_the_engine(tmp_path):
    rep = run_jobs([build_job(load_with_overrides(ROOT / "campaigns" / "tiny.toml", None))], tmp_path / "store",
                   n_jobs=1, quiet=True)
    s = rep.summaries[0]
    gold = json.loads((GOLDEN / "tiny_run.json").read_text())
    assert s["cut_complete"] is gold["cut_complete"] is True
    assert s["f_max_N"] == pytest.approx(gold["f_max_N"], rel=1e-9)
    assert s["displacement_at_f_max_mm"] == pytest.approx(gold["displacement_at_f_max_mm"], rel=1e-9)
    assert s["bonds_broken"] == gold["bonds_broken"]
