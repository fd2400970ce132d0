"""Power on demand (calib.loop.power) on lab-like twins without the engine: every specimen its own packing (the fake's
per-seed scatter is independent noise per packing seed, tests/test_loop_fakes.py), never one packing scaled by noise.

(1) a moderate moisture effect that three packings per condition miss: the loop adds packings until
    se_sim <= 0.5 se_meas and then finds it; (2) a null twin: the stated minimum detectable residual has power 0.8
    by an independent Monte-Carlo of the loop's own structure test, and by the noncentral t; (3) the run budget.
"""
from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from calib import loop
from calib.errors import SpecError
from calib.loop import power as pw, residuals as rs
from tests.test_loop_fakes import fake_simulator, make_lab_specimens

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "campaigns" / "loop_tiny.toml"
NOISE = 0.10  # packing-to-packing scatter of the fake, in the simulation and in every specimen
MOISTURE = (10.0, 15.0, 20.0, 25.0, 30.0)


@pytest.fixture(scope="module")
def tiny():
    camp, cfg = loop.load(SPEC)
    return camp, dataclasses.replace(cfg, packing_budget=None), dict(camp.model.params)


def _loop(tmp_path, tiny, data, calls=None, **cfg_changes):
    camp, cfg, model = tiny
    cfg = dataclasses.replace(cfg, **cfg_changes)
    out = tmp_path / "out"
    res = loop.run_loop(camp, data, out, cfg, simulate=fake_simulator(model, noise=NOISE, calls=calls))
    return res, json.loads((out / "loop" / "loop.json").read_text())


def _pooled_cv(mean, sd, n):
    ok = n >= 2
    return math.sqrt(np.sum((n[ok] - 1) * (sd[ok] / mean[ok]) ** 2) / np.sum(n[ok] - 1))


def _ratio(j):
    """se_sim / se_meas per condition, recomputed from residuals.csv's raw columns (pooled relative scatters)."""
    r = pd.DataFrame(j["residuals"])
    cv_m = _pooled_cv(r["measured_mean"].to_numpy(), r["measured_sd"].to_numpy(), r["measured_n"].to_numpy())
    cv_s = _pooled_cv(r["simulated_mean"].to_numpy(), r["simulated_sd"].to_numpy(), r["simulated_n"].to_numpy())
    se_m = cv_m * r["measured_mean"] / np.sqrt(r["measured_n"])
    se_s = cv_s * r["simulated_mean"] / np.sqrt(r["simulated_n"])
    need = r["measured_n"] * (cv_s * r["simulated_mean"] / (0.5 * cv_m * r["measured_mean"])) ** 2
    return (se_s / se_m).to_numpy(), np.ceil(need).to_numpy(), r["simulated_n"].to_numpy()


@pytest.fixture(scope="module")
def effect_twin(tmp_path_factory, tiny):
    """Five moisture conditions, 3 specimens each, each its own packing; strength x exp(-0.008 (m - 17.2))."""
    _, _, model = tiny
    d = tmp_path_factory.mktemp("effect")
    conds = [{"diameter_mm": 6.0, "moisture_pct": m} for m in MOISTURE]
    return make_lab_specimens(d / "measured", conds, lambda c: {**model, **c, "moisture_strength_slope": -0.008},
                              n=3, noise=NOISE)


# ------------------------------------------------------------------ (1) packings until the ratio holds
def test_fixed_seed_list_misses_the_effect(tmp_path, tiny, effect_twin):
    _, j = _loop(tmp_path, tiny, effect_twin, packing_budget=0)
    moist = next(t for t in j["covariate_tests"] if t["covariate"] == "moisture_pct")
    assert not j["structured"] and moist["p_holm"] > 0.05 and j["chosen"] is None
    assert "packings" not in j["runs"] and j["packings"]["stopped"] == "budget"
    ratio, _, m = _ratio(j)
    assert list(m) == [3] * 5 and ratio.min() > 1.0  # se_sim well above half of se_meas
    assert "budget is spent" in j["packings"]["statement"]


def test_packings_are_added_until_se_sim_is_half_se_meas_and_the_effect_is_found(tmp_path, tiny, effect_twin):
    calls = []
    res, j = _loop(tmp_path, tiny, effect_twin, calls=calls)
    ratio, need, m = _ratio(j)
    assert j["packings"]["stopped"] == "met" and np.all(ratio <= 0.5) and np.all(m <= 16)
    assert np.all(m >= need) and np.all(m < 2 * need)  # enough, and at most one doubling past what is needed
    assert list(m) == [8, 9, 11, 13, 11]
    assert j["runs"]["packings"] == int(np.sum(m - 3)) == j["packings"]["runs"]
    batches = [n for s, n in calls if s.startswith("packings/")]
    assert len(batches) == j["packings"]["batches"] == 3 and sum(batches) == j["runs"]["packings"]
    assert batches[0] == 15  # every condition in one batch, each at most doubled (3 -> 6)
    per = pd.DataFrame(j["packings"]["per_condition"])
    assert per["packings"].tolist() == list(m) and per["ratio"].to_numpy() == pytest.approx(ratio)
    moist = next(t for t in j["covariate_tests"] if t["covariate"] == "moisture_pct")
    assert j["structured"] and moist["p_holm"] < 0.05 and moist["slope"] < 0
    assert j["chosen"] == "moisture" and j["power"] is None  # structured: no power statement
    assert any(s.startswith("- packings:") for s in res.summary_lines())


