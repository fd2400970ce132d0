"""The paper's workflow: analysis of the paper's own tables (no engine) and a tiny campaign on the real engine."""
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from calib.cli import app
from calib.data import PAPER_DIR

ROOT = Path(__file__).resolve().parents[1]
PAPER = PAPER_DIR  # the paper's tables, shipped with the package (calib/data/paper)
TINY = ROOT / "campaigns" / "tiny_campaign.toml"


def invoke(args):
    res = CliRunner().invoke(app, args)
    return res


def test_ccd_on_the_papers_table(tmp_path):
    res = invoke(["ccd", "--results", str(PAPER / "table5_ccd.csv"), "--optimize", "--target", "199",
                  "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    info = json.loads((tmp_path / "ccd" / "ccd_model.json").read_text())
    # independent: numpy least squares on the full quadratic in coded units
    t = pd.read_csv(PAPER / "table5_ccd.csv")
    A, B, y = t["A_coded"].values, t["B_coded"].values, t["f_max_N"].values
    X = np.column_stack([np.ones_like(A), A, B, A * B, A ** 2, B ** 2])
    beta = np.linalg.lstsq(X, y, rcond=None)[0]
    r2 = 1 - ((y - X @ beta) ** 2).sum() / ((y - y.mean()) ** 2).sum()
    assert info["r2"] == pytest.approx(r2, rel=1e-9)
    assert info["model_p"] > 0.05  # the paper's "P < 0.0001" does not follow from its own Table 5
    opt = info["optimum"]
    assert opt["predicted"] == pytest.approx(199, abs=1e-6)
    x = np.array([opt["coded"]["A_coded"], opt["coded"]["B_coded"]])
    row = np.array([1, x[0], x[1], x[0] * x[1], x[0] ** 2, x[1] ** 2])
    assert row @ beta == pytest.approx(199, abs=1e-6)
    assert (tmp_path / "ccd" / "ccd_contour.png").exists()
    # Design-Expert's ANOVA table and fit statistics, under the names the report reads
    anova = pd.read_csv(tmp_path / "ccd" / "ccd_anova.csv")
    assert list(anova.columns) == ["source", "sum_sq", "df", "mean_sq", "F", "p"]
    assert list(anova["source"]) == ["Model", "A", "B", "AB", "A^2", "B^2", "Residual", "Lack of Fit", "Pure Error",
                                     "Cor Total"]
    a = anova.set_index("source")
    assert a.loc["Model", "sum_sq"] + a.loc["Residual", "sum_sq"] == pytest.approx(a.loc["Cor Total", "sum_sq"])
    assert a.loc["Residual", "sum_sq"] == pytest.approx(((y - X @ beta) ** 2).sum(), rel=1e-9)
    assert a.loc["Model", "p"] == pytest.approx(info["model_p"], rel=1e-12)
    assert a.loc["Lack of Fit", "p"] == pytest.approx(info["lack_of_fit_p"], rel=1e-12)
    fs = info["fit_statistics"]
    assert set(fs) == {"std_dev", "mean", "cv_pct", "press", "r2", "adj_r2", "pred_r2", "adeq_precision"}
    assert fs["std_dev"] == pytest.approx(np.sqrt(a.loc["Residual", "mean_sq"]), rel=1e-12)
    assert fs["mean"] == pytest.approx(y.mean()) and fs["r2"] == pytest.approx(r2, rel=1e-9)
    lo, hi = opt["ci95"]
    plo, phi = opt["pi95"]
    assert plo < lo < 199 < hi < phi
    # the adequacy gate: model p 0.35 and predicted R² -1.25, next to `calibrated`
    man = json.loads((tmp_path / "ccd" / "manifest.json").read_text())
    assert man["calibrated"] and man["adequate"] is False and info["adequate"] is False
    assert len(man["adequacy_warnings"]) == 2 and man["adequacy_warnings"] == info["adequacy_warnings"]
    assert all(any(w in m for m in man["warnings"]) for w in man["adequacy_warnings"])


def test_ccd_alpha_out_from_the_campaign(tmp_path):
    """[ccd].alpha_out sets elimination's alpha when --alpha-out is not given; --alpha-out wins."""
    from calib.model.campaign import load
    from calib.stages import workflow

    spec = tmp_path / "c.toml"
    spec.write_text(TINY.read_text().replace("[ccd]\n", "[ccd]\nalpha_out = 0.05\n"))
    camp = load(spec)
    assert camp.stage("ccd")["alpha_out"] == 0.05
    assert load(TINY).stage("ccd")["alpha_out"] == 0.10
    t5 = PAPER / "table5_ccd.csv"
    res = workflow.ccd(camp, tmp_path / "a", results=t5, optimize=False, elimination=True)
    assert res.model.terms == () and res.info["elimination"] == {"on": True, "alpha_out": 0.05}
    assert res.opt is None and res.summary_lines()[0].startswith("backward elimination (alpha out 0.05) removed")
    res = workflow.ccd(camp, tmp_path / "b", results=t5, optimize=False, elimination=True, alpha_out=0.10)
    assert res.model.term_labels == ["A", "A^2"] and res.info["elimination"]["alpha_out"] == 0.10
    assert list(res.to_frame().index) == ["Intercept", "A", "A^2"]


def test_steepest_on_the_papers_table(tmp_path):
    res = invoke(["steepest", "--results", str(PAPER / "table3_steepest.csv"), "--target", "199",
                  "--out", str(tmp_path)])
    assert res.exit_code == 0, res.output
    man = json.loads((tmp_path / "steepest" / "manifest.json").read_text())
    assert man["best_step"] == 3
    assert man["ccd_levels"]["ball_facet_kn"] == {"low": 15000.0, "center": 20000.0, "high": 25000.0}
    table = pd.read_csv(tmp_path / "steepest" / "steepest.csv")
    assert table["rel_error_pct"].iloc[0] == pytest.approx(100 * 88 / 199)  # the paper prints 79.3


@pytest.mark.parametrize("args,words", [
    (["ccd", "--results", "MISSING.csv", "--optimize", "--target", "199"], ["MISSING.csv"]),
    (["ccd", "--results", "BADCOLS", "--optimize", "--target", "199"], ["A_coded"]),
    (["ccd", "--results", "TABLE5", "--optimize", "--target", "5000"], ["target"]),
    (["ccd", "--results", "FEW", "--optimize", "--target", "199"], ["runs"]),
    (["single-factor", str(TINY), "--results", "ONELEVEL"], ["level"]),
])
def test_workflow_bad_input(tmp_path, args, words):
    t = pd.read_csv(PAPER / "table5_ccd.csv")
    subs = {"BADCOLS": t.drop(columns=["A_coded"]), "TABLE5": t, "FEW": t.head(4),
            "ONELEVEL": pd.DataFrame({"factor": ["pb_ten"] * 3, "pb_ten": [5e4] * 3, "ball_facet_kn": [17662.0] * 3,
                                      "seed": [1, 2, 3], "f_max_N": [1.0, 1.1, 0.9]})}
    args = [str(tmp_path / "MISSING.csv") if a == "MISSING.csv" else a for a in args]
    for k, df in subs.items():
        if k in args:
            p = tmp_path / f"{k}.csv"
            df.to_csv(p, index=False)
            args = [str(p) if a == k else a for a in args]
    from tests.clirun import calib

    res = calib([*args, "--out", tmp_path / "o"])  # in-process, reported as calib.cli.main reports
    assert res.code != 0
    assert "Traceback" not in res.stderr
    lines = res.lines
    assert len(lines) == 1, res.stderr
    for w in words:
        assert w.lower() in lines[0].lower(), lines[0]


@pytest.mark.engine
@pytest.mark.slow
def test_tiny_campaign_end_to_end(tmp_path):
    """screening -> steepest -> CCD + optimisation + verification runs -> verify -> report, on the real engine."""
    out = tmp_path / "c"
    for args in (["single-factor", str(TINY)], ["steepest", str(TINY)], ["ccd", str(TINY), "--optimize"],
                 ["verify", str(TINY)]):
        res = invoke([*args, "--out", str(out), "--quiet"])
        assert res.exit_code == 0, (args, res.output, res.exception)
    sf = json.loads((out / "single_factor" / "manifest.json").read_text())
    assert "pb_ten" in sf["significant"]  # bond strength controls a brittle straw's cutting force
    assert list(pd.read_csv(out / "single_factor" / "single_factor.csv")["factor"]) == ["pb_ten", "ball_facet_kn"]
    assert len(pd.read_csv(out / "single_factor" / "results.csv")) == 2 * 3 * 2
    st = json.loads((out / "steepest" / "manifest.json").read_text())
    assert st["best_step"] == 2  # the target lies inside the path
    design = pd.read_csv(out / "ccd" / "ccd_design.csv")
    assert len(design) == 4 + 4 + 3 and (design["status"] != "failed").all()
    model = json.loads((out / "ccd" / "ccd_model.json").read_text())
    assert model["verification"]["n"] == 2
    ver = pd.read_csv(out / "verify" / "verify.csv")
    assert list(ver["diameter_mm"]) == [5.5, 6.0, 6.5] and ver["simulated_N"].notna().all()
    res = invoke(["report", str(out)])
    assert res.exit_code == 0, res.output
    md = (out / "report.md").read_text()
    for title in ("Single-factor", "Steepest", "Central composite", "Verification"):
        assert title in md


def test_steepest_direction_from_screening(tmp_path, monkeypatch):
    """Without [steepest].direction the path climbs along the screening's first-order slopes, toward the target."""
    from calib.stages import workflow

    def fake(camp, rows, stage, out, fixed, execution):
        t = rows.reset_index(drop=True).copy()
        p = {**{f.name: f.base for f in camp.factors}, **fixed}
        kn = t["ball_facet_kn"] if "ball_facet_kn" in t else p["ball_facet_kn"]
        ten = t["pb_ten"] if "pb_ten" in t else p["pb_ten"]
        t["f_max_N"] = 0.3 * (ten / 5e4) + 0.01 * t["seed"] + 0.0 * kn
        t["status"], t["cut_complete"] = "ok", True
        (out / stage).mkdir(parents=True, exist_ok=True)
        t.to_csv(out / stage / "results.csv", index=False)
        return t

    monkeypatch.setattr(workflow, "simulate_rows", fake)
    text = TINY.read_text().replace('factors = ["pb_ten", "ball_facet_kn"]\n', "").replace(
        "direction = { pb_ten = 1.0, ball_facet_kn = 0.2 }\n", "")
    spec = tmp_path / "c.toml"
    spec.write_text(text.replace('measured = "campaigns/tiny_measured.csv"', f'measured = "{TINY.parent}/tiny_measured.csv"'))
    from calib.model.campaign import load

    camp = load(spec)
    workflow.single_factor(camp, tmp_path)
    res = workflow.steepest(camp, tmp_path)
    man = __import__("json").loads((tmp_path / "steepest" / "manifest.json").read_text())
    assert man["direction"]["source"] == "screening"
    unit = man["direction"]["unit"]
    assert set(unit) == {"pb_ten"}  # only the significant factor climbs
    assert unit["pb_ten"] == 1.0  # the base (0.315 N) is below the target 0.45: increase pb_ten
    assert res.best_step == 2  # F = 0.18, 0.33, 0.63 N along the path: 0.33 is nearest 0.45
    path = pd.read_csv(tmp_path / "steepest" / "steepest.csv")
    assert (path["pb_ten"].diff().dropna() > 0).all()
