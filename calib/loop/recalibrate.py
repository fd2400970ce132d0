"""Add the chosen effect and re-calibrate its strength (1-D) together with the earlier calibrated parameters.

The simulated feature at strength s is interpolated per condition (PCHIP through a handful of simulated strengths;
each is paired to the baseline seeds: s_i(s) = sbar_i + mean_k [s_ik(s) - s_ik(off)]). The earlier calibrated
parameters theta act through their relative sensitivities j_i = (ds_i / s_i) / (dtheta / theta) measured at the
calibrated point:  s_i(s, delta) = s_i(s) (1 + j_i . delta),  theta* = theta (1 + delta).
For each s the weighted least-squares delta is closed-form; s is found by scipy ``minimize_scalar`` (bounded, on
the simulated span, started from the best of a fine scan) of

    SSE(s) = min_delta sum_i w_i (ybar_i - s_i(s, delta))^2,   w_i = 1 / v_i,

with v_i the residual noise at the measured level (v_i = (vm_i / ybar_i^2 + vs_i / sbar_i^2) ybar_i^2: the relative
variances of calib.loop.residuals, so conditions weigh by their relative error).

Errors are reported per condition (relative error (s - y)/y), as RMSE, and under leave-one-condition-out
cross-validation: re-calibrate without condition l, predict l. "Before" is the calibrated model as it is; its
cross-validated version re-calibrates only the earlier parameters (delta), so the comparison credits the effect,
not the extra fit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Mapping, Sequence

import numpy as np
import pandas as pd


@dataclass(frozen=True)
class StrengthResponse:
    """Simulated feature per condition at a grid of effect strengths (rows: grid, columns: conditions)."""

    grid: tuple[float, ...]
    values: np.ndarray
    variances: np.ndarray | None = None

    def variance(self, s: float) -> np.ndarray:
        """The paired variance of the simulated change at s, linear between the simulated strengths (0 at off)."""
        if self.variances is None:
            return np.zeros(self.values.shape[1])
        order = np.argsort(self.grid)
        g = np.asarray(self.grid, float)[order]
        var = np.asarray(self.variances, float)[order]
        return np.array([float(np.interp(s, g, var[:, i])) for i in range(var.shape[1])])

    @property
    def bounds(self) -> tuple[float, float]:
        return (min(self.grid), max(self.grid))

    @cached_property
    def _interpolant(self):
        """One PCHIP through the sorted grid for every condition at once (linear through two points)."""
        from scipy.interpolate import PchipInterpolator

        order = np.argsort(self.grid)
        g = np.asarray(self.grid, float)[order]
        vals = np.asarray(self.values, float)[order]
        if len(g) == 1:
            return lambda s: vals[0].copy()
        if len(g) == 2:
            return lambda s: vals[0] + (s - g[0]) / (g[1] - g[0]) * (vals[1] - vals[0])
        f = PchipInterpolator(g, vals, axis=0)
        return lambda s: np.asarray(f(s), float)

    def predict(self, s: float) -> np.ndarray:
        return self._interpolant(float(s))


@dataclass(frozen=True)
class Fit:
    strength: float
    delta: np.ndarray
    predicted: np.ndarray
    sse: float
    at_edge: bool = False


def _delta(y: np.ndarray, w: np.ndarray, p: np.ndarray, jrel: np.ndarray | None,
           mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Closed-form weighted least-squares delta at fixed strength; (delta, prediction, SSE over mask)."""
    if jrel is None or jrel.size == 0:
        delta = np.zeros(0)
        pred = p
    else:
        D = p[:, None] * jrel
        sw = np.sqrt(w[mask])
        delta = np.linalg.lstsq(sw[:, None] * D[mask], sw * (y[mask] - p[mask]), rcond=None)[0]
        pred = p * (1 + jrel @ delta)
    return delta, pred, float(np.sum(w[mask] * (y[mask] - pred[mask]) ** 2))


def fit(y: np.ndarray, v: np.ndarray, resp: StrengthResponse, jrel: np.ndarray | None,
        mask: np.ndarray | None = None, strength: float | None = None) -> Fit:
    """Weighted least squares in (s, delta); ``strength`` fixes s (e.g. at the off value: delta only)."""
    from scipy.optimize import minimize_scalar

    y = np.asarray(y, float)
    w = 1 / np.asarray(v, float)
    mask = np.isfinite(y) & np.isfinite(w) if mask is None else mask & np.isfinite(y) & np.isfinite(w)
    if strength is not None:
        d, pred, e = _delta(y, w, resp.predict(strength), jrel, mask)
        return Fit(float(strength), d, pred, e)
    a, b = resp.bounds

    def sse(s: float) -> float:
        return _delta(y, w, resp.predict(s), jrel, mask)[2]

    scan = np.linspace(a, b, 201)
    vals = np.array([sse(s) for s in scan])
    k = int(np.argmin(vals))
    lo, hi = scan[max(k - 1, 0)], scan[min(k + 1, len(scan) - 1)]
    s = float(scan[k])
    if hi > lo:
        opt = minimize_scalar(sse, bounds=(lo, hi), method="bounded", options={"xatol": 1e-10 * max(1, abs(b - a))})
        if opt.fun <= vals[k]:
            s = float(opt.x)
    d, pred, e = _delta(y, w, resp.predict(s), jrel, mask)
    edge = bool(math.isclose(s, a, abs_tol=1e-3 * abs(b - a)) or math.isclose(s, b, abs_tol=1e-3 * abs(b - a)))
    return Fit(s, d, pred, e, edge)


