"""The set of parameter values consistent with the target, its extent and correlations, and what it identifies.

A point is consistent when ``|mu(x) - target| <= z * sqrt(sd_gp(x)^2 + sd_noise^2 + sd_measured^2)`` (log space for
a log response), read on a dense sample of the region.
"""
from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np
from scipy import stats

from ..design.factors import Factor, coded_to_actual
from .seeding import sobol
from .surrogate import Surrogate


def z_value(confidence: float) -> float:
    """The two-sided normal quantile for ``confidence``."""
    return float(stats.norm.ppf(0.5 + confidence / 2.0))


def _measured_sd_t(sur: Surrogate, target: float, measured_sd: float | None) -> float:
    if not measured_sd:
        return 0.0
    return float(measured_sd) / target if sur.log else float(measured_sd)


def consistent_mask(sur: Surrogate, Xc: np.ndarray, target: float, confidence: float,
                    measured_sd: float | None) -> np.ndarray:
    """True at the coded points consistent with the target given GP, seed and measurement uncertainty."""
    mu, sd = sur.predict(Xc)
    t = float(sur.transform(target))
    width = z_value(confidence) * np.sqrt(sd ** 2 + sur.noise_var + _measured_sd_t(sur, target, measured_sd) ** 2)
    return np.abs(mu - t) <= width


def dense(d: int, gen: np.random.Generator) -> np.ndarray:
    """The dense sample of the region the consistent set is read from (a grid for 1-2 factors, Sobol above)."""
    if d == 1:
        return np.linspace(-1, 1, 2001)[:, None]
    if d == 2:
        g = np.linspace(-1, 1, 121)
        a, b = np.meshgrid(g, g)
        return np.column_stack([a.ravel(), b.ravel()])
    return sobol(d, 8192, gen)


def _extent(S: np.ndarray, facs: Sequence[Factor]) -> dict[str, dict[str, float]]:
    """Per factor, the consistent set's range (actual and coded) and the fraction of the range it covers."""
    extent = {}
    for j, f in enumerate(facs):
        lo_c, hi_c = float(S[:, j].min()), float(S[:, j].max())
        extent[f.name] = {"min": float(coded_to_actual(lo_c, f)), "max": float(coded_to_actual(hi_c, f)),
                          "min_coded": lo_c, "max_coded": hi_c, "coverage": (hi_c - lo_c) / 2.0}
    return extent


def _pairs(S: np.ndarray, names: list[str], extent: dict) -> tuple[dict[str, float], float | None, list[str], set]:
    """Correlations within the set, its elongation, and the pairs unidentifiable along a contour."""
    corr: dict[str, float] = {}
    parts: list[str] = []
    paired: set[str] = set()
    n = len(names)
    if n < 2 or len(S) < 3:
        return corr, None, parts, paired
    sd = S.std(axis=0)
    C = np.corrcoef(S.T) if np.all(sd > 0) else np.full((n, n), np.nan)
    ev = np.linalg.eigvalsh(np.cov(S.T))
    elong = float(math.sqrt(ev[-1] / max(ev[0], 1e-12)))
    for i in range(n):
        for j in range(i + 1, n):
            r = float(C[i, j])
            corr[f"{names[i]}~{names[j]}"] = r
            sub = np.linalg.eigvalsh(np.cov(S[:, [i, j]].T))
            el2 = math.sqrt(sub[-1] / max(sub[0], 1e-12))
            if (math.isfinite(r) and abs(r) >= 0.6 and el2 >= 3 and extent[names[i]]["coverage"] >= 0.3
                    and extent[names[j]]["coverage"] >= 0.3):
                parts.append(f"{names[i]} and {names[j]} are unidentifiable along a contour: correlated "
                             f"(r={r:+.2f}) within the consistent set, so F_max fixes a combination of them, "
                             f"not each value; fix one (or add a second measurement) to pin the other")
                paired.update((names[i], names[j]))
    return corr, elong, parts, paired


def _factor_statement(name: str, e: dict[str, float]) -> str:
    if e["coverage"] >= 0.9:
        return f"{name} is not identified by F_max: consistent over its whole range [{e['min']:.4g}, {e['max']:.4g}]"
    return f"{name} identified to [{e['min']:.4g}, {e['max']:.4g}]"


def consistent_set(sur: Surrogate, facs: Sequence[Factor], target: float, confidence: float,
                   measured_sd: float | None, gen: np.random.Generator) -> tuple[dict[str, Any], str]:
    """The consistent set's summary (sizes, extent, correlation, elongation) and a plain statement of it."""
    X = dense(len(facs), gen)
    mask = consistent_mask(sur, X, target, confidence, measured_sd)
    S = X[mask]
    names = [f.name for f in facs]
    info: dict[str, Any] = {"n_sample": int(len(X)), "n_consistent": int(mask.sum()),
                            "fraction_of_region": float(mask.mean()), "z": z_value(confidence),
                            "criterion": "|mu - target| <= z sqrt(sd_gp^2 + sd_noise^2 + sd_measured^2) in log F"
                            if sur.log else "|mu - target| <= z sqrt(sd_gp^2 + sd_noise^2 + sd_measured^2)"}
    if len(S) == 0:
        mu, _ = sur.predict(X)
        f = sur.untransform(mu)
        info.update({"extent": {}, "correlation": {}, "elongation": None})
        return info, (f"no parameter values in the region are consistent with the target {target:g} N: the "
                      f"predicted F_max spans {f.min():.4g} to {f.max():.4g} N; widen the factor ranges or check "
                      f"the target")
    extent = _extent(S, facs)
    corr, elong, parts, paired = _pairs(S, names, extent)
    info.update({"extent": extent, "correlation": corr, "elongation": elong})
    parts += [_factor_statement(n, extent[n]) for n in names if n not in paired]
    return info, "; ".join(parts)
