"""Where to run next: the probability of landing within tol, its maximum, and a batch spread along the contour."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np
from scipy import optimize, stats

from ..design.factors import Factor, coded_to_actual
from .surrogate import Surrogate

RERUN_RADIUS = 0.01  # coded: one packing, points this close to a run are (nearly) that run again


@dataclass(frozen=True)
class Band:
    """The target band in the surrogate's units (log F for a log response): lo, hi, and the target in N."""

    lo: float
    hi: float
    target: float

    @classmethod
    def around(cls, target: float, tol: float, log_response: bool) -> "Band":
        lo, hi = target * (1 - tol), target * (1 + tol)
        return cls(math.log(lo) if log_response else lo, math.log(hi) if log_response else hi, target)


def score(sur: Surrogate, X: np.ndarray, band: Band) -> tuple[np.ndarray, np.ndarray]:
    """Acquisition (positive): P(within tol), plus a tiny closest-to-target term when P underflows; and P."""
    mu, sd = sur.predict(X)
    p = stats.norm.cdf((band.hi - mu) / sd) - stats.norm.cdf((band.lo - mu) / sd)
    t = sur.transform(band.target)
    z = np.abs(mu - t) / np.sqrt(sd ** 2 + sur.noise_var)
    return p + 1e-6 / (1.0 + z), p


def penalty(X: np.ndarray, centres: Sequence[np.ndarray], radius: float) -> np.ndarray:
    """A factor in [0, 1) that vanishes at each centre: keeps a batch's points (and failed runs) apart."""
    pen = np.ones(len(X))
    for c in centres:
        d2 = np.sum((X - c) ** 2, axis=1)
        pen *= 1.0 - np.exp(-d2 / (2 * radius ** 2))
    return pen


def maximise(sur: Surrogate, band: Band, cand: np.ndarray, centres: Sequence[np.ndarray],
             radius: float) -> np.ndarray:
    """The penalised score's maximum: the best candidate, polished by L-BFGS-B from the three best."""
    def obj(X):
        s, _ = score(sur, np.atleast_2d(X), band)
        return s * penalty(np.atleast_2d(X), centres, radius)

    vals = obj(cand)
    best = cand[int(np.argmax(vals))]
    best_v = float(vals.max())
    for i in np.argsort(vals)[::-1][:3]:
        r = optimize.minimize(lambda x: -float(obj(x)[0]), cand[i], method="L-BFGS-B",
                              bounds=[(-1, 1)] * cand.shape[1], options={"maxiter": 60})
        if -r.fun > best_v:
            best, best_v = np.clip(r.x, -1, 1), -float(r.fun)
    return best


def choose(sur: Surrogate, band: Band, cand: np.ndarray, evaluated: list[np.ndarray]) -> tuple[np.ndarray, bool]:
    """The best point: the continuous maximum of P(within tol), snapped to an evaluated point nearly as good."""
    cont = maximise(sur, band, cand, [], 1.0)
    s_cont = float(score(sur, cont[None], band)[0][0])
    if evaluated:
        P = np.array(evaluated)
        s_ev = score(sur, P, band)[0]
        i = int(np.argmax(s_ev))
        near = np.max(np.abs(P - cont), axis=1) <= 0.05
        if s_ev[i] >= s_cont - 0.02 or near.any():
            j = i if s_ev[i] >= s_cont - 0.02 else int(np.flatnonzero(near)[np.argmax(s_ev[near])])
            return P[j], True
    return cont, False


def best_evaluated(sur: Surrogate, band: Band, evaluated: list[np.ndarray]) -> np.ndarray:
    """The evaluated point with the highest score (the answer when the budget is spent)."""
    s_ev = score(sur, np.array(evaluated), band)[0]
    return evaluated[int(np.argmax(s_ev))]


def propose(sur: Surrogate, band: Band, cand: np.ndarray, x_best: np.ndarray, evaluated: bool, k: int,
            avoid: list[np.ndarray], one_packing: bool) -> tuple[list[np.ndarray], list[str]]:
    """The next ``k`` points and their roles: the best point (a replicate if run already), then explorers.

    Each explorer maximises the score penalised around the points picked so far and ``avoid`` (failed runs, and
    on one packing every run: a run is never repeated there).
    """
    radius = float(np.clip(0.3 * np.min(sur.length_scales), 0.05, 0.3))
    picks, roles = [x_best], ["replicate" if evaluated else "best"]
    if one_packing and evaluated:  # a replicate would repeat the same run: the best unrun point instead
        picks, roles = [maximise(sur, band, cand, avoid, RERUN_RADIUS)], ["best"]
    while len(picks) < k:
        picks.append(maximise(sur, band, cand, picks + avoid, radius))
        roles.append("explore")
    return picks, roles


def describe(sur: Surrogate, band: Band, factors: Sequence[Factor], x: np.ndarray) -> dict[str, Any]:
    """A point's coded and actual values, predicted F_max and sd (N), and P(within tol)."""
    mu, sd = sur.predict(x[None])
    _, p = score(sur, x[None], band)
    f = float(sur.untransform(mu)[0])
    return {"coded": {fa.name: float(v) for fa, v in zip(factors, x)},
            "actual": {fa.name: float(coded_to_actual(float(v), fa)) for fa, v in zip(factors, x)},
            "predicted_f_max_N": f, "predicted_sd_N": float(f * sd[0]) if sur.log else float(sd[0]),
            "probability_within_tol": float(p[0])}


def prediction_columns(sur: Surrogate | None, band: Band, factors: Sequence[Factor],
                       x: np.ndarray) -> dict[str, float]:
    """The prediction recorded with a proposed run (NaN before the first fit)."""
    if sur is None:
        return {"pred_f_max_N": float("nan"), "pred_sd_N": float("nan"), "pred_p_within_tol": float("nan")}
    dd = describe(sur, band, factors, x)
    return {"pred_f_max_N": dd["predicted_f_max_N"], "pred_sd_N": dd["predicted_sd_N"],
            "pred_p_within_tol": dd["probability_within_tol"]}
