"""Quadratic response-surface fit against hand computations with numpy, and the paper's Table 5."""

import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from calib.data import paper_table
from calib.design import rotatable_ccd
from calib.errors import SpecError, StatsError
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


def test_table5_elimination_removes_everything_at_alpha_005():
    res = fit_quadratic(pd.read_csv(TABLE5), ["A_coded", "B_coded"], "f_max_N", elimination=True, alpha=0.05)
    assert res.terms == ()
    assert res.model_F is None and any("intercept only" in w for w in res.warnings)
    with pytest.raises(StatsError, match="no terms left"):
        analyse_ccd_table(pd.read_csv(TABLE5), target=199, elimination=True, alpha=0.05)


# ------------------------------------------------------------------ Design-Expert's ANOVA, fit statistics, intervals
LABELS = ["A", "B", "AB", "A^2", "B^2"]


def unbalanced(seed=1):
    """A CCD with an axial run lost and a factorial run repeated: the terms are no longer orthogonal."""
    d = synthetic(seed)
    d = pd.concat([d.drop(index=[5]), d.iloc[[0]]], ignore_index=True)
    d.loc[len(d) - 1, "y"] += 4.0
    return d


def extra_ss(X, y, j):
    """Type III sum of squares of column j: SSE without it minus SSE with it (two numpy least-squares fits)."""
    def sse(M):
        e = y - M @ np.linalg.lstsq(M, y, rcond=None)[0]
        return e @ e
    return sse(np.delete(X, j, axis=1)) - sse(X)


def test_anova_table_is_type_iii_and_matches_statsmodels_and_extra_sums():
    from statsmodels.formula.api import ols
    from statsmodels.stats.anova import anova_lm

    d = unbalanced()
    res = fit_quadratic(d, ["A", "B"], "y")
    a = res.anova()
    assert list(a.index) == ["Model", *LABELS, "Residual", "Lack of Fit", "Pure Error", "Cor Total"]
    assert list(a.columns) == ["sum_sq", "df", "mean_sq", "F", "p"]
    A, B, y = d.A.to_numpy(), d.B.to_numpy(), d.y.to_numpy()
    X = quad_matrix(A, B)
    h = hand_stats(X, y)
    n, p = X.shape
    mse = h["sse"] / (n - p)
    # independent statsmodels fit with its own formula and column names
    ref = anova_lm(ols("v ~ a + b + a:b + I(a**2) + I(b**2)",
                       data=pd.DataFrame({"a": A, "b": B, "v": y})).fit(), typ=3)
    for lab, sm_lab, j in zip(LABELS, ["a", "b", "a:b", "I(a ** 2)", "I(b ** 2)"], range(1, 6)):
        ss = extra_ss(X, y, j)
        assert a.loc[lab, "sum_sq"] == pytest.approx(ref.loc[sm_lab, "sum_sq"], rel=1e-9)
        assert a.loc[lab, "sum_sq"] == pytest.approx(ss, rel=1e-8)
        assert a.loc[lab, "df"] == 1 and a.loc[lab, "mean_sq"] == pytest.approx(ss, rel=1e-8)
        assert a.loc[lab, "F"] == pytest.approx(ss / mse, rel=1e-8)
        assert a.loc[lab, "p"] == pytest.approx(stats.f.sf(ss / mse, 1, n - p), rel=1e-7)
    # Type III differs from the sequential sums here (the design is not orthogonal), and it is what is reported
    assert abs(res.anova_type1.loc["B", "sum_sq"] - a.loc["B", "sum_sq"]) > 1e-3 * a.loc["B", "sum_sq"]
    assert a.loc["Model", "sum_sq"] == pytest.approx(h["sst"] - h["sse"], rel=1e-10)
    assert (a.loc["Model", "df"], a.loc["Residual", "df"], a.loc["Cor Total", "df"]) == (5, n - 6, n - 1)
    assert a.loc["Model", "F"] == pytest.approx(h["F"], rel=1e-10)
    assert a.loc["Model", "p"] == pytest.approx(h["p"], rel=1e-8)
    assert a.loc["Residual", "sum_sq"] == pytest.approx(h["sse"], rel=1e-10)
    assert a.loc["Residual", "mean_sq"] == pytest.approx(mse, rel=1e-10)
    assert a.loc["Cor Total", "sum_sq"] == pytest.approx(h["sst"], rel=1e-10)
    F, pl, df_lof, df_pe = hand_lof(np.column_stack([A, B]), y, h["sse"], n - p)
    assert (a.loc["Lack of Fit", "df"], a.loc["Pure Error", "df"]) == (df_lof, df_pe) == (2, 5)
    assert a.loc["Lack of Fit", "sum_sq"] + a.loc["Pure Error", "sum_sq"] == pytest.approx(h["sse"], rel=1e-10)
    assert a.loc["Lack of Fit", "F"] == pytest.approx(F, rel=1e-10)
    assert a.loc["Lack of Fit", "p"] == pytest.approx(pl, rel=1e-10)
    assert np.isnan(a.loc["Residual", "F"]) and np.isnan(a.loc["Cor Total", "mean_sq"])


