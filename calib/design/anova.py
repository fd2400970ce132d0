"""One-way analysis of variance (statsmodels ``ols("y ~ C(level)")`` + ``anova_lm``), below both calib.design
(screening's analysis) and calib.stats (which re-exports it).

``F = (SS_between / (L - 1)) / (SS_within / (N - L))`` for N observations in L groups; p from F(L-1, N-L).
"""

from __future__ import annotations

import warnings as _warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd

from calib.errors import StatsError


@dataclass(frozen=True)
class OneWayAnova:
    df_between: int
    df_within: int
    ss_between: float
    ss_within: float
    F: float
    p: float

    def to_dict(self) -> dict:
        return {"df_between": self.df_between, "df_within": self.df_within, "ss_between": self.ss_between,
                "ss_within": self.ss_within, "F": self.F, "p": self.p}


def one_way_anova(y, groups, name: str = "factor") -> OneWayAnova:
    """One-way ANOVA of values ``y`` by group labels ``groups``.

    StatsError (naming ``name``) with fewer than two groups, without replication (df_within = 0), or when the
    values are identical within every group (F undefined).
    """
    from statsmodels.formula.api import ols
    from statsmodels.stats.anova import anova_lm

    y = np.asarray(y, dtype=float)
    g = np.asarray(groups)
    if y.shape != g.shape or y.ndim != 1:
        raise StatsError(f"{name}: values and group labels must be 1-D and the same length")
    keep = np.isfinite(y)
    y, g = y[keep], g[keep]
    labels, codes = np.unique(g, return_inverse=True)
    if len(labels) < 2:
        raise StatsError(f"{name}: only {len(labels)} level(s) with results; a one-way ANOVA needs at least two")
    dfw = len(y) - len(labels)
    if dfw <= 0:
        raise StatsError(f"{name}: no replication (one run per level, df_within=0); run several seeds per level")
    ss_tot = float(((y - y.mean()) ** 2).sum())
    means = np.bincount(codes, weights=y) / np.bincount(codes)
    ss_within = float(((y - means[codes]) ** 2).sum())
    if ss_within <= 1e-12 * max(ss_tot, 1.0):
        raise StatsError(f"{name}: values are identical within every level (no scatter between seeds), so F is "
                         "undefined; check that the seed changes the straw packing")
    data = pd.DataFrame({"y": y, "level": codes})
    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore")
        tab = anova_lm(ols("y ~ C(level)", data=data).fit())
    row, res = tab.loc["C(level)"], tab.loc["Residual"]
    return OneWayAnova(int(round(row["df"])), int(round(res["df"])), float(row["sum_sq"]), float(res["sum_sq"]),
                       float(row["F"]), float(row["PR(>F)"]))
