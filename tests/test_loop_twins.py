"""The loop on lab-like twins (real engine, tiny straw of campaigns/loop_tiny.toml): every specimen its own packing.

A lab-like twin is made the way a lab makes data: each specimen is its own straw (its own packing seed, never one of
the seeds calib simulates with), its caliper diameter jitters around the nominal 6 mm (sd 0.02 mm, read to 0.01 mm),
and its whole curve carries a lognormal 3 % instrument scatter on top of the packing-to-packing scatter (the pooled
specimen cv came out 17-28 %, the tiny straw's F_max being skewed); bench/twins.py makes them.
The engine makes the data with an effect calib is not told about; calib gets the specimen files and the model
without the effect, adds packings on demand (a budget of 3 per condition), and must:
- moisture (moisture_strength_slope -0.06 /% at 10 / 17 / 30 %): choose moisture;
- rate (rate_exponent 0.2 at 6 / 60 / 600 mm/min, the blade_speed_mm_min column): choose rate;
- rind (strength x 6 in a shell of the measured rind_thickness_mm, 0.6 / 1.2 / 2.4 mm): choose rind;
- internode (strength x 1.6 / 1.25 / 1.0 / 0.8 at internodes 1-4, a covariate no library effect follows): say the
  residual is structured along internode and no library effect explains it, and fit the empirical effect;
- scatter only: choose none and state what it could have detected (or, if a covariate test comes out significant
  by chance, why nothing was chosen);
and, where it chooses, the error of the confirmation runs must fall below the error before, and the 95 % interval of
the chosen strength must hold the planted one.

The twins cut that model with the cheap dashpots of docs/data/bench_run_tiny (`CHEAP`: bond dashpots integrated
exactly, no ball-facet shear dashpot, beta_s 0.25): 4-5 x fewer steps per run, at an F_max a few per cent from the
explicit dashpots'; truth and model share the scheme. On the rate twin the rate signature at its moderate strength is
measured on 3 paired packings (p 0.032; on one packing p 0.85), the strength runs use the same packings, and the
re-calibration (rate_exponent 0.19, 95 % CI 0.11 .. 0.29; pb_ten +51 %) confirms at +21 / +1 / +1 % (RMSE 0.187 ->
0.023 N). CHEAP sets every dashpot key, so the twins stay those of docs/data/loop_twins whatever loop_tiny's own
scheme.

Engine cost: 18-24 truth runs and 50-90 loop runs per twin (the signatures and sensitivities on paired packings):
make test's five twins about 10 min on 2 cores. Set CALIB_LOOP_TEST_STORE to keep the runs between sessions.
"""
from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path
from typing import Any, Mapping

import pytest

from calib import loop
from bench.twins import lab_twin

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "campaigns" / "loop_tiny.toml"
BUDGET = 3  # packings on demand per condition
# docs/data/bench_run_tiny "cheap" (on loop_tiny's implicit scheme: every key of it set)
CHEAP = {"pb_dashpot": "exact", "implicit_sweeps": 0, "contact_dashpot": "explicit", "facet_shear_damping": 0.0,
         "beta_s": 0.25}
pytestmark = [pytest.mark.engine, pytest.mark.slow]

# name: (covariate column, its values, the spec values of each condition's truth, specimen seed base)
TWINS: dict[str, tuple[str, tuple[float, ...], Any, int]] = {
    "moisture": ("moisture_pct", (10.0, 17.0, 30.0),
                 lambda x: {"moisture_pct": x, "moisture_strength_slope": -0.06}, 100),
    "rate": ("blade_speed_mm_min", (6.0, 60.0, 600.0), lambda x: {"loading_rate_mm_min": x, "rate_exponent": 0.2},
             200),
    "rind": ("rind_thickness_mm", (0.6, 1.2, 2.4), lambda x: {"rind_thickness_mm": x, "rind_strength_mul": 6.0},
             500),
    "internode": ("internode", (1.0, 2.0, 3.0, 4.0),
                  lambda x: {"pb_strength_mul": {1.0: 1.6, 2.0: 1.25, 3.0: 1.0, 4.0: 0.8}[x]}, 300),
    "none": ("moisture_pct", (10.0, 17.0, 30.0), lambda x: {"moisture_pct": x}, 400),
}


