"""The loop on the real engine (tiny straw, campaigns/loop_tiny.toml): data with an undeclared effect, and without.

"Measured" data are made with the engine: the tiny model carrying the moisture effect (moisture_strength_slope =
-0.06 per %, i.e. bonds x1.5 stronger at 10 % and x0.46 at 30 % moisture than at 17.2 %), one straw packing
(seed 7, not a seed calib simulates with) per condition, cut at moisture 10/17/30 %; four specimens per condition
whose curves are that run's curve x a lognormal 5 % specimen-to-specimen scatter (calib.model.seeds.rng). calib gets
only those files and the model WITHOUT the effect; it must select moisture, and the error must fall. The same
with no effect (scatter only): calib must select none.

Moisture is the effect whose signature is strongest and most distinct here: the straw's packing does not depend
on moisture, so without the moisture effect every condition is the same simulation, and rind, rate and
anisotropy change all conditions alike (absorbed by re-calibrating pb_ten).

Engine cost: 6 "truth" runs + 9 baseline (3 conditions x 3 seeds) + 3 sensitivity + 12 signatures (4 candidates)
+ <= 6 strengths + 3 confirmations <= 39 tiny runs; the no-effect loop reuses the baseline runs (cached by content).
Set CALIB_LOOP_TEST_STORE to keep the runs between sessions.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from calib import loop
from calib.loop.measured import write_specimens
from calib.model import seeds
from bench.twins import contact_curve

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "campaigns" / "loop_tiny.toml"
MOISTURE = (10.0, 17.0, 30.0)
TRUTH_SLOPE = -0.06
TRUTH_SEED = 7
N_SPECIMENS = 4
SCATTER = 0.05
MAX_RUNS = 66  # truth 6 + the loop (60 when measured: the sensitivity and the contenders' signatures on 3 paired packings)
pytestmark = [pytest.mark.engine, pytest.mark.slow, pytest.mark.long]  # make test-all; the loop on the engine is in
# make test through the lab-like twins (tests/test_loop_twins.py), its outputs on a fake simulator (tests/test_loop_units.py)


def _specimens(folder: Path, table: pd.DataFrame, stream: str) -> Path:
    """Four specimens per condition: the truth run's curve (from first contact) x lognormal scatter."""
    g = seeds.rng(TRUTH_SEED, stream)
    rows, curves = [], {}
    for ci, (_, r) in enumerate(table.iterrows()):
        ft = contact_curve(Path(r["run_dir"]))
        for j in range(N_SPECIMENS):
            sid = f"m{int(r['moisture_pct'])}-{j + 1}"
            rows.append({"specimen": sid, "diameter_mm": 6.0, "moisture_pct": float(r["moisture_pct"]),
                         "blade_speed_mm_min": 60.0, "variety": "tiny"})
            curves[sid] = ft.assign(force_N=ft["force_N"] * float(np.exp(SCATTER * g.standard_normal())))
    return write_specimens(folder, pd.DataFrame(rows), curves)


@pytest.fixture(scope="module")
def loops(tmp_path_factory):
    from calib.run.execution import Execution, default_store
    from calib.stages.workflow import simulate_rows

    tmp = tmp_path_factory.mktemp("loop_engine")
    store = Path(os.environ.get("CALIB_LOOP_TEST_STORE") or default_store())
    camp, cfg = loop.load(SPEC)
    truth = pd.DataFrame([{"case": case, "moisture_pct": m, "moisture_strength_slope": slope, "seed": TRUTH_SEED}
                          for case, slope in (("effect", TRUTH_SLOPE), ("none", 0.0)) for m in MOISTURE])
    runs = simulate_rows(camp, truth, "truth", tmp / "truth", {}, Execution(jobs=2, store=store, quiet=True))
    assert (runs["status"] != "failed").all(), runs["reason"].tolist()
    data = {case: _specimens(tmp / f"measured_{case}", runs[runs["case"] == case], f"scatter-{case}")
            for case in ("effect", "none")}
    out = {}
    for case in ("effect", "none"):
        res = loop.run_loop(camp, data[case], tmp / f"out_{case}", cfg,
                            execution=Execution(jobs=2, store=store, quiet=True))
        out[case] = (res, json.loads((tmp / f"out_{case}" / "loop" / "loop.json").read_text()), tmp / f"out_{case}")
    out["truth_runs"] = len(truth)
    return out


