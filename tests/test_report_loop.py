"""calib report on a loop output (its outputs on Table 8 at commit a3e018a, and loop.json with the model-comparison keys) and on a
calibration (no engine): a decision sentence, tables with the numbers, captioned figures, no raw Markdown."""
import copy
import json
import re
import shutil
from pathlib import Path

import pytest

from .clirun import calib
from .test_report import Doc, max_digits, row

ROOT = Path(__file__).resolve().parents[1]
PAPER_LOOP = ROOT / "tests" / "data" / "loop_a3e018a"  # the loop's outputs on Table 8 at commit a3e018a (a fixed input)
CONDITIONS = ["diameter_mm=13", "diameter_mm=15", "diameter_mm=17"]


def with_new_keys(lj: dict) -> dict:
    """The paper's loop.json plus the model-comparison keys (level, structure, comparison, noise, validation)."""
    lj = copy.deepcopy(lj)
    lj["level"] = {"relative_level": 0.0268, "ci95": [-0.061, 0.115], "t": -0.81, "t_level": 0.81, "df": 21.0,
                   "p_value": 0.43, "off": False}
    lj["structure"] = {"structured": True, "family": [
        {"test": "omnibus (Cochran Q beyond re-calibration)", "statistic": 4.07, "df1": 2, "df2": 21,
         "p_value": 0.032, "p_holm": 0.036, "significant": True},
        {"test": "diameter_mm: OLS slope", "statistic": 6.56, "df1": 1, "df2": 21, "p_value": 0.018,
         "p_holm": 0.036, "significant": True}]}
    lj["comparison"] = {"models": [
        {"name": "size", "kind": "physical", "sign": 1, "k": 2, "nll": 9.81, "aic": 23.62, "weight": 0.52,
         "likelihood_ratio": 1.0, "strength_key": "size_strength_exp", "strength": 0.73, "ci95": [0.16, 1.08],
         "p_holm": 0.012, "testable": True, "note": "**best** by AIC"},
        {"name": "anisotropy", "kind": "physical", "sign": -1, "k": 2, "nll": 10.28, "aic": 24.56, "weight": 0.33,
         "likelihood_ratio": 1.6, "strength_key": "axial_strength_mul", "strength": 0.62, "ci95": [0.41, 0.93],
         "testable": True, "note": ""},
        {"name": "recalibration", "kind": "recalibration", "sign": 0, "k": 1, "nll": 12.4, "aic": 26.8,
         "weight": 0.067, "likelihood_ratio": 13.3, "strength_key": "pb_strength_mul", "strength": 0.9727,
         "ci95": [0.93, 1.02], "testable": True, "note": ""},
        {"name": "rind", "kind": "physical", "sign": 1, "k": 2, "nll": 14.0, "aic": 32.0, "weight": 0.0,
         "likelihood_ratio": 67.0, "strength_key": None, "strength": None, "ci95": None, "testable": False,
         "note": "signature lost in the noise -> could not be tested"}],
        "best": "size", "ambiguous_with": [], "separate": None, "untested": ["rind"]}
    lj["noise"] = {"measurement": {"source": "assumed", "cv": 0.1, "n": 10, "df": 27},
                   "simulation": {"cv": 0.0998, "df": 21}, "signatures": {"paired": True, "df": 14},
                   "scenarios": [{"assumed_cv": cv, "assumed_n": n, "structured": cv < 0.2, "best": "size",
                                  "weight": 0.5, "level_p": 0.4} for cv in (0.05, 0.1, 0.2) for n in (10, 30)]}
    lj["validation"] = {"covariate": "diameter_mm", "folds": [
        {"condition": c, "measured": m, "loop": p, "loop_model": "size", "recalibration": r, "line": li,
         "power_law": pw} for c, m, p, r, li, pw in zip(
            CONDITIONS, [151.0, 199.0, 241.0], [157.2, 196.5, 251.0], [160.7, 203.1, 222.7], [157.0, 196.0, 247.0],
            [155.5, 196.8, 245.1])],
        "rmse": {"loop": 6.91, "recalibration": 12.9, "line": 5.83, "power_law": 4.27}, "noise_rmse": 7.1,
        "headline": "the DEM effect does **not** beat a power law through the measured means -> within the noise"}
    for key, cis in (("error_before", [(0.02, 0.16), (-0.04, 0.11), (-0.12, 0.02)]),
                     ("error_after", [(-0.07, 0.06), (-0.06, 0.08), (-0.07, 0.06)])):
        for r, ci in zip(lj[key]["per_condition"], cis):
            r["ci95"] = list(ci)
    return lj


