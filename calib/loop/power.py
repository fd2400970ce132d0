"""Power on demand: packings are added until the simulation's standard error is small against the measurement's,
and when the structure tests find nothing, calib says what they could have found.

Standard errors of the mean of condition i. They use the pooled relative scatters of calib.loop.residuals, so the
rule sees the noise the tests use. A condition with one specimen takes the pooled specimen scatter:

    se_m,i = cv_m ybar_i / sqrt(n_i),    se_s,i = cv_s sbar_i / sqrt(m_i)

Stopping rule. Condition i needs packings while se_s,i > rho se_m,i and it has fewer than ``max_packings``. It needs
m_i* = ceil(m_i (se_s,i / (rho se_m,i))^2) = ceil(n_i (cv_s sbar_i / (rho cv_m ybar_i))^2), capped at max_packings.
Each batch adds min(m_i* - m_i, m_i) at every condition that needs some: at most doubling, because cv_s from a few
packings is itself uncertain. cv_s is re-estimated after each batch, until no condition needs more or the run
budget is spent. When the budget is short of a batch, it goes one packing at a
time to the condition with the largest projected ratio se_s,i sqrt(m_i / (m_i + a_i)) / se_m,i.

Detectability. A structure test is a Wald F on (q, nu) (calib.loop.residuals). A true residual pattern mu gives
b = (X^+ mu)[1:] and F ~ noncentral F(q, nu, lambda), with lambda = b' C^-1 b and C = (X^+ V X^+')[1:, 1:]. For
mu = delta g (g a unit pattern), lambda = delta^2 lambda_g. The minimum detectable residual is
delta_min = sqrt(lambda_min / lambda_g), where lambda_min solves P(F'(q, nu, lambda) > F_{1-a}(q, nu)) = power and
a = alpha / k is the first Holm step over the k tested covariates. The patterns:
- a numeric covariate: g = (x - xbar) / (x_max - x_min), so delta is the residual's change across the range;
- a categorical covariate: one level offset from the others (the level that is hardest to detect);
- one condition's miss: t = r_i / se_i at alpha / L, so q = 1 and lambda = delta^2 / v_i (the noisiest condition).
The specimens (packings) needed to detect a residual delta are the smallest n (m) at every condition that give
power >= target. The noise is re-computed as v_i = cv_m^2 ybar_i^2 / n + cv_s^2 sbar_i^2 / m_i, with nu from
Satterthwaite and df_m = L (n - 1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
import pandas as pd

from .residuals import CovariateTests, NoiseModel, Residuals, design_matrix

SEARCH_CAP = 10_000  # the largest specimens or packings per condition searched for


# ------------------------------------------------------------------ packings until se_s <= rho se_m
def standard_errors(ybar, n, sbar, m, cv_m: float, cv_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(se_m, se_s) per condition: cv_m |ybar| / sqrt(n) and cv_s |sbar| / sqrt(m); NaN where unknown."""
    ybar, n, sbar, m = (np.asarray(a, float) for a in (ybar, n, sbar, m))
    with np.errstate(invalid="ignore", divide="ignore"):
        se_m = np.where(np.isfinite(n) & (n >= 1), cv_m * np.abs(ybar) / np.sqrt(n), math.nan)
        se_s = np.where(m >= 1, cv_s * np.abs(sbar) / np.sqrt(m), math.nan)
    return se_m, se_s


def packings_target(se_m, se_s, m, ratio: float, cap: int) -> np.ndarray:
    """m_i* = ceil(m_i (se_s,i / (rho se_m,i))^2), within [m_i, cap]; m_i where either se is unknown."""
    se_m, se_s, m = (np.asarray(a, float) for a in (se_m, se_s, m))
    ok = np.isfinite(se_m) & (se_m > 0) & np.isfinite(se_s)
    with np.errstate(invalid="ignore", divide="ignore"):
        need = np.ceil(m * (se_s / (ratio * se_m)) ** 2 - 1e-9)
    return np.where(ok, np.clip(np.nan_to_num(need, nan=0.0), m, max(cap, 0)), m).astype(int)


