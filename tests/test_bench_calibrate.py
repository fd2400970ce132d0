"""bench/bench_calibrate.py on its analytic stand-in (seconds, no engine): run counts of known designs and the
one-packing yardstick."""
import importlib.util
import json
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("bench_calibrate", ROOT / "bench" / "bench_calibrate.py")
bench = importlib.util.module_from_spec(spec)
spec.loader.exec_module(bench)


@pytest.fixture(scope="module")
def one_packing(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench")
    rc = bench.main(["--response", "analytic", "--spec", str(ROOT / "campaigns" / "bench_paper.toml"), "--jobs", "2",
                     "--one-packing", "--methods", "calib,paper", "--out", str(out)])
    assert rc == 0
    return {r["method"]: r for r in json.loads((out / "analytic" / "bench.json").read_text())}, out / "analytic"


def test_paper_workflow_spends_its_whole_design(one_packing):
    """2 factors x 5 levels x 3 seeds (screening) + 6 steps x 3 seeds (steepest) + 13 (rotatable CCD, 5 centre
    points) + 3 (verification at the optimum) = 64 runs, whatever the response."""
    rows, out = one_packing
    assert rows["paper workflow"]["runs"] == 30 + 18 + 13 + 3
    assert rows["paper workflow"]["stopped"] == "verification done"
    for stage, n in (("single_factor", 30), ("steepest", 18), ("ccd", 13), ("ccd_verify", 3)):
        assert len(pd.read_csv(out / "paper" / stage / "results.csv")) == n


def test_one_packing_check_is_the_answer_run_itself(one_packing):
    """calib on one packing: every run on seed 1, and the yardstick (the run at the answer on that packing) is the
    deterministic answer run, so check |error| equals calib's own final error."""
    rows, out = one_packing
    r = rows["calib calibrate"]
    assert r["stopped"] == "target met" and r["runs"] <= 20
    assert r["check_n"] == 1 and r["check_error"] == pytest.approx(r["error"], rel=1e-9) and r["error"] <= 0.02
    runs = pd.read_csv(out / "calib" / "calibrate" / "calibrate.csv")
    assert set(runs["seed"]) == {1} and len(runs) == r["runs"]