def report(tmp: Path, lj: dict | None = None) -> tuple[Path, Doc]:
    out = tmp / "out"
    shutil.copytree(PAPER_LOOP, out / "loop")
    if lj is not None:
        (out / "loop" / "loop.json").write_text(json.dumps(lj))
    res = calib(["report", out])
    assert res.code == 0, (res.stdout, res.stderr)
    return out, Doc((out / "report.html").read_text())


def clean(out: Path, doc: Doc) -> None:
    """No raw Markdown, no Python reprs, 4 significant digits, and a caption for every figure."""
    html = (out / "report.html").read_text()
    text = " ".join(doc.text)
    for bad in ("**", "->", "`", "None", "nan", "{'", "[{", "True", "False"):
        assert bad not in text, bad
    assert max_digits(text) <= 4
    md = (out / "report.md").read_text()
    assert "**" not in md and "->" not in md
    figs = re.findall(r"<figure>.*?</figure>", html, re.S)
    assert len(figs) == len(doc.imgs) >= 3
    for f in figs:
        cap = re.search(r"<figcaption><strong>Figure \d+\.</strong> (.+?)</figcaption>", f, re.S)
        assert cap and len(cap.group(1)) > 40, f


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    return report(tmp_path_factory.mktemp("paper_loop"))


def test_the_paper_loop_is_a_document(paper):
    out, doc = paper
    sec = doc.sections["loop"]
    decision = sec["decision"]
    assert not decision.startswith("Decision. Measured") and "measured: 3 conditions" not in decision
    assert "adds size" in decision and "size_strength_exp = 0.5025" in decision
    assert "RMSE 11.35 → 1.093 N" in decision and "20.58 → 6.622 N" in decision
    res = doc.table("Residual of F_max per condition")
    assert res["headers"][:5] == ["Condition", "Measured mean (N)", "SD (N)", "n", "Simulated mean (N)"]
    r13 = row(res, "diameter_mm=13")
    assert (r13["Measured mean (N)"], r13["Simulated mean (N)"], r13["Residual (N)"]) == ("151", "164.6", "-13.60")
    assert r13["se measured (N)"] == "unknown" and r13["se total (N)"] == "5.806" and r13["m (packings)"] == "8"
    assert row(doc.table("Trend tests of the residual"), "diameter_mm")["p (Holm)"] == "0.0182"
    # this loop.json has no model comparison: the report shows no other attribution in its place
    assert not any(t["caption"].startswith(("Candidate effects", "Models compared")) for t in doc.tables)
    assert "Explained fraction" not in " ".join(doc.text)
    rmse = doc.table("Errors over all conditions")
    assert row(rmse, "Calibrated model (before)")["RMSE (N)"] == "11.35"
    assert row(rmse, "After (effect and re-calibration)")["RMSE (N)"] == "1.093"
    assert row(doc.table("Errors per condition"), "diameter_mm=17")["After: simulated (N)"] == "240.5"
    assert row(doc.table("Parameters before and after"), "size_strength_exp")["After"] == "0.5025"
    assert row(doc.table("Packings per condition"), "diameter_mm=15")["Packings"] == "8"
    assert doc.imgs == ["loop/residuals.png", "loop/parity.png", "loop/attribution.png"]
    assert sec["warnings"]  # the unknown measurement noise, the missing interval
    assert "no 95 % interval for the chosen strength" in " ".join(doc.text)
    clean(out, doc)