def next_batch(se_m, se_s, m, attempted, ratio: float, cap: int, budget: int | None) -> np.ndarray:
    """Packings to add per condition: m_i* - m_i, at most m_i (doubling) and cap - attempted_i; when the budget is
    short of that, one packing at a time to the largest projected ratio."""
    m = np.asarray(m, int)
    k = np.minimum(packings_target(se_m, se_s, m, ratio, cap) - m, cap - np.asarray(attempted, int))
    k = np.clip(k, 0, np.maximum(m, 1))  # at most double per batch: cv_s from few packings is itself uncertain
    if budget is None or k.sum() <= budget:
        return k
    out = np.zeros_like(k)
    se_m, se_s = np.asarray(se_m, float), np.asarray(se_s, float)
    for _ in range(max(budget, 0)):
        proj = np.where(out < k, se_s * np.sqrt(m / (m + out)) / se_m, -np.inf)
        out[int(np.argmax(proj))] += 1
    return out


@dataclass(frozen=True)
class Packings:
    """The packings stage: per condition, specimens n, packings before/after and the se ratio before/after."""

    conditions: tuple[str, ...]
    specimens: np.ndarray
    initial: np.ndarray
    final: np.ndarray
    se_measured: np.ndarray
    se_simulated_initial: np.ndarray
    se_simulated: np.ndarray
    ratio: float
    max_packings: int
    budget: int | None
    runs: int
    batches: int
    stopped: str  # met | budget | max_packings | unknown

    @property
    def final_ratio(self) -> np.ndarray:
        with np.errstate(invalid="ignore", divide="ignore"):
            return self.se_simulated / self.se_measured

    def to_frame(self) -> pd.DataFrame:
        with np.errstate(invalid="ignore", divide="ignore"):
            r0 = self.se_simulated_initial / self.se_measured
        return pd.DataFrame({"condition": list(self.conditions), "specimens": self.specimens,
                             "packings_initial": self.initial, "packings": self.final,
                             "se_measured": self.se_measured, "se_simulated_initial": self.se_simulated_initial,
                             "se_simulated": self.se_simulated, "ratio_initial": r0, "ratio": self.final_ratio})

    def to_dict(self) -> dict[str, Any]:
        return {"ratio_target": self.ratio, "max_packings": self.max_packings, "budget": self.budget,
                "runs": self.runs, "batches": self.batches, "stopped": self.stopped, "statement": self.statement(),
                "per_condition": self.to_frame().to_dict(orient="records")}

    def statement(self) -> str:
        r = self.final_ratio
        worst = f"{np.nanmax(r):.2f}" if np.isfinite(r).any() else "unknown"
        spent = f"{self.runs} packing run(s) in {self.batches} batch(es)" if self.runs else "no packing runs"
        budget = "no run budget" if self.budget is None else f"budget {self.budget} run(s)"
        why = {"met": f"se_sim <= {self.ratio:g} se_meas at every condition (largest ratio {worst})",
               "budget": f"the packing budget is spent ({budget}); largest se_sim/se_meas {worst} > {self.ratio:g}",
               "max_packings": f"max_packings = {self.max_packings} reached; largest se_sim/se_meas {worst} > "
                               f"{self.ratio:g}",
               "unknown": "the measurement standard error is unknown, so se_sim/se_meas cannot be "
                          "judged"}[self.stopped]
        n = ", ".join(f"{int(a)}" for a in self.final)
        return f"packings: {spent}; {why}; packings per condition {n}"


def packings_report(conditions: Sequence[str], n, se_m, se_s0, m0, se_s, m, ratio: float, cap: int,
                    budget: int | None, runs: int, batches: int, attempted) -> Packings:
    """The stage's record, with why it stopped (met, budget, max_packings or unknown)."""
    se_m = np.asarray(se_m, float)
    known = np.isfinite(se_m) & (se_m > 0)
    with np.errstate(invalid="ignore"):
        over = known & ~(np.asarray(se_s, float) <= ratio * se_m)
    if not known.any():
        stopped = "unknown"
    elif not over.any():
        stopped = "met"
    elif budget is not None and runs >= budget and np.any(np.asarray(attempted)[over] < cap):
        stopped = "budget"
    else:
        stopped = "max_packings"
    return Packings(tuple(conditions), np.asarray(n, float), np.asarray(m0, int), np.asarray(m, int), se_m,
                    np.asarray(se_s0, float), np.asarray(se_s, float), ratio, cap, budget, runs, batches, stopped)


