"""Factors/coding, single-factor design and analysis, CCD layouts."""

import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from calib.design import (Factor, analyse_single_factor, ccd_design, coded_to_actual, actual_to_coded,  # noqa: E402
                          levels, one_at_a_time, rotatable_alpha, rotatable_ccd, to_actual, to_coded)
from calib.errors import SpecError, StatsError  # noqa: E402

KN = Factor("ball_facet_kn", 2e2, 2e6, "log", base=2e4)
KS = Factor("ball_facet_ks", 1e3, 1e7, "log", base=1e5)
PB = Factor("pb_ten", 5e2, 5e6, "log", base=5e4)


# ---------------------------------------------------------------- factors / coding
def test_linear_coding_equation():
    f = Factor("a", 10.0, 30.0, "linear")
    assert coded_to_actual(0.0, f) == 20.0
    assert coded_to_actual(-1.0, f) == 10.0 and coded_to_actual(1.0, f) == 30.0
    assert actual_to_coded(25.0, f) == pytest.approx(0.5)


def test_log_coding_is_linear_in_log10():
    assert coded_to_actual(0.0, KN) == pytest.approx(2e4)          # geometric centre of 2e2..2e6
    assert coded_to_actual(0.5, KN) == pytest.approx(2e5)
    assert actual_to_coded(2e3, KN) == pytest.approx(-0.5)


def test_paper_table4_coding():
    """Table 4: kn centre 20000 ± 5000, ks 100000 ± 25000 (linear); ±α = ±1.41421 -> 12929/27071, 64645/135355."""
    kn = Factor("ball_facet_kn", 15000, 25000, "linear")
    ks = Factor("ball_facet_ks", 75000, 125000, "linear")
    a = rotatable_alpha(2)
    assert round(coded_to_actual(-a, kn)) == 12929 and round(coded_to_actual(a, kn)) == 27071
    assert round(coded_to_actual(-a, ks)) == 64645 and round(coded_to_actual(a, ks)) == 135355


def test_round_trip_dataframe():
    rng = np.random.default_rng(0)
    coded = pd.DataFrame({"ball_facet_kn": rng.uniform(-2, 2, 20), "ball_facet_ks": rng.uniform(-2, 2, 20),
                          "other": np.arange(20)})
    actual = to_actual(coded, [KN, KS])
    assert (actual["other"] == coded["other"]).all()
    assert not np.allclose(actual["ball_facet_kn"], coded["ball_facet_kn"])
    back = to_coded(actual, [KN, KS])
    np.testing.assert_allclose(back[["ball_facet_kn", "ball_facet_ks"]], coded[["ball_facet_kn", "ball_facet_ks"]],
                               atol=1e-12)


def test_factor_validation_and_missing_column():
    with pytest.raises(SpecError):
        Factor("x", 5, 1, "linear")
    with pytest.raises(SpecError):
        Factor("x", -1, 1, "log")
    with pytest.raises(SpecError):
        Factor("x", 1, 2, "cubic")
    with pytest.raises(StatsError, match="ball_facet_ks"):
        to_actual(pd.DataFrame({"ball_facet_kn": [0.0]}), [KN, KS])


# ---------------------------------------------------------------- single factor design
def test_levels_log_spaced_as_paper():
    assert list(levels(KN, 5)) == [2e2, 2e3, 2e4, 2e5, 2e6]
    np.testing.assert_allclose(levels(Factor("x", 0, 4, "linear"), 5), [0, 1, 2, 3, 4])


def test_one_at_a_time_table():
    df = one_at_a_time([KN, KS], n_levels=5, seeds=[1, 2, 3])
    assert list(df.columns) == ["factor", "level_index", "ball_facet_kn", "ball_facet_ks", "seed"]
    assert len(df) == 2 * 5 * 3
    kn_rows = df[df.factor == "ball_facet_kn"]
    assert (kn_rows.ball_facet_ks == 1e5).all()                  # the other factor sits at base
    np.testing.assert_allclose(sorted(kn_rows.ball_facet_kn.unique()), levels(KN))
    assert sorted(kn_rows.seed.unique()) == [1, 2, 3]
    with pytest.raises(SpecError, match="base"):
        one_at_a_time([Factor("x", 1, 10)])