def test_the_new_keys_give_weights_intervals_and_the_nested_validation(tmp_path):
    lj = with_new_keys(json.loads((PAPER_LOOP / "loop.json").read_text()))
    lj["decision"] = ("- **size** is added: size_strength_exp = 0.73 (95 % CI 0.16 – 1.08); RMSE 11.35 -> 4.2 N; "
                      "nested leave-one-out 6.91 N against 4.27 N for a power law")
    out, doc = report(tmp_path, lj)
    assert doc.sections["loop"]["decision"] == ("Decision. Size is added: size_strength_exp = 0.73 (95 % CI 0.16 – "
                                                "1.08); RMSE 11.35 → 4.2 N; nested leave-one-out 6.91 N against 4.27 "
                                                "N for a power law.")
    fam = doc.table("Structure tests of the residual")
    assert row(fam, "diameter_mm: OLS slope")["p (Holm)"] == "0.0360"
    mods = doc.table("Models compared")
    size = row(mods, "size")
    assert (size["Weight"], size["Value"], size["95 % CI"], size["p (Holm)"]) == ("0.5200", "0.7300",
                                                                                  "0.1600 – 1.080", "0.0120")
    assert row(mods, "rind")["95 % CI"] == "–" and row(mods, "rind")["Testable"] == "no"
    assert row(mods, "rind")["p (Holm)"] == "–"
    assert "rind: signature lost in the noise → could not be tested" in " ".join(doc.text)
    per = doc.table("Errors per condition")
    assert row(per, "diameter_mm=13")["Before: 95 % CI (%)"] == "2 – 16"
    assert row(per, "diameter_mm=13")["After: 95 % CI (%)"] == "-7 – 6"
    val = doc.table("Nested leave-one-condition-out")
    assert val["headers"] == ["Held out", "Measured (N)", "Loop (nested) (N)", "Re-calibration alone (N)",
                              "Straight line (N)", "Power law (N)", "Loop's model"]
    assert row(val, "RMSE")["Power law (N)"] == "4.270" and row(val, "diameter_mm=17")["Loop (nested) (N)"] == "251.0"
    assert "does not beat a power law" in " ".join(doc.text)
    noise = doc.table("Noise model")
    assert row(noise, "Measurement (specimens)")["CV (%)"] == "10" and row(noise, "Measurement (specimens)")["n"] == "10"
    assert len(Doc.body(doc.table("The answer under an assumed measurement scatter"))) == 6
    facts = " ".join(doc.text)
    assert "2.68 % (95 % CI -6.1 – 11.5 %), t = 0.81 on 21 df" in facts and "Could not be tested" in facts
    assert "no 95 % interval" not in facts  # the comparison gives it
    clean(out, doc)


def test_without_its_decision_the_sentence_is_composed_from_the_new_keys(tmp_path):
    lj = with_new_keys(json.loads((PAPER_LOOP / "loop.json").read_text()))
    lj["chosen"], lj["chosen_kind"] = None, None
    lj["comparison"].update(ambiguous_with=["anisotropy"], separate="a fourth diameter (19 mm, 10 specimens)")
    out, doc = report(tmp_path, lj)
    d = doc.sections["loop"]["decision"]
    assert d.startswith("Decision. The loop adds no effect: the data are ambiguous between size and anisotropy "
                        "(a fourth diameter (19 mm, 10 specimens))")
    assert "RMSE 11.35 → 1.093 N" in d and "nested leave-one-condition-out RMSE" in d
    assert "4.27 N for a power law" in d and "not nested" not in d
    clean(out, doc)


