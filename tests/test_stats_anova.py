"""One-way ANOVA against scipy.stats.f_oneway."""

import numpy as np
import pytest
from scipy import stats

from calib.design import Factor, analyse_single_factor, one_at_a_time
from calib.errors import StatsError
from calib.stats import one_way_anova


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_one_way_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    sizes = rng.integers(2, 6, size=5)
    groups = [rng.normal(loc=rng.normal(0, 1), scale=1.0, size=n) for n in sizes]
    y = np.concatenate(groups)
    g = np.repeat(np.arange(len(groups)), sizes)
    res = one_way_anova(y, g)
    ref = stats.f_oneway(*groups)
    assert res.F == pytest.approx(ref.statistic, rel=1e-10, abs=1e-10)
    assert res.p == pytest.approx(ref.pvalue, rel=1e-10, abs=1e-10)
    assert (res.df_between, res.df_within) == (len(groups) - 1, len(y) - len(groups))


def test_single_factor_matches_scipy():
    rng = np.random.default_rng(5)
    f = Factor("kn", 2e2, 2e6, "log", base=2e4)
    df = one_at_a_time([f], n_levels=5, seeds=[1, 2, 3])
    df["f_max_N"] = rng.normal(200, 20, len(df)) + np.log10(df.kn) * 5
    res = analyse_single_factor(df, [f])
    ref = stats.f_oneway(*[g.f_max_N.to_numpy() for _, g in df.groupby("kn")])
    assert res["kn"].F == pytest.approx(ref.statistic, rel=1e-10)
    assert res["kn"].p == pytest.approx(ref.pvalue, rel=1e-10)


def test_one_way_errors():
    with pytest.raises(StatsError, match="two"):
        one_way_anova([1.0, 2.0, 3.0], [0, 0, 0])
    with pytest.raises(StatsError, match="replication"):
        one_way_anova([1.0, 2.0, 3.0], [0, 1, 2])
    with pytest.raises(StatsError, match="identical"):
        one_way_anova([1.0, 1.0, 2.0, 2.0], [0, 0, 1, 1])
