"""calib.loop without the engine: measured-data ingest, residual tests, attribution and re-calibration on a synthetic
`simulate` (tests/test_loop_fakes.py), every branch: effect found, not structured, absorbed by re-calibration, no
candidate explains, ambiguous, bad inputs; and the `loop` command in-process."""
from __future__ import annotations

import dataclasses
import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import typer
from scipy import stats
from typer.testing import CliRunner

from calib import loop
from calib.data import paper_table
from calib.errors import InputError, SpecError, StatsError
from calib.loop import attribution as att, measured as ms, recalibrate as rc, residuals as rs
from tests.test_loop_fakes import fake_f_max, fake_simulator, make_lab_specimens, make_specimens, triangle

ROOT = Path(__file__).resolve().parents[1]
SPEC = ROOT / "campaigns" / "loop_tiny.toml"
DATA = ROOT / "tests" / "data"


@pytest.fixture(scope="module")
def tiny():
    camp, cfg = loop.load(SPEC)
    return camp, cfg, dict(camp.model.params)


def _moist(m):
    return {"diameter_mm": 6.0, "moisture_pct": m}


# ------------------------------------------------------------------ 1. measured data
def test_curve_features_of_a_triangle():
    c = triangle(2.0, x_peak=1.0, n=101)
    f = ms.curve_features(c["displacement_mm"], c["force_N"])
    assert f.f_max_N == pytest.approx(2.0)
    assert f.displacement_at_f_max_mm == pytest.approx(1.0)
    assert f.stiffness_N_mm == pytest.approx(2.0, rel=1e-6)
    assert f.energy_mJ == pytest.approx(0.5 * 2.0 * 1.5, rel=1e-3)  # triangle area


def test_curve_without_peak_is_an_error_or_excluded(tmp_path):
    x = np.linspace(0, 1, 20)
    with pytest.raises(ms.NoPeakError, match="no peak"):
        ms.curve_features(x, 3 * x)
    make_specimens(tmp_path, [_moist(10.0), _moist(30.0)], lambda c: 1.0, n=3)
    pd.DataFrame({"displacement_mm": x, "force_N": 3 * x}).to_csv(tmp_path / "c0s1.csv", index=False)
    with pytest.raises(ms.NoPeakError, match=r"c0s1\.csv.*no peak.*on_no_peak"):
        ms.read_specimens(tmp_path)
    m = ms.read_specimens(tmp_path, ms.MeasuredConfig(on_no_peak="exclude"))
    assert len(m.specimens) == 5 and any("c0s1 excluded" in s for s in m.statements)


def test_bad_cell_names_file_and_line(tmp_path):
    make_specimens(tmp_path, [_moist(10.0)], lambda c: 1.0, n=2)
    p = tmp_path / "c0s0.csv"
    lines = p.read_text().splitlines()
    lines[5] = "0.1,abc"
    p.write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"c0s0\.csv: line 6: force_N value 'abc' is not a finite number"):
        ms.read_specimens(tmp_path)


@pytest.mark.parametrize("edit, match", [
    (lambda d: (d / "specimens.csv").write_text("id,diameter_mm\na,6\n"), "no 'specimen' column"),
    (lambda d: (d / "c0s1.csv").unlink(), r"line 3: specimen 'c0s1': curve file .* not found"),
    (lambda d: (d / "specimens.csv").write_text("specimen,diameter_mm,moisture_pct\nc0s0,6,10\nc0s0,6,10\n"),
     "line 3: specimen 'c0s0' appears twice"),
    (lambda d: (d / "specimens.csv").write_text("specimen,diameter_mm,moisture_pct\nc0s0,6,\nc0s1,6,10\n"),
     "line 2: moisture_pct is empty"),
    (lambda d: (d / "c0s0.csv").write_text("x,f\n0,0\n1,1\n2,0\n"), "missing column.*displacement_mm"),
    (lambda d: (d / "c0s0.csv").write_text("displacement_mm,force_N\n0,0\n2,1\n1,0\n3,0\n"),
     "line 4: displacement 1 mm is below"),
    (lambda d: shutil.rmtree(d), "measured data not found"),
])
def test_bad_specimen_folders(tmp_path, edit, match):
    d = tmp_path / "m"
    make_specimens(d, [_moist(10.0)], lambda c: 1.0, n=2)
    edit(d)
    with pytest.raises(InputError, match=match):
        ms.load_measured(d)


def test_conditions_mean_sd_and_t_interval(tmp_path):
    make_specimens(tmp_path, [_moist(10.0), _moist(30.0)], lambda c: 2.0 if c["moisture_pct"] < 20 else 1.0, n=5)
    m = ms.load_measured(tmp_path)
    assert m.kind == "specimens" and len(m.conditions) == 2 and list(m.conditions["n"]) == [5, 5]
    sp = m.specimens[m.specimens["moisture_pct"] == 10.0]["f_max_N"].to_numpy()
    row = m.conditions.iloc[0]
    assert row["f_max_N_mean"] == pytest.approx(sp.mean())
    assert row["f_max_N_sd"] == pytest.approx(sp.std(ddof=1))
    h = stats.t.ppf(0.975, 4) * sp.std(ddof=1) / math.sqrt(5)
    assert (row["f_max_N_ci_low"], row["f_max_N_ci_high"]) == pytest.approx((sp.mean() - h, sp.mean() + h))
    assert m.kinds == {"diameter_mm": "numeric", "moisture_pct": "numeric"}
    assert set(ms.FEATURES) <= {c[:-5] for c in m.conditions.columns if c.endswith("_mean")}


def test_condition_column_groups_specimens_and_single_specimens_are_stated(tmp_path):
    make_specimens(tmp_path, [{"diameter_mm": d} for d in (5.9, 6.1, 6.0)], lambda c: 1.0, n=1)
    m = ms.load_measured(tmp_path)
    assert len(m.conditions) == 3 and any("single specimen" in s for s in m.statements)
    sp = pd.read_csv(tmp_path / "specimens.csv")
    sp["condition"] = "d6"
    sp.to_csv(tmp_path / "specimens.csv", index=False)
    m = ms.load_measured(tmp_path)
    assert len(m.conditions) == 1 and m.conditions["diameter_mm"].iloc[0] == pytest.approx(6.0)
    assert any("varies within conditions" in s for s in m.statements)


