"""Design factors and the coded <-> actual transformation.

A factor spans ``[low, high]``; its coded value is -1 at ``low`` and +1 at ``high``:

* linear scale: ``x = c + h * coded`` with ``c = (low + high) / 2`` and ``h = (high - low) / 2``;
* log scale: the same in log10 space, ``log10(x) = c + h * coded`` with ``c``, ``h`` from ``log10(low)``,
  ``log10(high)``, so equal coded steps are equal ratios (stiffnesses spanning decades).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
import pandas as pd

from calib.errors import SpecError, StatsError

SCALES = ("log", "linear")


@dataclass(frozen=True)
class Factor:
    """One design factor: ``name`` (the column/parameter key), range ``low < high``, ``scale`` and optional ``base``.

    ``base`` is the value the factor is held at while other factors are varied (single-factor screening).
    """

    name: str
    low: float
    high: float
    scale: str = "log"
    base: float | None = None

    def __post_init__(self) -> None:
        if self.scale not in SCALES:
            raise SpecError(f"factor {self.name!r}: scale {self.scale!r} is unknown; use 'log' or 'linear'")
        low, high = float(self.low), float(self.high)
        if not (math.isfinite(low) and math.isfinite(high)) or not low < high:
            raise SpecError(f"factor {self.name!r}: need finite low < high, got low={self.low}, high={self.high}")
        if self.scale == "log" and low <= 0:
            raise SpecError(f"factor {self.name!r}: a log-scale factor needs low > 0 (got {self.low}); "
                            "use scale 'linear' or a positive range")
        if self.base is not None and self.scale == "log" and float(self.base) <= 0:
            raise SpecError(f"factor {self.name!r}: base {self.base} must be > 0 for a log-scale factor")

    @property
    def center(self) -> float:
        """Actual value at coded 0 (arithmetic mid-point for linear, geometric for log)."""
        return float(coded_to_actual(0.0, self))

    @property
    def is_log(self) -> bool:
        return self.scale == "log"


def _c_h(factor: Factor) -> tuple[float, float]:
    if factor.scale == "log":
        lo, hi = math.log10(factor.low), math.log10(factor.high)
    else:
        lo, hi = float(factor.low), float(factor.high)
    return (lo + hi) / 2.0, (hi - lo) / 2.0


def coded_to_actual(coded, factor: Factor):
    """Actual value(s) for coded value(s): ``c + h*coded`` (linear) or ``10**(c + h*coded)`` (log)."""
    c, h = _c_h(factor)
    z = c + h * np.asarray(coded, dtype=float)
    out = np.power(10.0, z) if factor.scale == "log" else z
    return float(out) if out.ndim == 0 else out


def actual_to_coded(actual, factor: Factor):
    """Coded value(s) for actual value(s): ``(x - c)/h`` (linear) or ``(log10 x - c)/h`` (log)."""
    c, h = _c_h(factor)
    x = np.asarray(actual, dtype=float)
    if factor.scale == "log":
        if np.any(x <= 0):
            raise StatsError(f"factor {factor.name!r}: log-scale values must be > 0; fix the non-positive values")
        x = np.log10(x)
    out = (x - c) / h
    return float(out) if out.ndim == 0 else out


def _check_columns(df: pd.DataFrame, factors: Sequence[Factor], what: str) -> None:
    missing = [f.name for f in factors if f.name not in df.columns]
    if missing:
        raise StatsError(f"{what} table lacks factor column(s) {', '.join(missing)}; add them "
                         f"(columns present: {', '.join(map(str, df.columns))})")


def to_actual(coded_df: pd.DataFrame, factors: Iterable[Factor]) -> pd.DataFrame:
    """Copy of ``coded_df`` with each factor column (named ``factor.name``) converted coded -> actual.

    Other columns pass through unchanged.
    """
    factors = list(factors)
    _check_columns(coded_df, factors, "coded")
    out = coded_df.copy()
    for f in factors:
        out[f.name] = coded_to_actual(coded_df[f.name].to_numpy(dtype=float), f)
    return out


def to_coded(actual_df: pd.DataFrame, factors: Iterable[Factor]) -> pd.DataFrame:
    """Copy of ``actual_df`` with each factor column (named ``factor.name``) converted actual -> coded."""
    factors = list(factors)
    _check_columns(actual_df, factors, "actual")
    out = actual_df.copy()
    for f in factors:
        out[f.name] = actual_to_coded(actual_df[f.name].to_numpy(dtype=float), f)
    return out


def factor_from_levels(name: str, minus_one: float, plus_one: float, scale: str = "linear",
                       base: float | None = None) -> Factor:
    """Factor whose coded -1/+1 are the given actual values (e.g. the steps either side of the best step)."""
    lo, hi = sorted((float(minus_one), float(plus_one)))
    return Factor(name, lo, hi, scale, base)