# ------------------------------------------------------------------ power of the structure tests
def power_at(ncp: float, q: float, df: float, alpha: float) -> float:
    """P(F'(q, df, ncp) > F_{1-alpha}(q, df)); chi-square (q W) when df is infinite."""
    from scipy import stats

    ncp = max(float(ncp), 0.0)
    if math.isfinite(df):
        c = stats.f.ppf(1 - alpha, q, df)
        return float(stats.ncf.sf(c, q, df, ncp)) if ncp > 0 else float(stats.f.sf(c, q, df))
    c = stats.chi2.ppf(1 - alpha, q)
    return float(stats.ncx2.sf(c, q, ncp)) if ncp > 0 else float(alpha)


def ncp_for_power(q: float, df: float, alpha: float, power: float) -> float:
    """lambda_min: the noncentrality at which the F test on (q, df) at alpha has the given power (brentq)."""
    from scipy.optimize import brentq

    hi = 1.0
    while power_at(hi, q, df, alpha) < power:
        hi *= 2
        if hi > 1e9:
            return math.inf
    return float(brentq(lambda lam: power_at(lam, q, df, alpha) - power, 0.0, hi, xtol=1e-10))


def pattern_ncp(X: np.ndarray, v: np.ndarray, g: np.ndarray) -> float:
    """lambda_g = b' C^-1 b with b = (X^+ g)[1:], C = (X^+ diag(v) X^+')[1:, 1:]: the noncentrality of a unit
    residual pattern g."""
    A = np.linalg.pinv(X)
    b = (A @ g)[1:]
    C = (A * v) @ A.T
    return float(b @ np.linalg.solve(C[1:, 1:], b))


def smallest(ok: Callable[[int], bool], lo: int = 2, hi: int = SEARCH_CAP) -> int | None:
    """The smallest integer k in [lo, hi] with ok(k), for ok monotone in k; None when ok(hi) is false."""
    if not ok(hi):
        return None
    while lo < hi:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if ok(mid) else (mid + 1, hi)
    return lo


def what_if(res: Residuals, keep: np.ndarray, n: float | None = None, m: float | None = None) -> NoiseModel:
    """The residual noise with n specimens (m packings) at every condition, the rest as measured:
    v_i = cv_m^2 ybar_i^2 / n + cv_s^2 sbar_i^2 / m_i, df_m = L (n - 1) (Satterthwaite nu in NoiseModel.df)."""
    nm = res.noise
    vm, vs, df_m, df_s = nm.vm[keep], nm.vs[keep], nm.df_m, nm.df_s
    L = int(keep.sum())
    if n is not None:
        vm = (nm.cv_m * res.measured[keep]) ** 2 / n
        df_m = L * (n - 1)
    if m is not None:
        vs = (nm.cv_s * res.simulated[keep]) ** 2 / m
        df_s = L * (m - 1)
    return NoiseModel(np.nan_to_num(vm), np.nan_to_num(vs), df_m, df_s, nm.cv_m, nm.cv_s)


@dataclass(frozen=True)
class Detection:
    """What one test could detect: delta_min at the target power, and the sample that detects ``given``."""

    test: str
    pattern: str
    q: int
    alpha: float
    df: float
    ncp: float
    detectable: float
    detectable_relative: float
    slope: float
    power_at_given: float
    specimens_needed: int | None
    packings_needed: int | None

    def to_dict(self) -> dict[str, Any]:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class Detectability:
    """The power statement of a loop that found no structure."""

    feature: str
    power: float
    alpha: float
    tested: int
    given: float
    given_relative: float
    given_source: str
    level: float
    rows: tuple[Detection, ...]
    measurement_known: bool = True

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame([r.to_dict() for r in self.rows])

    def to_dict(self) -> dict[str, Any]:
        return {"feature": self.feature, "power": self.power, "alpha": self.alpha, "tested_covariates": self.tested,
                "given": self.given, "given_relative": self.given_relative, "given_source": self.given_source,
                "mean_measured": self.level, "measurement_known": self.measurement_known,
                "tests": [r.to_dict() for r in self.rows],
                "statements": self.statements()}

    def statements(self) -> list[str]:
        out = [] if self.measurement_known else [
            ("power: the measurement standard error is unknown, so the detectable residuals below count the "
             "simulation noise only (they are lower bounds) and the specimens needed cannot be computed")]
        for r in self.rows:
            a = f"power {self.power:g} at alpha {r.alpha:.3g}"
            out.append(f"power: a {r.pattern} smaller than {r.detectable:.3g} ({100 * r.detectable_relative:.1f} % "
                       f"of the mean measured) would be missed ({a})")
        for r in self.rows:
            n = "the specimens needed are unknown" if not self.measurement_known else \
                "specimens alone cannot reach it" if r.specimens_needed is None else \
                f"it takes {r.specimens_needed} specimens per condition (at the present packings)"
            m = "packings alone cannot reach it" if r.packings_needed is None else \
                f"{r.packings_needed} packings per condition (at the present specimens)"
            out.append(f"power: a {r.pattern} of {self.given:.3g} ({100 * self.given_relative:.1f} %, "
                       f"{self.given_source}) is detected with power {r.power_at_given:.2f}; for power "
                       f"{self.power:g} {n}; {m}")
        return out


