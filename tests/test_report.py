"""calib report on the paper's tables (no engine): report.html is a document of HTML tables, figures and warnings."""
import json
import re
import shutil
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from calib.data import PAPER_DIR
from calib.design.single_factor import one_at_a_time
from calib.model.campaign import load

from .clirun import calib

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "campaigns" / "tiny_campaign.toml"
CCD_FIGURES = ["ccd_pred_vs_actual.png", "ccd_normal_plot.png", "ccd_resid_vs_pred.png", "ccd_resid_vs_run.png",
               "ccd_contour_actual.png", "ccd_surface.png"]


class Doc(HTMLParser):
    """The parts of report.html a test reads: visible text, tables (caption, headers, rows), images, boxes."""

    def __init__(self, text: str):
        super().__init__()
        self.text, self.tables, self.imgs, self.sections = [], [], [], {}
        self._stack, self._cell, self._section = [], None, None
        self.feed(text)

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "br" and self._cell is not None:
            self._cell.append(" ")
        if tag not in ("br", "img", "meta", "link", "hr"):  # void elements have no end tag
            self._stack.append(tag)
        if tag == "section" and a.get("id"):
            self._section = a["id"]
            self.sections[self._section] = {"warnings": [], "decision": "", "tables": []}
        if tag == "table":
            self.tables.append({"caption": "", "headers": [], "rows": [], "section": self._section})
            if self._section:
                self.sections[self._section]["tables"].append(self.tables[-1])
        elif tag == "tr" and self.tables:
            self.tables[-1]["rows"].append([])
        elif tag in ("th", "td", "caption"):
            self._cell = []
        elif tag == "img":
            self.imgs.append(a["src"])
        elif tag == "div" and "warnings" in a.get("class", "") and self._section:
            self.sections[self._section]["warnings"].append(True)
        elif tag == "p" and a.get("class") == "decision":
            self._cell = []
            self._stack[-1] = "decision"

    def handle_endtag(self, tag):
        top = self._stack.pop() if self._stack else None
        if tag in ("th", "td", "caption") and self._cell is not None:
            cell = " ".join("".join(self._cell).split())
            t = self.tables[-1]
            if tag == "caption":
                t["caption"] = cell
            elif tag == "th" and len(t["rows"]) == 1:
                t["headers"].append(cell)
            else:
                t["rows"][-1].append(cell)
            self._cell = None
        elif top == "decision" and self._cell is not None:
            self.sections[self._section]["decision"] = " ".join("".join(self._cell).split())
            self._cell = None

    def handle_data(self, data):
        if "style" in self._stack:
            return
        self.text.append(data)
        if self._cell is not None:
            self._cell.append(data)

    def table(self, caption_start: str) -> dict:
        hits = [t for t in self.tables if t["caption"].startswith(caption_start)]
        assert hits, (caption_start, [t["caption"] for t in self.tables])
        return hits[0]

    @staticmethod
    def body(t: dict) -> list[list[str]]:
        return [r for r in t["rows"] if r]  # the header row holds th cells only


def row(t: dict, first: str) -> dict:
    for r in Doc.body(t):
        if r[0] == first:
            return dict(zip(t["headers"], r))
    raise AssertionError(f"no row {first!r} in {t['caption']}: {Doc.body(t)}")


def max_digits(text: str) -> int:
    """The most significant digits of any decimal number in ``text``."""
    return max((len(m.replace(".", "").lstrip("0")) for m in re.findall(r"\d+\.\d+", text)), default=0)


def screening_table(path: Path) -> pd.DataFrame:
    """A made-up screening of the tiny campaign's two factors: F_max rises with log pb_ten, kn does nothing."""
    rows = one_at_a_time(load(TINY).factors, n_levels=3, seeds=[1, 2, 3])
    noise = np.random.default_rng(7).normal(0, 0.01, len(rows))
    rows["f_max_N"] = 0.3 + 0.2 * np.log10(rows["pb_ten"] / 1e4) + noise
    rows.to_csv(path, index=False)
    return rows