def test_fit_statistics_against_hand_computation():
    d = unbalanced()
    res = fit_quadratic(d, ["A", "B"], "y")
    st = res.fit_statistics()
    assert set(st) == {"std_dev", "mean", "cv_pct", "press", "r2", "adj_r2", "pred_r2", "adeq_precision"}
    X = quad_matrix(d.A.to_numpy(), d.B.to_numpy())
    y = d.y.to_numpy()
    h = hand_stats(X, y)                     # PRESS from explicit leave-one-out refits
    n, p = X.shape
    s = np.sqrt(h["sse"] / (n - p))
    assert st["std_dev"] == pytest.approx(s, rel=1e-10)
    assert st["mean"] == pytest.approx(y.mean(), rel=1e-12)
    assert st["cv_pct"] == pytest.approx(100 * s / y.mean(), rel=1e-10)
    assert st["press"] == pytest.approx(h["press"], rel=1e-8)
    assert st["pred_r2"] == pytest.approx(h["pred_r2"], rel=1e-8)
    assert (st["r2"], st["adj_r2"]) == (pytest.approx(h["r2"], rel=1e-10), pytest.approx(h["adj"], rel=1e-10))
    # adequate precision: range of the predictions over the mean prediction variance s² x_i'(X'X)^-1 x_i
    yhat = X @ h["beta"]
    v = s ** 2 * np.einsum("ij,jk,ik->i", X, np.linalg.inv(X.T @ X), X)
    assert st["adeq_precision"] == pytest.approx((yhat.max() - yhat.min()) / np.sqrt(v.mean()), rel=1e-9)


def test_table5_design_expert_view():
    res = fit_quadratic(pd.read_csv(TABLE5), ["A_coded", "B_coded"], "f_max_N")
    a = res.anova()
    np.testing.assert_allclose(a.loc[LABELS, "sum_sq"], [1169.6665, 125.48759, 841.0, 3126.2156, 2205.2008],
                               rtol=1e-6)
    assert a.loc["Model", "sum_sq"] == pytest.approx(8255.6125, rel=1e-7)
    assert a.loc["Pure Error", "sum_sq"] == pytest.approx(4195.2)
    st = res.fit_statistics()
    assert st["std_dev"] == pytest.approx(35.07371, rel=1e-6)
    assert st["mean"] == pytest.approx(2487 / 13)
    assert st["cv_pct"] == pytest.approx(18.33367, rel=1e-6)
    assert st["press"] == pytest.approx(37957.36, rel=1e-6)
    assert st["adeq_precision"] == pytest.approx(4.22612, rel=1e-5)
    text = "\n".join(res.summary_lines())
    for cell in ("Model", "Lack of Fit", "Pure Error", "Cor Total", "1.342", "0.3483", "-1.250", "4.226", "37957",
                 "Predicted R²", "Adeq Precision", "< 0.0001"):
        assert cell in text, cell
    d = json.loads(json.dumps(res.to_dict()))
    assert [r["source"] for r in d["anova"]][-1] == "Cor Total" and d["anova"][-1]["F"] is None
    assert d["fit_statistics"]["adeq_precision"] == pytest.approx(st["adeq_precision"])


