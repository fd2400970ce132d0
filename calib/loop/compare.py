"""Attribution as model comparison under the propagated noise, and the level-first structure gate.

Every explanation of the residual r = ybar - sbar is a linear model of it, scored on the same footing:

    as_is           mu = 0                                   (the calibrated model as it is; k = 0)
    recalibration   mu = J delta                             (the calibrated parameters re-fitted; k = rank J)
    effect c        mu = J delta + beta g_c                  (k = rank J + 1; beta >= 0 for a one-sided effect)

J holds the sensitivities dsbar/dlog(theta) and g_c the candidate's paired change at its probe strength; both are
finite differences on a few packings, so both are noisy: with their paired variances uJ and u_c the residual's
variance is, to first order (errors in variables),

    Var_i = v_i + beta^2 u_ci + sum_k delta_k^2 uJ_ik,

v_i the measurement + replicate noise of calib.loop.residuals. Each model is fitted by maximum likelihood
(NLL = 1/2 sum [log Var_i + (r_i - mu_i)^2 / Var_i]) and scored by AIC = 2k + 2 NLL; Akaike weights
w_m = exp(-AIC_m / 2) / sum exp(-AIC / 2) are the models' relative support, the likelihood ratio of two models with
equal k is exp(NLL_b - NLL_a). An effect's interval is the profile-likelihood set 2 (NLL(beta) - NLL_min) <= F_0.95
(1, nu), mapped to its strength by strength = off + beta (probe - off). Its test against re-calibration alone is the
signed likelihood ratio root on t(nu), one-sided in the effect's direction.

The level comes first (Level): the GLS scale a of r on sbar (ybar = (1 + a) sbar), t on nu, with the model's
relative level error 1/(1 + a) - 1 and its interval. The structure beyond the level is tested by an omnibus test,
sum (r - a sbar)^2 / v on (L - 1, nu), in one Holm family with the covariate trend tests, so neither a uniform miss
nor a miss at one condition goes unreported.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from .residuals import holm

AMBIGUOUS_LR = 3.0


# ------------------------------------------------------------------ level and structure
@dataclass(frozen=True)
class Level:
    """The GLS scale of the residual on the simulated level: is the model off everywhere?"""

    scale: float
    se: float
    t: float
    df: float
    p_value: float
    relative_level: float
    ci95: tuple[float, float]
    alpha: float = 0.05

    @property
    def off(self) -> bool:
        return bool(math.isfinite(self.p_value) and self.p_value < self.alpha)

    @property
    def t_level(self) -> float:
        """t of the level 1/(1 + scale) - 1, whose sign is the reverse of the scale's."""
        return -self.t

    def to_dict(self) -> dict[str, Any]:
        return {"scale": self.scale, "se": self.se, "t": self.t, "t_level": self.t_level, "df": self.df,
                "p_value": self.p_value, "relative_level": self.relative_level, "ci95": list(self.ci95),
                "off": self.off}

    def sentence(self) -> str:
        lo, hi = self.ci95
        return (f"level: the model is {100 * self.relative_level:+.1f} % off on average (95 % CI {100 * lo:+.1f} .. "
                f"{100 * hi:+.1f} %; t {self.t_level:.3g} on {self.df:.3g} df, p {self.p_value:.3g})"
                + (": re-calibration alone corrects it" if self.off else ": not significant"))


def _t_quantile(df: float, q: float = 0.975) -> float:
    from scipy import stats

    return float(stats.t.ppf(q, df)) if math.isfinite(df) and df > 0 else float(stats.norm.ppf(q))


def _t_sf(t: float, df: float) -> float:
    from scipy import stats

    return float(stats.t.sf(t, df)) if math.isfinite(df) and df > 0 else float(stats.norm.sf(t))


def level_test(r: np.ndarray, v: np.ndarray, sbar: np.ndarray, df: float, alpha: float = 0.05) -> Level:
    """GLS of r on sbar (no intercept): ybar = (1 + a) sbar; the model's relative level error 1/(1 + a) - 1."""
    ok = np.isfinite(r) & np.isfinite(sbar) & (v > 0)
    w = 1 / v[ok]
    info = float(np.sum(w * sbar[ok] ** 2))
    if not ok.any() or info <= 0:
        return Level(math.nan, math.nan, math.nan, df, math.nan, math.nan, (math.nan, math.nan), alpha)
    a = float(np.sum(w * sbar[ok] * r[ok]) / info)
    se = 1 / math.sqrt(info)
    t = a / se
    p = 2 * _t_sf(abs(t), df)
    tq = _t_quantile(df)

    def rel(x: float) -> float:
        return 1 / (1 + x) - 1 if x > -1 else math.inf

    lo, hi = sorted((rel(a + tq * se), rel(a - tq * se)))
    return Level(a, se, t, df, p, rel(a), (lo, hi), alpha)