def strength_interval(y: np.ndarray, v: np.ndarray, resp: StrengthResponse, jrel: np.ndarray | None, df: float,
                      level: float = 0.95) -> tuple[float, float]:
    """The profile-likelihood interval of the strength on the interpolant: {s : 2 (NLL(s) - NLL(s_hat)) <= t^2},
    NLL(s) = 1/2 sum [log V_i(s) + (y_i - s_i(s, delta_s))^2 / V_i(s)], V = v + the response's paired variance at
    s, delta_s re-fitted at every s; an end that does not close inside the simulated strengths is that bound."""
    from scipy import stats

    from .compare import profile_interval

    y, v = np.asarray(y, float), np.asarray(v, float)
    mask = np.isfinite(y) & np.isfinite(v)

    def nll(s: float) -> float:
        var = v + resp.variance(s)
        _, pred, _ = _delta(y, 1 / var, resp.predict(s), jrel, mask)
        return float(0.5 * np.sum(np.log(var[mask]) + (y[mask] - pred[mask]) ** 2 / var[mask]))

    q = float(stats.t.ppf(0.5 + level / 2, df)) ** 2 if math.isfinite(df) and df > 0 else \
        float(stats.chi2.ppf(level, 1))
    a, b = resp.bounds
    scan = np.linspace(a, b, 201)
    vals = [nll(x) for x in scan]
    k = int(np.argmin(vals))
    return profile_interval(nll, float(scan[k]), float(vals[k]), q, a, b)


def loco(y: np.ndarray, v: np.ndarray, resp: StrengthResponse, jrel: np.ndarray | None,
         strength: float | None = None) -> np.ndarray:
    """Leave-one-condition-out predictions: re-calibrate without condition l, predict l (NaN if undetermined)."""
    L = len(y)
    n_par = (0 if strength is not None else 1) + (0 if jrel is None else jrel.shape[1])
    out = np.full(L, math.nan)
    for l in range(L):
        mask = np.ones(L, bool)
        mask[l] = False
        if int((mask & np.isfinite(y)).sum()) < max(n_par, 1):
            continue
        out[l] = fit(y, v, resp, jrel, mask, strength).predicted[l]
    return out


def errors(labels: Sequence[str], y: np.ndarray, pred: np.ndarray) -> dict[str, Any]:
    """Per-condition relative error (pred - y)/y, RMSE and mean |relative error| (NaN predictions skipped)."""
    y, pred = np.asarray(y, float), np.asarray(pred, float)
    rel = (pred - y) / y
    ok = np.isfinite(rel)

    def num(x):
        return None if not math.isfinite(x) else float(x)

    return {"per_condition": [{"condition": c, "measured": num(a), "simulated": num(b), "relative_error": num(e)}
                              for c, a, b, e in zip(labels, y, pred, rel)],
            "rmse": num(float(np.sqrt(np.mean((pred[ok] - y[ok]) ** 2)))) if ok.any() else None,
            "mean_abs_relative_error": num(float(np.mean(np.abs(rel[ok])))) if ok.any() else None,
            "max_abs_relative_error": num(float(np.max(np.abs(rel[ok])))) if ok.any() else None}


@dataclass(frozen=True)
class Recalibration:
    """Before/after predictions of the chosen effect's re-calibration (all per condition)."""

    effect: str
    strength: str
    estimate: float
    delta: Mapping[str, float]
    parameters: Mapping[str, float]
    conditions: tuple[str, ...]
    measured: np.ndarray
    before: np.ndarray
    nuisance_only: np.ndarray
    after: np.ndarray
    cv_before: np.ndarray
    cv_after: np.ndarray
    grid: tuple[float, ...]
    confirmed: np.ndarray | None = None
    statements: tuple[str, ...] = ()
    ci95: tuple[float, float] | None = None
    confirmed_var: np.ndarray | None = None  # the variance of `confirmed` (paired over its packings)

    def error_before(self) -> dict[str, Any]:
        e = errors(self.conditions, self.measured, self.before)
        e["recalibrated_without_effect"] = errors(self.conditions, self.measured, self.nuisance_only)
        e["cv"] = errors(self.conditions, self.measured, self.cv_before)
        return e

    def error_after(self) -> dict[str, Any]:
        e = errors(self.conditions, self.measured, self.after)
        e["source"] = "interpolant of the simulated strengths"
        if self.confirmed is not None:
            e["simulated"] = errors(self.conditions, self.measured, self.confirmed)
            e["simulated"]["source"] = ("confirmation runs at the re-calibrated values (paired to the baseline "
                                        "seeds: sbar + mean of the same-seed changes)")
        e["cv"] = errors(self.conditions, self.measured, self.cv_after)
        return e

    def to_frame(self) -> pd.DataFrame:
        df = pd.DataFrame({"condition": list(self.conditions), "measured": self.measured, "before": self.before,
                           "recalibrated_without_effect": self.nuisance_only, "after": self.after,
                           "cv_before": self.cv_before, "cv_after": self.cv_after})
        if self.confirmed is not None:
            df["after_simulated"] = self.confirmed
        return df

    def plot(self, ax):
        """Parity: simulated vs measured, before and after (and the confirmation runs)."""
        y = self.measured
        ax.plot(y, self.before, "o", label="before")
        ax.plot(y, self.after, "s", label=f"after (+{self.effect}, interpolant)")
        if self.confirmed is not None:
            ax.plot(y, self.confirmed, "^", label="after (simulated)")
        ax.plot(y, self.cv_after, "x", c="k", label="after, leave-one-condition-out")
        allv = np.concatenate([y, self.before, self.after])
        lim = [0, 1.1 * float(np.nanmax(allv))]
        ax.plot(lim, lim, "k--", lw=1)
        ax.set_xlabel("measured")
        ax.set_ylabel("simulated")
        ax.legend(fontsize=8)
        return ax


