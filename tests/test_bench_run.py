"""bench/bench_run.py's side-by-side table on made-up runs: the paired difference, its median, the packings within
1 %, the step ratio and the count of incomplete cuts against values computed here by hand; and which runs of a
call were reused from the store."""
from __future__ import annotations

from types import SimpleNamespace

import pandas as pd
import pytest
from scipy import stats

from bench.bench_run import compare, report_rows


def runs() -> pd.DataFrame:
    today = [1.00, 2.00, 3.00, 4.00]
    new = [1.005, 1.90, 3.30, 4.02]
    rows = []
    for setting, f, steps, complete in (("today", today, 100, [True] * 4), ("new", new, 25, [True, True, False, True])):
        for seed, (fm, ok) in enumerate(zip(f, complete), start=1):
            rows.append({"setting": setting, "diameter_mm": 6.0, "seed": seed, "f_max_N": fm, "bonds_broken": 10 * seed,
                         "steps": steps + seed, "wall_s": steps / 10, "cut_complete": ok,
                         "steps_before_contact": 10.0, "steps_after_sever": 0.0,
                         "peak_after_sever": None if not ok else (setting == "new" and seed == 4)})
    return pd.DataFrame(rows)


def test_compare_pairs_each_packing_with_today():
    rows = {r["setting"]: r for r in compare(runs(), ["new"])}
    rel = [0.005, -0.05, 0.10, 0.005]
    mean = sum(rel) / 4
    half = stats.t.ppf(0.975, 3) * pd.Series(rel).std() / 2
    new = rows["new"]
    assert new["paired_pct"] == pytest.approx(100 * mean)
    assert (new["ci_lo_pct"], new["ci_hi_pct"]) == pytest.approx((100 * (mean - half), 100 * (mean + half)))
    assert new["paired_median_pct"] == pytest.approx(0.5 * (0.5 + 0.5))
    assert new["within_1pct"] == 2 and new["incomplete"] == 1 and rows["today"]["incomplete"] == 0
    assert new["late"] == 1 and rows["today"]["late"] == 0
    assert new["step_ratio"] == pytest.approx(102.5 / 27.5)
    assert new["f_max_diff_pct"] == pytest.approx(100 * (10.225 / 10.0 - 1))


def test_a_late_peak_is_one_after_the_straw_was_first_severed():
    from bench.bench_run import late_peak

    cut = {"cut_complete": True, "severed_at_mm": 7.96, "displacement_at_f_max_mm": 8.45}
    assert late_peak(cut) is True
    assert late_peak({**cut, "displacement_at_f_max_mm": 6.2}) is False
    assert late_peak({**cut, "cut_complete": False}) is False and late_peak(None) is None


def test_report_rows_say_which_runs_were_reused():
    """A stored run's wall time was measured in another call: its row says so (bench_run prints how many)."""
    summ = {"f_max_N": 1.5, "bonds_broken": 7, "dt_s": 1e-7, "steps": 100, "wall_s": 2.0, "cut_complete": True}
    rep = SimpleNamespace(summaries=[summ, summ, None], rows={"reason": ["", "", "engine died"],
                                                              "run_dir": [None, None, None],
                                                              "status": ["reused", "ok", "failed"]})
    todo = [("today", 6.0, 1, {}), ("new", 6.0, 1, {}), ("new", 6.0, 2, {})]
    rows = report_rows(todo, rep)
    assert [r["reused"] for r in rows] == [True, False, False]
    assert rows[0]["wall_s"] == 2.0 and rows[2]["f_max_N"] is None and rows[2]["reason"] == "engine died"
    assert rows[1]["setting"] == "new" and rows[1]["peak_after_sever"] is False