def test_engine_budget(loops):
    effect_runs = sum(loops["effect"][1]["runs"].values())
    none_new = sum(v for k, v in loops["none"][1]["runs"].items() if k != "baseline")  # baseline is reused
    assert loops["truth_runs"] + effect_runs + none_new <= MAX_RUNS


def test_undeclared_moisture_effect_is_found(loops):
    res, j, out = loops["effect"]
    assert j["structured"] is True
    moist = next(t for t in j["covariate_tests"] if t["feature"] == "f_max_N" and t["covariate"] == "moisture_pct")
    assert moist["p_holm"] < 0.05 and moist["slope"] < 0  # wetter straw measured weaker than simulated
    models = {m["name"]: m for m in j["comparison"]["models"]}
    effects = {n for n, m in models.items() if m["kind"] in ("physical", "empirical")}
    assert effects == {"rind", "rate", "moisture", "anisotropy", "size", "empirical"}
    idle = {n for n, m in models.items() if "no effect at these conditions" in (m["note"] or "")}
    assert idle == {"rate", "size"}  # every condition at the model's loading rate and diameter: not simulated
    assert all(models[n]["weight"] is None for n in idle)
    assert models["moisture"]["p_holm"] < 0.05 and models["moisture"]["verdict"].startswith("the best supported")
    assert all(models[n]["verdict"] and not models[n]["verdict"].startswith("the best")
               for n in effects - {"moisture"})  # each set aside, with why
    assert j["chosen"] == "moisture" and j["comparison"]["best"] == "moisture"
    # moisture carries the weight among the library's effects, its interval holds the truth
    assert models["moisture"]["weight"] > max(m["weight"] for k, m in models.items()
                                              if k not in ("moisture", "empirical") and m["weight"] is not None)
    lo, hi = j["strength_ci95"]
    assert lo <= -0.06 <= hi
    slope = j["parameters"]["after"]["moisture_strength_slope"]
    assert -0.2 <= slope < 0  # inside the declared range, on the weakening side


def test_error_falls_and_is_cross_validated(loops):
    _, j, _ = loops["effect"]
    before, after = j["error_before"], j["error_after"]
    assert after["rmse"] < 0.5 * before["rmse"]
    assert after["cv"]["rmse"] < before["cv"]["rmse"]
    assert after["simulated"]["rmse"] < 0.5 * before["rmse"]  # the confirmation runs, not only the interpolant
    assert max(abs(c["relative_error"]) for c in after["simulated"]["per_condition"]) < \
        max(abs(c["relative_error"]) for c in before["per_condition"])


def test_no_effect_selects_none(loops):
    res, j, out = loops["none"]
    assert j["structured"] is False
    assert j["chosen"] is None and j["comparison"] is None and j["error_after"] is None
    assert "signature" not in j["runs"]
    assert any("not significantly structured" in s for s in j["statements"])


def test_outputs_and_statements(loops):
    res, j, out = loops["effect"]
    d = out / "loop"
    for name in ("loop.json", "manifest.json", "residuals.png", "parity.png", "weights.png", "residuals.csv",
                 "specimens.csv", "candidates.csv", "models.csv", "recalibration.csv"):
        assert (d / name).exists(), name
    man = json.loads((d / "manifest.json").read_text())
    assert man["stage"] == "loop" and man["chosen"] == "moisture" and man["summary_lines"]
    st = " ".join(j["statements"])
    assert "diameter_mm: one value (6.0): not tested" in st and "variety: one value (tiny): not tested" in st
    assert "blade_speed_mm_min (60 mm/min, the test) is the loading rate loading_rate_mm_min" in st  # not speed_m_s
    feats = {t["feature"] for t in j["covariate_tests"]}
    assert {"f_max_N", "stiffness_N_mm", "energy_mJ", "displacement_at_f_max_mm"} <= feats
