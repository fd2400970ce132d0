"""Quadratic response-surface fit against hand computations with numpy, and the paper's Table 5."""

import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from calib.data import paper_table
from calib.design import rotatable_ccd
from calib.errors import StatsError
from calib.stats import analyse_ccd_table, fit_quadratic

TABLE5 = paper_table("table5_ccd.csv")


def quad_matrix(A, B):
    return np.column_stack([np.ones_like(A), A, B, A * B, A ** 2, B ** 2])


def synthetic(seed=0, noise=3.0):
    rng = np.random.default_rng(seed)
    d = rotatable_ccd(2, n_center=5)
    A, B = d.A.to_numpy(), d.B.to_numpy()
    d["y"] = 150 + 12 * A - 7 * B + 4 * A * B - 9 * A ** 2 + 3 * B ** 2 + rng.normal(0, noise, len(d))
    return d


def hand_stats(X, y):
    beta = np.linalg.lstsq(X, y, rcond=None)[0]
    e = y - X @ beta
    n, p = X.shape
    sse, sst = e @ e, ((y - y.mean()) ** 2).sum()
    r2 = 1 - sse / sst
    adj = 1 - (sse / (n - p)) / (sst / (n - 1))
    press = 0.0
    for i in range(n):                       # explicit leave-one-out refits
        keep = np.arange(n) != i
        b_i = np.linalg.lstsq(X[keep], y[keep], rcond=None)[0]
        press += (y[i] - X[i] @ b_i) ** 2
    F = ((sst - sse) / (p - 1)) / (sse / (n - p))
    return dict(beta=beta, sse=sse, sst=sst, r2=r2, adj=adj, press=press, pred_r2=1 - press / sst, F=F,
                p=stats.f.sf(F, p - 1, n - p))


def hand_lof(X2, y, sse, df_resid):
    groups = {}
    for row, v in zip(map(tuple, np.round(X2, 9)), y):
        groups.setdefault(row, []).append(v)
    ss_pe = sum(((np.array(g) - np.mean(g)) ** 2).sum() for g in groups.values())
    df_pe = sum(len(g) - 1 for g in groups.values())
    df_lof = df_resid - df_pe
    F = ((sse - ss_pe) / df_lof) / (ss_pe / df_pe)
    return F, stats.f.sf(F, df_lof, df_pe), df_lof, df_pe


