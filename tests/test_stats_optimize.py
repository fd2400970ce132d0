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


# ------------------------------------------------------------------ regions and intervals
from calib.errors import SpecError  # noqa: E402
from calib.stats import resolve_region  # noqa: E402

T5 = paper_table("table5_ccd.csv")


def t5_model():
    return fit_quadratic(pd.read_csv(T5), ["A_coded", "B_coded"], "f_max_N")


def test_named_regions_and_the_design_default():
    m = exact_model([100, 10, 5, 0, 0, 0])
    a = 2 ** 0.5
    default = resolve_region(m)
    assert default.name == "sphere" and default.radius == pytest.approx(a)   # rotatable CCD: its sphere
    np.testing.assert_allclose(resolve_region(m, "cube").bounds, [[-1, 1], [-1, 1]])
    axial = resolve_region(m, "axial")
    assert axial.radius is None
    np.testing.assert_allclose(axial.bounds, [[-a, a], [-a, a]])
    face = rotatable_ccd(2, n_center=3, alpha=1.0)
    face["y"] = 1.0 + face.A + face.B ** 2 + 0.1 * (np.arange(len(face)) % 3)
    assert resolve_region(fit_quadratic(face, ["A", "B"], "y")).name == "cube"    # face-centred: its cube
    with pytest.raises(SpecError, match="--region"):
        resolve_region(m, "ball")
    with pytest.raises(SpecError, match="not both"):
        resolve_region(m, "cube", bounds_coded=1.0)


def test_linear_surface_in_sphere_cube_and_axial_box():
    m = exact_model([100, 10, 5, 0, 0, 0])
    t = 100 + 1.3 * np.sqrt(125)                      # the projection of the target lies at radius 1.3
    proj = np.array([10.0, 5.0]) * (t - 100) / 125
    for reg in (None, "sphere", "axial"):
        opt = choose_point(m, t, region=reg)
        np.testing.assert_allclose(list(opt.coded.values()), proj, atol=1e-6)
        assert opt.outside_factorial and any("outside the factorial range (A = 1.163" in w for w in opt.warnings)
    cube = choose_point(m, t, region="cube")            # A pinned at +1, then the smallest B that reaches t
    np.testing.assert_allclose(list(cube.coded.values()), [1.0, (t - 110) / 5], atol=1e-6)
    assert not cube.outside_factorial and not cube.warnings
    assert cube.to_dict()["region"]["name"] == "cube"
    with pytest.raises(StatsError, match="rotatable sphere"):   # beyond radius α no point of the sphere reaches t
        choose_point(m, 100 + 1.5 * np.sqrt(125))
    far = choose_point(m, 100 + 1.5 * np.sqrt(125), region="axial")
    assert far.distance == pytest.approx(1.5, abs=1e-6)
    assert any("farther from the centre than any run" in w for w in far.warnings)


def test_table5_target_245_is_outside_the_rotatable_sphere():
    m = t5_model()
    th = np.linspace(0, 2 * np.pi, 20001)             # independent: the maximum over the circle r = 1.414
    rim = m.predict(1.414 * np.column_stack([np.cos(th), np.sin(th)])).max()
    assert rim == pytest.approx(240.86, abs=0.01)      # the sphere's maximum is on its rim (saddle surface)
    with pytest.raises(StatsError, match=r"rotatable sphere \(radius 1.414\).*max 240.9.*--region axial"):
        choose_point(m, 245.0)
    opt = choose_point(m, 245.0, region="axial")       # the old default box: a corner point, warned
    assert opt.distance == pytest.approx(1.4844, abs=1e-4)
    assert opt.coded["B_coded"] == pytest.approx(-1.414)
    assert opt.outside_factorial and len(opt.warnings) == 1 and "B_coded = -1.414" in opt.warnings[0]
    inside = choose_point(m, 235.0)                    # reachable inside the sphere, but beyond B = -1
    assert inside.distance <= 1.414 + 1e-9 and inside.coded["B_coded"] < -1
    assert any("outside the factorial range" in w for w in inside.warnings)
    with pytest.raises(StatsError, match="factorial cube"):
        choose_point(m, 235.0, region="cube")


def test_optimum_intervals_match_statsmodels():
    from statsmodels.formula.api import ols

    df = pd.read_csv(T5)
    model, opt = analyse_ccd_table(df, target=199)
    ref = ols("f ~ a + b + a:b + I(a**2) + I(b**2)",
              data=pd.DataFrame({"a": df.A_coded, "b": df.B_coded, "f": df.f_max_N})).fit()
    x = list(opt.coded.values())
    sf = ref.get_prediction(pd.DataFrame({"a": [x[0]], "b": [x[1]]})).summary_frame(alpha=0.05).iloc[0]
    assert sf["mean"] == pytest.approx(199.0, abs=1e-6)
    np.testing.assert_allclose(opt.ci95, [sf["mean_ci_lower"], sf["mean_ci_upper"]], rtol=1e-9)
    np.testing.assert_allclose(opt.pi95, [sf["obs_ci_lower"], sf["obs_ci_upper"]], rtol=1e-9)
    d = opt.to_dict()
    assert d["ci95"] == list(opt.ci95) and d["pi95"] == list(opt.pi95)
    assert d["region"]["name"] == "sphere" and d["outside_factorial_range"] is False
    assert {"ci95_lo", "ci95_hi", "pi95_lo", "pi95_hi"} <= set(opt.to_frame().columns)