def test_prediction_intervals_match_statsmodels():
    from statsmodels.formula.api import ols

    d = unbalanced()
    res = fit_quadratic(d, ["A", "B"], "y")
    pts = np.array([[0.0, 0.0], [0.3, -0.7], [1.2, 0.9], [-1.414, 0.0]])
    got = res.intervals(pts)
    ref = ols("v ~ a + b + a:b + I(a**2) + I(b**2)", data=pd.DataFrame({"a": d.A, "b": d.B, "v": d.y})).fit()
    sf = ref.get_prediction(pd.DataFrame({"a": pts[:, 0], "b": pts[:, 1]})).summary_frame(alpha=0.05)
    np.testing.assert_allclose(got["predicted"], sf["mean"], rtol=1e-10)
    np.testing.assert_allclose(got["se_mean"], sf["mean_se"], rtol=1e-9)
    for mine, theirs in (("ci_lo", "mean_ci_lower"), ("ci_hi", "mean_ci_upper"), ("pi_lo", "obs_ci_lower"),
                         ("pi_hi", "obs_ci_upper")):
        np.testing.assert_allclose(got[mine], sf[theirs], rtol=1e-9)
    wide = res.intervals(pts, level=0.99)
    assert np.all(wide["pi_hi"] - wide["pi_lo"] > got["pi_hi"] - got["pi_lo"])


def test_single_centre_point_leverage_one_gives_no_predicted_r2():
    """Table 5 with one centre point: coded 1.414 for √2 leaves the centre's leverage at 1 - 1.8e-7."""
    d = pd.read_csv(TABLE5).drop(index=[4, 5, 9, 12])
    res = fit_quadratic(d, ["A_coded", "B_coded"], "f_max_N")
    assert 0 < 1 - res.leverage.max() < 1e-6
    assert res.pred_r2 is None and res.press is None
    st = res.fit_statistics()
    assert st["pred_r2"] is None and st["press"] is None
    assert any("leverage 1" in w for w in res.warnings)
    assert json.loads(json.dumps(res.to_dict()))["fit_statistics"]["pred_r2"] is None
    lines = res.summary_lines()
    assert next(ln for ln in lines if ln.startswith("PRESS")).split()[1] == "n/a"
    assert next(ln for ln in lines if "Predicted R²" in ln).split()[-1] == "n/a"
    assert any("predicted R² not defined" in w for w in res.adequacy())


def test_adequacy_gate():
    t5 = fit_quadratic(pd.read_csv(TABLE5), ["A_coded", "B_coded"], "f_max_N")
    why = t5.adequacy()
    assert len(why) == 2 and "not significant" in why[0] and "p = 0.348" in why[0]
    assert "predicted R² = -1.25" in why[1]
    assert fit_quadratic(synthetic(noise=1.0), ["A", "B"], "y").adequacy() == []
    d = synthetic(noise=0.3)                           # a cubic the quadratic cannot follow, tight replicates
    d["y"] += 25 * d.A ** 3
    lof = fit_quadratic(d, ["A", "B"], "y")
    assert lof.lack_of_fit_p < 0.05
    assert any(w.startswith("lack of fit significant") for w in lof.adequacy())
    no_terms = fit_quadratic(pd.read_csv(TABLE5), ["A_coded", "B_coded"], "f_max_N", elimination=True, alpha=0.05)
    assert any("no F test" in w for w in no_terms.adequacy())


def test_elimination_alpha_out_default_is_design_experts_010():
    from statsmodels.formula.api import ols

    df = pd.read_csv(TABLE5)
    res = fit_quadratic(df, ["A_coded", "B_coded"], "f_max_N", elimination=True)
    assert res.term_labels == ["A", "A^2"]            # A^2 has p <= 0.10 once AB, B^2 and B are gone
    assert [e["term"] for e in res.eliminated] == ["AB", "B^2", "B"]
    assert res.table.loc["A^2", "p"] <= 0.10 < min(e["p"] for e in res.eliminated)
    # independent: the reduced model fitted directly
    ref = ols("f ~ a + I(a**2)", data=pd.DataFrame({"a": df.A_coded, "f": df.f_max_N})).fit()
    np.testing.assert_allclose(res.table["p"], ref.pvalues, rtol=1e-9)
    assert ref.pvalues.iloc[2] == pytest.approx(0.0984, abs=5e-5)
    for bad in (0, 1, 1.5, -0.1, True):
        with pytest.raises(SpecError, match="between 0 and 1"):
            fit_quadratic(df, ["A_coded", "B_coded"], "f_max_N", elimination=True, alpha=bad)
