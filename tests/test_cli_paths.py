"""Paths of the command line that could fail silently: each must give one clean error line (no traceback), keep
every row of data, and never do nothing with exit 0. In-process (typer's CliRunner on calib.cli.app), no engine."""
import json
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from calib.data import paper_table
from tests.clirun import calib, check_clean_error

ROOT = Path(__file__).resolve().parents[1]
TABLE3 = paper_table("table3_steepest.csv")
TABLE5 = paper_table("table5_ccd.csv")
TABLE8 = paper_table("table8_verification.csv")
TINY = ROOT / "campaigns" / "tiny_campaign.toml"


def edit_csv(src: Path, dst: Path, line: int, col: str, text: str) -> Path:
    """Copy CSV ``src`` to ``dst`` with the cell at file line ``line`` (header = line 1), column ``col`` set."""
    lines = src.read_text().splitlines()
    header = lines[0].split(",")
    cells = lines[line - 1].split(",")
    cells[header.index(col)] = text
    lines[line - 1] = ",".join(cells)
    dst.write_text("\n".join(lines) + "\n")
    return dst


# ------------------------------------------------------------------ ccd --elimination printed a None pred R2
def test_ccd_elimination_prints_missing_statistics_as_na(tmp_path):
    res = calib(["ccd", "--results", TABLE5, "--elimination", "--alpha-out", "0.05", "--out", tmp_path / "o"])
    assert res.code == 0, res.stderr
    model = next(ln for ln in res.stdout.splitlines() if ln.startswith("Model "))
    assert model.split()[-2:] == ["n/a", "n/a"]  # every term eliminated: no model F test
    assert "removed AB (p 0.436), B^2 (p 0.209), B (p 0.763), A^2 (p 0.0984), A (p 0.385)" in res.stdout
    info = json.loads((tmp_path / "o" / "ccd" / "ccd_model.json").read_text())
    assert info["model_F"] is None and info["terms"][0]["term"] == "Intercept" and len(info["terms"]) == 1
    assert any("no F test" in ln for ln in res.lines)


# ------------------------------------------------------------------ Design-Expert's view of the CCD on the console
def test_ccd_console_anova_fit_statistics_and_intervals(tmp_path):
    res = calib(["ccd", "--results", TABLE5, "--optimize", "--target", "199", "--out", tmp_path])
    assert res.code == 0, res.stderr
    out = res.stdout.splitlines()
    head = out.index(next(ln for ln in out if ln.startswith("source")))
    assert out[head].split() == ["source", "sum_sq", "df", "mean_sq", "F", "p"]
    assert [ln.split("  ")[0].strip() for ln in out[head + 1:head + 11]] == [
        "Model", "A", "B", "AB", "A^2", "B^2", "Residual", "Lack of Fit", "Pure Error", "Cor Total"]
    assert out[head + 1].split() == ["Model", "8256", "5", "1651", "1.342", "0.3483"]
    assert out[head + 10].split() == ["Cor", "Total", "16867", "12"]
    stats = "\n".join(out)
    for cell in ("Std. Dev.  35.07", "C.V. %     18.33", "Predicted R²    -1.250", "Adeq Precision   4.226"):
        assert cell in stats, cell
    assert "predicted f_max_N 199.0  95% CI [162.6, 235.4]  95% PI [108.4, 289.6]" in stats
    assert "adequate: no" in stats
    warn = [ln for ln in res.lines if "not adequate" in ln]
    assert len(warn) == 2 and all(ln.startswith("warning: model not adequate: ") for ln in warn)
    assert "p = 0.348 > 0.05" in warn[0] and "predicted R² = -1.25 < 0" in warn[1]