# ------------------------------------------------------------------ (3) the budget
def test_the_budget_stops_the_packings_and_is_stated(tmp_path, tiny, effect_twin):
    calls = []
    _, j = _loop(tmp_path, tiny, effect_twin, calls=calls, packing_budget=7)
    assert j["runs"]["packings"] == 7 and [n for s, n in calls if s.startswith("packings/")] == [7]
    assert j["packings"]["stopped"] == "budget" and j["packings"]["budget"] == 7
    assert any("the packing budget is spent (budget 7 run(s))" in s for s in j["statements"])
    per = pd.DataFrame(j["packings"]["per_condition"])
    assert per["packings"].sum() == 15 + 7 and per["packings"].max() <= 6
    assert per["ratio"].max() > 0.5  # the ratio is not met, and calib says so rather than pretending


def test_next_batch_rule():
    se_m = np.array([1.0, 1.0, 1.0])
    se_s = np.array([1.0, 0.75, 0.4])  # se_sim / se_meas 1, 0.75 and 0.4: the last is <= 0.5, met
    m = np.array([3, 3, 3])
    assert list(pw.packings_target(se_m, se_s, m, 0.5, 16)) == [12, 7, 3]  # ceil(3 (ratio / 0.5)^2)
    assert list(pw.next_batch(se_m, se_s, m, m, 0.5, 16, None)) == [3, 3, 0]  # at most doubling
    assert list(pw.next_batch(se_m, se_s, m, m, 0.5, 5, None)) == [2, 2, 0]  # max_packings
    # a short budget goes to the largest projected ratio: 1 sqrt(3/4) = 0.87 and 1 sqrt(3/5) = 0.77 stay above 0.75
    assert list(pw.next_batch(se_m, se_s, m, m, 0.5, 16, 3)) == [3, 0, 0]
    assert list(pw.next_batch(se_m, se_s, m, m, 0.5, 16, 4)) == [3, 1, 0]  # the first is at its doubling
    assert list(pw.next_batch([math.nan] * 3, se_s, m, m, 0.5, 16, None)) == [0, 0, 0]  # se_meas unknown


# ------------------------------------------------------------------ (2) a null twin: what could have been found
@pytest.fixture(scope="module")
def null_loop(tmp_path_factory, tiny):
    """Six conditions (moisture 10/20/30 x internode 1/3), 3 specimens each, each its own packing; no effect."""
    camp, cfg, model = tiny
    d = tmp_path_factory.mktemp("null")
    conds = [{"diameter_mm": 6.0, "moisture_pct": m, "internode": float(k)} for k in (1, 3) for m in (10.0, 20.0, 30.0)]
    data = make_lab_specimens(d / "measured", conds, lambda c: {**model, "moisture_pct": c["moisture_pct"]},
                              n=3, noise=NOISE, first_packing=300_000)
    res = loop.run_loop(camp, data, d / "out", cfg, simulate=fake_simulator(model, noise=NOISE))
    return res, json.loads((d / "out" / "loop" / "loop.json").read_text()), d / "out"


@pytest.fixture
def no_gc(monkeypatch):
    """statsmodels' multipletests (the loop's Holm step) runs gc.collect() on every call: 0.1 s in a test process."""
    import gc

    monkeypatch.setattr(gc, "collect", lambda *a: 0)


def _mc_power(res, pattern, delta, reps, seed, n=None):
    """Monte-Carlo power of the loop's own structure test (estimated scatters, Satterthwaite, Holm over the tested
    covariates) with a residual delta x pattern planted in the measured means; specimens and packings drawn with
    the scatters the loop estimated, around the levels it found."""
    r = res.residuals["f_max_N"]
    kinds = dict(res.measured.kinds)
    g = np.random.default_rng(seed)
    n = r.measured_n.astype(int) if n is None else np.full(len(r.measured), n)
    m = r.simulated_n.astype(int)
    hits = 0
    for _ in range(reps):
        y = [r.measured[i] * (1 + r.noise.cv_m * g.standard_normal(n[i])) + delta * pattern[i] for i in range(len(n))]
        s = [r.simulated[i] * (1 + r.noise.cv_s * g.standard_normal(m[i])) for i in range(len(m))]
        ym, ysd = np.array([a.mean() for a in y]), np.array([a.std(ddof=1) for a in y])
        sm, ssd = np.array([a.mean() for a in s]), np.array([a.std(ddof=1) for a in s])
        nm = rs.noise_model(ym, ysd, n.astype(float), sm, ssd, m.astype(float))
        sample = dataclasses.replace(r, measured=ym, measured_sd=ysd, measured_n=n.astype(float), simulated=sm,
                                     simulated_sd=ssd, noise=nm)
        t = rs.covariate_tests(sample, kinds, 0.05)
        hits += next(x for x in t.tests if x.covariate == "moisture_pct").significant
    return hits / reps