@dataclass(frozen=True)
class FamilyTest:
    test: str
    statistic: float
    df1: float
    df2: float
    p_value: float
    p_holm: float = math.nan
    significant: bool = False

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Structure:
    """The residual beyond the level: an omnibus test and the covariate trend tests, Holm over both."""

    family: tuple[FamilyTest, ...]
    alpha: float

    @property
    def structured(self) -> bool:
        return any(t.significant for t in self.family)

    @property
    def testable(self) -> bool:
        return any(math.isfinite(t.p_value) for t in self.family)

    def to_dict(self) -> dict[str, Any]:
        return {"structured": self.structured, "family": [t.to_dict() for t in self.family]}

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame([t.to_dict() for t in self.family])

    def sentence(self) -> str:
        parts = [f"{t.test} p_Holm {t.p_holm:.3g}" for t in self.family if math.isfinite(t.p_holm)]
        return ("structure beyond the level: " + "; ".join(parts) + (" (structured)" if self.structured
                                                                      else " (not structured)")) if parts else \
            "structure beyond the level: not testable"


def omnibus(r: np.ndarray, v: np.ndarray, sbar: np.ndarray, df: float, level: Level) -> FamilyTest:
    """sum (r - a sbar)^2 / v over the L conditions, as F on (L - 1, nu): any pattern beyond a uniform scale."""
    from scipy import stats

    ok = np.isfinite(r) & np.isfinite(sbar) & (v > 0)
    L = int(ok.sum())
    if L < 2 or not math.isfinite(level.scale):
        return FamilyTest("omnibus beyond the level", math.nan, math.nan, df, math.nan)
    q = float(np.sum((r[ok] - level.scale * sbar[ok]) ** 2 / v[ok]))
    F = q / (L - 1)
    p = float(stats.f.sf(F, L - 1, df)) if math.isfinite(df) else float(stats.chi2.sf(q, L - 1))
    return FamilyTest("omnibus beyond the level", F, L - 1, df, p)


def trend_beyond_level(r: np.ndarray, v: np.ndarray, sbar: np.ndarray, df: float, level: Level, name: str,
                       x: np.ndarray, kind: str) -> FamilyTest:
    """The covariate's trend (numeric: slope; categorical: level offsets) in the residual beyond the level,
    r - a sbar, as the Wald F of calib.loop.residuals.wald_test."""
    from .residuals import design_matrix, wald_test

    ok = np.isfinite(r) & np.isfinite(sbar) & (v > 0)
    xs = np.asarray(x)[ok]
    label = f"{name} ({'OLS slope' if kind == 'numeric' else 'one-way ANOVA'} beyond the level)"
    X = design_matrix(xs, kind) if len(set(xs.tolist())) > 1 else None
    if X is None or not math.isfinite(level.scale) or int(ok.sum()) <= X.shape[1] - 1:
        return FamilyTest(label, math.nan, math.nan, df, math.nan)
    F, q, p, _ = wald_test(r[ok] - level.scale * sbar[ok], X, v[ok], df)
    return FamilyTest(label, F, q, df, p)


def structure(r: np.ndarray, v: np.ndarray, sbar: np.ndarray, df: float, level: Level,
              covariates: Mapping[str, tuple[np.ndarray, str]], alpha: float = 0.05,
              fallback: Sequence[Any] = ()) -> Structure:
    """The omnibus test and every covariate's trend beyond the level, Holm over all; without a noise estimate, the
    covariate tests of calib.loop.residuals (``fallback``: against the residuals' own scatter)."""
    if np.all(v[np.isfinite(r)] > 0) and math.isfinite(level.scale):
        fam = [omnibus(r, v, sbar, df, level)]
        fam += [trend_beyond_level(r, v, sbar, df, level, k, x, kind) for k, (x, kind) in covariates.items()]
        fam = [t for t in fam if math.isfinite(t.p_value)]
    else:
        fam = [FamilyTest(f"{t.covariate} ({t.method})", t.statistic, t.df1, t.df2, t.p_value)
               for t in fallback if math.isfinite(t.p_value)]
    adj = holm([t.p_value for t in fam])
    out = tuple(FamilyTest(t.test, t.statistic, t.df1, t.df2, t.p_value, float(a),
                           bool(math.isfinite(a) and a < alpha)) for t, a in zip(fam, adj))
    return Structure(out, alpha)


