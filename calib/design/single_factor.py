"""Single-factor (one-at-a-time) screening: design, one-way ANOVA per factor, main-effects plot.

Each factor is swept over ``n`` levels while the others stay at their base values, with several seeds
(replicate straw packings) per level, as in Zheng et al. 2021 (five levels, three seeds).  Each sweep is
tested with a one-way ANOVA, ``F = MS_between / MS_within``, ``df_between = L - 1``, ``df_within = N - L``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd

from calib.design.factors import Factor
from calib.errors import SpecError, StatsError
from calib.design.anova import one_way_anova

DEFAULT_SEEDS = (1, 2, 3)


def levels(factor: Factor, n: int = 5) -> np.ndarray:
    """``n`` levels from low to high: log-spaced for log factors (2e2..2e6 -> 2e2, 2e3, ..., 2e6), else linear.

    Log levels are rounded to 12 significant digits so decades come out exact.
    """
    if int(n) != n or n < 2:
        raise SpecError(f"factor {factor.name!r}: need at least 2 levels, got n={n}")
    n = int(n)
    if factor.scale == "log":
        raw = np.logspace(math.log10(factor.low), math.log10(factor.high), n)
        return np.array([float(f"{v:.12g}") for v in raw])  # 5e6, not 4999999.999999999
    return np.linspace(float(factor.low), float(factor.high), n)


def _base_values(factors: Sequence[Factor], base: Mapping[str, float] | None) -> dict[str, float]:
    base = dict(base or {})
    out = {}
    for f in factors:
        if f.name in base and base[f.name] is not None:
            out[f.name] = float(base[f.name])
        elif f.base is not None:
            out[f.name] = float(f.base)
        else:
            raise SpecError(f"factor {f.name!r} has no base value; give it a base (the value held while "
                            "other factors are varied)")
    return out


def one_at_a_time(factors: Sequence[Factor], base: Mapping[str, float] | None = None, n_levels: int = 5,
                  seeds: Sequence[int] = DEFAULT_SEEDS) -> pd.DataFrame:
    """Run table of the one-at-a-time screening.

    One row per (swept factor, level, seed), columns ``factor, level_index, <each factor's actual value>, seed``.
    Factors not being swept hold their base value (``base[name]``, else ``factor.base``).
    """
    factors = list(factors)
    if not factors:
        raise SpecError("single-factor design: no factors given; list at least one factor")
    if len({f.name for f in factors}) != len(factors):
        raise SpecError("single-factor design: factor names repeat; give each factor a unique name")
    seeds = list(seeds)
    if not seeds:
        raise SpecError("single-factor design: no seeds given; give at least one seed (three to test significance)")
    b = _base_values(factors, base)
    rows = []
    for f in factors:
        for i, lv in enumerate(levels(f, n_levels)):
            for s in seeds:
                row: dict[str, Any] = {"factor": f.name, "level_index": i}
                row.update(b)
                row[f.name] = float(lv)
                row["seed"] = s
                rows.append(row)
    return pd.DataFrame(rows, columns=["factor", "level_index", *[f.name for f in factors], "seed"])


def significance_mark(p: float) -> str:
    """``"**"`` for p < 0.01, ``"*"`` for p < 0.05, else ``""`` (the paper's Table 2 convention)."""
    if p is None or not np.isfinite(p):
        return ""
    return "**" if p < 0.01 else "*" if p < 0.05 else ""


@dataclass(frozen=True)
class LevelStats:
    """Response summary at one level of a swept factor; ``frac_cut`` is None without a cut column."""

    value: float
    mean: float
    sd: float
    n: int
    frac_cut: float | None = None


@dataclass(frozen=True)
class FactorAnova:
    """One-way ANOVA of one factor's sweep."""

    factor: str
    df_between: int
    df_within: int
    ss_between: float
    ss_within: float
    F: float
    p: float
    mark: str
    levels: tuple[LevelStats, ...]


@dataclass(frozen=True, eq=False)
class SingleFactorResult:
    """Screening result: one ANOVA per factor, the significant ones (p < alpha) and the base values."""

    response: str
    alpha: float
    factors: tuple[Factor, ...]
    base: dict[str, float]
    anovas: tuple[FactorAnova, ...]
    significant: tuple[str, ...]
    warnings: tuple[str, ...] = field(default=())

    def __getitem__(self, name: str) -> FactorAnova:
        for a in self.anovas:
            if a.factor == name:
                return a
        raise KeyError(name)

    def to_frame(self) -> pd.DataFrame:
        """One row per factor: df_between, df_within, F, p, mark, significant."""
        return pd.DataFrame(
            [{"factor": a.factor, "df_between": a.df_between, "df_within": a.df_within, "F": a.F, "p": a.p,
              "mark": a.mark, "significant": a.factor in self.significant} for a in self.anovas]
        ).set_index("factor")

    def levels_frame(self) -> pd.DataFrame:
        """One row per (factor, level): value, mean, sd, n, frac_cut."""
        return pd.DataFrame(
            [{"factor": a.factor, "level_index": i, "value": lv.value, "mean": lv.mean, "sd": lv.sd, "n": lv.n,
              "frac_cut": lv.frac_cut} for a in self.anovas for i, lv in enumerate(a.levels)]
        )

    def to_manifest(self) -> dict:
        """JSON-able summary: significant factors, the fixed (base) values of the others, the ANOVA table."""
        def num(v):
            return None if v is None or not np.isfinite(v) else float(v)

        return {
            "response": self.response,
            "alpha": self.alpha,
            "significant": list(self.significant),
            "fixed": {k: v for k, v in self.base.items() if k not in self.significant},
            "table": [
                {"factor": a.factor, "df_between": a.df_between, "df_within": a.df_within, "F": num(a.F),
                 "p": num(a.p), "mark": a.mark,
                 "levels": [{"value": lv.value, "mean": num(lv.mean), "sd": num(lv.sd), "n": lv.n,
                             "frac_cut": num(lv.frac_cut)} for lv in a.levels]}
                for a in self.anovas
            ],
            "warnings": list(self.warnings),
        }

    def plot(self, fig_or_axes):
        """Main-effects plot: mean ± sd of the response per level, one panel per factor (log x for log factors).

        Accepts a matplotlib Figure (panels are created on it) or an array/list of Axes (one per factor).
        Returns the Figure.
        """
        from matplotlib.figure import Figure

        n = len(self.anovas)
        if isinstance(fig_or_axes, Figure):
            fig = fig_or_axes
            ncols = min(n, 4)
            nrows = math.ceil(n / ncols)
            axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
            for ax in axes[n:]:
                ax.set_visible(False)
        else:
            axes = np.atleast_1d(np.asarray(fig_or_axes, dtype=object)).ravel()
            if len(axes) < n:
                raise StatsError(f"main-effects plot needs {n} axes (one per factor), got {len(axes)}; "
                                 "pass more axes or a Figure")
            fig = axes[0].figure
        scale = {f.name: f.scale for f in self.factors}
        for ax, a in zip(axes, self.anovas):
            x = [lv.value for lv in a.levels]
            y = [lv.mean for lv in a.levels]
            e = [0.0 if not np.isfinite(lv.sd) else lv.sd for lv in a.levels]
            ax.errorbar(x, y, yerr=e, marker="o", capsize=3)
            if scale.get(a.factor) == "log":
                ax.set_xscale("log")
            ax.set_xlabel(a.factor)
            ax.set_ylabel(self.response)
            ax.set_title(f"{a.factor}  F={a.F:.3g} p={a.p:.2g}{a.mark}")
        return fig


def _infer_base(df: pd.DataFrame, f: Factor) -> float | None:
    """The value of ``f`` in rows where other factors were swept, if it is constant there."""
    other = df.loc[df["factor"] != f.name, f.name].dropna().unique()
    return float(other[0]) if len(other) == 1 else None


def analyse_single_factor(df: pd.DataFrame, factors: Sequence[Factor], response: str = "f_max_N",
                          cut_col: str | None = "cut_complete", alpha: float = 0.05,
                          base: Mapping[str, float] | None = None) -> SingleFactorResult:
    """One-way ANOVA of ``response`` for each factor's sweep (statsmodels ``ols("y ~ C(level)")`` + ``anova_lm``).

    ``df`` is the run table of :func:`one_at_a_time` plus the response (and optionally ``cut_col``, a boolean
    "straw cut through").  Levels are the distinct values of the factor's column in its sweep rows; rows with a
    missing response are dropped (noted in ``warnings``).  Base values: ``base`` > ``factor.base`` > the value the
    factor held while the others were swept.
    """
    factors = list(factors)
    for col in ("factor", response):
        if col not in df.columns:
            raise StatsError(f"single-factor table lacks column {col!r}; add it (the runner's results table has it)")
    warnings: list[str] = []
    anovas = []
    base_out: dict[str, float] = {}
    for f in factors:
        if f.name not in df.columns:
            raise StatsError(f"single-factor table lacks factor column {f.name!r}; add the actual values used")
        if base and f.name in base:
            base_out[f.name] = float(base[f.name])
        elif f.base is not None:
            base_out[f.name] = float(f.base)
        else:
            inferred = _infer_base(df, f)
            if inferred is not None:
                base_out[f.name] = inferred
        sub = df.loc[df["factor"] == f.name, [f.name, response] + ([cut_col] if cut_col in df.columns else [])]
        n_missing = int(sub[response].isna().sum())
        if n_missing:
            warnings.append(f"{f.name}: {n_missing} run(s) without {response} were left out")
        sub = sub.dropna(subset=[response, f.name])
        if sub.empty:
            raise StatsError(f"factor {f.name!r}: no runs with a {response} value; run its sweep first")
        vals = np.sort(sub[f.name].unique())
        if len(vals) < 2:
            raise StatsError(f"factor {f.name!r}: only one level ({vals[0]:g}) has results; "
                             "a one-way ANOVA needs at least two levels")
        aov = one_way_anova(sub[response].to_numpy(dtype=float), sub[f.name].to_numpy(dtype=float),
                            name=f"factor {f.name!r}")
        lvstats = []
        for i, v in enumerate(vals):
            g = sub[sub[f.name] == v]
            y = g[response].to_numpy(dtype=float)
            frac = None
            if cut_col in g.columns and g[cut_col].notna().any():
                frac = float(g[cut_col].dropna().astype(float).mean())
            lvstats.append(LevelStats(float(v), float(y.mean()),
                                      float(y.std(ddof=1)) if len(y) > 1 else float("nan"), int(len(y)), frac))
        anovas.append(FactorAnova(f.name, aov.df_between, aov.df_within, aov.ss_between, aov.ss_within, aov.F,
                                  aov.p, significance_mark(aov.p), tuple(lvstats)))
    if not anovas:
        raise StatsError("single-factor analysis: no factors given; list the screened factors")
    significant = tuple(a.factor for a in anovas if np.isfinite(a.p) and a.p < alpha)
    return SingleFactorResult(response, float(alpha), tuple(factors), base_out, tuple(anovas), significant,
                              tuple(warnings))