@pytest.fixture(scope="module")
def twin(tmp_path_factory):
    """twin(name) -> (LoopResult, loop.json, truth runs), each twin made and looped once per session."""
    from calib.run.execution import Execution, default_store

    store = Path(os.environ.get("CALIB_LOOP_TEST_STORE") or default_store())
    camp, cfg = loop.load(SPEC)
    cheap = dataclasses.replace(camp, model=camp.model.with_values(CHEAP))
    cfg = dataclasses.replace(cfg, packing_budget=None, max_packings=len(cfg.seeds) + BUDGET)
    done: dict[str, tuple[Any, Mapping[str, Any], int]] = {}

    def get(name: str):
        if name not in done:
            tmp = tmp_path_factory.mktemp(f"twin_{name}")
            data, n_truth = lab_twin(cheap, name, tmp, store, TWINS[name])
            res = loop.run_loop(cheap, data, tmp / "out", cfg, execution=Execution(jobs=2, store=store, quiet=True))
            done[name] = (res, json.loads((tmp / "out" / "loop" / "loop.json").read_text()), n_truth)
        return done[name]

    return get


def _confirmed_error_falls(j: Mapping[str, Any]) -> None:
    before, confirmed = j["error_before"], j["error_after"]["simulated"]
    assert confirmed["rmse"] < 0.6 * before["rmse"]
    after = [abs(c["relative_error"]) for c in confirmed["per_condition"] if c["relative_error"] is not None]
    assert len(after) == len(confirmed["per_condition"]), "a confirmation run failed"
    assert max(after) < max(abs(c["relative_error"]) for c in before["per_condition"])


def _packings_added(j: Mapping[str, Any], n_conditions: int) -> None:
    pk = j["packings"]
    assert pk["runs"] > 0 and pk["runs"] <= BUDGET * n_conditions
    assert pk["stopped"] in ("met", "max_packings")


def _interval_holds(j: Mapping[str, Any], truth: float) -> None:
    lo, hi = j["strength_ci95"]
    assert lo <= truth <= hi, f"95 % interval {lo:.4g} .. {hi:.4g} misses the planted {truth:g}"


def test_lab_twin_moisture_is_found(twin):
    _, j, _ = twin("moisture")
    assert j["structured"] is True and j["chosen"] == "moisture"
    assert -0.2 <= j["parameters"]["after"]["moisture_strength_slope"] < 0
    _interval_holds(j, -0.06)
    _packings_added(j, 3)
    _confirmed_error_falls(j)
    st = " ".join(j["statements"])
    assert "diameter_mm" in st and "not tested" in st  # caliper jitter below the resolution


def test_lab_twin_rate_follows_the_test_speed(twin):
    _, j, _ = twin("rate")
    assert j["structured"] is True and j["chosen"] == "rate"
    assert 0 < j["parameters"]["after"]["rate_exponent"] <= 0.3
    _interval_holds(j, 0.2)
    assert "is the loading rate loading_rate_mm_min" in " ".join(j["statements"])
    _confirmed_error_falls(j)


def test_lab_twin_rind_is_found_from_the_measured_thickness(twin):
    _, j, _ = twin("rind")
    assert j["structured"] is True and j["chosen"] == "rind"
    assert 1 < j["parameters"]["after"]["rind_strength_mul"] <= 20
    _interval_holds(j, 6.0)
    assert "rind_thickness_mm" not in j["parameters"]["effect"]["on_values"]  # the shell is the measured one
    _confirmed_error_falls(j)


def test_lab_twin_unrepresentable_effect_is_fitted_empirically(twin):
    _, j, _ = twin("internode")
    assert j["structured"] is True
    t = next(t for t in j["covariate_tests"] if t["feature"] == "f_max_N" and t["covariate"] == "internode")
    assert t["p_holm"] < 0.05 and t["slope"] < 0  # later internodes weaker than simulated
    assert j["chosen_kind"] == "empirical" and j["chosen"] == "empirical"
    assert all(m["verdict"] and not m["verdict"].startswith("the best") for m in j["comparison"]["models"]
               if m["kind"] == "physical")  # every library effect set aside, with why
    assert any("structured along internode and no library effect explains it" in s for s in j["statements"])
    _confirmed_error_falls(j)


def test_lab_twin_scatter_only_selects_none(twin):
    """No effect is added. A covariate test may come out significant by chance (alpha of null data sets); then the
    statements must say why nothing was chosen."""
    _, j, _ = twin("none")
    assert j["chosen"] is None and j["chosen_kind"] is None and j["error_after"] is None
    st = " ".join(j["statements"])
    if j["structured"]:
        assert "no effect is needed" in st or "no candidate explains" in st
    else:
        assert j["comparison"] is None and j["power"] and "would be missed" in st