def run_paper(out: Path, tmp: Path) -> pd.DataFrame:
    sf = screening_table(tmp / "screening.csv")
    for args in (["single-factor", TINY, "--results", tmp / "screening.csv"],
                 ["steepest", "--results", PAPER_DIR / "table3_steepest.csv", "--target", "199"],
                 ["ccd", "--results", PAPER_DIR / "table5_ccd.csv", "--optimize", "--target", "199"],
                 ["report"]):
        res = calib([*args, out] if args == ["report"] else [*args, "--out", out])
        assert res.code == 0, (args, res.stdout, res.stderr)
    return sf


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("report")
    out = tmp / "out"
    sf = run_paper(out, tmp)
    return out, Doc((out / "report.html").read_text()), sf


def quadratic(t: pd.DataFrame):
    A, B, y = t["A_coded"].to_numpy(), t["B_coded"].to_numpy(), t["f_max_N"].to_numpy(float)
    X = np.column_stack([np.ones_like(A), A, B, A * B, A ** 2, B ** 2])
    beta, *_ = np.linalg.lstsq(X, y, rcond=None)
    return X, y, beta


def test_report_is_an_html_document_with_the_papers_numbers(paper):
    out, doc, sf = paper
    html_text = (out / "report.html").read_text()
    assert html_text.lstrip().startswith("<!DOCTYPE html>")
    assert set(doc.sections) == {"single_factor", "steepest", "ccd"}
    for key, sec in doc.sections.items():
        assert sec["decision"].startswith("Decision.") and len(sec["decision"]) > 40, key
        assert sec["tables"], key
    # CCD: the ANOVA table Design-Expert prints, and numbers computed here independently
    anova = doc.table("ANOVA for the quadratic model")
    assert anova["headers"][:6] == ["Source", "Sum of squares (N²)", "df", "Mean square (N²)", "F-value", "p-value"]
    assert [r[0] for r in Doc.body(anova)][:1] == ["Model"] and "Lack of Fit" in [r[0] for r in Doc.body(anova)]
    t5 = pd.read_csv(PAPER_DIR / "table5_ccd.csv")
    X, y, beta = quadratic(t5)
    coef = doc.table("Coefficients in terms of coded factors")
    assert coef["headers"][:3] == ["Term", "Estimate (N)", "Std. error (N)"]
    for term, b in zip(["Intercept", "A", "B", "AB", "A²", "B²"], beta):
        assert float(row(coef, term)["Estimate (N)"]) == pytest.approx(b, rel=5e-4), term
    centre = t5[(t5.A_coded == 0) & (t5.B_coded == 0)]["f_max_N"]
    ss_pe = float(((centre - centre.mean()) ** 2).sum())
    ss_res = float(((y - X @ beta) ** 2).sum())
    df_pe, df_lof = len(centre) - 1, len(y) - 6 - (len(centre) - 1)
    f_lof = ((ss_res - ss_pe) / df_lof) / (ss_pe / df_pe)
    lof = row(anova, "Lack of Fit")
    assert float(lof["F-value"]) == pytest.approx(f_lof, rel=5e-4)
    assert len(lof["F-value"].replace(".", "").lstrip("0")) <= 4  # 4 significant digits, not 16
    assert float(row(anova, "Model")["p-value"]) > 0.05
    # steepest: the relative error of the best step, in %
    path = doc.table("Steepest-ascent path")
    assert path["headers"][1:3] == ["ball_facet_kn (N/m)", "ball_facet_ks (N/m)"]
    assert float(row(path, "3")["Relative error (%)"]) == pytest.approx(100 * 23 / 199, rel=5e-4)
    # screening: the one-way ANOVA F of pb_ten's sweep
    sweep = sf[sf["factor"] == "pb_ten"]
    f_ten = stats.f_oneway(*[g["f_max_N"].to_numpy() for _, g in sweep.groupby("pb_ten")]).statistic
    aov = doc.table("One-way ANOVA")
    assert float(row(aov, "pb_ten")["F-value"]) == pytest.approx(f_ten, rel=5e-4)
    assert row(aov, "ball_facet_kn")["Significance"] == "not significant"
    assert "pb_ten is significant" in doc.sections["single_factor"]["decision"]
    assert "Step 3" in doc.sections["steepest"]["decision"]
    opt = json.loads((out / "ccd" / "manifest.json").read_text())["model"]["optimum"]
    kn = round(opt["actual"]["ball_facet_kn"])
    assert f"ball_facet_kn = {kn} N/m" in doc.sections["ccd"]["decision"]