def recalibrate(effect: str, strength_key: str, off: float, conditions: Sequence[str], y: np.ndarray,
                v: np.ndarray, base: np.ndarray, resp: StrengthResponse, jrel: np.ndarray | None,
                nuisance: Mapping[str, float], domain: tuple[float, float]) -> tuple[Recalibration, Fit]:
    """Fit (s, delta) on every condition, the delta-only fit, and both cross-validated (see module docstring)."""
    statements: list[str] = []
    f = fit(y, v, resp, jrel)
    f0 = fit(y, v, resp, jrel, strength=off)
    cv_after = loco(y, v, resp, jrel)
    cv_before = loco(y, v, resp, jrel, strength=off) if jrel is not None and jrel.size else np.asarray(base, float)
    if f.at_edge:
        lo, hi = resp.bounds
        full = min(domain) >= lo - 1e-12 and max(domain) <= hi + 1e-12
        statements.append(f"{strength_key} = {f.strength:.4g} lies at the edge of the simulated strengths "
                          f"{lo:g}..{hi:g}" + ("" if full else ": extend [loop].strengths to bracket the optimum"))
    delta = {k: float(d) for k, d in zip(nuisance, f.delta)}
    params = {strength_key: f.strength, **{k: float(nuisance[k] * (1 + d)) for k, d in delta.items()}}
    for k, d in delta.items():
        if abs(d) > 0.5:
            statements.append(f"{k} changes by {100 * d:+.0f} %: beyond the linear range of its finite-difference "
                              f"sensitivity; trust the confirmation runs, not the interpolant")
    if int(np.isfinite(cv_after).sum()) < len(y):
        statements.append("leave-one-condition-out: some conditions cannot be predicted (fewer remaining "
                          "conditions than parameters)")
    rec = Recalibration(effect, strength_key, f.strength, delta, params, tuple(conditions), np.asarray(y, float),
                        np.asarray(base, float), f0.predicted, f.predicted, cv_before, cv_after, tuple(resp.grid),
                        None, tuple(statements))
    return rec, f


def secant_sensitivity(jrel: np.ndarray, delta: np.ndarray, p: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The relative sensitivities updated through one confirmation (Broyden 1965): the finite-difference J is the
    tangent at the calibrated point; the model simulated at theta (1 + delta) gives c_i where the interpolant at the
    same strength (theta unchanged) gives p_i, so r_i = c_i / p_i - 1 is the change delta made, and
    J1 = J + (r - J delta) delta^T / |delta|^2 is the least change of J that reproduces it (the secant). A condition
    without a finite confirmation keeps its row of J."""
    jrel, delta = np.asarray(jrel, float), np.asarray(delta, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.asarray(c, float) / np.asarray(p, float) - 1
    gap = np.where(np.isfinite(r), r - jrel @ delta, 0.0)
    return jrel + np.outer(gap, delta) / float(delta @ delta)


def grid_strengths(plan, beta: float, existing: Sequence[float], n_extra: int = 2) -> list[float]:
    """Extra strengths to simulate around the linear estimate s_lin = off + beta (moderate - off): s_lin and
    s_lin + 0.5 (s_lin - off), clipped to the effect's domain; points within 2.5 % of the domain of an existing
    one are dropped."""
    lo, hi = sorted(plan.domain)
    width = hi - lo
    s_lin = plan.strength_at(beta)
    cand = [s_lin, s_lin + 0.5 * (s_lin - plan.off), s_lin - 0.5 * (s_lin - plan.off)][:max(n_extra, 0)]
    out: list[float] = []
    for s in cand:
        s = float(min(max(s, lo), hi))
        if all(abs(s - e) > 0.025 * width for e in [*existing, *out]):
            out.append(s)
    return out


__all__ = ["StrengthResponse", "Fit", "fit", "strength_interval", "loco", "errors", "Recalibration", "recalibrate",
           "grid_strengths", "secant_sensitivity"]