def test_null_twin_states_what_it_could_have_detected(null_loop):
    res, j, out = null_loop
    assert not j["structured"] and j["chosen"] is None and j["packings"]["stopped"] == "met"
    p = j["power"]
    assert p["power"] == 0.8 and p["tested_covariates"] == 2 and p["given_source"] == "the largest condition miss"
    rows = {t["test"]: t for t in p["tests"]}
    assert set(rows) == {"moisture_pct (OLS slope)", "internode (OLS slope)", "one condition (t test)"}
    moist = rows["moisture_pct (OLS slope)"]
    assert moist["alpha"] == pytest.approx(0.025) and moist["df"] == pytest.approx(res.residuals["f_max_N"].noise.df)
    assert moist["slope"] == pytest.approx(moist["detectable"] / 20.0)
    assert moist["detectable_relative"] == pytest.approx(moist["detectable"] / p["mean_measured"])
    assert 0.03 < moist["detectable_relative"] < 0.3
    r = res.residuals["f_max_N"]
    assert p["given"] == pytest.approx(np.max(np.abs(r.r)))
    st = " ".join(j["statements"])
    assert "residual trend along moisture_pct (change across 10..30) smaller than" in st
    assert any(s.startswith("- power: a residual trend along moisture_pct") for s in res.summary_lines())
    assert (out / "loop" / "power.csv").exists() and (out / "loop" / "packings.csv").exists()
    man = json.loads((out / "loop" / "manifest.json").read_text())
    assert man["power"]["tests"] == p["tests"]


def test_minimum_detectable_trend_has_power_080_by_monte_carlo(null_loop, no_gc):
    res, j, _ = null_loop
    moist = next(t for t in j["power"]["tests"] if t["test"].startswith("moisture_pct"))
    x = res.residuals["f_max_N"].covariates["moisture_pct"].to_numpy(float)
    pattern = (x - x.mean()) / (x.max() - x.min())
    power = _mc_power(res, pattern, moist["detectable"], 800, 1)
    assert power == pytest.approx(0.8, abs=0.05)  # binomial se 0.014
    assert _mc_power(res, pattern, 0.5 * moist["detectable"], 300, 2) < 0.5  # half of it is mostly missed


def test_specimens_needed_detect_the_given_residual_by_monte_carlo(null_loop, no_gc):
    res, j, _ = null_loop
    moist = next(t for t in j["power"]["tests"] if t["test"].startswith("moisture_pct"))
    n = moist["specimens_needed"]
    assert n is not None and n > 3 and moist["power_at_given"] < 0.8
    x = res.residuals["f_max_N"].covariates["moisture_pct"].to_numpy(float)
    pattern = (x - x.mean()) / (x.max() - x.min())
    assert _mc_power(res, pattern, j["power"]["given"], 300, 3, n=n) >= 0.74


def test_minimum_detectable_condition_miss_by_the_noncentral_t(null_loop):
    res, j, _ = null_loop
    row = next(t for t in j["power"]["tests"] if t["test"] == "one condition (t test)")
    nu, L = res.residuals["f_max_N"].noise.df, 6
    se = math.sqrt(np.max(res.residuals["f_max_N"].noise.v))
    tc = stats.t.ppf(1 - 0.05 / (2 * L), nu)
    d = row["detectable"] / se
    assert stats.nct.sf(tc, nu, d) + stats.nct.cdf(-tc, nu, d) == pytest.approx(0.8, abs=1e-6)
    assert row["alpha"] == pytest.approx(0.05 / L)


# ------------------------------------------------------------------ configuration
@pytest.mark.parametrize("data, match", [
    ({"power_ratio": 0}, r"\[loop\]\.power_ratio must be > 0"),
    ({"max_packings": 1}, r"\[loop\]\.max_packings must be at least 2"),
    ({"seeds": [1, 2, 3], "max_packings": 2}, r"max_packings = 2 is below the 3 \[loop\]\.seeds; give at least 3"),
    ({"packing_budget": -1}, r"\[loop\]\.packing_budget must be a whole number >= 0"),
    ({"power": 1.5}, r"\[loop\]\.power must be between alpha"),
    ({"detect_residual": -0.1}, r"\[loop\]\.detect_residual must be > 0"),
])
def test_power_config_errors(data, match):
    with pytest.raises(SpecError, match=match):
        loop.LoopConfig.from_mapping(data)


def test_power_config_defaults_and_campaign():
    cfg = loop.LoopConfig.from_mapping({})
    assert (cfg.power_ratio, cfg.max_packings, cfg.packing_budget, cfg.power) == (0.5, 16, None, 0.8)
    _, tiny = loop.load(SPEC)
    assert tiny.packing_budget == 0  # the engine test's campaign keeps its cost: no packings added