def test_report_text_has_no_python_reprs(paper):
    out, doc, _ = paper
    text = " ".join(doc.text)
    for bad in ("{'", "None", "**", "nan", "NaN", "[{", "True", "False", "<p>|"):
        assert bad not in text, bad
    assert max_digits(text) <= 4  # no 16-digit floats
    md = (out / "report.md").read_text()
    for bad in ("{'", "None", "nan", "**"):
        assert bad not in md, bad
    assert max_digits(md) <= 4
    for sec in doc.sections.values():  # report.md carries the same decisions
        assert sec["decision"].removeprefix("Decision. ") in md


def test_report_figures_exist_relative_and_survive_a_move(paper, tmp_path):
    out, doc, _ = paper
    expected = ["single_factor/main_effects_se.png", "steepest/steepest_path.png",
                *[f"ccd/{f}" for f in CCD_FIGURES]]
    assert doc.imgs == expected
    for src in doc.imgs:
        assert not Path(src).is_absolute()
        assert (out / src).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", src
    assert len(re.findall(r"<figcaption>", (out / "report.html").read_text())) == len(expected)
    moved = tmp_path / "elsewhere"
    shutil.copytree(out, moved)
    for src in Doc((moved / "report.html").read_text()).imgs:
        assert (moved / src).is_file()


def test_warning_box_follows_the_manifests(paper):
    out, doc, _ = paper
    for stage in ("single_factor", "steepest", "ccd"):
        man = json.loads((out / stage / "manifest.json").read_text())
        warned = bool(man.get("warnings") or man.get("adequacy_warnings") or (man.get("model") or {}).get("warnings"))
        assert bool(doc.sections[stage]["warnings"]) == warned, stage
    assert doc.sections["ccd"]["warnings"]  # the paper's model is not significant: it must say so


def test_identity_at_the_end(paper):
    out, doc, _ = paper
    ident = doc.tables[-1]
    assert ident["caption"].startswith("Engine and templates") and "report.html.j2 sha256:" in ident["caption"]
    assert ident["headers"] == ["Stage", "Engine", "Deck templates (hash)", "Results analysed"]
    man = json.loads((out / "ccd" / "manifest.json").read_text())
    assert row(ident, "Central composite design and response surface")["Deck templates (hash)"] == man["template_hash"]
    sf = json.loads((out / "single_factor" / "manifest.json").read_text())
    engine = row(ident, "Single-factor screening (one-way ANOVA)")["Engine"]
    assert engine.startswith("not available") or sf["engine"]["calib_lmp"] in engine


