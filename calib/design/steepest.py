"""Steepest ascent/descent: direction from a first-order model, the path, and the choice of the CCD region.

With a first-order model ``y = b0 + Σ b_j x_j`` in coded units, the steepest direction is ``±b``.  calib
normalises it so the factor with the largest ``|b_j|`` moves by ``step`` coded units per step
(``Δx_j = sign * step * b_j / max|b|``), with ``sign = +1`` when the base response is below the target and ``-1``
otherwise.  Along the path, the step whose mean response has the smallest relative error
``|F - target| / target`` is the centre of the next design; the steps either side become its ±1 levels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
import pandas as pd

from calib.design.factors import Factor, actual_to_coded, coded_to_actual, factor_from_levels, to_coded
from calib.errors import SpecError, StatsError


@dataclass(frozen=True)
class SteepestDirection:
    """Per-step move in coded units: ``increments[name] = step * unit[name]`` with ``max |unit| = 1``."""

    unit: dict[str, float]
    step: float
    sign: int = 1
    source: str = "spec"

    @property
    def increments(self) -> dict[str, float]:
        return {k: self.step * v for k, v in self.unit.items()}

    def to_dict(self) -> dict:
        return {"unit": dict(self.unit), "step": self.step, "sign": self.sign, "source": self.source,
                "increments": self.increments}


def _normalise(vec: Mapping[str, float], what: str) -> dict[str, float]:
    vals = {str(k): float(v) for k, v in vec.items() if str(k) != "Intercept"}
    if not vals or not all(math.isfinite(v) for v in vals.values()):
        raise StatsError(f"steepest ascent: the {what} must be finite numbers, got {dict(vec)}; fix the {what}")
    m = max(abs(v) for v in vals.values())
    if m == 0:
        raise StatsError(f"steepest ascent: the {what} is all zero, so there is no direction; "
                         "give a non-zero direction or screen significant factors")
    return {k: v / m for k, v in vals.items()}


def fit_first_order(df: pd.DataFrame, factors: Sequence[Factor], response: str = "f_max_N") -> pd.Series:
    """First-order model ``y ~ x_1 + ... + x_k`` on coded factors (statsmodels OLS); returns the coefficients.

    Works on one-at-a-time screening tables too (each sweep varies one factor, the rest sit at base).
    """
    from statsmodels.formula.api import ols

    factors = list(factors)
    if response not in df.columns:
        raise StatsError(f"first-order fit: column {response!r} is missing; add the response column")
    data = to_coded(df[[f.name for f in factors] + [response]].dropna(), factors)
    names = {f.name: f"x{i}" for i, f in enumerate(factors)}
    data = data.rename(columns=names).rename(columns={response: "y"})
    if len(data) < len(factors) + 2:
        raise StatsError(f"first-order fit: {len(data)} runs with {response}; need at least {len(factors) + 2}")
    for f in factors:
        if data[names[f.name]].nunique() < 2:
            raise StatsError(f"first-order fit: factor {f.name!r} takes a single value; vary it to estimate its effect")
    fit = ols("y ~ " + " + ".join(names.values()), data=data).fit()
    inv = {v: k for k, v in names.items()}
    return pd.Series({inv.get(k, k): float(v) for k, v in fit.params.items()})


def direction_from_screening(coefs: Mapping[str, float] | None = None, *, base_response: float | None = None,
                             target: float | None = None, step: float = 1.0,
                             direction: Mapping[str, float] | None = None) -> SteepestDirection:
    """Steepest direction in coded units, from first-order ``coefs`` or an explicit ``direction`` (spec).

    From ``coefs``: ``unit = sign * b / max|b|`` with ``sign = +1`` if ``base_response < target`` else ``-1``.
    From ``direction``: used as given (normalised so its largest component is ±1).  Each step moves the
    leading factor by ``step`` coded units.
    """
    if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
        raise SpecError(f"steepest ascent: step must be a positive number of coded units, got {step!r}")
    if direction is not None:
        return SteepestDirection(_normalise(direction, "direction"), float(step), 1, "spec")
    if coefs is None:
        raise SpecError("steepest ascent: give either first-order coefficients or an explicit direction")
    if base_response is None or target is None:
        raise SpecError("steepest ascent: with coefficients, give base_response and target to choose the sign")
    sign = 1 if float(base_response) < float(target) else -1
    unit = {k: sign * v for k, v in _normalise(coefs, "coefficient vector").items()}
    return SteepestDirection(unit, float(step), sign, "screening")


def steepest_path(base: Mapping[str, float], direction: SteepestDirection | Mapping[str, float],
                  step: float | None = None, n_steps: int = 5, factors: Sequence[Factor] = (),
                  start: int = 0) -> pd.DataFrame:
    """Actual factor values along the path ``x_i = coded(base) + i * increments``, ``i = start .. start+n_steps-1``.

    Columns: ``step`` (1-based), ``offset`` (i), ``<name>_coded`` and ``<name>`` (actual) for every factor.
    Factors missing from ``direction`` stay at base.  ``start < 0`` puts the base inside the path (the paper's
    Table 3 has the base 2e4/1e5 at step 3: ``start=-2``).
    """
    factors = list(factors)
    if not factors:
        raise SpecError("steepest path: give the factors (needed to convert coded steps to actual values)")
    if int(n_steps) != n_steps or n_steps < 1:
        raise SpecError(f"steepest path: n_steps must be a whole number >= 1, got {n_steps}")
    if not isinstance(direction, SteepestDirection):
        direction = direction_from_screening(direction=direction, step=1.0 if step is None else step)
    elif step is not None:
        direction = SteepestDirection(direction.unit, float(step), direction.sign, direction.source)
    names = [f.name for f in factors]
    unknown = [k for k in direction.unit if k not in names]
    if unknown:
        raise SpecError(f"steepest path: direction names unknown factor(s) {', '.join(unknown)}; "
                        f"use factor names {', '.join(names)}")
    missing = [n for n in names if n not in base]
    if missing:
        raise SpecError(f"steepest path: base lacks value(s) for {', '.join(missing)}; give the base point")
    inc = direction.increments
    offsets = np.arange(int(start), int(start) + int(n_steps))
    out = pd.DataFrame({"step": np.arange(1, int(n_steps) + 1), "offset": offsets})
    for f in factors:
        c0 = actual_to_coded(float(base[f.name]), f)
        out[f"{f.name}_coded"] = c0 + offsets * inc.get(f.name, 0.0)
    for f in factors:
        out[f.name] = coded_to_actual(out[f"{f.name}_coded"].to_numpy(), f)
    return out


@dataclass(frozen=True, eq=False)
class SteepestResult:
    """Path summary per step and the chosen region.

    ``ccd_levels[name] = {"low", "center", "high"}``: the factor's value at the best step (centre) and at the
    steps either side (sorted into low/high); they become the CCD's coded 0 and ±1.
    """

    target: float
    response: str
    table: pd.DataFrame
    best_step: int
    ccd_steps: tuple[int, int, int]
    ccd_levels: dict[str, dict[str, float]]
    warnings: tuple[str, ...] = field(default=())

    def to_frame(self) -> pd.DataFrame:
        return self.table.copy()

    def ccd_factors(self, scale: str | Mapping[str, str] = "linear") -> list[Factor]:
        """Factors coded so -1/0/+1 are the steps either side of the best step and the best step itself."""
        out = []
        for name, lv in self.ccd_levels.items():
            sc = scale.get(name, "linear") if isinstance(scale, Mapping) else scale
            out.append(factor_from_levels(name, lv["low"], lv["high"], sc, base=lv["center"]))
        return out

    def to_dict(self) -> dict:
        def num(v):
            return None if v is None or (isinstance(v, float) and not math.isfinite(v)) else v

        rows = [{k: num(v.item() if hasattr(v, "item") else v) for k, v in r.items()}
                for r in self.table.to_dict(orient="records")]
        return {"target": self.target, "response": self.response, "best_step": self.best_step,
                "ccd_steps": list(self.ccd_steps), "ccd_levels": self.ccd_levels, "table": rows,
                "warnings": list(self.warnings)}


_NON_FACTOR = {"seed", "offset", "run", "level_index"}


def analyse_steepest(df: pd.DataFrame, target: float, response: str = "f_max_N", step_col: str = "step",
                     factors: Sequence[Factor | str] | None = None) -> SteepestResult:
    """Mean/sd of ``response`` per step, relative error ``|mean - target| / target``, the best step, CCD levels.

    The best step (smallest relative error of the mean) must have a step on each side; if it is the first or
    last step, StatsError asks to extend the path.
    """
    target = float(target)
    if not (math.isfinite(target) and target != 0):
        raise StatsError(f"steepest analysis: target must be a finite non-zero number, got {target}")
    for col in (step_col, response):
        if col not in df.columns:
            raise StatsError(f"steepest table lacks column {col!r}; add it")
    if factors is None:
        names = [c for c in df.columns
                 if c not in _NON_FACTOR | {step_col, response} and not str(c).endswith("_coded")
                 and pd.api.types.is_numeric_dtype(df[c]) and not pd.api.types.is_bool_dtype(df[c])]
    else:
        names = [f.name if isinstance(f, Factor) else str(f) for f in factors]
        missing = [n for n in names if n not in df.columns]
        if missing:
            raise StatsError(f"steepest table lacks factor column(s) {', '.join(missing)}; add the actual values")
    warnings = []
    data = df.dropna(subset=[response])
    if len(data) < len(df):
        warnings.append(f"{len(df) - len(data)} run(s) without {response} were left out")
    g = data.groupby(step_col, sort=True)
    table = pd.DataFrame({"mean": g[response].mean(), "sd": g[response].std(ddof=1), "n": g[response].size()})
    for n in names:
        spread = g[n].max() - g[n].min()
        if (spread.abs() > 1e-9 * g[n].max().abs().clip(lower=1e-300)).any():
            raise StatsError(f"steepest table: factor {n!r} varies within a step; each step needs one setting")
        table[n] = g[n].first()
    table["rel_error"] = (table["mean"] - target).abs() / abs(target)
    table["rel_error_pct"] = 100.0 * table["rel_error"]
    table = table.reset_index().rename(columns={step_col: "step"})
    if len(table) < 3:
        raise StatsError(f"steepest analysis: {len(table)} step(s) with results; need at least 3 "
                         "(the best step and one on each side)")
    i = int(table["rel_error"].to_numpy().argmin())
    best = table.loc[i, "step"]
    if i == 0 or i == len(table) - 1:
        where = "first" if i == 0 else "last"
        raise StatsError(f"steepest analysis: the best step ({best}) is the {where} step of the path; "
                         f"extend the path beyond it so the target is bracketed")
    steps = (table.loc[i - 1, "step"], best, table.loc[i + 1, "step"])
    levels = {}
    for n in names:
        lo, c, hi = (float(table.loc[j, n]) for j in (i - 1, i, i + 1))
        a, b = sorted((lo, hi))
        levels[n] = {"low": a, "center": c, "high": b}
        if b == a:
            warnings.append(f"{n} does not change along the path; it cannot be a CCD factor")
        elif abs((a + b) / 2 - c) > 1e-6 * abs(b - a) and abs(math.sqrt(abs(a * b)) - abs(c)) > 1e-6 * abs(b - a):
            warnings.append(f"{n}: the best step is not midway between its neighbours (linear or log)")
    conv = lambda v: v.item() if hasattr(v, "item") else v  # noqa: E731
    return SteepestResult(target, response, table, conv(best), tuple(conv(s) for s in steps), levels,
                          tuple(warnings))
