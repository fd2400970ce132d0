"""Statistics: one-way ANOVA, response-surface fitting and locating the target response."""

from __future__ import annotations

from typing import Sequence

import numpy as np
import pandas as pd

from calib.design.anova import OneWayAnova, one_way_anova
from calib.stats.optimize import Optimum, Region, TargetContour, choose_point, resolve_region, target_contour
from calib.stats.rsm import (RSMResult, adequacy, anova_table, fit_quadratic, fit_statistics, parse_term,
                             prediction_intervals, quadratic_terms, term_label)

__all__ = [
    "OneWayAnova", "one_way_anova", "RSMResult", "fit_quadratic", "parse_term", "quadratic_terms", "term_label",
    "anova_table", "fit_statistics", "prediction_intervals", "adequacy",
    "Optimum", "Region", "TargetContour", "choose_point", "resolve_region", "target_contour", "analyse_ccd_table",
    "infer_factors",
]

_SKIP = {"run", "std_order", "run_order", "seed"}


def infer_factors(df: pd.DataFrame, factor_cols: Sequence[str], response: str) -> list | None:
    """Recover the coding of each coded column from an actual-value column that follows it.

    For coded column ``X_coded`` find the other numeric column with ``actual = c + h*coded`` (or the same in log10)
    at every run, to 0.05 % of ``h`` (tables print coded ±1.414 for α = 1.41421).  ``c`` and ``h`` come from the
    runs at coded ±1 when present.  Returns Factors in ``factor_cols`` order, or None if any column has no match.
    """
    from calib.design.factors import Factor

    out = []
    cands = [c for c in df.columns if c not in set(factor_cols) | {response} | _SKIP
             and pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c])]
    for col in factor_cols:
        x = df[col].to_numpy(dtype=float)
        found = None
        for cand in cands:
            a = df[cand].to_numpy(dtype=float)
            if not np.all(np.isfinite(a)):
                continue
            for scale in ("linear", "log"):
                if scale == "log":
                    if np.any(a <= 0):
                        continue
                    v = np.log10(a)
                else:
                    v = a
                lo, hi = np.isclose(x, -1.0), np.isclose(x, 1.0)
                if lo.any() and hi.any():
                    c = (v[lo].mean() + v[hi].mean()) / 2
                    h = (v[hi].mean() - v[lo].mean()) / 2
                else:
                    h, c = np.polyfit(x, v, 1)
                if not h > 0:
                    continue
                if np.max(np.abs(v - (c + h * x))) <= 5e-4 * h * max(1.0, np.max(np.abs(x))):
                    lo_v, hi_v = c - h, c + h
                    if scale == "log":
                        lo_v, hi_v = 10 ** lo_v, 10 ** hi_v
                    base = float(10 ** c if scale == "log" else c)
                    found = Factor(str(cand), float(lo_v), float(hi_v), scale, base=base)
                    break
            if found is not None:
                break
        if found is None:
            return None
        out.append(found)
        cands.remove(found.name)
    return out


def analyse_ccd_table(df: pd.DataFrame, factor_cols: Sequence[str] = ("A_coded", "B_coded"),
                      response: str = "f_max_N", target: float | None = None, elimination: bool = False,
                      alpha: float = 0.10, factors: Sequence | None = None, bounds_coded=None,
                      terms: Sequence[str] | None = None,
                      region: str | None = None) -> tuple[RSMResult, Optimum | None]:
    """Fit the quadratic model to a CCD table and, with ``target``, choose the point nearest the centre inside
    ``region`` (``"cube"``, ``"sphere"``, ``"axial"``; default the design's own).  ``alpha``: elimination's alpha out.

    ``factors`` (aligned with ``factor_cols``) give actual values of the optimum; if omitted they are inferred
    from the table's actual-value columns (e.g. ball_facet_kn next to A_coded in the paper's Table 5).
    """
    model = fit_quadratic(df, list(factor_cols), response, elimination=elimination, alpha=alpha, terms=terms)
    if target is None:
        return model, None
    if factors is None:
        factors = infer_factors(df, list(factor_cols), response)
    return model, choose_point(model, float(target), bounds_coded=bounds_coded, factors=factors, region=region)