def test_ccd_region_default_sphere_and_the_factorial_range_warning(tmp_path):
    out = tmp_path / "o"
    check_clean_error(calib(["ccd", "--results", TABLE5, "--optimize", "--target", "245", "--out", out]), out,
                      "rotatable sphere (radius 1.414)", "max 240.9", "--region axial")
    res = calib(["ccd", "--results", TABLE5, "--optimize", "--target", "245", "--region", "axial", "--out", out])
    assert res.code == 0, res.stderr
    warn = [ln for ln in res.lines if "factorial range" in ln]
    assert len(warn) == 1 and "B_coded = -1.414" in warn[0] and "radius 1.484" in warn[0]
    man = json.loads((out / "ccd" / "manifest.json").read_text())
    assert man["model"]["optimum"]["outside_factorial_range"] is True
    assert man["model"]["optimum"]["region"]["name"] == "axial"
    assert any("factorial range" in w for w in man["warnings"])
    res = calib(["ccd", "--results", TABLE5, "--optimize", "--target", "199", "--region", "cube", "--out", out])
    assert res.code == 0 and not any("factorial range" in ln for ln in res.lines)
    assert "factorial cube" in res.stdout


# ------------------------------------------------------------------ bad cells in --results were dropped silently
@pytest.mark.parametrize("line,col,text,shown", [
    (6, "f_max_N", "abc", "'abc'"),      # non-numeric response
    (6, "f_max_N", "nan", "'nan'"),      # NaN response
    (3, "f_max_N", "", "empty"),         # empty response
    (4, "A_coded", "x", "'x'"),          # non-numeric coded factor
    (9, "B_coded", "", "empty"),         # missing coded factor
    (5, "ball_facet_kn", "12929x", "'12929x'"),  # typo in an actual-value column (the optimum's actual values)
])
def test_ccd_results_bad_cell_is_an_error(tmp_path, line, col, text, shown):
    bad = edit_csv(TABLE5, tmp_path / "t5.csv", line, col, text)
    out = tmp_path / "o"
    msg = check_clean_error(calib(["ccd", "--results", bad, "--optimize", "--target", "199", "--out", out]), out,
                            "t5.csv", f"line {line}", f"column {col}", shown, "--drop-bad-rows")
    assert msg.startswith("error: ")


def test_ccd_results_drop_bad_rows_warns_and_lists_them(tmp_path):
    bad = edit_csv(TABLE5, tmp_path / "t5.csv", 6, "f_max_N", "abc")
    bad = edit_csv(bad, bad, 9, "B_coded", "")
    out = tmp_path / "o"
    res = calib(["ccd", "--results", bad, "--optimize", "--target", "199", "--out", out, "--drop-bad-rows"])
    assert res.code == 0, res.stderr
    warn = [ln for ln in res.lines if "--drop-bad-rows" in ln]
    assert len(warn) == 1 and warn[0].startswith("warning: ")
    assert "left out 2 row(s)" in warn[0] and "line 6 (f_max_N 'abc')" in warn[0]
    assert "line 9 (B_coded empty)" in warn[0]
    info = json.loads((out / "ccd" / "ccd_model.json").read_text())
    assert info["n_runs"] == 11 and any("line 6" in w for w in info["warnings"])
    assert len(pd.read_csv(out / "ccd" / "ccd_design.csv")) == 11


def test_single_factor_results_bad_cell(tmp_path):
    t = pd.DataFrame({"factor": ["pb_ten"] * 6 + ["ball_facet_kn"] * 6,
                      "pb_ten": [5e4, 5e4, 1e5, 1e5, 2e5, 2e5] + [1e5] * 6,
                      "ball_facet_kn": [2e4] * 6 + [1e4, 1e4, 2e4, 2e4, 4e4, 4e4],
                      "seed": [1, 2] * 6, "f_max_N": [1.0, 1.1, 2.0, 2.1, 3.0, 3.2, 1.5, 1.4, 2.0, 2.2, 2.5, 2.4]})
    t.to_csv(tmp_path / "sf.csv", index=False)
    bad = edit_csv(tmp_path / "sf.csv", tmp_path / "bad.csv", 10, "ball_facet_kn", "2e4?")
    out = tmp_path / "o"
    check_clean_error(calib(["single-factor", TINY, "--results", bad, "--out", out]), out,
                      "bad.csv", "line 10", "ball_facet_kn", "'2e4?'")
    res = calib(["single-factor", TINY, "--results", bad, "--out", out, "--drop-bad-rows"])
    assert res.code == 0, res.stderr
    assert any(ln.startswith("warning: ") and "line 10 (ball_facet_kn '2e4?')" in ln for ln in res.lines)


