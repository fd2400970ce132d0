"""The quasi-static verdicts (bench/quasi_static.py) on hand-computed numbers."""
import importlib.util
from pathlib import Path

import pandas as pd
import pytest

_PATH = Path(__file__).resolve().parents[1] / "bench" / "quasi_static.py"
_spec = importlib.util.spec_from_file_location("quasi_static", _PATH)
qs = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(qs)


def _runs(pairs):
    rows = []
    for seed, (fast, slow) in enumerate(pairs, start=1):
        rows += [{"seed": seed, "speed_m_s": 0.1, "f_max_N": fast}, {"seed": seed, "speed_m_s": 0.05, "f_max_N": slow}]
    return pd.DataFrame(rows)


def test_two_pairs_hand_computed():
    # rel diffs 0.02 and 0.04: mean 0.03, sd 0.0141421, t(0.975, 1) = 12.7062 -> half-width 0.127062
    (r,) = qs.verdicts(_runs([(1.02, 1.0), (2.08, 2.0)]))
    assert r["n_pairs"] == 2
    assert r["paired_rel_diff_mean"] == pytest.approx(0.03)
    assert r["paired_rel_diff_ci"][0] == pytest.approx(0.03 - 0.127062, abs=1e-5)
    assert r["paired_rel_diff_ci"][1] == pytest.approx(0.03 + 0.127062, abs=1e-5)
    # means 1.55 vs 1.5 -> 3.333 %: outside the criterion
    assert r["rel_diff_of_means"] == pytest.approx(0.05 / 1.5)
    assert not r["within_criterion"]
    assert not r["shown_with_95pct_confidence"]


def test_tight_pairs_are_shown_with_confidence():
    pairs = [(1.0 + 0.001 * k, 1.0) for k in range(5)]  # 0 .. 0.4 %
    (r,) = qs.verdicts(_runs(pairs))
    assert r["within_criterion"] and r["shown_with_95pct_confidence"]
    assert r["rel_diff_of_means"] == pytest.approx(0.002)


def test_three_speeds_give_two_verdicts_fast_first():
    runs = pd.concat([_runs([(1.1, 1.0)]), pd.DataFrame([{"seed": 1, "speed_m_s": 0.025, "f_max_N": 0.99}])])
    a, b = qs.verdicts(runs)
    assert (a["v_m_s"], a["v_half_m_s"]) == (0.1, 0.05)
    assert (b["v_m_s"], b["v_half_m_s"]) == (0.05, 0.025)
    assert b["rel_diff_of_means"] == pytest.approx(0.01 / 0.99)
    assert b["within_criterion"]
    assert b["paired_rel_diff_sd"] != b["paired_rel_diff_sd"]  # one pair: no sd (nan)


def test_explicit_pairs_on_another_column_reference_second():
    # the section check: section 60 vs the whole 120 mm (the reference), rel diffs +3 % and -2 %
    runs = pd.DataFrame([{"seed": 1, "section_mm": 120.0, "f_max_N": 100.0},
                         {"seed": 1, "section_mm": 60.0, "f_max_N": 103.0},
                         {"seed": 2, "section_mm": 120.0, "f_max_N": 200.0},
                         {"seed": 2, "section_mm": 60.0, "f_max_N": 196.0}])
    (r,) = qs.verdicts(runs, col="section_mm", pairs=[(60.0, 120.0)])
    assert r["paired_rel_diff_mean"] == pytest.approx(0.005)
    assert r["rel_diff_of_means"] == pytest.approx(0.5 / 150.0)  # means 149.5 vs 150
    assert r["within_criterion"]
    text = qs.verdict_text(r, "section 60 mm", "valid")
    assert "paired difference +0.50 %" in text and "valid (<= 3 %)" in text and "NOT" not in text