def test_summary_table_like_the_papers_table8():
    m = ms.load_measured(DATA / "table8_measured.csv", ms.MeasuredConfig(n_col="n"))
    assert m.kind == "summary" and m.features == ("f_max_N",)
    assert list(m.conditions["f_max_N_mean"]) == [151, 199, 241]
    assert list(m.conditions["condition"]) == ["diameter_mm=13", "diameter_mm=15", "diameter_mm=17"]
    assert any("gives no sd" in s for s in m.statements) and any("does not give n" in s for s in m.statements)
    p = ms.load_measured(paper_table("table8_verification.csv"),
                         ms.MeasuredConfig(mean_col="f_max_experiment_N", covariates=("diameter_mm",)))
    assert list(p.conditions["f_max_N_mean"]) == [151, 199, 241]


def test_summary_table_errors(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("diameter_mm,f_max_N,sd\n13,151,x\n")
    with pytest.raises(InputError, match="line 2: sd value 'x' is not a number"):
        ms.read_summary(p, ms.MeasuredConfig(sd_col="sd"))
    p.write_text("diameter_mm,force\n13,151\n")
    with pytest.raises(InputError, match="no 'f_max_N' column"):
        ms.read_summary(p)
    p.write_text("diameter_mm,f_max_N,n\n13,151,2.5\n")
    with pytest.raises(InputError, match="line 2: n must be a positive whole number"):
        ms.read_summary(p, ms.MeasuredConfig(n_col="n"))


# ------------------------------------------------------------------ 2. residual statistics
def _res(r_meas, sim, v_meas_sd=0.05, n=4, covs=None):
    k = len(r_meas)
    covs = covs if covs is not None else pd.DataFrame({"x": np.arange(k, dtype=float)})
    nm = rs.noise_model(np.asarray(r_meas, float), np.full(k, v_meas_sd), np.full(k, n), np.asarray(sim, float),
                        np.full(k, 0.03), np.full(k, 3.0))
    return rs.Residuals("f_max_N", tuple(f"c{i}" for i in range(k)), covs, np.asarray(r_meas, float),
                        np.full(k, v_meas_sd), np.full(k, n), np.asarray(sim, float), np.full(k, 0.03),
                        np.full(k, 3.0), nm)


def test_wald_test_reduces_to_the_known_variance_slope_test():
    x = np.array([0.0, 1.0, 2.0, 3.0])
    r = np.array([0.1, 0.3, 0.2, 0.6])
    v = np.full(4, 0.01)
    F, q, p, beta = rs.wald_test(r, np.column_stack([np.ones(4), x]), v, math.inf)
    b = np.polyfit(x, r, 1)[0]
    se = math.sqrt(0.01 / np.sum((x - x.mean()) ** 2))
    assert beta[1] == pytest.approx(b) and F == pytest.approx((b / se) ** 2)
    assert p == pytest.approx(stats.chi2.sf((b / se) ** 2, 1))


def test_covariate_tests_numeric_categorical_one_value_and_holm():
    covs = pd.DataFrame({"moisture_pct": [10.0, 10.0, 30.0, 30.0], "variety": ["A", "B", "A", "B"],
                         "diameter_mm": [6.0] * 4})
    res = _res([1.0, 1.5, 1.0, 1.5], [1.0] * 4, covs=covs)
    t = rs.covariate_tests(res, {"moisture_pct": "numeric", "variety": "categorical", "diameter_mm": "numeric"})
    by = {x.covariate: x for x in t.tests}
    assert by["variety"].method == "one-way ANOVA" and by["variety"].significant
    assert not by["moisture_pct"].significant and by["diameter_mm"].note.startswith("one value")
    assert math.isnan(by["diameter_mm"].p_value)
    raw = [by["moisture_pct"].p_value, by["variety"].p_value]
    from statsmodels.stats.multitest import multipletests

    assert [by["moisture_pct"].p_holm, by["variety"].p_holm] == pytest.approx(multipletests(raw, method="holm")[1])
    assert t.structured and len(t.to_frame()) == 3


def test_noise_model_pools_relative_scatter_and_satterthwaite():
    nm = rs.noise_model(np.array([1.0, 2.0]), np.array([0.1, 0.2]), np.array([5, 5]), np.array([1.0, 2.0]),
                        np.array([0.05, 0.1]), np.array([3, 3]))
    assert nm.cv_m == pytest.approx(0.1) and nm.cv_s == pytest.approx(0.05)
    assert nm.vm == pytest.approx([0.01 / 5, 0.04 / 5]) and nm.vs == pytest.approx([0.0025 / 3, 0.01 / 3])
    sm, ss = nm.vm.sum(), nm.vs.sum()
    assert nm.df == pytest.approx((sm + ss) ** 2 / (sm ** 2 / 8 + ss ** 2 / 4))


def test_no_noise_falls_back_to_ols_and_says_so():
    covs = pd.DataFrame({"d": [13.0, 15.0, 17.0]})
    nm = rs.NoiseModel(np.zeros(3), np.zeros(3), 0, 0, math.nan, math.nan)
    res = rs.Residuals("f_max_N", ("a", "b", "c"), covs, np.array([151.0, 199, 241]), np.full(3, np.nan),
                       np.full(3, np.nan), np.array([146.0, 184, 219]), np.full(3, np.nan), np.ones(3), nm)
    t = rs.covariate_test(res, "d", "numeric")
    assert "own scatter" in t.note and t.df2 == 1


# ------------------------------------------------------------------ 3. attribution (pure)
def _plans(model):
    return {c.name: c for c in att.candidates(model)}


def test_candidate_plans_and_moderate_values(tiny):
    _, _, model = tiny
    p = _plans(model)
    assert set(p) == {"rind", "rate", "moisture", "anisotropy", "size"}  # the empirical effect is no candidate
    assert p["moisture"].moderate == pytest.approx(-0.05) and p["moisture"].domain == (-0.2, 0.0)
    assert p["rind"].strength == "rind_strength_mul" and p["rind"].on_values == {"rind_thickness_mm": 1.125}
    assert p["rate"].moderate == pytest.approx(0.075) and p["anisotropy"].moderate == pytest.approx(3.25)
    # reference parameters sit at the model's condition, so the calibrated condition is unchanged
    assert p["moisture"].on_values == {"moisture_ref_pct": 17.2} and p["rate"].on_values == {"rate_ref_mm_min": 60.0}
    assert p["size"].on_values == {"size_ref_mm": 6.0} and p["size"].moderate == pytest.approx(0.5)
    assert p["size"].two_sided and not p["moisture"].two_sided and p["size"].domain == (-2.0, 2.0)
    # the fractional rind instead of the thickness: the thickness is not switched on as well
    fr = att.candidates(model, ["rind"], {"rind": {"on": {"rind_fraction": 0.1}}})[0]
    assert fr.on_values == {"rind_fraction": 0.1}
    # a measured rind thickness (a mapped covariate) is the data's, per condition: the candidate leaves it alone
    meas = att.candidates(model, ["rind"], measured={"rind_thickness_mm", "diameter_mm"})[0]
    assert meas.on_values == {} and meas.values(5.0) == {"rind_strength_mul": 5.0}
    with pytest.raises(SpecError, match="'empirical' is not a candidate"):
        att.candidates(model, names=["empirical"])
    assert "moisture" not in {c.name for c in att.candidates({**model, "moisture_strength_slope": -0.01})}
    with pytest.raises(SpecError, match="not a parameter"):
        att.candidates(model, overrides={"rind": {"strength": "pb_ten"}})
    with pytest.raises(SpecError, match="unknown effect"):
        att.candidates(model, names=["viscosity"])


# ------------------------------------------------------------------ 4. re-calibration (pure)
def test_strength_fit_recovers_a_known_strength():
    s_true = 0.6
    grid = (0.0, 0.25, 0.5, 1.0)
    f = lambda s: np.array([1.0, 1.0, 1.0]) * np.exp(np.array([-1.0, 0.0, 1.0]) * s)  # noqa: E731
    resp = rc.StrengthResponse(grid, np.vstack([f(s) for s in grid]))
    y = 1.2 * f(s_true)  # and a 20 % scale error the calibrated parameter absorbs
    jrel = np.ones((3, 1))
    out = rc.fit(y, np.full(3, 1e-4), resp, jrel)
    assert out.strength == pytest.approx(s_true, abs=0.01) and out.delta[0] == pytest.approx(0.2, abs=0.01)
    cv = rc.loco(y, np.full(3, 1e-4), resp, jrel)
    assert np.all(np.isfinite(cv)) and np.max(np.abs(cv / y - 1)) < 0.05
    e = rc.errors(["a", "b", "c"], y, out.predicted)
    assert e["rmse"] < 1e-2 and len(e["per_condition"]) == 3


def test_grid_strengths_clip_and_dedupe():
    p = att.Candidate("moisture", "moisture_strength_slope", 0.0, -0.2, 0.0, -0.05)
    assert rc.grid_strengths(p, 1.2, [0.0, -0.05]) == pytest.approx([-0.06, -0.09])
    assert rc.grid_strengths(p, 10.0, [0.0, -0.05]) == pytest.approx([-0.2])  # both clipped to the end: one left


# ------------------------------------------------------------------ the whole loop on the fake simulate
def _run(tmp_path, tiny, conds, truth, cfg=None, calls=None, **kw):
    camp, cfg0, model = tiny
    d = make_specimens(tmp_path / "measured", conds, truth, **kw)
    res = loop.run_loop(camp, d, tmp_path / "out", cfg or cfg0, simulate=fake_simulator(model, calls=calls))
    return res, json.loads((tmp_path / "out" / "loop" / "loop.json").read_text())


def test_loop_finds_moisture_and_the_error_falls(tmp_path, tiny):
    _, _, model = tiny
    calls = []
    truth = lambda c: 1.1 * fake_f_max({**model, **c, "moisture_strength_slope": -0.07}, 7, noise=0)  # noqa: E731
    res, j = _run(tmp_path, tiny, [_moist(m) for m in (10.0, 17.0, 30.0)], truth, calls=calls)
    assert j["structured"] and j["chosen"] == "moisture" and res.chosen == "moisture"
    models = {m["name"]: m for m in j["comparison"]["models"]}
    assert j["comparison"]["best"] == "moisture" and models["moisture"]["weight"] > 0.9
    assert models["moisture"]["verdict"].startswith("the best supported explanation")
    assert j["parameters"]["after"]["moisture_strength_slope"] == pytest.approx(-0.07, abs=0.01)
    assert j["parameters"]["after"]["pb_ten"] == pytest.approx(3.3e4, rel=0.05)  # the 10 % scale, absorbed
    assert j["error_after"]["rmse"] < 0.1 * j["error_before"]["rmse"]
    assert j["error_after"]["cv"]["rmse"] < 0.2 * j["error_before"]["cv"]["rmse"]
    assert j["error_after"]["simulated"]["rmse"] < 0.1 * j["error_before"]["rmse"]
    assert list(dict.fromkeys(s.split("/")[0] for s, _ in calls)) == ["baseline", "sensitivity", "signature",
                                                                       "empirical", "strength", "confirm"]
    # every condition at the model's diameter and loading rate: size and rate change no bond, and are not run
    # the contender, measured on one packing, is simulated again on the 3 paired packings of [loop].seeds
    assert {s for s, _ in calls if s.startswith("signature")} == {f"signature/{n}" for n in
                                                                  ("rind", "moisture", "anisotropy")} | \
        {"signature/moisture/paired"}
    idle = {n: m for n, m in models.items() if m["weight"] is None}
    assert set(idle) == {"rate", "size"} and all("no effect at these conditions" in m["verdict"]
                                                 for m in idle.values())
    for key in ("covariate_tests", "comparison", "chosen", "parameters", "error_before", "error_after"):
        assert key in j
    assert "candidates" not in j and "beyond_recalibration" not in j  # the comparison is the one attribution
    man = json.loads((tmp_path / "out" / "loop" / "manifest.json").read_text())
    assert man["summary_lines"] and all(isinstance(s, str) for s in man["summary_lines"])
    assert any("**moisture**" in s for s in man["summary_lines"])
    aside = next(s for s in man["summary_lines"] if s.startswith("- set aside: "))
    assert "rate, size: no effect at these conditions" in aside and "empirical (empirical): less supported" in aside
    cands = pd.read_csv(tmp_path / "out" / "loop" / "candidates.csv")
    assert set(cands["name"]) == {"rind", "moisture", "anisotropy", "size", "rate", "empirical"}
    assert "explained_fraction" not in cands and "attribution.png" not in man["figures"]
    for f in man["figures"] + man["tables"]:
        assert (tmp_path / "out" / "loop" / f).exists()
    assert len(res.to_frame()) == 3 and set(res.residuals) == {"f_max_N"}


def test_no_structure_selects_none_without_simulating_candidates(tmp_path, tiny):
    _, _, model = tiny
    calls = []
    truth = lambda c: fake_f_max({**model, **c}, 7, noise=0)  # noqa: E731
    res, j = _run(tmp_path, tiny, [_moist(m) for m in (10.0, 17.0, 30.0)], truth, calls=calls)
    assert not j["structured"] and j["chosen"] is None and j["comparison"] is None and j["error_after"] is None
    assert [s for s, _ in calls] == ["baseline"]
    assert any("not significantly structured" in s for s in j["statements"])
    assert j["error_before"]["cv"]["note"].startswith("nothing is re-fitted")


def test_scale_error_is_absorbed_by_recalibration(tmp_path, tiny):
    _, _, model = tiny
    truth = lambda c: 1.4 * fake_f_max({**model, **c}, 7, noise=0)  # noqa: E731
    res, j = _run(tmp_path, tiny, [{"diameter_mm": d} for d in (5.0, 6.0, 7.0)], truth)
    # the raw residual grows with diameter, but it is a uniform 40 % scale: the level is off, nothing beyond it
    assert next(t for t in j["covariate_tests"] if t["covariate"] == "diameter_mm")["significant"]
    assert j["level"]["off"] and j["level"]["relative_level"] == pytest.approx(1 / 1.4 - 1, abs=0.03)
    assert j["level"]["ci95"][0] < 1 / 1.4 - 1 < j["level"]["ci95"][1]
    assert not j["structured"] and j["chosen"] is None  # re-calibrating pb_ten absorbs it
    assert "re-calibration alone" in j["decision"]
    assert j["error_before"]["recalibrated_without_effect"]["rmse"] < 0.2 * j["error_before"]["rmse"]


def test_structure_no_candidate_explains(tmp_path, tiny):
    _, _, model = tiny
    conds = [{"moisture_pct": m, "variety": v} for v in ("A", "B") for m in (10.0, 30.0)]
    def truth(c):
        return fake_f_max({**model, "moisture_pct": c["moisture_pct"]}, 7, noise=0) * (1.5 if c["variety"] == "B" else 1)

    res, j = _run(tmp_path, tiny, conds, truth)
    assert j["structured"]
    var = next(t for t in j["covariate_tests"] if t["covariate"] == "variety")
    assert var["method"] == "one-way ANOVA" and var["significant"]
    assert j["chosen"] is None
    assert any("no candidate explains" in s for s in j["statements"])
    # nothing in the library follows variety, but one offset per level describes it: the best model, with its RMSE
    top = min(j["comparison"]["models"], key=lambda m: m["aic"])
    assert top["name"] == "offsets:variety" and top["weight"] > 0.5
    assert "one offset per level of variety describes it" in j["decision"]
    assert any("'variety' varies between conditions" in s and "no spec mapping" in s for s in j["statements"])


def test_ambiguous_candidates_select_none(tmp_path, tiny):
    camp, cfg, model = tiny
    cfg = loop.LoopConfig.from_mapping({"seeds": [1, 2, 3], "recalibrate": ["pb_ten"],
                                        "effect": {"rate": {"moderate": 0.3}}})
    conds = [{"moisture_pct": m, "blade_speed_mm_min": v} for m, v in ((10.0, 480.0), (17.0, 60.0), (30.0, 6.0))]
    def truth(c):
        return fake_f_max({**model, "moisture_pct": c["moisture_pct"], "loading_rate_mm_min": c["blade_speed_mm_min"],
                           "moisture_strength_slope": -0.03, "rate_exponent": 0.1}, 7, noise=0)

    res, j = _run(tmp_path, tiny, conds, truth, cfg=cfg)
    assert set(j["comparison"]["ambiguous_with"]) >= {"moisture", "rate"}
    assert j["chosen"] is None and any("ambiguous" in s for s in j["statements"])
    assert [c["loading_rate_mm_min"] for c in j["simulated_conditions"]] == [480.0, 60.0, 6.0]
    assert all("speed_m_s" not in c for c in j["simulated_conditions"])
    assert any("is the loading rate loading_rate_mm_min" in s for s in j["statements"])


def test_blade_speed_mapped_to_the_dem_speed_does_not_change_the_material(tmp_path, tiny):
    """Mapped on request to the DEM blade speed, the test speed moves the blade; the rate effect follows the
    loading rate only, so it has no signature there."""
    cfg = loop.LoopConfig.from_mapping({"seeds": [1, 2, 3], "recalibrate": ["pb_ten"], "attribute_always": True,
                                        "covariates": {"blade_speed_mm_min": "speed_m_s"}})
    conds = [{"moisture_pct": 17.2, "blade_speed_mm_min": v} for v in (48000.0, 30000.0, 12000.0)]
    res, j = _run(tmp_path, tiny, conds, lambda c: 0.3, cfg=cfg)
    assert j["simulated_conditions"][0]["speed_m_s"] == pytest.approx(0.8)
    assert any("DEM runs at the test speed" in s for s in j["statements"])
    rate = next(m for m in j["comparison"]["models"] if m["name"] == "rate")
    assert rate["weight"] is None and "no effect at these conditions" in rate["verdict"]


def test_bad_inputs_to_the_loop(tmp_path, tiny):
    camp, cfg, model = tiny
    sim = fake_simulator(model)
    d = make_specimens(tmp_path / "a", [{"diameter_mm": 0.5}, {"diameter_mm": 6.0}], lambda c: 1.0)
    with pytest.raises(InputError, match="condition 'diameter_mm=0.5' cannot be simulated.*particle_diameter_mm"):
        loop.run_loop(camp, d, tmp_path / "o", cfg, simulate=sim)
    d = make_specimens(tmp_path / "b", [{"moisture_pct": "wet"}, {"moisture_pct": "dry"}], lambda c: 1.0)
    with pytest.raises(InputError, match="'moisture_pct' maps to spec key 'moisture_pct' but has non-numeric"):
        loop.run_loop(camp, d, tmp_path / "o", cfg, simulate=sim)
    d = make_specimens(tmp_path / "c", [_moist(10.0), _moist(30.0)], lambda c: 1.0)
    with pytest.raises(SpecError, match="at least 2 seeds"):
        loop.run_loop(camp, d, tmp_path / "o", loop.LoopConfig(seeds=(1,)), simulate=sim)
    with pytest.raises(SpecError, match="give the measured data"):
        loop.run_loop(camp, None, tmp_path / "o", cfg, simulate=sim)
    failing = fake_simulator(model, fail=lambda p: p["moisture_pct"] == 30.0)
    with pytest.raises(StatsError, match="every simulation of condition.*moisture_pct=30 failed"):
        loop.run_loop(camp, d, tmp_path / "o", cfg, simulate=failing)
    with pytest.raises(StatsError, match="one row per input row"):
        loop.run_loop(camp, d, tmp_path / "o", cfg, simulate=lambda rows, stage: rows.iloc[:1])


def test_summary_table_loop_states_unknown_measurement_error(tmp_path, tiny):
    camp, cfg, model = tiny
    p = tmp_path / "t.csv"
    rows = [(d, fake_f_max({**model, "diameter_mm": d, "rind_thickness_mm": 1.0, "rind_strength_mul": 3.0}, 7, noise=0))
            for d in (5.0, 6.0, 7.0)]
    p.write_text("diameter_mm,f_max_N\n" + "".join(f"{d},{f}\n" for d, f in rows))
    loop.run_loop(camp, p, tmp_path / "o", cfg, simulate=fake_simulator(model))
    j = json.loads((tmp_path / "o" / "loop" / "loop.json").read_text())
    assert any("measurement standard error unknown" in s for s in j["statements"])
    assert j["measured"]["kind"] == "summary"


def test_config_loading_and_errors(tmp_path):
    camp, cfg = loop.load(SPEC)
    assert camp.path == SPEC and cfg.recalibrate == ("pb_ten",) and cfg.signature_seeds == (1,)
    bad = tmp_path / "bad.toml"
    bad.write_text(SPEC.read_text() + "\n[loop.effect.rind]\nstrength = 'rind_strength_mul'\nfoo = 1\n")
    with pytest.raises(SpecError, match="effect.rind: keys are"):
        loop.load(bad)
    bad.write_text(SPEC.read_text().replace("alpha = 0.05", "alpha = 0.05\nbogus = 1"))
    with pytest.raises(SpecError, match=r"bad\.toml: \[loop\]: unknown key 'bogus'"):
        loop.load(bad)
    bad.write_text(SPEC.read_text().replace("[bond]", "[bond]\nnope = 1"))
    with pytest.raises(SpecError, match=r"bad\.toml: unknown key \[bond\]\.nope"):
        loop.load(bad)
    with pytest.raises(SpecError, match="seeds needs at least 2"):
        loop.LoopConfig.from_mapping({"seeds": [1]})
    with pytest.raises(SpecError, match="not a spec key"):
        rs.CovariateMap.from_mapping({"internode": "internode_no"})


def test_loop_command_in_process(tmp_path, tiny, monkeypatch):
    from calib.cli import loop as loop_cli

    camp, cfg, model = tiny
    monkeypatch.setattr(loop, "engine_simulator", lambda *a, **k: fake_simulator(model))
    d = make_specimens(tmp_path / "m", [_moist(m) for m in (10.0, 17.0, 30.0)],
                       lambda c: fake_f_max({**model, **c, "moisture_strength_slope": -0.05}, 7, noise=0))
    app = typer.Typer()
    loop_cli.register(app)

    @app.callback()
    def _main():  # a group, so that "loop" is a subcommand as in calib's CLI
        pass

    r = CliRunner().invoke(app, ["loop", str(SPEC), "--measured", str(d), "--out", str(tmp_path / "o"), "--quiet"])
    assert r.exit_code == 0, r.output
    assert "chosen effect: **moisture**" in r.output
    j = json.loads((tmp_path / "o" / "loop" / "loop.json").read_text())
    assert j["chosen"] == "moisture"
    r = CliRunner().invoke(app, ["loop", str(SPEC), "--measured", str(d), "--out", str(tmp_path / "o"),
                                 "--map", "oops"])
    assert r.exit_code != 0 and isinstance(r.exception, SpecError)


def test_one_condition_cannot_be_tested_and_adds_nothing(tmp_path, tiny):
    _, _, model = tiny
    res, j = _run(tmp_path, tiny, [_moist(17.0)], lambda c: 2 * fake_f_max({**model, **c}, 7, noise=0))
    assert j["chosen"] is None and not j["structured"]
    assert any("no covariate could be tested" in s for s in j["statements"])
    assert j["error_before"]["per_condition"][0]["relative_error"] == pytest.approx(-0.5, abs=0.1)


def test_assumed_cv_is_recorded_as_an_assumption(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("diameter_mm,f_max_N,n\n13,151,10\n15,199,30\n")
    m = ms.read_summary(p, ms.MeasuredConfig(n_col="n", assumed_cv=0.1))
    assert list(m.conditions["f_max_N_sd"]) == pytest.approx([15.1, 19.9])
    assert any(s.startswith("ASSUMPTION") for s in m.statements)
    assert np.isfinite(m.conditions["f_max_N_ci_low"]).all()


def test_calibrated_values_come_from_the_newer_stage_manifest(tmp_path):
    import os

    camp, cfg = loop.load(SPEC)
    assert loop.calibrated_parameters(camp, tmp_path, cfg) == ({}, "the campaign's model values")
    for stage, val, t in (("ccd", 1e4, 1000), ("calibrate", 2e4, 2000)):
        (tmp_path / stage).mkdir()
        man = tmp_path / stage / "manifest.json"
        man.write_text(json.dumps({"calibrated": {"pb_ten": val}}))
        os.utime(man, (t, t))
    cal, src = loop.calibrated_parameters(camp, tmp_path, cfg)
    assert cal == {"pb_ten": 2e4} and "calibrate" in src
    os.utime(tmp_path / "ccd" / "manifest.json", (3000, 3000))
    assert loop.calibrated_parameters(camp, tmp_path, cfg)[0] == {"pb_ten": 1e4}


# ------------------------------------------------------------------ what varies, and what was tested
def _jittered(tmp_path, resolution=None):
    """Three moisture conditions, four specimens each, every specimen's caliper diameter 6 mm +- a few 0.01 mm."""
    jitter = [0.012, -0.008, 0.004, -0.01, 0.006, 0.0, -0.004, 0.011, -0.012, 0.007, 0.002, -0.006]
    rows, curves = [], {}
    for ci, m in enumerate((10.0, 17.0, 30.0)):
        for j in range(4):
            sid = f"c{ci}s{j}"
            rows.append({"specimen": sid, "diameter_mm": 6.0 + jitter[4 * ci + j], "moisture_pct": m,
                         "blade_speed_mm_min": 60.0})
            curves[sid] = triangle(0.3 * math.exp(-0.05 * (m - 17.2)) * (1 + 0.03 * (j - 1.5)))
    folder = ms.write_specimens(tmp_path / "jit", pd.DataFrame(rows), curves)
    cfg = ms.MeasuredConfig() if resolution is None else ms.MeasuredConfig(resolution=resolution)
    return ms.read_specimens(folder, cfg), pd.DataFrame(rows)


def test_a_covariate_below_its_resolution_does_not_split_conditions(tmp_path):
    m, rows = _jittered(tmp_path)
    assert len(m.conditions) == 3  # grouped by moisture only
    means = rows.groupby("moisture_pct")["diameter_mm"].mean()
    spread = float(means.max() - means.min())
    assert spread < 0.1
    u = m.unresolved["diameter_mm"]
    assert u["spread"] == pytest.approx(spread) and u["resolution"] == 0.1
    assert u["mean"] == pytest.approx(float(means.mean()))
    assert set(m.unresolved) == {"diameter_mm"}  # moisture resolved, blade speed single-valued
    assert f"not tested: diameter_mm varies by {spread:.2g} mm < resolution 0.1 mm" in " ".join(m.statements)
    fine, _ = _jittered(tmp_path / "fine", resolution={"diameter_mm": 0.0005})
    assert len(fine.conditions) == 12 and not fine.unresolved  # every caliper reading its own condition
    p = tmp_path / "t.csv"
    p.write_text("diameter_mm,moisture_pct,f_max_N\n15.02,10,150\n14.99,20,160\n15.0,30,170\n")
    s = ms.read_summary(p)
    assert s.unresolved["diameter_mm"]["spread"] == pytest.approx(0.03) and "moisture_pct" not in s.unresolved


def test_caliper_jitter_wider_than_the_resolution_is_still_one_level(tmp_path):
    """Levels by single linkage at the resolution: 16 caliper readings spanning 0.11 mm (> 0.1 mm) with no gap above
    0.1 mm are one level and split no condition; the designed covariate (internode) still splits."""
    x = pd.Series([6.06, 5.95, 6.0, 6.02, 13.04, 12.96, 15.0, 15.1])
    assert ms.levels(x, 0.1).round(6).tolist() == [6.0075] * 4 + [13.0, 13.0, 15.0, 15.1]
    assert ms.levels(x, 0.0).tolist() == x.tolist()
    d = np.round(np.linspace(5.95, 6.06, 16), 2)
    rows, curves = [], {}
    for k, dk in enumerate(d):
        node = 1 + k % 2
        sid = f"n{node}s{k}"
        rows.append({"specimen": sid, "diameter_mm": dk, "internode": node})
        curves[sid] = triangle(0.3 * (1.3 if node == 1 else 1.0) * (1 + 0.01 * (k % 3)))
    m = ms.read_specimens(ms.write_specimens(tmp_path / "nodes", pd.DataFrame(rows), curves))
    assert sorted(m.conditions["internode"]) == [1.0, 2.0] and (m.conditions["n"] == 8).all()
    assert "diameter_mm" in m.unresolved


def test_unresolved_covariate_is_not_tested_nor_simulated_apart_and_not_drawn(tmp_path, tiny):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    camp, cfg, model = tiny
    m, rows = _jittered(tmp_path)
    res = loop.run_loop(camp, m, tmp_path / "out", cfg, simulate=fake_simulator(model))
    j = json.loads((tmp_path / "out" / "loop" / "loop.json").read_text())
    tests = {t["covariate"]: t for t in j["covariate_tests"] if t["feature"] == "f_max_N"}
    assert tests["diameter_mm"]["p_value"] is None and tests["diameter_mm"]["note"].startswith("not tested")
    assert tests["moisture_pct"]["p_holm"] == pytest.approx(tests["moisture_pct"]["p_value"])  # one Holm slot
    d_mean = float(rows.groupby("moisture_pct")["diameter_mm"].mean().mean())
    assert [c["diameter_mm"] for c in j["simulated_conditions"]] == pytest.approx([d_mean] * 3)
    untested = {u["covariate"]: u for u in j["untested_covariates"]}
    assert set(untested) == {"diameter_mm", "blade_speed_mm_min"}
    assert untested["diameter_mm"]["resolution"] == 0.1 and "spread" not in untested["blade_speed_mm_min"]
    man = json.loads((tmp_path / "out" / "loop" / "manifest.json").read_text())
    assert man["untested_covariates"] == j["untested_covariates"]
    assert any(s.startswith("- not tested (varies below its resolution): diameter_mm") for s in man["summary_lines"])
    fig = plt.figure()
    res.plot_residuals(fig)
    assert [ax.get_xlabel() for ax in fig.axes] == ["moisture_pct"]  # only the tested covariate has a panel
    plt.close(fig)
    with pytest.raises(SpecError, match="resolution must be a table"):
        loop.LoopConfig.from_mapping({"resolution": {"diameter_mm": -1}})
    assert loop.LoopConfig.from_mapping({"resolution": {"diameter_mm": 0.01}}).measured.resolution == \
        {"diameter_mm": 0.01, "moisture_pct": 1.0}


# ------------------------------------------------------------------ size and empirical effects in the loop
def test_loop_finds_a_size_effect(tmp_path, tiny):
    camp, cfg, model = tiny

    def truth(c):
        return fake_f_max({**model, **c, "size_strength_exp": 1.0, "size_ref_mm": 6.0}, 7, noise=0)

    seen = []
    d = make_specimens(tmp_path / "measured", [{"diameter_mm": d} for d in (5.0, 6.0, 7.0, 8.0)], truth)
    loop.run_loop(camp, d, tmp_path / "out", cfg, simulate=fake_simulator(model, seen=seen))
    j = json.loads((tmp_path / "out" / "loop" / "loop.json").read_text())
    assert j["structured"] and j["chosen"] == "size" and j["chosen_kind"] == "physical"
    # at the reference diameter (the model's, 6 mm) the size effect changes no bond: those runs are not made
    size_runs = [rows for stage, rows in seen if stage == "signature/size" or stage.startswith("strength/")]
    assert len(size_runs) >= 2 and all(sorted(set(r["diameter_mm"])) == [5.0, 7.0, 8.0] for r in size_runs)
    assert any(s.startswith("signature/size: not simulated at diameter_mm=6") for s in j["statements"])
    assert j["parameters"]["after"]["size_strength_exp"] == pytest.approx(1.0, abs=0.1)
    assert j["parameters"]["after"]["size_ref_mm"] == 6.0
    assert j["error_after"]["rmse"] < 0.2 * j["error_before"]["rmse"]


def test_structure_no_library_effect_explains_is_fitted_empirically(tmp_path, tiny):
    _, cfg, model = tiny
    conds = [{"moisture_pct": 17.2, "internode": float(i)} for i in (1, 2, 3, 4)]
    trend = {"empirical_ref": 2.5, "empirical_scale": 3.0, "empirical_strength_slope": -0.45}

    def truth(c):
        return 1.1 * fake_f_max({**model, **trend, "empirical_x": c["internode"]}, 7, noise=0)

    calls = []
    res, j = _run(tmp_path, tiny, conds, truth, calls=calls)
    assert j["structured"] and j["chosen"] == "empirical" and j["chosen_kind"] == "empirical"
    assert all(m["verdict"] and not m["verdict"].startswith("the best") for m in j["comparison"]["models"]
               if m["kind"] == "physical")
    assert j["parameters"]["effect"]["on_values"] == {"empirical_ref": 2.5, "empirical_scale": 3.0}
    assert j["parameters"]["after"]["empirical_strength_slope"] == pytest.approx(-0.45, abs=0.03)  # beta < 0
    assert [c["empirical_x"] for c in j["simulated_conditions"]] == [1.0, 2.0, 3.0, 4.0]
    st = " ".join(j["statements"])
    assert "structured along internode and no library effect explains it" in st and "EMPIRICAL" in st
    assert any("EMPIRICAL" in s for s in res.summary_lines())
    assert "empirical" in {s for s, _ in calls} and j["error_after"]["rmse"] < 0.2 * j["error_before"]["rmse"]
    off = dataclasses.replace(cfg, empirical=False)
    calls.clear()
    _, j2 = _run(tmp_path / "off", tiny, conds, truth, cfg=off, calls=calls)
    assert j2["chosen"] is None and "empirical" not in {s for s, _ in calls}


def _rate_series(tmp_path, tiny, cfg, path):
    camp, _, model = tiny
    conds = [{"diameter_mm": 6.0, "blade_speed_mm_min": v} for v in (6.0, 60.0, 600.0)]
    truth = lambda c: fake_f_max({**model, "loading_rate_mm_min": c["blade_speed_mm_min"],  # noqa: E731
                                  "rate_exponent": 0.15}, 7, noise=0)
    d = make_specimens(tmp_path / "measured", conds, truth)
    seen: list = []
    loop.run_loop(camp, d, tmp_path / "out", cfg, simulate=fake_simulator(model, noise=0.15, path=path, seen=seen))
    j = json.loads((tmp_path / "out" / "loop" / "loop.json").read_text())
    return {s: rows for s, rows in seen}, j


def test_a_signature_on_one_packing_is_measured_on_paired_packings_before_a_stronger_probe(tmp_path, tiny):
    """With 15 % packing scatter and one signature seed, the rate effect's signature at its moderate strength (0.075)
    rests on an unpaired noise bound; calib simulates it on the paired packings of [loop].seeds at the same
    strength, where it stands out, and chooses it without a probe beyond its linear range."""
    stages, j = _rate_series(tmp_path, tiny, tiny[1], 0.0)
    assert "signature/rate/more" in stages and "signature/rate/far" not in stages
    assert set(stages["signature/rate/more"]["rate_exponent"]) == {0.075}
    assert set(stages["signature/rate/more"]["seed"]) == {2, 3}
    assert any("rate: its signature at rate_exponent = 0.075 rested on one packing's unpaired noise bound" in s
               and "simulated on 3 paired packings per condition" in s for s in j["statements"])
    assert j["chosen"] == "rate" and j["parameters"]["after"]["rate_exponent"] == pytest.approx(0.15, abs=0.02)


def test_a_weak_paired_signature_is_probed_again_at_the_end_of_its_range(tmp_path, tiny):
    """Three paired signature packings whose cuts change path when the bonds change (10 % path noise): the moderate
    probe (0.075) is not distinct from that paired noise, so calib simulates the end of the range (0.3), on the same
    packings, where it is, and fits through both probes."""
    cfg = dataclasses.replace(tiny[1], signature_seeds=(1, 2, 3), max_signature_seeds=3)
    stages, j = _rate_series(tmp_path, tiny, cfg, 0.1)
    assert "signature/rate/far" in stages and "signature/rate/more" not in stages
    assert set(stages["signature/rate/far"]["rate_exponent"]) == {0.3}
    assert set(stages["signature/rate/far"]["seed"]) == {1, 2, 3}
    assert any("rate: its signature at rate_exponent = 0.075 was not distinct from its paired noise" in s
               and "simulated again at 0.3" in s for s in j["statements"])
    rate = next(m for m in j["comparison"]["models"] if m["name"] == "rate")
    assert rate["testable"] and j["chosen"] == "rate" and 0.3 in j["parameters"]["strength_grid"]
    lo, hi = rate["ci95"]
    assert lo <= 0.15 <= hi


def test_a_two_sided_effect_whose_truth_is_negative_is_probed_on_that_side_and_found(tmp_path, tiny):
    """Larger is weaker (size_strength_exp -1 at 5-8 mm); the size effect's moderate probe (+0.5, the positive side)
    is lost in a 10 % path noise on its 3 paired packings, so its stronger probe goes where the residual asks for:
    -2, the negative end of its range, not +2. There the size effect is found, its interval holding -1 (at these
    four diameters the rind effect, a shell that is a smaller share of a thicker straw, fits about as well: the answer
    may be "ambiguous between size and rind", never an effect of the other sign)."""
    camp, cfg, model = tiny
    cfg = dataclasses.replace(cfg, signature_seeds=(1, 2, 3), max_signature_seeds=3)
    weaker = {"size_strength_exp": -1.0, "size_ref_mm": 6.0}
    truth = lambda c: fake_f_max({**model, **c, **weaker}, 7, noise=0)  # noqa: E731
    d = make_specimens(tmp_path / "measured", [{"diameter_mm": x} for x in (5.0, 6.0, 7.0, 8.0)], truth)
    seen: list = []
    loop.run_loop(camp, d, tmp_path / "out", cfg, simulate=fake_simulator(model, noise=0.15, path=0.1, seen=seen))
    j = json.loads((tmp_path / "out" / "loop" / "loop.json").read_text())
    stages = {s: rows for s, rows in seen}
    assert set(stages["signature/size"]["size_strength_exp"]) == {0.5}
    assert set(stages["signature/size/far"]["size_strength_exp"]) == {-2.0}
    size = next(m for m in j["comparison"]["models"] if m["name"] == "size")
    assert size["ci95"][0] <= -1.0 <= size["ci95"][1] < 0
    assert j["chosen"] == "size" or "size" in j["comparison"]["ambiguous_with"]


def test_a_moisture_series_on_one_signature_packing_is_attributed_to_moisture(tmp_path, tiny):
    """bench-loop's case: 4 moisture levels x 8 specimens, each its own packing (24 % packing scatter, 3 % of it a
    path that pairing does not cancel), one signature seed. Moisture's moderate probe is lost in one packing's
    unpaired bound; it is measured on the paired packings of [loop].seeds before any stronger probe, so the library
    effect that made the data is chosen (not the empirical trend at its range end) and its interval holds -0.06."""
    camp, cfg, model = tiny
    conds = [_moist(m) for m in (10.0, 17.0, 24.0, 30.0)]
    truth = lambda c: {**model, **c, "moisture_strength_slope": -0.06}  # noqa: E731
    d = make_lab_specimens(tmp_path / "measured", conds, truth, n=8, noise=0.24)
    seen: list = []
    res = loop.run_loop(camp, d, tmp_path / "out", cfg,
                        simulate=fake_simulator(model, noise=0.24, path=0.03, seen=seen))
    j = json.loads((tmp_path / "out" / "loop" / "loop.json").read_text())
    stages = [s for s, _ in seen]
    assert "signature/moisture/more" in stages and "signature/moisture/far" not in stages
    more = next(rows for s, rows in seen if s == "signature/moisture/more")
    assert set(more["moisture_strength_slope"]) == {-0.05} and set(more["seed"]) == {2, 3}
    strength = [rows for s, rows in seen if s.startswith("strength/")]
    assert strength and all(set(rows["seed"]) == {1, 2, 3} for rows in strength)  # the probe's packings, paired alike
    assert res.chosen == "moisture" and j["chosen"] == "moisture"
    lo, hi = res.recalibration.ci95
    assert lo <= -0.06 <= hi


def test_nested_loo_of_a_straight_line_truth_does_not_beat_the_line(tmp_path, tiny):
    """The measured F_max is a straight line in diameter: no DEM effect can predict a held-out diameter better than
    the line through the others (within the noise), and the headline must not say it does."""
    _, _, model = tiny
    truth = lambda c: 0.30 + 0.12 * (c["diameter_mm"] - 6.0)  # noqa: E731
    res, j = _run(tmp_path, tiny, [{"diameter_mm": d} for d in (5.0, 6.0, 7.0, 8.0)], truth)
    val = j["validation"]
    assert val["covariate"] == "diameter_mm" and len(val["folds"]) == 4
    assert all(f["line"] is not None and f["power_law"] is not None for f in val["folds"])
    assert "better than it" not in val["headline"] or "no better than" in val["headline"]
    assert val["rmse"]["loop"] >= val["rmse"]["line"] - val["noise_rmse"]


def test_a_recalibration_beyond_the_linear_range_takes_a_secant_step(tmp_path, tiny):
    """F_max grows as sqrt(pb_ten) (J = 0.5 at the calibrated point); the truth is the moisture slope -0.07 with a
    strength 1.8 x the model's: pb_ten must rise by 1.8^2 - 1 = +224 %. The linear sensitivity asks for about
    +166 %, whose confirmation is 1 - sqrt(2.66)/1.8 = 9 % low; the secant through that confirmation asks for about
    +211 % (within 3 %), which is kept: the loop states the step and its SSE, and the confirmed error falls."""
    camp, cfg0, model = tiny
    ref = model["pb_ten"]
    plain = fake_simulator(model, noise=0.0)

    def simulate(rows: pd.DataFrame, stage: str) -> pd.DataFrame:
        out = plain(rows, stage)
        scale = np.sqrt(ref / rows["pb_ten"].astype(float).to_numpy()) if "pb_ten" in rows else 1.0
        out["f_max_N"] = out["f_max_N"] * scale
        return out

    truth = lambda c: 1.8 * fake_f_max({**model, **c, "moisture_strength_slope": -0.07}, 7, noise=0)  # noqa: E731
    d = make_specimens(tmp_path / "measured", [_moist(m) for m in (10.0, 17.0, 30.0)], truth)
    loop.run_loop(camp, d, tmp_path / "out", cfg0, simulate=simulate)
    j = json.loads((tmp_path / "out" / "loop" / "loop.json").read_text())
    assert j["chosen"] == "moisture"
    step = next(s for s in j["statements"] if s.startswith("the confirmation runs missed the interpolant"))
    assert "one secant step" in step and "the second is kept" in step
    first, second = (float(x) for x in re.search(r"pb_ten ([+-]\d+) % -> ([+-]\d+) %", step).groups())
    assert first == pytest.approx(166, abs=10) and second == pytest.approx(211, abs=8)  # the truth needs +224 %
    after = j["parameters"]["after"]["pb_ten"] / ref - 1
    assert after == pytest.approx(second / 100, abs=0.01)
    assert j["error_after"]["simulated"]["max_abs_relative_error"] < 0.04  # the linear step's was 9 % low


def test_secant_sensitivity_reproduces_the_confirmed_change():
    """Broyden's update: J1 delta = r (the confirmed relative change), J1 - J is rank one along delta, and a
    condition without a confirmation keeps its row."""
    J = np.array([[0.5, 0.1], [0.5, 0.2], [0.4, 0.0]])
    delta = np.array([1.0, -0.5])
    p = np.array([1.0, 2.0, 3.0])
    c = np.array([np.sqrt(2.0), 2.0 * 1.3, np.nan])
    J1 = rc.secant_sensitivity(J, delta, p, c)
    assert J1[:2] @ delta == pytest.approx([np.sqrt(2.0) - 1, 0.3], rel=1e-12)
    assert np.linalg.matrix_rank(J1 - J) == 1 and np.allclose((J1 - J) @ np.array([0.5, 1.0]), 0)
    assert np.array_equal(J1[2], J[2])


def test_the_decision_names_the_trend_the_chosen_effect_cannot_be_told_from():
    """Table 8's case: size chosen (Akaike weight 0.40) while an empirical trend along diameter has 0.52: the one
    sentence says so with both weights; without a tie it adds nothing."""
    from types import SimpleNamespace

    from calib.loop.result import LoopResult

    models = [SimpleNamespace(name="size", weight=0.4023), SimpleNamespace(name="empirical", weight=0.5172)]
    tied = SimpleNamespace(chosen="size", comparison=SimpleNamespace(indistinct_from=("empirical",), models=models))
    assert LoopResult._tie_clause(tied) == ("; the data cannot tell it (Akaike weight 0.40) from empirical (0.52), "
                                            "a trend along the structured covariate")
    alone = SimpleNamespace(chosen="size", comparison=SimpleNamespace(indistinct_from=(), models=models))
    assert LoopResult._tie_clause(alone) == ""