def test_report_renders_design_expert_outputs_when_present_and_falls_back_when_absent(tmp_path):
    """The ccd stage's ANOVA csv, fit statistics, intervals and adequacy warnings, from a fixture; then without."""
    out = tmp_path / "o"
    res = calib(["ccd", "--results", PAPER_DIR / "table5_ccd.csv", "--optimize", "--target", "199", "--out", out])
    assert res.code == 0, res.stderr
    d = out / "ccd"
    model = json.loads((d / "ccd_model.json").read_text())
    man = json.loads((d / "manifest.json").read_text())
    rows = [("Model", 8256.0, 5, 1651.2, 1.342, 0.3483), ("A", 1170.0, 1, 1170.0, 0.9508, 0.362),
            ("Residual", 8611.0, 7, 1230.2, None, None), ("Lack of Fit", 4416.0, 3, 1472.0, 1.403, 0.3644),
            ("Pure Error", 4195.0, 4, 1048.8, None, None), ("Cor Total", 16867.0, 12, None, None, 0.123456)]
    pd.DataFrame(rows, columns=["source", "sum_sq", "df", "mean_sq", "F", "p"]).to_csv(d / "ccd_anova.csv",
                                                                                    index=False)
    model["fit_statistics"] = {"std_dev": 35.07, "mean": 191.3, "cv_pct": 18.33, "press": None, "r2": 0.4895,
                               "adj_r2": 0.1248, "pred_r2": None, "adeq_precision": 7.777}
    model["optimum"]["ci95"], model["optimum"]["pi95"] = [162.6, 235.4], [108.4, 289.6]
    (d / "ccd_model.json").write_text(json.dumps(model))
    man["adequacy_warnings"] = ["fixture: predicted R² not defined"]
    man["warnings"] = ["model not adequate: fixture: predicted R² not defined"]
    (d / "manifest.json").write_text(json.dumps(man))
    assert calib(["report", out]).code == 0
    doc = Doc((out / "report.html").read_text())
    anova = doc.table("ANOVA for the quadratic model")
    assert [r[0] for r in Doc.body(anova)] == [r[0] for r in rows]
    assert row(anova, "Cor Total")["p-value"] == "" and row(anova, "Residual")["F-value"] == ""
    fit = doc.table("Fit statistics")
    assert row(fit, "Adeq Precision")["Value"] == "7.777" and row(fit, "PRESS")["Value"] == "n/a"
    pred = doc.table("Prediction at the chosen point")
    assert row(pred, "95 % confidence interval")["Value"] == "162.6 – 235.4"
    assert row(pred, "95 % prediction interval")["Value"] == "108.4 – 289.6"
    html_text = (out / "report.html").read_text()
    assert html_text.count("fixture: predicted R² not defined") == 1  # the prefixed copy is not repeated
    assert doc.sections["ccd"]["warnings"] and "adequacy check" in doc.sections["ccd"]["decision"]
    assert "None" not in " ".join(doc.text)

    # without any of them (an older ccd stage): the ANOVA from the model's own tables, no interval rows
    (d / "ccd_anova.csv").unlink()
    for k in ("fit_statistics", "anova", "anova_type3", "adequacy_warnings"):
        model.pop(k, None)
    for k in ("ci95", "pi95", "region", "outside_factorial_range"):
        model["optimum"].pop(k, None)
    (d / "ccd_model.json").write_text(json.dumps(model))
    man = {k: v for k, v in man.items() if k not in ("adequacy_warnings", "warnings")}
    man["model"] = model
    (d / "manifest.json").write_text(json.dumps(man))
    assert calib(["report", out]).code == 0
    doc = Doc((out / "report.html").read_text())
    anova = doc.table("ANOVA for the quadratic model")
    assert "Type II" in anova["caption"]
    assert float(row(anova, "Lack of Fit")["F-value"]) == pytest.approx(model["lack_of_fit_F"], rel=5e-4)
    assert float(row(anova, "Cor Total")["Sum of squares (N²)"]) == pytest.approx(
        float(((t := pd.read_csv(PAPER_DIR / "table5_ccd.csv"))["f_max_N"] - t["f_max_N"].mean()).pow(2).sum()),
        rel=5e-4)
    assert "95 % confidence interval" not in [r[0] for r in Doc.body(doc.table("Prediction at the chosen point"))]
    assert not doc.sections["ccd"]["warnings"]
    text = " ".join(doc.text)
    assert "None" not in text and "nan" not in text


def test_ccd_diagnostics_are_the_externally_studentized_residuals(tmp_path):
    res = calib(["ccd", "--results", PAPER_DIR / "table5_ccd.csv", "--out", tmp_path])
    assert res.code == 0, res.stderr
    diag = pd.read_csv(tmp_path / "ccd" / "ccd_diagnostics.csv")
    t5 = pd.read_csv(PAPER_DIR / "table5_ccd.csv")
    X, y, beta = quadratic(t5)
    n, p = X.shape
    h = np.diag(X @ np.linalg.solve(X.T @ X, X.T))
    e = y - X @ beta
    s2_i = (e @ e - e ** 2 / (1 - h)) / (n - p - 1)
    assert diag["studentized_external"].to_numpy() == pytest.approx(e / np.sqrt(s2_i * (1 - h)), rel=1e-6)
    assert diag["run"].tolist() == t5["run"].tolist()
    assert diag["ball_facet_kn"].to_numpy() == pytest.approx(t5["ball_facet_kn"].to_numpy(), rel=2e-4)
    for f in CCD_FIGURES:  # without --optimize: no target contour, but every diagnostic figure
        assert (tmp_path / "ccd" / f).stat().st_size > 10_000, f


def test_number_formats():
    from calib.stages.report import num, pval

    assert num(1.4034950208244532) == "1.403"
    assert num(20868.589557979394) == "20869"
    assert num(2e7) == "2e7" and num(8.185e-4) == "8.185e-4"
    assert num(None) == "n/a" and num(float("nan")) == "n/a" and num(5) == "5"
    assert pval(5.3e-6) == "< 0.0001" and pval(0.36199) == "0.3620" and pval(None) == "n/a"


def test_report_of_an_empty_folder_is_one_line(tmp_path):
    res = calib(["report", tmp_path])
    assert res.code != 0 and len(res.lines) == 1 and "no stage manifests" in res.lines[0]
    assert not (tmp_path / "report.html").exists()