def test_fit_matches_numpy_hand_computation():
    d = synthetic()
    res = fit_quadratic(d, ["A", "B"], "y")
    X = quad_matrix(d.A.to_numpy(), d.B.to_numpy())
    h = hand_stats(X, d.y.to_numpy())
    np.testing.assert_allclose(res.params, h["beta"], rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(res.to_frame()["coef"].to_numpy(), h["beta"], rtol=1e-10, atol=1e-10)
    assert list(res.to_frame().index) == ["Intercept", "A", "B", "AB", "A^2", "B^2"]
    assert res.r2 == pytest.approx(h["r2"], rel=1e-10)
    assert res.adj_r2 == pytest.approx(h["adj"], rel=1e-10)
    assert res.press == pytest.approx(h["press"], rel=1e-8)
    assert res.pred_r2 == pytest.approx(h["pred_r2"], rel=1e-8)
    assert res.model_F == pytest.approx(h["F"], rel=1e-10)
    assert res.model_p == pytest.approx(h["p"], rel=1e-8)
    F, p, df_lof, df_pe = hand_lof(d[["A", "B"]].to_numpy(), d.y.to_numpy(), h["sse"], len(d) - 6)
    assert (res.lack_of_fit["df_lof"], res.lack_of_fit["df_pe"]) == (df_lof, df_pe) == (3, 4)
    assert res.lack_of_fit_F == pytest.approx(F, rel=1e-10)
    assert res.lack_of_fit_p == pytest.approx(p, rel=1e-10)
    np.testing.assert_allclose(res.predict(d), X @ h["beta"], rtol=1e-12)
    # type I ANOVA sums of squares add up to the model SS
    a1 = res.anova_type1
    assert a1.loc[["A", "B", "AB", "A^2", "B^2"], "sum_sq"].sum() == pytest.approx(h["sst"] - h["sse"], rel=1e-10)
    assert "A^2" in res.anova_type2.index


def test_gradient_is_derivative():
    res = fit_quadratic(synthetic(), ["A", "B"], "y", terms=["A", "B", "AB", "A^2", "B^2", "A^2B"])
    x = np.array([[0.3, -0.7]])
    e = 1e-6
    num = [(res.predict(x + e * np.eye(2)[j]) - res.predict(x - e * np.eye(2)[j]))[0] / (2 * e) for j in range(2)]
    np.testing.assert_allclose(res.gradient(x)[0], num, rtol=1e-6)


def test_too_few_runs_and_unestimable_design():
    d = synthetic().iloc[:6]
    with pytest.raises(StatsError, match="at least 7 runs"):
        fit_quadratic(d, ["A", "B"], "y")
    fc = synthetic()
    fc = fc[fc.point_type != "axial"]          # factorial + centre: squares cannot be separated
    with pytest.raises(StatsError, match="CCD"):
        fit_quadratic(fc, ["A", "B"], "y")
    with pytest.raises(StatsError, match="C_coded"):
        fit_quadratic(fc, ["A", "C_coded"], "y")


def test_no_replicates_gives_no_lack_of_fit():
    d = synthetic()
    d = d[d.point_type != "center"].copy()
    d = pd.concat([d, pd.DataFrame({"A": [0.0], "B": [0.0], "y": [150.0]})], ignore_index=True)
    res = fit_quadratic(d, ["A", "B"], "y")
    assert res.lack_of_fit_F is None and res.lack_of_fit_p is None
    assert any("lack of fit" in w for w in res.warnings)


def test_hierarchical_elimination():
    rng = np.random.default_rng(3)
    d = rotatable_ccd(2, n_center=5)
    A, B = d.A.to_numpy(), d.B.to_numpy()
    d["y"] = 100 + 0.0 * A + 20 * B + 15 * A ** 2 + rng.normal(0, 0.5, len(d))
    res = fit_quadratic(d, ["A", "B"], "y", elimination=True)
    labels = res.term_labels
    assert "A^2" in labels and "B" in labels
    assert "A" in labels, "A must stay while A^2 is in the model (hierarchy)"
    assert "AB" not in labels and "B^2" not in labels
    assert [e["term"] for e in res.eliminated][:1] in (["AB"], ["B^2"])


def test_to_dict_is_json():
    res = fit_quadratic(synthetic(), ["A", "B"], "y")
    d = json.loads(json.dumps(res.to_dict()))
    for key in ("terms", "r2", "adj_r2", "pred_r2", "model_F", "model_p", "lack_of_fit_F", "lack_of_fit_p",
                "formula", "warnings"):
        assert key in d
    assert d["formula"] == "y ~ A + B + A:B + I(A**2) + I(B**2)"
    assert d["terms"][0]["term"] == "Intercept"


# ------------------------------------------------------------------ the paper's Table 5
def test_table5_honest_statistics():
    df = pd.read_csv(TABLE5)
    res, opt = analyse_ccd_table(df)
    assert opt is None
    A, B, y = df.A_coded.to_numpy(), df.B_coded.to_numpy(), df.f_max_N.to_numpy(dtype=float)
    h = hand_stats(quad_matrix(A, B), y)
    np.testing.assert_allclose(res.params, h["beta"], rtol=1e-10)
    assert res.r2 == pytest.approx(h["r2"], rel=1e-10)
    assert res.model_p == pytest.approx(h["p"], rel=1e-8)
    F, p, _, _ = hand_lof(np.column_stack([A, B]), y, h["sse"], 7)
    assert res.lack_of_fit_F == pytest.approx(F, rel=1e-10)
    # what calib computes (recorded)
    np.testing.assert_allclose(res.params, [193.396738, 12.092576, -3.960848, -14.5, -21.203497, 17.808285],
                               atol=1e-5)
    assert res.r2 == pytest.approx(0.48946, abs=1e-5)
    assert res.adj_r2 == pytest.approx(0.12479, abs=1e-5)
    assert res.pred_r2 == pytest.approx(-1.25042, abs=1e-5)
    assert res.model_F == pytest.approx(1.34220, abs=1e-5)
    assert res.model_p == pytest.approx(0.34831, abs=1e-5)
    assert res.lack_of_fit_F == pytest.approx(1.40350, abs=1e-5)
    assert res.lack_of_fit_p == pytest.approx(0.36440, abs=1e-5)
    assert res.lack_of_fit["ss_pe"] == pytest.approx(4195.2)     # centre points 189, 245, 155, 189, 189
    # the paper claims P < 0.0001 for the model; these data do not support it
    assert res.model_p > 0.01


def test_table5_elimination_removes_everything():
    res = fit_quadratic(pd.read_csv(TABLE5), ["A_coded", "B_coded"], "f_max_N", elimination=True)
    assert res.terms == ()
    assert res.model_F is None and any("intercept only" in w for w in res.warnings)
    with pytest.raises(StatsError, match="no terms left"):
        analyse_ccd_table(pd.read_csv(TABLE5), target=199, elimination=True)
