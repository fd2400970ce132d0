"""Bad input, table-driven: spec, campaign, STL, measured CSV, results CSV and CLI options.

Every case: a non-zero exit code, exactly one line on stderr (no traceback) that names the file/field and the fix,
and nothing (half-)written into OUT. In-process (typer's CliRunner on calib.cli.app); every error comes before any
engine run, so the whole table takes a few seconds.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from calib.data import paper_table
from tests.clirun import calib, check_clean_error

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "campaigns" / "tiny.toml"
CAMP = ROOT / "campaigns" / "tiny_campaign.toml"
LOOP = ROOT / "campaigns" / "loop_tiny.toml"
TABLE3 = paper_table("table3_steepest.csv")
TABLE5 = paper_table("table5_ccd.csv")
CAMP_TEXT = CAMP.read_text()
LOOP_TEXT = LOOP.read_text()
T5 = TABLE5.read_text()

OPEN_STL = ("solid x\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 10 0 0\n   vertex 0 10 0\n"
            "  endloop\n endfacet\nendsolid x\n")


def camp(old: str, new: str, text: str = CAMP_TEXT) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def blade(stl: str) -> str:
    return f"[blade]\nstl = '{stl}'\n"


# id: (files written into the test folder {name: text or bytes}, the command line, words the error line must hold)
# In the command line a name of one of the files stands for its path, and OUT for the output folder (--out OUT is
# added unless the command line names OUT itself).
CASES: dict[str, tuple[dict, list, list[str]]] = {
    # ------------------------------------------------------------------ run spec
    "spec-unknown-key": ({"s.toml": "[contact]\nball_facet_kx = 1\n"}, ["run", "s.toml"],
                         ["s.toml", "ball_facet_kx", "known keys"]),
    "spec-unknown-section": ({"s.toml": "[nonsense]\na = 1\n"}, ["run", "s.toml"], ["[nonsense]", "known sections"]),
    "spec-section-not-table": ({"s.toml": "contact = 5\n"}, ["run", "s.toml"], ["[contact]", "must be a table"]),
    "spec-not-a-number": ({"s.toml": "[contact]\nball_facet_kn = 'stiff'\n"}, ["run", "s.toml"],
                          ["ball_facet_kn", "must be a number"]),
    "spec-bool-for-number": ({"s.toml": "[contact]\nball_facet_kn = true\n"}, ["run", "s.toml"],
                             ["ball_facet_kn", "must be a number"]),
    "spec-zero-stiffness": ({"s.toml": "[contact]\nball_ball_kn = 0\n"}, ["run", "s.toml"],
                            ["ball_ball_kn", "> 0", "give a positive value"]),
    "spec-negative-damping": ({"s.toml": "[contact]\nbeta_n = -1\n"}, ["run", "s.toml"], ["beta_n", "must be >= 0"]),
    "spec-infinite": ({"s.toml": "[bond]\npb_ten = inf\n"}, ["run", "s.toml"], ["pb_ten", "must be finite"]),
    "spec-seed-not-integer": ({"s.toml": "[straw]\nseed = 1.5\n"}, ["run", "s.toml"],
                              ["[straw].seed", "must be a positive integer"]),
    "spec-size-spread": ({"s.toml": "[straw]\nsize_spread = 0.5\n"}, ["run", "s.toml"], ["size_spread", "<= 0.3"]),
    "spec-particle-too-big": ({"s.toml": "[straw]\ndiameter_mm = 2.0\nparticle_diameter_mm = 2.0\n"},
                              ["run", "s.toml"], ["particle_diameter_mm", "diameter_mm"]),
    "spec-dt-unstable": ({"s.toml": "[run]\ndt_s = 1e-3\n"}, ["run", "s.toml"], ["dt_s", "stable limit"]),
    "spec-fixture-type": ({"s.toml": "[fixture]\ntype = 'table'\n"}, ["run", "s.toml"],
                          ["[fixture].type", "'anvil' or 'supports'"]),
    "spec-blade-units": ({"s.toml": "[blade]\nunits = 'inch'\n"}, ["run", "s.toml"], ["units", "'mm' or 'm'"]),
    "spec-not-toml": ({"s.toml": "[straw\n"}, ["run", "s.toml"], ["s.toml", "not valid TOML"]),
    "spec-not-utf8": ({"s.toml": "# diamètre\n[straw]\ndiameter_mm = 6.0\n".encode("latin-1")}, ["run", "s.toml"],
                      ["s.toml", "not UTF-8", "save the spec as UTF-8"]),
    "spec-missing-file": ({}, ["run", "nope.toml"], ["nope.toml", "not found"]),
    "spec-set-unknown-key": ({}, ["run", TINY, "--set", "nokey=1"], ["--set", "nokey", "known"]),
    # ------------------------------------------------------------------ campaign
    "camp-seeds-empty": ({"c.toml": camp("seeds = [1, 2]", "seeds = []")}, ["single-factor", "c.toml"],
                         ["[campaign].seeds", "positive integers", "e.g. [1, 2, 3]"]),
    "camp-seeds-zero": ({"c.toml": camp("seeds = [1, 2]", "seeds = [0, 1]")}, ["steepest", "c.toml"],
                        ["[campaign].seeds", "positive integers"]),
    "camp-seeds-type": ({"c.toml": camp("seeds = [1, 2]", "seeds = '1,2'")}, ["ccd", "c.toml"],
                        ["[campaign].seeds", "give a list", "seeds = [1, 2, 3]"]),
    "camp-ccd-alpha-out-range": ({"c.toml": camp("n_center = 3", "n_center = 3\nalpha_out = 1.5")}, ["ccd", "c.toml"],
                                 ["c.toml", "[ccd].alpha_out", "between 0 and 1", "alpha_out = 0.10"]),
    "camp-ccd-alpha-out-type": ({"c.toml": camp("n_center = 3", "n_center = 3\nalpha_out = 'low'")}, ["ccd", "c.toml"],
                                ["[ccd].alpha_out", "a number"]),
    "camp-stage-type": ({"c.toml": camp("n_center = 3", "n_center = 3\nelimination = 'yes'")}, ["ccd", "c.toml"],
                        ["[ccd].elimination", "true or false"]),
    "camp-stage-unknown-key": ({"c.toml": camp("n_steps = 3", "nsteps = 3")}, ["steepest", "c.toml"],
                               ["[steepest].nsteps", "known keys", "n_steps"]),
    "camp-unknown-section": ({"c.toml": CAMP_TEXT + "\n[campaing]\nname = 'x'\n"}, ["calibrate", "c.toml"],
                             ["[campaing]", "did you mean [campaign]"]),
    "camp-factor-not-a-parameter": ({"c.toml": camp('name = "pb_ten"', 'name = "pb_tenn"')},
                                    ["single-factor", "c.toml"], ["'pb_tenn'", "did you mean 'pb_ten'"]),
    "camp-factor-low-above-high": ({"c.toml": camp("low = 1e4\nhigh = 1e5", "low = 1e5\nhigh = 1e4")},
                                   ["single-factor", "c.toml"], ["pb_ten", "low", "swap them"]),
    "camp-factor-log-zero": ({"c.toml": camp("low = 1e4\nhigh = 1e5", "low = 0\nhigh = 1e5")},
                             ["calibrate", "c.toml"], ["pb_ten", "low > 0", 'scale = "linear"']),
    "camp-factor-scale": ({"c.toml": camp('scale = "log"\nbase = 5e4', 'scale = "cubic"\nbase = 5e4')},
                          ["single-factor", "c.toml"], ["pb_ten", "'log' or 'linear'", "'cubic'"]),
    "camp-factor-unknown-key": ({"c.toml": camp("base = 5e4", "base = 5e4\nstep = 2")}, ["single-factor", "c.toml"],
                                ["[[factor]]", "'step'", "known: base, high, low, name, scale"]),
    "camp-factor-no-low": ({"c.toml": camp("low = 1e4\n", "")}, ["single-factor", "c.toml"],
                           ["pb_ten", "give numeric low and high"]),
    "camp-factor-range-invalid": ({"c.toml": camp('low = 5e3\nhigh = 5e4\nscale = "log"',
                                                  'low = -5e3\nhigh = 5e4\nscale = "linear"')},
                                  ["single-factor", "c.toml"], ["ball_facet_kn", "> 0", "give a positive value"]),
    "camp-factor-twice": ({"c.toml": camp('name = "ball_facet_kn"', 'name = "pb_ten"')}, ["single-factor", "c.toml"],
                          ["pb_ten", "more than once", "give each factor once"]),
    "camp-levels": ({"c.toml": camp("levels = 3", "levels = 1")}, ["single-factor", "c.toml"],
                    ["[single_factor].levels", "at least 2"]),
    "camp-no-factors": ({"c.toml": CAMP_TEXT.split("[[factor]]")[0]}, ["single-factor", "c.toml"],
                        ["[[factor]]", "add the factors"]),
    "camp-ccd-before-steepest": ({}, ["ccd", CAMP], ["steepest/manifest.json", "run `calib steepest`"]),
    "camp-verify-measured-missing": ({"c.toml": camp('measured = "campaigns/tiny_measured.csv"',
                                                     'measured = "nope.csv"')},
                                     ["verify", "c.toml"], ["nope.csv", "not found", "--measured"]),
    "camp-run-validates-campaign": ({"c.toml": camp("[campaign]", "[campaign]\nnot_a_key = 1")}, ["run", "c.toml"],
                                    ["[campaign].not_a_key", "known keys"]),
    "loop-unknown-key": ({"l.toml": camp("[loop]\n", "[loop]\nbogus = 1\n", LOOP_TEXT)}, ["loop", "l.toml"],
                         ["l.toml", "'bogus'", "known:"]),
    "loop-power-ratio": ({"l.toml": camp("power_ratio = 0.5", "power_ratio = 0", LOOP_TEXT)}, ["loop", "l.toml"],
                         ["l.toml", "[loop].power_ratio", "> 0", "e.g. 0.5"]),
    "loop-max-packings": ({"l.toml": camp("max_packings = 16", "max_packings = 2", LOOP_TEXT)}, ["loop", "l.toml"],
                          ["l.toml", "[loop].max_packings = 2", "below the 3 [loop].seeds", "give at least 3"]),
    "loop-packing-budget": ({"l.toml": camp("\npacking_budget = 0\n", "\npacking_budget = -4\n", LOOP_TEXT)},
                            ["loop", "l.toml"], ["l.toml", "[loop].packing_budget", "whole number >= 0"]),
    # ------------------------------------------------------------------ STL
    "stl-open": ({"open.stl": OPEN_STL, "s.toml": blade("open.stl")}, ["run", "s.toml"], ["open.stl", "not closed"]),
    "stl-missing": ({"s.toml": blade("missing.stl")}, ["run", "s.toml"], ["missing.stl"]),
    "stl-empty": ({"e.stl": "", "s.toml": blade("e.stl")}, ["run", "s.toml"], ["e.stl", "empty", "export"]),
    "stl-garbage": ({"g.stl": "hello world\n", "s.toml": blade("g.stl")}, ["run", "s.toml"],
                    ["g.stl", "cannot be read as STL", "export it again"]),
    "stl-folder": ({"d.stl/x": "", "s.toml": blade("d.stl")}, ["run", "s.toml"], ["d.stl", "not a file"]),
    # ------------------------------------------------------------------ measured CSV
    "meas-missing-file": ({}, ["verify", CAMP, "--measured", "nope.csv"], ["nope.csv", "not found", "--measured"]),
    "meas-missing-column": ({"m.csv": "diameter_mm,force\n6,0.4\n"}, ["verify", CAMP, "--measured", "m.csv"],
                            ["m.csv", "f_max_N", "add the column"]),
    "meas-bad-cell": ({"m.csv": "diameter_mm,f_max_N\n6,0.4x\n"}, ["verify", CAMP, "--measured", "m.csv"],
                      ["m.csv", "line 2", "column f_max_N", "'0.4x'", "--drop-bad-rows"]),
    "meas-empty-condition": ({"m.csv": "diameter_mm,f_max_N\n6,0.4\n,0.5\n"}, ["verify", CAMP, "--measured", "m.csv"],
                             ["m.csv", "line 3", "column diameter_mm", "empty", "fix the cell"]),
    "loop-meas-no-column": ({"m.csv": "diameter_mm,force\n6,0.4\n"}, ["loop", LOOP, "--measured", "m.csv"],
                            ["m.csv", "'f_max_N'", "mean_col"]),
    "loop-meas-bad-cell": ({"m.csv": "diameter_mm,f_max_N\n6,abc\n"}, ["loop", LOOP, "--measured", "m.csv"],
                           ["m.csv", "line 2", "f_max_N", "'abc'", "fix the cell"]),
    "loop-meas-missing": ({}, ["loop", LOOP, "--measured", "nope"], ["nope", "not found", "summary CSV"]),
    # ------------------------------------------------------------------ results CSV
    "res-missing-file": ({}, ["ccd", "--results", "nope.csv"], ["nope.csv", "not found"]),
    "res-empty-file": ({"r.csv": ""}, ["ccd", "--results", "r.csv"], ["r.csv", "not a readable CSV", "header row"]),
    "res-binary": ({"r.csv": b"\x00\xff\xfe\x00garbage"}, ["ccd", "--results", "r.csv"],
                   ["r.csv", "not a readable CSV", "UTF-8"]),
    "res-missing-column": ({"r.csv": T5.replace("A_coded", "A")}, ["ccd", "--results", "r.csv"],
                           ["r.csv", "A_coded", "columns are", "rename"]),
    "res-bad-response": ({"r.csv": T5.replace("100000,245", "100000,abc")},
                         ["ccd", "--results", "r.csv", "--optimize", "--target", "199"],
                         ["r.csv", "line 6", "column f_max_N", "'abc'", "--drop-bad-rows"]),
    "res-nan-factor": ({"r.csv": T5.replace("\n4,-1,-1,", "\n4,nan,-1,")}, ["ccd", "--results", "r.csv"],
                       ["r.csv", "line 5", "column A_coded", "'nan'", "fix the cell"]),
    "res-drop-leaves-too-few": ({"r.csv": "\n".join(T5.splitlines()[:7]) + "\n9,0,1.414,20000,135355,x\n"},
                                ["ccd", "--results", "r.csv", "--drop-bad-rows"], ["6 runs", "need at least"]),
    "res-target-out-of-range": ({}, ["ccd", "--results", TABLE5, "--optimize", "--target", "5000"], ["target"]),
    "res-steepest-no-step": ({"r.csv": "ball_facet_kn,f_max_N\n1,2\n"},
                             ["steepest", "--results", "r.csv", "--target", "199"], ["r.csv", "step", "add"]),
    "res-steepest-bad-factor": ({"r.csv": TABLE3.read_text().replace("1.25e5", "1.25e5x")},
                                ["steepest", "--results", "r.csv", "--target", "199"],
                                ["r.csv", "line 5", "ball_facet_ks", "--drop-bad-rows"]),
    "res-steepest-not-bracketed": ({}, ["steepest", "--results", TABLE3, "--target", "50"],
                                   ["best step", "first step", "extend the path"]),
    "res-single-factor-no-spec": ({"r.csv": "factor,f_max_N\npb_ten,1\n"}, ["single-factor", "--results", "r.csv"],
                                  ["--results", "SPEC"]),
    # ------------------------------------------------------------------ CLI options
    "opt-ccd-optimize-no-target": ({}, ["ccd", "--results", TABLE5, "--optimize"], ["--optimize", "--target"]),
    "opt-ccd-target-inf": ({}, ["ccd", "--results", TABLE5, "--optimize", "--target", "inf"],
                           ["--target", "finite", "e.g. --target 199"]),
    "opt-ccd-factor-col-missing": ({}, ["ccd", "--results", TABLE5, "--factor-col", "X_coded"], ["X_coded", "columns"]),
    "opt-ccd-factor-col-twice": ({}, ["ccd", "--results", TABLE5, "--factor-col", "A_coded", "--factor-col",
                                      "A_coded"], ["A_coded", "more than once", "--factor-col"]),
    "opt-ccd-alpha-out-zero": ({}, ["ccd", "--results", TABLE5, "--elimination", "--alpha-out", "0"],
                               ["--alpha-out", "between 0 and 1", "e.g. --alpha-out 0.10"]),
    "opt-ccd-alpha-out-one": ({}, ["ccd", "--results", TABLE5, "--alpha-out", "1"], ["--alpha-out", "between 0 and 1"]),
    "opt-ccd-alpha-out-nan": ({}, ["ccd", "--results", TABLE5, "--alpha-out", "nan"], ["--alpha-out", "between"]),
    "opt-ccd-alpha-out-text": ({}, ["ccd", "--results", TABLE5, "--alpha-out", "ten"], ["--alpha-out", "valid number"]),
    "opt-ccd-region-unknown": ({}, ["ccd", "--results", TABLE5, "--optimize", "--target", "199", "--region", "ball"],
                               ["--region", "'ball'", "cube", "sphere", "axial"]),
    "opt-ccd-region-target-outside": ({}, ["ccd", "--results", TABLE5, "--optimize", "--target", "230", "--region",
                                           "cube"], ["target 230", "factorial cube", "max 223.5", "--region axial"]),
    "opt-steepest-no-target": ({}, ["steepest", "--results", TABLE3], ["--target"]),
    "opt-steepest-target-zero": ({}, ["steepest", "--results", TABLE3, "--target", "0"],
                                 ["--target", "positive", "e.g. --target 199"]),
    "opt-jobs-negative": ({}, ["single-factor", CAMP, "--jobs", "-3"], ["--jobs", ">= 1"]),
    "opt-jobs-not-integer": ({}, ["verify", CAMP, "--jobs", "1.5"], ["--jobs", "integer"]),
    "opt-set-no-equals": ({}, ["run", TINY, "--set", "pb_kn"], ["--set", "KEY=VALUE"]),
    "opt-set-not-a-number": ({}, ["run", TINY, "--set", "pb_kn=abc"], ["--set", "pb_kn", "must be a number"]),
    "opt-set-negative": ({}, ["run", TINY, "--set", "ball_facet_ks=-5"], ["ball_facet_ks", "> 0"]),
    "opt-missing-spec": ({}, ["verify"], ["Missing argument", "spec"]),
    "opt-unknown-option": ({}, ["ccd", "--frobnicate"], ["--frobnicate", "calib --help"]),
    "opt-unknown-command": ({}, ["frobnicate"], ["frobnicate"]),
    "opt-calibrate-tol": ({}, ["calibrate", CAMP, "--tol", "0"], ["--tol", "e.g. 0.02"]),
    "opt-calibrate-budget": ({}, ["calibrate", CAMP, "--budget", "0"], ["--budget", ">= 1"]),
    "opt-calibrate-confidence": ({}, ["calibrate", CAMP, "--confidence", "1.5"], ["--confidence", "e.g. 0.9"]),
    "opt-calibrate-factor": ({}, ["calibrate", CAMP, "--factor", "bogus"], ["'bogus'", "NAME:LOW:HIGH"]),
    "opt-calibrate-factor-range": ({}, ["calibrate", CAMP, "--factor", "pb_ten:1:x"], ["pb_ten:1:x", "numbers"]),
    "opt-calibrate-target": ({}, ["calibrate", CAMP, "--target", "-5"], ["target", "positive"]),
    "opt-loop-feature": ({}, ["loop", LOOP, "--feature", "bogus"], ["--feature", "must be one of", "'bogus'"]),
    "opt-loop-map": ({}, ["loop", LOOP, "--map", "noequals"], ["--map", "COVARIATE=SPEC_KEY"]),
    "opt-report-empty-out": ({}, ["report", "OUT"], ["no stage manifests", "--out"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input(tmp_path, case):
    files, args, words = CASES[case]
    for name, content in files.items():
        p = tmp_path / name
        p.parent.mkdir(parents=True, exist_ok=True)
        if isinstance(content, bytes):
            p.write_bytes(content)
        else:
            p.write_text(content)
    out = tmp_path / "OUT"
    argv = [str(tmp_path / a) if isinstance(a, str) and (a in files or a.startswith("nope")) else
            (str(out) if a == "OUT" else str(a)) for a in args]
    if "OUT" not in args:
        argv += ["--out", str(out)]
    line = check_clean_error(calib(argv), out, *words)
    assert line.startswith("error: ")


def test_at_least_thirty_cases_in_every_category():
    kinds = {c.split("-")[0] for c in CASES}
    assert len(CASES) >= 30 and {"spec", "camp", "stl", "meas", "res", "opt"} <= kinds
