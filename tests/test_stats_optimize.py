"""Target contour and the chosen point nearest the design centre."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from calib.data import paper_table  # noqa: E402
from calib.design import rotatable_ccd  # noqa: E402
from calib.errors import StatsError  # noqa: E402
from calib.stats import analyse_ccd_table, choose_point, fit_quadratic, target_contour  # noqa: E402
from calib.stats.rsm import _design_matrix, quadratic_terms  # noqa: E402


def exact_model(coefs, k=2, seed=0):
    """Quadratic fit whose coefficients are exactly ``coefs``: noise is projected orthogonal to the design."""
    d = rotatable_ccd(k, n_center=5)
    names = list("ABC"[:k])
    X = d[names].to_numpy()
    D = _design_matrix(X, quadratic_terms(k))
    r = np.random.default_rng(seed).normal(0, 1, len(d))
    e = r - D @ np.linalg.lstsq(D, r, rcond=None)[0]
    d["y"] = D @ np.asarray(coefs, dtype=float) + e
    return fit_quadratic(d, names, "y")


def test_linear_surface_nearest_point_is_projection():
    m = exact_model([100, 10, 5, 0, 0, 0])
    np.testing.assert_allclose(m.params, [100, 10, 5, 0, 0, 0], atol=1e-9)
    opt = choose_point(m, 110.0)
    expected = np.array([10.0, 5.0]) * 10 / 125
    np.testing.assert_allclose(list(opt.coded.values()), expected, atol=1e-4)
    assert opt.predicted == pytest.approx(110.0, abs=1e-6)
    assert opt.success and not opt.warnings
    frame = opt.to_frame()
    assert list(frame.columns[:2]) == ["A", "B"]


def test_three_factor_projection():
    m = exact_model([100, 10, 5, 2] + [0] * 6, k=3)
    opt = choose_point(m, 110.0)
    np.testing.assert_allclose(list(opt.coded.values()), np.array([10, 5, 2]) * 10 / 129, atol=1e-4)


def test_contour_points_meet_target():
    m = exact_model([100, 10, 5, 0, 0, 0])
    c = target_contour(m, 110.0, bounds_coded=1.0, n_grid=101)
    assert len(c.points) > 10
    np.testing.assert_allclose(m.predict(c.points), 110.0, atol=1e-8)   # linear surface: interpolation exact
    assert np.all(np.abs(c.points) <= 1.0 + 1e-12)
    assert list(c.to_frame().columns) == ["segment", "A", "B"]


def test_target_out_of_range():
    m = exact_model([100, 10, 5, 0, 0, 0])
    with pytest.raises(StatsError, match=r"outside.*min.*max"):
        choose_point(m, 200.0)
    with pytest.raises(StatsError, match="outside"):
        choose_point(m, 110.0, bounds_coded=0.5)          # max over ±0.5 box is 107.5


def test_curved_surface_kkt():
    m = exact_model([100, 4, 3, 2, 6, -5])
    opt = choose_point(m, 104.0)
    x = np.array(list(opt.coded.values()))
    g = m.gradient(x)[0]
    assert m.predict(x)[0] == pytest.approx(104.0, abs=1e-7)
    assert abs(x[0] * g[1] - x[1] * g[0]) < 1e-6          # x parallel to the gradient (Lagrange condition)
    c = target_contour(m, 104.0)
    assert opt.distance <= np.sqrt((c.points ** 2).sum(axis=1)).min() + 1e-9


def test_table5_target_199_and_plot():
    df = pd.read_csv(paper_table("table5_ccd.csv"))
    model, opt = analyse_ccd_table(df, target=199)
    x = np.array(list(opt.coded.values()))
    assert opt.predicted == pytest.approx(199.0, abs=1e-6)
    np.testing.assert_allclose(x, [0.173718, -0.333542], atol=1e-5)
    assert opt.actual["ball_facet_kn"] == pytest.approx(20000 + 5000 * x[0])
    assert opt.actual["ball_facet_ks"] == pytest.approx(100000 + 25000 * x[1])
    fig, ax = plt.subplots()
    opt.plot(ax)
    assert len(ax.lines) >= 2
    plt.close(fig)