def test_verify_measured_bad_cell(tmp_path):
    bad = edit_csv(TABLE8, tmp_path / "m.csv", 3, "f_max_experiment_N", "n/a")
    out = tmp_path / "o"
    res = calib(["verify", ROOT / "campaigns" / "zheng2021_campaign.toml", "--measured", bad,
                 "--results", TABLE8, "--out", out])
    check_clean_error(res, out, "m.csv", "line 3", "f_max_experiment_N", "'n/a'")


# ------------------------------------------------------------------ steepest dropped a whole factor silently
def test_steepest_results_bad_factor_cell_is_an_error(tmp_path):
    bad = edit_csv(TABLE3, tmp_path / "t3.csv", 5, "ball_facet_ks", "1.25e5x")
    out = tmp_path / "o"
    check_clean_error(calib(["steepest", "--results", bad, "--target", "199", "--out", out]), out,
                      "t3.csv", "line 5", "column ball_facet_ks", "'1.25e5x'", "--drop-bad-rows")
    bad = edit_csv(TABLE3, tmp_path / "t3e.csv", 2, "ball_facet_kn", "")
    check_clean_error(calib(["steepest", "--results", bad, "--target", "199", "--out", out]), out,
                      "t3e.csv", "line 2", "column ball_facet_kn", "empty")


def test_steepest_results_drop_bad_rows_keeps_the_factor(tmp_path):
    bad = edit_csv(TABLE3, tmp_path / "t3.csv", 5, "ball_facet_ks", "1.25e5x")
    out = tmp_path / "o"
    res = calib(["steepest", "--results", bad, "--target", "199", "--out", out, "--drop-bad-rows"])
    assert res.code == 0, res.stderr
    assert any(ln.startswith("warning: ") and "line 5 (ball_facet_ks '1.25e5x')" in ln for ln in res.lines)
    man = json.loads((out / "steepest" / "manifest.json").read_text())
    assert set(man["ccd_levels"]) == {"ball_facet_kn", "ball_facet_ks"}  # the factor is kept, step 4 is not
    assert [r["step"] for r in man["table"]] == [1, 2, 3, 5]


# ------------------------------------------------------------------ --optimize without --target did nothing
def test_ccd_optimize_needs_a_target(tmp_path):
    out = tmp_path / "o"
    check_clean_error(calib(["ccd", "--results", TABLE5, "--optimize", "--out", out]), out, "--optimize",
                      "--target")


# ------------------------------------------------------------------ "success": "True" (a string) in ccd_model.json
def test_ccd_model_json_success_is_a_boolean(tmp_path):
    res = calib(["ccd", "--results", TABLE5, "--optimize", "--target", "199", "--out", tmp_path])
    assert res.code == 0, res.stderr
    text = (tmp_path / "ccd" / "ccd_model.json").read_text()
    info = json.loads(text)
    assert info["optimum"]["success"] is True
    man = json.loads((tmp_path / "ccd" / "manifest.json").read_text())
    assert man["model"]["optimum"]["success"] is True
    assert '"True"' not in text and '"False"' not in text


# ------------------------------------------------------------------ a spec with non-UTF-8 bytes: traceback
@pytest.mark.parametrize("verb", [["run"], ["single-factor"], ["calibrate"]])
def test_spec_not_utf8(tmp_path, verb):
    spec = tmp_path / "latin1.toml"
    spec.write_bytes("[straw]\n# diamètre\ndiameter_mm = 6.0\n".encode("latin-1"))
    out = tmp_path / "o"
    check_clean_error(calib([*verb, spec, "--out", out]), out, "latin1.toml", "UTF-8")