# ------------------------------------------------------------------ signatures with their noise
@dataclass(frozen=True)
class Signature:
    """A candidate's paired change g at its probe strength, with its variance u (paired over packings, df)."""

    strength: float
    g: np.ndarray
    u: np.ndarray
    df: float
    paired: bool = True

    def test(self) -> tuple[float, float]:
        """(F, p): does the signature stand out of its own paired noise? F = mean g^2 / u over the conditions
        where it acts, on (a, df)."""
        from scipy import stats

        act = (np.abs(self.g) > 0) & (self.u > 0) & np.isfinite(self.g)
        a = int(act.sum())
        if a == 0:
            return math.nan, (0.0 if np.any(np.abs(self.g) > 0) else math.nan)
        F = float(np.sum(self.g[act] ** 2 / self.u[act]) / a)
        p = float(stats.f.sf(F, a, self.df)) if math.isfinite(self.df) and self.df > 0 else \
            float(stats.chi2.sf(F * a, a))
        return F, p


def paired_change(on: pd.DataFrame, off: pd.DataFrame, feature: str,
                  conditions: Sequence[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per condition (change, its variance, packings): the change off -> on at off's mean level,
    sbar_off mean_k(on_k / off_k - 1) over the seeds both have, and that mean's variance from the same-seed scatter
    (NaN with a single seed)."""
    mean = np.full(len(conditions), math.nan)
    var = np.full(len(conditions), math.nan)
    m = np.zeros(len(conditions))
    for i, c in enumerate(conditions):
        a = on[(on["condition"] == c) & (on["status"] != "failed")].set_index("seed")[feature].astype(float)
        b = off[(off["condition"] == c) & (off["status"] != "failed")].set_index("seed")[feature].astype(float)
        common = a.index.intersection(b.index)
        if not len(common) or not (b[common] > 0).all():
            continue
        d = float(b.mean()) * (a[common] / b[common] - 1)
        mean[i], m[i] = float(d.mean()), len(common)
        if len(common) >= 2:
            var[i] = float(d.var(ddof=1)) / len(common)
    return mean, var, m


def signature_noise(var: np.ndarray, m: np.ndarray, fallback: np.ndarray,
                    neutral: np.ndarray | None = None) -> tuple[np.ndarray, float, bool]:
    """(u, df, paired): the paired variance per condition where every simulated condition has >= 2 packings
    (df = sum(m - 1)), else ``fallback`` (the unpaired bound 2 cv_s^2 sbar^2 / m, conservative); 0 where the
    candidate is neutral (not simulated: exactly no change)."""
    neutral = np.zeros(len(var), bool) if neutral is None else neutral
    sim = ~neutral & (m > 0)
    if sim.any() and np.all(m[sim] >= 2) and np.all(np.isfinite(var[sim])):
        u, df, paired = np.where(sim, var, 0.0), float(np.sum(m[sim] - 1)), True
    else:
        u, df, paired = np.where(neutral, 0.0, fallback), math.inf, False
    return np.nan_to_num(u), df, paired


# ------------------------------------------------------------------ likelihood of a linear explanation
def _nll(r: np.ndarray, v: np.ndarray, mu: np.ndarray, var_extra: np.ndarray) -> float:
    var = v + var_extra
    return float(0.5 * np.sum(np.log(2 * np.pi * var) + (r - mu) ** 2 / var))


def eiv_fit(r: np.ndarray, v: np.ndarray, J: np.ndarray | None, uJ: np.ndarray | None, g: np.ndarray | None = None,
            u: np.ndarray | None = None, sign: int = 0,
            beta_fixed: float | None = None) -> tuple[float, float, np.ndarray]:
    """(NLL, beta, delta) of r = J delta + beta g + e, Var e_i = v_i + beta^2 u_i + sum delta_k^2 uJ_ik, by maximum
    likelihood from the GLS start; sign +1/-1 bounds beta to that side, ``beta_fixed`` holds it."""
    from scipy.optimize import minimize

    L = len(r)
    Jm = np.zeros((L, 0)) if J is None else np.asarray(J, float).reshape(L, -1)
    uJm = np.zeros_like(Jm) if uJ is None else np.nan_to_num(np.asarray(uJ, float).reshape(L, -1))
    has_g = g is not None and beta_fixed is None
    gg = np.zeros(L) if g is None else np.asarray(g, float)
    uu = np.zeros(L) if u is None else np.nan_to_num(np.asarray(u, float))
    b0 = 0.0 if beta_fixed is None else float(beta_fixed)
    X = np.column_stack([Jm, gg]) if has_g else Jm
    if X.shape[1] == 0:
        return _nll(r, v, b0 * gg, b0 ** 2 * uu), b0, np.zeros(0)
    sw = 1 / np.sqrt(v)
    start = np.linalg.lstsq(sw[:, None] * X, sw * (r - (0 if has_g else b0 * gg)), rcond=None)[0]
    p = Jm.shape[1]

    def split(x: np.ndarray) -> tuple[np.ndarray, float]:
        return x[:p], (float(x[p]) if has_g else b0)

    def f(x: np.ndarray) -> float:
        d, b = split(x)
        return _nll(r, v, Jm @ d + b * gg, b ** 2 * uu + uJm @ d ** 2)

    if p == 1 and not has_g:  # one scale with beta held (the profile): a scalar search
        from scipy.optimize import minimize_scalar

        step = max(abs(float(start[0])), 1e-3)
        one = minimize_scalar(lambda d: f(np.array([d])), bracket=(float(start[0]) - step, float(start[0]) + step))
        x = np.array([one.x]) if one.fun <= f(start) else start
        return float(f(x)), b0, x
    bounds: list[tuple[float | None, float | None]] = [(None, None)] * p
    if has_g:
        bounds.append((0.0, None) if sign > 0 else (None, 0.0) if sign < 0 else (None, None))
        if sign:
            start[p] = max(start[p], 0.0) if sign > 0 else min(start[p], 0.0)
    best = minimize(f, start, method="L-BFGS-B", bounds=bounds)
    x = best.x if best.fun <= f(start) else start
    d, b = split(x)
    return float(min(best.fun, f(start))), b, d


def profile_interval(nll_at, x_hat: float, nll_min: float, q: float, lo: float, hi: float) -> tuple[float, float]:
    """The set {x : 2 (nll(x) - nll_min) <= q} around x_hat within [lo, hi], by bisection on each side (an end
    that does not close inside [lo, hi] is returned as that bound)."""
    from scipy.optimize import brentq

    def h(x: float) -> float:
        return 2 * (nll_at(x) - nll_min) - q

    ends = []
    for edge in (lo, hi):
        if not math.isfinite(edge) or h(edge) <= 0:
            ends.append(edge)
            continue
        try:
            ends.append(float(brentq(h, min(x_hat, edge), max(x_hat, edge), xtol=1e-6 * max(1.0, abs(x_hat)))))
        except ValueError:
            ends.append(edge)
    return ends[0], ends[1]


@dataclass(frozen=True)
class Model:
    """One explanation of the residual, fitted and scored."""

    name: str
    kind: str
    k: int
    nll: float
    beta: float = 0.0
    delta: tuple[float, ...] = ()
    sign: int = 0
    strength_key: str | None = None
    strength: float | None = None
    ci95: tuple[float, float] | None = None
    beta_ci95: tuple[float, float] | None = None
    p_value: float = math.nan
    p_holm: float = math.nan
    signature_p: float = math.nan
    testable: bool = True
    weight: float = math.nan
    likelihood_ratio: float = math.nan
    note: str = ""
    fitted: tuple[float, ...] = ()

    @property
    def aic(self) -> float:
        return 2 * self.k + 2 * self.nll

    @property
    def scored(self) -> bool:
        """Weighted beside the other models (False: an effect not simulated, e.g. inert at these conditions)."""
        return math.isfinite(self.weight)

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in self.__dict__.items() if k not in ("delta",)}
        d["aic"] = self.aic
        d["delta"] = list(self.delta)
        d["ci95"] = list(self.ci95) if self.ci95 else None
        d["beta_ci95"] = list(self.beta_ci95) if self.beta_ci95 else None
        return d


@dataclass(frozen=True)
class Effect:
    """What the comparison needs of a candidate: its probe signature (the strongest simulated strength, which its
    test uses), every other simulated strength, its plan's off value, direction, kind."""

    name: str
    strength_key: str
    off: float
    probe: float
    sign: int
    kind: str
    signature: Signature
    note: str = ""
    others: tuple[Signature, ...] = ()

    def strength_at(self, beta: float) -> float:
        return self.off + beta * (self.probe - self.off)

    def sliced(self, mask: np.ndarray) -> "Effect":
        """The same effect at the conditions in ``mask`` only."""
        def cut(s: Signature) -> Signature:
            return Signature(s.strength, s.g[mask], s.u[mask], s.df, s.paired)

        return dataclasses.replace(self, signature=cut(self.signature), others=tuple(cut(o) for o in self.others))

    def response(self, beta: float) -> tuple[np.ndarray, np.ndarray]:
        """(change, its variance) at beta: piecewise linear in strength through off (no change) and every
        simulated strength, extended along the outermost segment on each side (on a side without a probe, along
        the segment from off to the nearest one); the variance combines the two probes' as independent. With one
        probe this is (beta g, beta^2 u), the linear explanation."""
        z = np.zeros(len(self.signature.g))
        pts = sorted([(0.0, z, z)] + [((o.strength - self.off) / (self.probe - self.off), o.g, o.u)
                                      for o in (self.signature, *self.others)], key=lambda t: t[0])
        xs = [t[0] for t in pts]
        k = int(np.clip(np.searchsorted(xs, beta) - 1, 0, len(pts) - 2))
        (xa, ga, ua), (xb, gb, ub) = pts[k], pts[k + 1]
        w = (beta - xa) / (xb - xa)
        return (1 - w) * ga + w * gb, (1 - w) ** 2 * ua + w ** 2 * ub


def _effect_model(e: Effect, r, v, J, uJ, base_nll: float, df: float, alpha: float) -> Model:
    """One effect's ML fit, its beta and strength intervals, and its one-sided LR test against re-calibration."""
    k0 = 0 if J is None else int(np.linalg.matrix_rank(np.asarray(J).reshape(len(r), -1)))
    F_sig, sig_p = e.signature.test()
    if e.note or not np.any(np.abs(e.signature.g) > 0):
        return Model(e.name, e.kind, k0 + 1, base_nll, strength_key=e.strength_key, strength=e.off,
                     signature_p=sig_p, testable=False, note=e.note or "no change at any condition")
    fit = _curve_fit if e.others else _line_fit
    (nll, beta, delta), (nll_u, beta_u), prof = fit(e, r, v, J, uJ)
    lr = max(0.0, 2 * (base_nll - nll))
    p = _t_sf(math.sqrt(lr), df) if e.sign else 2 * _t_sf(math.sqrt(lr), df)
    q = _t_quantile(df) ** 2
    width = 50 * max(1.0, abs(beta_u))
    b_lo, b_hi = profile_interval(prof, beta_u, nll_u, q, beta_u - width, beta_u + width)
    s_ci = tuple(sorted((e.strength_at(b_lo), e.strength_at(b_hi))))
    testable = bool(math.isfinite(sig_p) and sig_p < alpha)
    note = "" if testable else f"could not be tested: its signature is not distinct from its paired noise " \
                               f"(p {sig_p:.2g})"
    return Model(e.name, e.kind, k0 + 1, nll, beta, tuple(delta), e.sign, e.strength_key, e.strength_at(beta),
                 (float(s_ci[0]), float(s_ci[1])), (b_lo, b_hi), p, math.nan, sig_p, testable, note=note)


Fit = tuple[tuple[float, float, np.ndarray], tuple[float, float], Callable[[float], float]]


def _line_fit(e: Effect, r, v, J, uJ) -> Fit:
    """One probe: r = J delta + beta g (eiv_fit), its unconstrained optimum and its profile in beta."""
    g, u = e.signature.g, e.signature.u
    nll, beta, delta = eiv_fit(r, v, J, uJ, g, u, e.sign)
    nll_u, beta_u = (nll, beta) if e.sign == 0 else eiv_fit(r, v, J, uJ, g, u)[:2]
    return (nll, beta, delta), (nll_u, beta_u), lambda b: eiv_fit(r, v, J, uJ, g, u, 0, beta_fixed=b)[0]


def _curve_fit(e: Effect, r, v, J, uJ) -> Fit:
    """Several simulated strengths: r = J delta + G(beta) with G the effect's piecewise-linear response
    (Effect.response), beta by a grid over the probes' span and a bounded search around the best cell, on the
    effect's side of off and unconstrained."""
    from scipy.optimize import minimize_scalar

    def prof(b: float) -> float:
        g, u = e.response(b)
        return eiv_fit(r, v, J, uJ, g, u, 0, beta_fixed=1.0)[0]

    span = 4 * max(1.0, *(abs((o.strength - e.off) / (e.probe - e.off)) for o in e.others))

    def best(lo: float, hi: float) -> tuple[float, float]:
        grid = np.linspace(lo, hi, 161)
        nll = [prof(b) for b in grid]
        k = int(np.argmin(nll))
        a, c = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        one = minimize_scalar(prof, bounds=(a, c), method="bounded")
        return (float(one.fun), float(one.x)) if one.fun <= nll[k] else (nll[k], float(grid[k]))

    nll_u, beta_u = best(-span, span)
    nll, beta = (nll_u, beta_u) if e.sign == 0 or e.sign * beta_u >= 0 else \
        best(*sorted((0.0, e.sign * span)))
    g, u = e.response(beta)
    delta = eiv_fit(r, v, J, uJ, g, u, 0, beta_fixed=1.0)[2]
    return (nll, beta, delta), (nll_u, beta_u), prof


@dataclass(frozen=True)
class Comparison:
    """Every model scored, with weights; the decision and why."""

    models: tuple[Model, ...]
    best: str | None
    ambiguous_with: tuple[str, ...] = ()
    indistinct_from: tuple[str, ...] = ()
    separate: str | None = None
    statements: tuple[str, ...] = ()
    untested: tuple[str, ...] = field(default_factory=tuple)
    alpha: float = 0.05

    def model(self, name: str) -> Model:
        return next(m for m in self.models if m.name == name)

    def verdict(self, m: Model) -> str:
        """Why an effect is chosen or set aside, in words, from its fit and the decision (empty for the models
        that are not candidates): the one reading of the comparison that loop.json, the summary and the report
        give."""
        lead = self.best or next(iter(self.ambiguous_with), None)
        if m.kind not in ("physical", "empirical"):
            return ""
        if m.name == self.best:
            return "the best supported explanation " + _support(m)
        if not (m.scored and m.testable):
            return m.note
        if m.name in self.ambiguous_with:
            return f"ambiguous with {', '.join(n for n in self.ambiguous_with if n != m.name)}: the data do not " \
                   f"tell them apart"
        if m.name in self.indistinct_from:
            return f"a trend that {self.best} cannot be told from along the structured covariate"
        if m.sign and m.beta * m.sign <= 0:
            return "the residual asks for the reverse of this effect: its fit rests at the off value"
        if not (math.isfinite(m.p_holm) and m.p_holm < self.alpha):
            return f"not significant against re-calibration alone (p_Holm {m.p_holm:.3g})"
        if not _eligible(m, self.alpha):
            return "its 95 % interval holds the off value"
        return f"less supported than {lead} (likelihood ratio {_lr(m.aic - self.model(lead).aic):.2g})" if lead \
            else ""

    def to_dict(self) -> dict[str, Any]:
        return {"models": [{**m.to_dict(), "verdict": self.verdict(m)} for m in self.models], "best": self.best,
                "ambiguous_with": list(self.ambiguous_with), "indistinct_from": list(self.indistinct_from),
                "separate": self.separate, "untested": list(self.untested), "statements": list(self.statements)}

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame([{**m.to_dict(), "verdict": self.verdict(m)} for m in self.models])

    def plot(self, ax):
        """Akaike weight per model; the chosen one filled; an effect not simulated is marked."""
        names = [m.name for m in self.models]
        w = [0.0 if not math.isfinite(m.weight) else m.weight for m in self.models]
        ax.bar(names, w, color=["tab:green" if m.name == self.best else "tab:gray" for m in self.models])
        for i, m in enumerate(self.models):
            if not m.scored:
                ax.annotate("not simulated", (i, 0.02), rotation=90, ha="center", va="bottom", fontsize=7)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("Akaike weight")
        ax.tick_params(axis="x", rotation=30, labelsize=8)
        ax.set_title(f"best: {self.best or 'none'}" + (f" (ambiguous with {', '.join(self.ambiguous_with)})"
                                                         if self.ambiguous_with else ""), fontsize=9)
        return ax


def _support(m: Model) -> str:
    """An effect's weight, test and strength interval, in parentheses."""
    ci = f"; {m.strength_key} = {m.strength:.4g}, 95 % CI {m.ci95[0]:.4g} .. {m.ci95[1]:.4g}" \
        if m.ci95 and m.strength is not None else ""
    return f"(Akaike weight {m.weight:.2f}, p_Holm {m.p_holm:.3g} against re-calibration alone{ci})"


def _lr(d_aic: float) -> float:
    """The likelihood ratio exp(d_aic / 2) of two models AIC d_aic apart (capped: no overflow)."""
    return math.exp(min(d_aic / 2, 700.0))


def _weights(models: Sequence[Model]) -> list[Model]:
    aic = np.array([m.aic for m in models])
    w = np.exp(-(aic - aic.min()) / 2)
    w /= w.sum()
    return [Model(**{**m.__dict__, "weight": float(wi)}) for m, wi in zip(models, w)]


def offsets_model(r: np.ndarray, v: np.ndarray, J: np.ndarray | None, uJ: np.ndarray | None, sbar: np.ndarray,
                  x: np.ndarray, name: str) -> Model:
    """One relative offset per level of a categorical covariate (beside the first), with re-calibration:
    mu = J delta + sum_l a_l sbar [level = l]. It needs no simulation: it describes the difference, it explains
    nothing; its fitted values give the before/after a structure no library effect represents."""
    labs = sorted(set(np.asarray(x).tolist()), key=str)
    L = len(r)
    Jm = np.zeros((L, 0)) if J is None else np.asarray(J, float).reshape(L, -1)
    uJm = np.zeros_like(Jm) if uJ is None else np.asarray(uJ, float).reshape(L, -1)
    D = np.column_stack([sbar * (np.asarray(x) == lab) for lab in labs[1:]]) if len(labs) > 1 else np.zeros((L, 0))
    X, uX = np.column_stack([Jm, D]), np.column_stack([uJm, np.zeros_like(D)])
    nll, _, d = eiv_fit(r, v, X, uX)
    k = int(np.linalg.matrix_rank(X)) if X.size else 0
    return Model(f"offsets:{name}", "offsets", k, nll, delta=tuple(d), fitted=tuple(X @ d),
                 note=f"one offset per level of {name}: describes the difference, explains nothing")


def compare(r: np.ndarray, v: np.ndarray, df: float, J: np.ndarray | None, uJ: np.ndarray | None,
            effects: Sequence[Effect], alpha: float = 0.05, sbar: np.ndarray | None = None,
            categorical: Mapping[str, np.ndarray] | None = None) -> list[Model]:
    """The as-is model, re-calibration alone and every effect, fitted under the propagated noise, with Akaike
    weights and each effect's one-sided p against re-calibration, Holm-adjusted over the testable physical effects
    (the empirical trend, which describes and explains nothing, on its own). An effect with a ``note`` (not
    simulated: inert here) is listed last with that note and no weight."""
    r, v = np.asarray(r, float), np.asarray(v, float)
    as_is = Model("as_is", "as_is", 0, eiv_fit(r, v, None, None)[0])
    models = [as_is]
    base_nll = as_is.nll
    if J is not None and np.asarray(J).size:
        nll0, _, d0 = eiv_fit(r, v, J, uJ)
        k0 = int(np.linalg.matrix_rank(np.asarray(J).reshape(len(r), -1)))
        models.append(Model("recalibration", "recalibration", k0, nll0, delta=tuple(d0)))
        base_nll = nll0
    if sbar is not None:
        models += [offsets_model(r, v, J, uJ, np.asarray(sbar, float), x, k) for k, x in (categorical or {}).items()]
    eff = [_effect_model(e, r, v, J, uJ, base_nll, df, alpha) for e in effects if not e.note]
    adj = holm([m.p_value if m.testable and m.kind == "physical" else math.nan for m in eff])
    eff = [Model(**{**m.__dict__, "p_holm": float(a) if m.kind == "physical" else m.p_value}) for m, a in zip(eff, adj)]
    idle = [_effect_model(e, r, v, J, uJ, base_nll, df, alpha) for e in effects if e.note]
    return [*_weights([*models, *eff]), *idle]


def _eligible(m: Model, alpha: float) -> bool:
    """An effect may be chosen: testable, significant against re-calibration (Holm), and its beta interval on the
    effect's side of off (excluding off itself)."""
    ci = m.beta_ci95
    if ci is None or m.kind not in ("physical", "empirical") or not m.testable:
        return False
    side = ci[0] > 0 if m.sign > 0 else ci[1] < 0 if m.sign < 0 else (ci[0] > 0 or ci[1] < 0)
    return bool(side and math.isfinite(m.p_holm) and m.p_holm < alpha)


def _none_supported(models: Sequence[Model], eff: Sequence[Model], structured: bool) -> str:
    """Why no effect is chosen: re-calibration alone explains as well, or nothing in the library does."""
    if not eff:
        return "no candidate effects were scored"
    rec = [m for m in models if m.kind == "recalibration"]
    if not structured and rec and min(m.aic for m in models if m.kind != "as_is") >= rec[0].aic - 1e-9:
        return ("the structured residual is absorbed by re-calibrating the calibrated parameters (re-calibration "
                "alone has the lowest AIC): no effect is needed")
    return ("no candidate explains the structured residual: none is testable, significant against re-calibration "
            "alone and away from its off value; the missing physics is not in the effect library (or not at these "
            "conditions)")


def decide(models: Sequence[Model], alpha: float = 0.05, ratio: float = AMBIGUOUS_LR,
           structured: bool = True) -> Comparison:
    """The best eligible effect unless another physical effect is within a likelihood ratio ``ratio`` of it
    (ambiguous: none chosen); an empirical trend that close is stated (the effect cannot be told from a mere trend
    along that covariate). The model weights and every alternative are kept."""
    eff = [m for m in models if m.kind in ("physical", "empirical")]
    untested = tuple(m.name for m in eff if m.scored and not m.testable)
    elig = sorted((m for m in eff if _eligible(m, alpha)), key=lambda m: m.aic)
    phys = [m for m in elig if m.kind == "physical"]
    emp = [m for m in elig if m.kind == "empirical"]
    best = phys[0] if phys else (emp[0] if emp else None)
    if best is not None and emp and best.kind == "physical" and _lr(best.aic - emp[0].aic) >= ratio:
        best = emp[0]  # the trend fits decisively better than any library effect
    st: list[str] = []
    top = min(models, key=lambda m: m.aic)
    out = tuple(Model(**{**m.__dict__, "likelihood_ratio": _lr(m.aic - top.aic) if m.scored else math.nan})
                for m in models)
    if best is None:
        st = [_none_supported(models, eff, structured)]
        if top.kind == "offsets" and structured:
            st.append(f"the residual is described by {top.note.split(':')[0]} (Akaike weight {top.weight:.2f}); no "
                      f"library effect represents it")
        return Comparison(out, None, untested=untested, statements=tuple(st), alpha=alpha)
    rivals = [m for m in eff if m.name != best.name and m.kind == "physical" and m.testable and m.beta != 0
              and m.aic >= best.aic - 1e-12 and _lr(m.aic - best.aic) < ratio]
    if best.kind == "physical" and rivals:
        lr = _lr(rivals[0].aic - best.aic)
        st.append(f"ambiguous between {best.name} and {', '.join(m.name for m in rivals)} (likelihood ratio "
                  f"{lr:.2g} < {ratio:g}): none is chosen")
        return Comparison(out, None, (best.name, *(m.name for m in rivals)), (), None, tuple(st), untested, alpha)
    trend = [m for m in eff if m.kind == "empirical" and m.name != best.name and m.testable and m.beta != 0
             and _lr(abs(m.aic - best.aic)) < ratio]
    if best.kind == "physical" and trend:
        st.append(f"{best.name} cannot be told from {trend[0].name} along the structured covariate (likelihood ratio "
                  f"{_lr(abs(trend[0].aic - best.aic)):.2g}): the data show the pattern, not that it is this effect")
    return Comparison(out, best.name, (), tuple(m.name for m in trend), None, tuple(st), untested, alpha)


def separating_condition(labels: Sequence[str], a: np.ndarray, b: np.ndarray, ybar: np.ndarray, cv_m: float,
                         vs: np.ndarray, z: float = 2.8) -> str:
    """Where the two fitted patterns a, b differ most against the noise, and the specimens there that would show
    the difference at 80 % power (z = 1.96 + 0.84): n = (z cv_m ybar / |a - b|)^2 with the simulation's se kept."""
    d = np.abs(np.asarray(a) - np.asarray(b))
    if not np.any(d > 0):
        return "no measured condition separates them (their fitted patterns coincide): add a condition where they " \
               "differ, e.g. beyond the measured range"
    cv = cv_m if math.isfinite(cv_m) and cv_m > 0 else 0.1  # unknown specimen cv: 10 % assumed, and said so
    vs = np.nan_to_num(np.asarray(vs, float))  # a condition without a simulation se: its measurement's alone
    i = int(np.nanargmax(d / np.sqrt(np.maximum(vs, 1e-300) + (cv * ybar) ** 2 / 10)))
    room = (d[i] / z) ** 2 - vs[i]
    if room <= 0:
        return (f"{labels[i]} separates them most (fitted difference {d[i]:.3g}); the simulation's own se there is "
                f"too large: add packings first")
    n = math.ceil((cv * ybar[i]) ** 2 / room)
    return (f"{labels[i]} separates them most (fitted difference {d[i]:.3g}): about {n} specimens there "
            f"(specimen cv {100 * cv:.0f} %" + ("" if math.isfinite(cv_m) and cv_m > 0 else ", assumed") +
            ") would show it at 80 % power")


__all__ = ["Level", "level_test", "FamilyTest", "Structure", "omnibus", "structure", "Signature", "paired_change",
           "signature_noise", "trend_beyond_level", "eiv_fit", "profile_interval", "Model", "Effect", "Comparison", "compare", "decide",
           "separating_condition", "offsets_model", "AMBIGUOUS_LR"]
