"""Nested leave-one-condition-out validation of the loop, beside data-only baselines.

For each condition l in turn, everything that decides is redone on the other conditions only: the level and the
structure gate (calib.loop.driver.gate on those conditions), the model comparison and its choice, and the chosen model's
fit on its strength response (calib.loop.recalibrate.fit); condition l is then predicted. The simulations stay
those of the whole run (a fold cannot run new ones), so a probe strength chosen on all conditions is reused.

Beside it, the same folds for baselines that use no DEM effect: a straight line and a power law through the
remaining measured means along the covariate, and the calibrated model re-calibrated without any effect. The
headline says whether the loop predicts better than the best data-only baseline, by more than the noise of a
held-out condition (the rms of its residual se).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np
import pandas as pd

from .compare import Effect, compare, decide
from .recalibrate import StrengthResponse, fit


@dataclass(frozen=True)
class Inputs:
    """Everything a fold needs, per condition (length L) unless said."""

    labels: tuple[str, ...]
    y: np.ndarray
    sbar: np.ndarray
    v: np.ndarray
    df: float
    v_fit: np.ndarray
    J: np.ndarray | None
    uJ: np.ndarray | None
    jrel: np.ndarray | None
    effects: tuple[Effect, ...]
    responses: Mapping[str, StrengthResponse]
    x: np.ndarray | None
    covariate: str | None
    gate: Callable[[np.ndarray], tuple[Any, Any]]
    alpha: float = 0.05


@dataclass(frozen=True)
class Validation:
    covariate: str | None
    folds: pd.DataFrame
    rmse: Mapping[str, float | None]
    noise_rmse: float
    headline: str

    def to_dict(self) -> dict[str, Any]:
        return {"covariate": self.covariate, "folds": self.folds.to_dict(orient="records"), "rmse": dict(self.rmse),
                "noise_rmse": self.noise_rmse, "headline": self.headline}

    def to_frame(self) -> pd.DataFrame:
        return self.folds

    def summary_lines(self) -> list[str]:
        return [self.headline]


def _fold_choice(inp: Inputs, m: np.ndarray) -> tuple[str, float | None]:
    """(model, prediction at the left-out condition) decided on the conditions in ``m`` only."""
    r = inp.y - inp.sbar
    l = int(np.flatnonzero(~m)[0])
    lev, st = inp.gate(m)
    if st.structured and inp.effects:
        models = compare(r[m], inp.v[m], inp.df, None if inp.J is None else inp.J[m],
                         None if inp.uJ is None else inp.uJ[m], [e.sliced(m) for e in inp.effects], inp.alpha)
        best = decide(models, inp.alpha).best
        if best is not None and best in inp.responses:
            return best, float(fit(inp.y, inp.v_fit, inp.responses[best], inp.jrel, m).predicted[l])
    if (st.structured or lev.off) and inp.jrel is not None:
        return "recalibration", _recal(inp, m)
    return "as_is", float(inp.sbar[l])


def _recal(inp: Inputs, m: np.ndarray) -> float | None:
    if inp.jrel is None:
        return None
    l = int(np.flatnonzero(~m)[0])
    resp0 = StrengthResponse((0.0,), inp.sbar[None, :])
    return float(fit(inp.y, inp.v_fit, resp0, inp.jrel, m, strength=0.0).predicted[l])


def _line(x: np.ndarray | None, y: np.ndarray, m: np.ndarray, log: bool) -> float | None:
    """A straight line (or a power law: a line in log-log) through the remaining measured means, at the left-out x."""
    l = int(np.flatnonzero(~m)[0])
    if not m.any():
        return None
    if x is None or int(m.sum()) < 2 or len(set(x[m].tolist())) < 2:
        return float(np.mean(y[m])) if not log else None
    if log:
        if np.any(x <= 0) or np.any(y[m] <= 0):
            return None
        b, a = np.polyfit(np.log(x[m]), np.log(y[m]), 1)
        return float(np.exp(a + b * math.log(x[l])))
    b, a = np.polyfit(x[m], y[m], 1)
    return float(a + b * x[l])


def nested_loo(inp: Inputs) -> Validation:
    """Every fold's choice and prediction, the baselines' predictions, their RMSEs and the headline."""
    L = len(inp.y)
    rows = []
    for l in range(L):
        m = np.ones(L, bool)
        m[l] = False
        name, pred = _fold_choice(inp, m) if L >= 3 else ("as_is", float(inp.sbar[l]))
        rows.append({"condition": inp.labels[l], "measured": float(inp.y[l]), "loop": pred, "loop_model": name,
                     "recalibration": _recal(inp, m), "line": _line(inp.x, inp.y, m, False),
                     "power_law": _line(inp.x, inp.y, m, True)})
    folds = pd.DataFrame(rows)
    rmse = {k: _rmse(folds[k], folds["measured"]) for k in ("loop", "recalibration", "line", "power_law")}
    noise = float(np.sqrt(np.mean(inp.v_fit)))
    return Validation(inp.covariate, folds, rmse, noise, _headline(rmse, noise, inp.covariate))


def _rmse(pred: pd.Series, y: pd.Series) -> float | None:
    p = pd.to_numeric(pred, errors="coerce").to_numpy(float)
    ok = np.isfinite(p)
    return float(np.sqrt(np.mean((p[ok] - y.to_numpy(float)[ok]) ** 2))) if ok.all() and len(p) else None


def best_baseline(rmse: Mapping[str, float | None]) -> str | None:
    """The data-only baseline (line or power law) with the lowest leave-one-out RMSE; None without one."""
    base = {k: v for k, v in rmse.items() if k in ("line", "power_law") and v is not None}
    return min(base, key=lambda b: base[b]) if base else None


def _headline(rmse: Mapping[str, float | None], noise: float, cov: str | None) -> str:
    loop, k = rmse.get("loop"), best_baseline(rmse)
    if loop is None:
        return "nested leave-one-condition-out: not every condition could be predicted"
    if k is None:
        return f"nested leave-one-condition-out RMSE {loop:.4g}; no data-only baseline (no numeric covariate)"
    b = float(rmse[k] or math.nan)
    diff = b - loop
    verdict = ("better than it by more than" if diff > noise else "worse than it by more than" if -diff > noise
               else "no better than it within")
    return (f"nested leave-one-condition-out: the loop's RMSE {loop:.4g} against {b:.4g} for the best data-only "
            f"baseline ({k.replace('_', ' ')} through the other conditions along {cov}): {verdict} the "
            f"noise of a held-out condition ({noise:.3g})")


__all__ = ["Inputs", "Validation", "best_baseline", "nested_loo"]