@pytest.mark.parametrize("case, words", [
    ({"structure": {"structured": False, "family": []}, "comparison": {"models": [], "best": None}},
     "the residual is not structured"),
    ({"structured": False, "level": {"relative_level": -0.18, "ci95": [-0.26, -0.10], "off": True}},
     "not structured beyond the noise, but the model is off by -18 % at every condition (95 % CI -26 – -10 %)"),
    ({"comparison": {"models": [{"name": "recalibration", "kind": "recalibration", "strength_key": "pb_strength_mul",
                                 "strength": 0.82, "ci95": [0.78, 0.86]}], "best": "recalibration"}},
     "re-calibration alone accounts for the data (pb_strength_mul = 0.82 (95 % CI 0.78 – 0.86))"),
    ({"comparison": {"models": [], "best": None, "untested": ["size", "rind"]}},
     "size and rind could not be tested"),
])
def test_why_nothing_was_added(tmp_path, case, words):
    lj = json.loads((PAPER_LOOP / "loop.json").read_text())
    lj.update(chosen=None, chosen_kind=None, error_after=None, **case)
    out, doc = report(tmp_path, lj)
    d = doc.sections["loop"]["decision"]
    assert "The loop adds no effect" in d and words in d and "RMSE of the calibrated model 11.35 N" in d
    clean(out, doc)


def test_a_figure_without_a_known_caption_gets_one(tmp_path):
    out = tmp_path / "out"
    shutil.copytree(PAPER_LOOP, out / "loop")
    shutil.copy(PAPER_LOOP / "parity.png", out / "loop" / "model_weights.png")
    assert calib(["report", out]).code == 0
    doc = Doc((out / "report.html").read_text())
    assert doc.imgs[-1] == "loop/model_weights.png"
    assert "Model weights, as calib loop draws it" in " ".join(doc.text)


def test_the_calibration_is_a_document(tmp_path):
    from calib.calibrate import calibrate
    from calib.calibrate.settings import build

    from .test_calibrate import FACTORS, Analytic

    res = calibrate(build(None, tmp_path, factors=FACTORS, target=100.0, budget=14, batch=4, simulate=Analytic(),
                          seeds=[1, 2]))
    assert calib(["report", tmp_path]).code == 0
    doc = Doc((tmp_path / "report.html").read_text())
    d = doc.sections["calibrate"]["decision"]
    assert f"after {res.runs_used} of 14 runs" in d and f"P(within ± {100 * res.tol:g} %)" in d
    fac = doc.table("Factors searched")
    assert row(fac, "kn")["Low"] == "5000" and row(fac, "ks")["High"] == "500000"
    pred = doc.table("Prediction at the chosen point")
    assert float(row(pred, "Predicted F_max")["Value"]) == pytest.approx(res.predicted_f_max_N, rel=5e-4)
    assert float(row(pred, "Predicted SD")["Value"]) == pytest.approx(res.predicted_sd_N, rel=5e-4)
    assert len(Doc.body(doc.table("The best point after each batch"))) == len(res.history)
    assert sum(int(r[1]) for r in Doc.body(doc.table("Runs per batch"))) == res.runs_used
    assert doc.imgs == ["calibrate/calibrate.png"]
    html = (tmp_path / "report.html").read_text()
    assert html.count("<figcaption>") == 1 and "consistent set" in html
    text = " ".join(doc.text)
    for bad in ("None", "nan", "**", "<=", "->"):
        assert bad not in text, bad
    assert max_digits(text) <= 4


def test_without_loop_json_the_summary_lines_are_plain_text(tmp_path):
    out = tmp_path / "out"
    shutil.copytree(PAPER_LOOP, out / "loop")
    (out / "loop" / "loop.json").unlink()
    assert calib(["report", out]).code == 0
    doc = Doc((out / "report.html").read_text())
    text = " ".join(doc.text)
    assert "structured" in text and "**" not in text and "->" not in text and "`" not in text
    assert len(doc.imgs) == 3
