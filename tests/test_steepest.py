"""Steepest-ascent direction, path and analysis (synthetic and the paper's Table 3)."""

import json

import numpy as np
import pandas as pd
import pytest

from calib.design import (Factor, analyse_steepest, direction_from_screening, fit_first_order, one_at_a_time,
                          steepest_path)
from calib.data import paper_table
from calib.errors import SpecError, StatsError

TABLE3 = paper_table("table3_steepest.csv")
KN = Factor("ball_facet_kn", 1e4, 3e4, "linear")
KS = Factor("ball_facet_ks", 5e4, 1.5e5, "linear")


def test_direction_normalised_and_signed():
    d = direction_from_screening({"Intercept": 5.0, "a": 4.0, "b": -2.0}, base_response=100, target=199, step=0.5)
    assert d.unit == {"a": 1.0, "b": -0.5} and d.sign == 1
    assert d.increments == {"a": 0.5, "b": -0.25}
    down = direction_from_screening({"a": 4.0, "b": -2.0}, base_response=300, target=199, step=0.5)
    assert down.unit == {"a": -1.0, "b": 0.5} and down.sign == -1
    spec = direction_from_screening(direction={"a": 2.0, "b": 2.0}, step=0.5)
    assert spec.increments == {"a": 0.5, "b": 0.5} and spec.source == "spec"
    with pytest.raises(StatsError, match="zero"):
        direction_from_screening({"a": 0.0}, base_response=1, target=2)
    with pytest.raises(SpecError):
        direction_from_screening({"a": 1.0})


def test_first_order_fit_from_screening_table():
    f1, f2 = Factor("a", 1, 10, "log", base=3), Factor("b", 0, 4, "linear", base=2)
    df = one_at_a_time([f1, f2], n_levels=5, seeds=[1, 2])
    from calib.design import to_coded
    c = to_coded(df, [f1, f2])
    df["y"] = 10 + 3 * c.a - 1.5 * c.b + np.where(df.seed == 1, 0.1, -0.1)
    coefs = fit_first_order(df, [f1, f2], "y")
    assert coefs["a"] == pytest.approx(3.0) and coefs["b"] == pytest.approx(-1.5)
    d = direction_from_screening(coefs, base_response=10, target=20, step=1.0)
    assert d.unit == pytest.approx({"a": 1.0, "b": -0.5})


def test_path_reproduces_paper_table3():
    d = direction_from_screening(direction={"ball_facet_kn": 1, "ball_facet_ks": 1}, step=0.5)
    path = steepest_path({"ball_facet_kn": 2e4, "ball_facet_ks": 1e5}, d, None, 5, [KN, KS], start=-2)
    t3 = pd.read_csv(TABLE3)
    np.testing.assert_allclose(path.ball_facet_kn, t3.ball_facet_kn)
    np.testing.assert_allclose(path.ball_facet_ks, t3.ball_facet_ks)
    assert list(path.step) == [1, 2, 3, 4, 5] and list(path.offset) == [-2, -1, 0, 1, 2]
    with pytest.raises(SpecError, match="unknown"):
        steepest_path({"ball_facet_kn": 2e4, "ball_facet_ks": 1e5}, {"x": 1}, 0.5, 5, [KN, KS])


def test_log_path_steps_are_ratios():
    f = Factor("k", 1e2, 1e6, "log")           # h = 2 decades per coded unit
    path = steepest_path({"k": 1e4}, {"k": 1.0}, 0.5, 3, [f])
    np.testing.assert_allclose(path.k, [1e4, 1e5, 1e6])


def test_table3_correct_relative_errors():
    t3 = pd.read_csv(TABLE3)
    res = analyse_steepest(t3, target=199, response="f_max_N", factors=["ball_facet_kn", "ball_facet_ks"])
    rel = res.table.set_index("step")["rel_error_pct"]
    assert rel[1] == pytest.approx(44.2, abs=0.05)            # |111 - 199| / 199
    assert rel[1] != pytest.approx(t3.relative_error_pct[0], abs=1.0)   # the paper prints 79.3
    np.testing.assert_allclose(rel.to_numpy(), 100 * np.abs(t3.f_max_N - 199) / 199)
    assert res.best_step == 3 and res.ccd_steps == (2, 3, 4)
    assert res.ccd_levels["ball_facet_kn"] == {"low": 1.5e4, "center": 2e4, "high": 2.5e4}
    assert res.ccd_levels["ball_facet_ks"] == {"low": 7.5e4, "center": 1e5, "high": 1.25e5}
    kn, ks = res.ccd_factors()
    assert (kn.low, kn.high, kn.center) == (1.5e4, 2.5e4, 2e4)      # the paper's Table 4 coding
    json.dumps(res.to_dict())
    # without `factors`, every numeric column that is constant within a step counts as a factor column
    auto = analyse_steepest(t3.drop(columns="relative_error_pct"), target=199)
    assert set(auto.ccd_levels) == {"ball_facet_kn", "ball_facet_ks"}


def test_synthetic_linear_crossing_with_replicates():
    rng = np.random.default_rng(1)
    steps = np.repeat(np.arange(1, 8), 3)
    x = 10.0 * steps
    df = pd.DataFrame({"step": steps, "x": x, "seed": np.tile([1, 2, 3], 7),
                       "f": 50 + 3.0 * x + rng.normal(0, 1, len(steps))})
    res = analyse_steepest(df, target=175, response="f")        # crossing at x = 41.7 -> step 4
    assert res.best_step == 4 and res.ccd_steps == (3, 4, 5)
    row = res.table.set_index("step").loc[4]
    assert row["n"] == 3 and row["sd"] > 0
    assert res.ccd_levels["x"] == {"low": 30.0, "center": 40.0, "high": 50.0}


def test_best_at_end_asks_to_extend():
    df = pd.DataFrame({"step": [1, 2, 3, 4], "x": [1, 2, 3, 4], "f": [10, 20, 30, 40]})
    with pytest.raises(StatsError, match="extend the path"):
        analyse_steepest(df, target=45, response="f")
    with pytest.raises(StatsError, match="extend the path"):
        analyse_steepest(df, target=5, response="f")