def _power_tests(res: Residuals, tests: CovariateTests, alpha: float, keep: np.ndarray):
    """(test, pattern, q, alpha_t, lambda_g(v), span) for each tested covariate, and for one condition's miss."""
    k = len(tests.tested)
    out: list[tuple[str, str, int, float, Callable[..., float], float]] = []
    for t in tests.tested:
        x = res.covariates[t.covariate].to_numpy()[keep]
        X = design_matrix(x, t.kind)
        if t.kind == "numeric":
            xf = x.astype(float)
            span = float(xf.max() - xf.min())
            g = (xf - xf.mean()) / span
            pattern = f"residual trend along {t.covariate} (change across {xf.min():g}..{xf.max():g})"
            out.append((f"{t.covariate} ({t.method})", pattern, 1, alpha / k,
                        lambda v, X=X, g=g: pattern_ncp(X, v, g), span))
        else:
            gs = [(x == lev).astype(float) for lev in sorted(set(x.tolist()), key=str)]
            out.append((f"{t.covariate} ({t.method})", f"residual offset of one {t.covariate} level", X.shape[1] - 1,
                        alpha / k, lambda v, X=X, gs=gs: min(pattern_ncp(X, v, g) for g in gs), math.nan))
    L = int(keep.sum())
    out.append(("one condition (t test)", "single-condition miss", 1, alpha / L,
                lambda v: float(np.min(1.0 / v)), math.nan))
    return out


def detectability(res: Residuals, tests: CovariateTests, alpha: float, power: float = 0.8,
                  detect: float | None = None) -> Detectability:
    """delta_min of every structure test and of one condition's miss, and the specimens or packings per condition
    that detect ``given`` = detect x mean measured (default: the largest condition miss max |r_i|)."""
    keep = np.isfinite(res.r) & (res.noise.v > 0)
    level = float(np.mean(np.abs(res.measured[keep])))
    r = np.abs(res.r[keep])
    if detect is None:
        given, source = float(r.max()), "the largest condition miss"
    else:
        given, source = float(detect * level), "[loop].detect_residual"
    nm = res.noise
    v = nm.v[keep]
    rows = []
    for name, pattern, q, a, lam, span in _power_tests(res, tests, alpha, keep):
        lam_min = ncp_for_power(q, nm.df, a, power)
        det = math.sqrt(lam_min / lam(v))

        def detects(w: NoiseModel, lam=lam, q=q, a=a) -> bool:
            return power_at(given ** 2 * lam(w.v), q, w.df, a) >= power

        n = smallest(lambda k: detects(what_if(res, keep, n=k))) if math.isfinite(nm.cv_m) and given > 0 else None
        m = smallest(lambda k: detects(what_if(res, keep, m=k))) if math.isfinite(nm.cv_s) and given > 0 else None
        rows.append(Detection(name, pattern, q, a, nm.df, lam_min, det, det / level, det / span,
                              power_at(given ** 2 * lam(v), q, nm.df, a), n, m))
    return Detectability(res.feature, power, alpha, len(tests.tested), given, given / level, source, level,
                         tuple(rows), bool(math.isfinite(nm.cv_m) and nm.vm[keep].all()))


__all__ = ["standard_errors", "packings_target", "next_batch", "Packings", "packings_report", "power_at",
           "ncp_for_power", "pattern_ncp", "smallest", "what_if", "Detection", "Detectability", "detectability"]