def _screening_data(seed=0):
    """kn has a strong effect, ks a small one, pb_ten none; three seeds per level."""
    rng = np.random.default_rng(seed)
    df = one_at_a_time([KN, KS, PB], n_levels=5, seeds=[1, 2, 3])
    y = 200 * (df.ball_facet_kn / 2e4) ** 0.5 + 2 * np.log10(df.ball_facet_ks / 1e5) + rng.normal(0, 5, len(df))
    df["f_max_N"] = y
    df["cut_complete"] = df.pb_ten < 5e6
    return df


def test_analyse_single_factor_marks_and_manifest():
    df = _screening_data()
    res = analyse_single_factor(df, [KN, KS, PB])
    assert "ball_facet_kn" in res.significant and "pb_ten" not in res.significant
    assert res["ball_facet_kn"].mark == "**"
    a = res["ball_facet_kn"]
    assert (a.df_between, a.df_within) == (4, 10)
    assert [lv.n for lv in a.levels] == [3] * 5
    assert res["pb_ten"].levels[-1].frac_cut == 0.0 and res["pb_ten"].levels[0].frac_cut == 1.0
    frame = res.to_frame()
    assert list(frame.index) == ["ball_facet_kn", "ball_facet_ks", "pb_ten"]
    man = res.to_manifest()
    json.dumps(man)
    assert man["fixed"]["pb_ten"] == 5e4 and "ball_facet_kn" not in man["fixed"]


def test_base_inferred_when_not_given():
    df = _screening_data()
    bare = [Factor(f.name, f.low, f.high, f.scale) for f in (KN, KS, PB)]
    res = analyse_single_factor(df, bare)
    assert res.base == {"ball_facet_kn": 2e4, "ball_facet_ks": 1e5, "pb_ten": 5e4}


def test_single_factor_errors():
    df = _screening_data()
    one_level = df[(df.factor != "pb_ten") | (df.level_index == 0)]
    with pytest.raises(StatsError, match="pb_ten"):
        analyse_single_factor(one_level, [KN, KS, PB])
    no_rep = df[df.seed == 1]
    with pytest.raises(StatsError, match="replication"):
        analyse_single_factor(no_rep, [KN, KS, PB])


def test_main_effects_plot_figure_and_axes():
    res = analyse_single_factor(_screening_data(), [KN, KS, PB])
    fig = res.plot(plt.figure())
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert len(visible) == 3 and visible[0].get_xscale() == "log"
    fig2, axes = plt.subplots(1, 3)
    assert res.plot(axes) is fig2
    plt.close("all")


# ---------------------------------------------------------------- CCD
def test_ccd_k2_layout():
    d = rotatable_ccd(2, n_center=5)
    a = 2 ** 0.5
    expected = [[-1, -1], [1, -1], [-1, 1], [1, 1], [-a, 0], [a, 0], [0, -a], [0, a]] + [[0, 0]] * 5
    np.testing.assert_allclose(d[["A", "B"]].to_numpy(), expected, atol=1e-12)
    assert list(d.point_type) == ["factorial"] * 4 + ["axial"] * 4 + ["center"] * 5
    assert list(d.std_order) == list(range(1, 14))
    assert rotatable_alpha(2) == pytest.approx(1.41421, abs=1e-5)


def test_ccd_k3_layout():
    d = rotatable_ccd(3, n_center=6)
    a = rotatable_alpha(3)
    assert a == pytest.approx(1.68179, abs=1e-5)
    fact = [[-1, -1, -1], [1, -1, -1], [-1, 1, -1], [1, 1, -1], [-1, -1, 1], [1, -1, 1], [-1, 1, 1], [1, 1, 1]]
    axial = [[-a, 0, 0], [a, 0, 0], [0, -a, 0], [0, a, 0], [0, 0, -a], [0, 0, a]]
    np.testing.assert_allclose(d[["A", "B", "C"]].to_numpy(), fact + axial + [[0, 0, 0]] * 6, atol=1e-12)
    assert (d.point_type.value_counts() == pd.Series({"factorial": 8, "axial": 6, "center": 6})).all()
    assert len(d) == 20


def test_ccd_design_actual_values_match_table5():
    kn = Factor("ball_facet_kn", 15000, 25000, "linear")
    ks = Factor("ball_facet_ks", 75000, 125000, "linear")
    d = ccd_design([kn, ks])
    assert sorted(np.round(d.ball_facet_kn.unique())) == [12929, 15000, 20000, 25000, 27071]
    assert sorted(np.round(d.ball_facet_ks.unique())) == [64645, 75000, 100000, 125000, 135355]
    with pytest.raises(SpecError):
        rotatable_ccd(1)