# ------------------------------------------------------------------ `calib run` refused every campaign
def test_run_accepts_a_campaign_file(tmp_path):
    from calib.model import campaign
    from calib.stages.run import load_with_overrides

    for name in ("tiny_campaign.toml", "loop_tiny.toml", "zheng2021_campaign.toml", "loop_paper.toml"):
        path = ROOT / "campaigns" / name
        s = load_with_overrides(path, ["pb_ten=1e5"])
        assert s.params == {**campaign.load(path).model.params, "pb_ten": 1e5}, name
    # on the CLI it gets as far as the engine (here: none installed), not "unknown section [campaign]"
    out = tmp_path / "o"
    res = calib(["run", TINY, "--out", out],
                env={"CALIB_ENGINE": "", "CALIB_LIGGGHTS": str(tmp_path / "no-liggghts"),
                     "CALIB_CACHE": str(tmp_path / "cache")})
    check_clean_error(res, out, "LIGGGHTS")
    assert "[campaign]" not in res.stderr


def test_run_on_a_campaign_still_validates_it(tmp_path):
    text = TINY.read_text().replace("[campaign]", "[campaign]\nnot_a_key = 1", 1)
    spec = tmp_path / "camp.toml"
    spec.write_text(text)
    out = tmp_path / "o"
    check_clean_error(calib(["run", spec, "--out", out]), out, "camp.toml", "not_a_key")


def test_run_help_says_spec_or_campaign():
    res = calib(["run", "--help"])
    assert res.code == 0 and "run-spec TOML, or a campaign TOML" in " ".join(res.stdout.split())


# ------------------------------------------------------------------ bench scripts
def test_bench_scripts_give_one_line_for_a_user_error(capsys):
    from calib.cli import script_main
    from calib.errors import EngineError, SpecError

    def bad_spec():
        raise SpecError("x.toml: [bond].pb_ten must be a number, got 'a'; give e.g. 5e6")

    assert script_main(bad_spec) == 2
    assert capsys.readouterr().err == "error: x.toml: [bond].pb_ten must be a number, got 'a'; give e.g. 5e6\n"
    assert script_main(lambda: (_ for _ in ()).throw(EngineError("no engine"))) == 3
    assert script_main(lambda: 0) == 0 and script_main(lambda: None) == 0
    with pytest.raises(ZeroDivisionError):  # a bug keeps its traceback
        script_main(lambda: 1 / 0)
    res = subprocess.run([sys.executable, str(ROOT / "bench" / "bench_run.py"), "--spec", str(ROOT / "nope.toml")],
                         capture_output=True, text=True)
    assert res.returncode == 2 and "nope.toml" in res.stderr and "Traceback" not in res.stderr


def test_the_run_line_says_when_f_max_comes_after_the_straw_was_severed():
    """A complete cut whose peak comes after the straw was first severed is the blade pressing a fragment: the one
    line `calib run` prints says so; a peak before it, or an incomplete cut, prints as before."""
    from calib.stages.run import summary_line

    s = {"f_max_N": 9.09, "displacement_at_f_max_mm": 8.45, "cut_complete": True, "severed_at_mm": 7.96,
         "bonds_broken": 1409, "bonds_total": 3640, "particles": 977, "solid_fraction": 0.636, "dt_s": 3.56e-7,
         "steps": 51221}
    assert "F_max = 9.09 N at 8.45 mm (AFTER the straw was severed at 7.96 mm: a fragment pressed" in summary_line(s)
    assert "AFTER" not in summary_line({**s, "displacement_at_f_max_mm": 2.1})
    assert "AFTER" not in summary_line({**s, "cut_complete": False, "severed_at_mm": None})
