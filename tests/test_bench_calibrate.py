"""bench/bench_calibrate.py on its analytic stand-in (seconds, no engine): run counts of known designs and the
one-packing yardstick."""
import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("bench_calibrate", ROOT / "bench" / "bench_calibrate.py")
bench = importlib.util.module_from_spec(spec)
sys.modules["bench_calibrate"] = bench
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


boxes_spec = importlib.util.spec_from_file_location("calibrate_boxes", ROOT / "bench" / "calibrate_boxes.py")
boxes = importlib.util.module_from_spec(boxes_spec)
sys.modules["calibrate_boxes"] = boxes  # its dataclass needs its module registered
boxes_spec.loader.exec_module(boxes)


def test_emulator_is_deterministic_smooth_plus_roughness_and_boxes_straddle_the_target(tmp_path):
    """The emulator of one packing: fitted to run tables found under a folder (seed-1 rows only, duplicates once),
    the same point gives the same force twice, its smooth part follows the power law it was fitted to, and every
    sub-box it draws has the target inside its emulated range."""
    from calib.model.campaign import load

    camp = load(ROOT / "campaigns" / "bench_paper.toml")
    facs = tuple(camp.factors)
    g = np.random.default_rng(3)
    ten, coh = 10 ** g.uniform(np.log10(2.5e6), 7, 30), 10 ** g.uniform(np.log10(5e6), np.log10(2e7), 30)
    f = 199.0 * (ten / 5e6) ** 0.6 * (coh / 1e7) ** 0.3
    (tmp_path / "a").mkdir()
    pd.DataFrame({"pb_ten": ten, "pb_coh": coh, "seed": 1, "f_max_N": f}).to_csv(tmp_path / "a" / "calibrate.csv")
    pd.DataFrame({"pb_ten": ten[:5], "pb_coh": coh[:5], "seed": 2, "f_max_N": 1.0}).to_csv(
        tmp_path / "a" / "results.csv")  # another packing: ignored
    runs = boxes.engine_runs(tmp_path, ["pb_ten", "pb_coh"], 1)
    assert len(runs) == 30
    emu = boxes.Emulator.fit(runs, facs, 1)
    pt = pd.DataFrame({"pb_ten": [6e6, 6e6], "pb_coh": [1.2e7, 1.2e7], "seed": 1})
    a, b = emu(pt, "calibrate")["f_max_N"]
    assert a == b
    assert emu.smooth(pt)[0] == pytest.approx(199.0 * 1.2 ** 0.6 * 1.2 ** 0.3, rel=0.01)
    for _, sub in boxes.sub_boxes(facs, emu, 199.0, 5, 0.5, 1):
        corners = pd.DataFrame({"pb_ten": [sub[0].low, sub[0].high], "pb_coh": [sub[1].low, sub[1].high]})
        lo, hi = emu.smooth(corners)  # F rises with both factors: the corners bound the box's range
        assert lo < 199.0 < hi
