"""Attribution by simulation: which effect of the library produces the residual's pattern across conditions?

Each candidate effect is switched on at a moderate strength s1 (a quarter of the way from its off value to the far
end of its declared range, unless given) and simulated at every condition with the signature seeds. Its
signature is the paired (same seed) change of the feature, g_i = mean_k [s_ik(on) - s_ik(off)].

What re-calibrating the existing calibrated parameters absorbs is removed first: their sensitivities J (finite
differences, J_i = ds_i/dlog theta) span the nuisance space. In whitened units (W = diag(v)^-1/2, v the residual
noise of calib.loop.residuals) with M = I - WJ (WJ)^+ the projection onto its orthogonal complement,

    r_p = M W r,   g_p = M W g,   beta = g_p.r_p / |g_p|^2,
    explained fraction  EF = (g_p.r_p)^2 / (|g_p|^2 |r_p|^2),
    F = beta^2 |g_p|^2 = EF |r_p|^2  on (1, nu)        (F-test of adding the signature regressor, noise scale 1)

The residual beyond re-calibration is tested by F = |r_p|^2 / d on (d, nu), d = L - rank(J). A candidate is
testable when its projected signature stands out of the replicate noise (|g_p|^2 against 2 cv_s^2 sbar^2 / m_sig,
chi-square on d) and selectable when, in addition, beta > 0 (the residual asks for the effect, not its reverse)
and its Holm-adjusted p (over the testable candidates) is below alpha. None is chosen when the residual is not
structured, when no candidate is selectable, or when two selectable candidates explain alike (EF within
``ambiguity_margin``): the data do not discriminate. For an effect whose off value lies inside its declared range
(size: exponent -2..2) both signs are physical, so beta < 0 is selectable too.

A candidate that changes no bond at any condition (``inert``: e.g. rate when every condition is at the reference
loading rate) is not simulated: its signature is exactly zero. The empirical effect (calib.effects.empirical) is not
a candidate; the loop tries it along the structured covariate only when no candidate explains the residual.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Collection, Mapping, Sequence

import numpy as np
import pandas as pd

from ..errors import SpecError
from .residuals import holm

# The strength parameter calibrated for each effect of calib.effects (a fifth effect defaults to its first switch).
DEFAULT_STRENGTH = {"rind": "rind_strength_mul", "moisture": "moisture_strength_slope", "rate": "rate_exponent",
                    "anisotropy": "axial_strength_mul", "size": "size_strength_exp",
                    "empirical": "empirical_strength_slope"}
MODERATE_FRACTION = 0.25


def moderate_value(off: float, lo: float, hi: float, fraction: float = MODERATE_FRACTION) -> float:
    """A quarter of the way from the off value to the far end of [lo, hi] (from the near end if off is outside)."""
    if lo <= off <= hi:
        far = hi if abs(hi - off) >= abs(off - lo) else lo
        return off + fraction * (far - off)
    near, far = (lo, hi) if abs(off - lo) <= abs(off - hi) else (hi, lo)
    return near + fraction * (far - near)


@dataclass(frozen=True)
class Candidate:
    """One effect as a 1-D family: the strength parameter varies, ``on_values`` switch the effect on."""

    name: str
    strength: str
    off: float
    low: float
    high: float
    moderate: float
    on_values: Mapping[str, float] = field(default_factory=dict)
    kind: str = "physical"

    def values(self, s: float) -> dict[str, float]:
        """Spec values of the effect at strength s (s = off reproduces the model without the effect)."""
        return {**self.on_values, self.strength: float(s)}

    def strength_at(self, beta: float) -> float:
        """The strength the linear signature model asks for: off + beta (moderate - off)."""
        return self.off + beta * (self.moderate - self.off)

    @property
    def two_sided(self) -> bool:
        """Off strictly inside the declared range: the effect may act either way."""
        return self.low < self.off < self.high and not (math.isclose(self.off, self.low)
                                                         or math.isclose(self.off, self.high))

    @property
    def domain(self) -> tuple[float, float]:
        """The side of the declared range that switches the effect on (the range itself if off is inside it)."""
        if math.isclose(self.off, self.low) or self.off < self.low:
            return (self.off, self.high)
        if math.isclose(self.off, self.high) or self.off > self.high:
            return (self.low, self.off)
        return (self.low, self.high)

    @property
    def far(self) -> float:
        """The end of the declared range on the moderate strength's side of off: the strongest probe."""
        lo, hi = self.domain
        return max(lo, hi) if self.moderate > self.off else min(lo, hi)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "kind": self.kind, "strength": self.strength, "off": self.off,
                "range": [self.low, self.high], "moderate": self.moderate, "on_values": dict(self.on_values)}


def candidate(effect, model: Mapping[str, Any], strength: str | None = None, moderate: float | None = None,
              on: Mapping[str, float] | None = None, measured: Collection[str] = ()) -> Candidate:
    """The candidate plan of one calib.effects Effect: its anchors (reference parameters) at the model's value of
    their spec key, so the calibrated condition is unchanged; every other parameter keeps the model's value. A
    switch that the measured conditions set (``measured``: e.g. a measured rind_thickness_mm) is theirs, per
    condition: the candidate does not set it."""
    strength = strength or DEFAULT_STRENGTH.get(effect.name, effect.switches[0])
    if strength not in effect.parameters:
        raise SpecError(f"[loop.effect.{effect.name}].strength {strength!r} is not a parameter of the effect "
                        f"({', '.join(effect.parameters)})")
    off, lo, hi = effect.parameters[strength]
    mod = moderate_value(off, lo, hi) if moderate is None else float(moderate)
    on = dict(on or {})
    on_values: dict[str, float] = {ref: float(model[key]) for ref, key in effect.anchors.items()
                                   if ref != strength and key in model}
    if strength not in effect.switches and not any(sw in on or sw in measured for sw in effect.switches):
        sw = effect.switches[0]  # e.g. rind: the multiplier acts only inside a shell of some thickness
        on_values[sw] = moderate_value(*effect.parameters[sw])
    for key, val in on.items():
        if key not in effect.parameters:
            raise SpecError(f"[loop.effect.{effect.name}].on: {key!r} is not a parameter of the effect")
        on_values[key] = float(val)
    c = Candidate(effect.name, strength, float(off), float(lo), float(hi), float(mod), on_values,
                  "empirical" if effect.empirical else "physical")
    dlo, dhi = c.domain
    if not (min(dlo, dhi) <= mod <= max(dlo, dhi)) or math.isclose(mod, off):
        raise SpecError(f"[loop.effect.{effect.name}].moderate = {mod:g} must differ from the off value {off:g} and "
                        f"lie within {dlo:g}..{dhi:g}")
    return c


def candidates(model: Mapping[str, Any], names: Sequence[str] | None = None,
               overrides: Mapping[str, Mapping[str, Any]] | None = None,
               measured: Collection[str] = ()) -> list[Candidate]:
    """Candidate plans for the physical effects of calib.effects.registry() (all of them unless ``names``);
    ``measured``: the spec keys the measured conditions set."""
    from .. import effects

    reg = effects.registry()
    names = list(names) if names else effects.physical()
    unknown = [n for n in names if n not in reg]
    if unknown:
        raise SpecError(f"[loop].effects: unknown effect {unknown[0]!r}; known: {', '.join(effects.physical())}")
    emp = [n for n in names if reg[n].empirical]
    if emp:
        raise SpecError(f"[loop].effects: {emp[0]!r} is not a candidate (it describes, it does not explain): the "
                        f"loop tries it when no candidate explains the residual; [loop].empirical = false turns "
                        f"that off")
    active = effects.active(model)
    out = []
    for n in names:
        if n in active:
            continue  # already in the model: not a candidate
        o = dict((overrides or {}).get(n, {}))
        out.append(candidate(reg[n], model, o.get("strength"), o.get("moderate"), o.get("on"), measured))
    return out


def neutral(plan: Candidate, conditions: Sequence[Mapping[str, Any]], strength: float | None = None) -> np.ndarray:
    """Per condition: True when switching the candidate on (at ``strength``, default its moderate one) changes no
    bond there (the effects' combined multipliers and bond options are the same as without it), e.g. the size
    effect at its reference diameter: the run would repeat the baseline's, and its change is exactly 0."""
    from .. import effects

    s = plan.moderate if strength is None else strength
    return np.array([effects.combine({**c, **plan.values(s)}) == effects.combine(c) for c in conditions], bool)


def inert(plan: Candidate, conditions: Sequence[Mapping[str, Any]]) -> bool:
    """True when the candidate at its moderate strength is neutral at every condition: its signature is 0."""
    return bool(neutral(plan, conditions).all())


def paired_difference(on: pd.DataFrame, off: pd.DataFrame, feature: str,
                      conditions: Sequence[str]) -> np.ndarray:
    """Per condition: the change from ``off`` to ``on`` at the level of off's mean, s_off * mean_k(on_k / off_k - 1)
    over the seeds both have (common random numbers); the difference of the means where they share none.

    Relative, because the effects scale bond stiffness and strength and a packing's F_max scales with them: a
    packing 15 % stronger than the mean changes 15 % more, so the paired ratio, not the paired difference, is what
    carries from the signature seeds to the mean."""
    out = np.full(len(conditions), math.nan)
    for i, c in enumerate(conditions):
        a = on[(on["condition"] == c) & (on["status"] != "failed")].set_index("seed")[feature]
        b = off[(off["condition"] == c) & (off["status"] != "failed")].set_index("seed")[feature]
        common = a.index.intersection(b.index)
        if len(common) and (b[common] > 0).all():
            out[i] = float(b.mean() * (a[common] / b[common] - 1).mean())
        elif len(common):
            out[i] = float((a[common] - b[common]).mean())
        elif len(a) and len(b):
            out[i] = float(a.mean() - b.mean())
    return out


def projector(v: np.ndarray, J: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, int]:
    """(W, M, d): whitening diag(v)^-1/2, the projection onto the complement of W J, and its dimension."""
    L = len(v)
    W = 1 / np.sqrt(v)
    if J is None or J.size == 0:
        return W, np.eye(L), L
    WJ = W[:, None] * J
    rank = int(np.linalg.matrix_rank(WJ, tol=1e-9 * max(1.0, float(np.abs(WJ).max()))))
    return W, np.eye(L) - WJ @ np.linalg.pinv(WJ, rcond=1e-9), L - rank


@dataclass(frozen=True)
class CandidateScore:
    name: str
    strength: str
    explained_fraction: float
    beta: float
    strength_estimate: float
    F: float = math.nan
    df1: float = 1.0
    df2: float = math.nan
    p_value: float = math.nan
    p_holm: float = math.nan
    signature_p: float = math.nan
    signature_norm: float = 0.0
    testable: bool = False
    selectable: bool = False
    note: str = ""
    kind: str = "physical"

    def to_dict(self) -> dict[str, Any]:
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in self.__dict__.items()}


@dataclass(frozen=True)
class Attribution:
    """Candidates ranked by explained fraction, the choice (or None) and why."""

    candidates: tuple[CandidateScore, ...]
    chosen: str | None
    dimension: int
    beyond_F: float
    beyond_p: float
    statements: tuple[str, ...]
    signatures: Mapping[str, np.ndarray] = field(default_factory=dict)
    projected_residual: np.ndarray | None = None

    def to_frame(self) -> pd.DataFrame:
        return pd.DataFrame([c.to_dict() for c in self.candidates])

    def to_list(self) -> list[dict[str, Any]]:
        return [c.to_dict() for c in self.candidates]

    def plot(self, ax):
        """Explained fraction per candidate (selectable ones filled), with their p-values."""
        names = [c.name for c in self.candidates]
        ef = [0.0 if not math.isfinite(c.explained_fraction) else c.explained_fraction for c in self.candidates]
        bars = ax.bar(names, ef, color=["tab:green" if c.name == self.chosen else "tab:gray"
                                        for c in self.candidates])
        for b, c in zip(bars, self.candidates):
            txt = "n/a" if not math.isfinite(c.p_holm) else f"p={c.p_holm:.2g}"
            ax.annotate(txt, (b.get_x() + b.get_width() / 2, b.get_height()), ha="center", va="bottom", fontsize=8)
        ax.set_ylim(0, 1.1)
        ax.set_ylabel("explained fraction of the residual")
        ax.set_title(f"chosen: {self.chosen or 'none'}", fontsize=9)
        return ax


@dataclass(frozen=True)
class _Space:
    """The residual beyond re-calibration in whitened units, what every candidate's signature is scored in:
    W, M and d of :func:`projector`, r_p and |r_p|^2, the noise df and the signatures' mean whitened noise."""

    W: np.ndarray
    M: np.ndarray
    d: int
    rp: np.ndarray
    q: float
    df: float
    sig_noise: float


def _usable(r: np.ndarray, v: np.ndarray, J: np.ndarray | None, signatures: Mapping[str, np.ndarray]) -> np.ndarray:
    """The conditions that enter the attribution: finite residual, signatures and sensitivities, positive noise."""
    keep = np.isfinite(r) & (v > 0)
    for g in signatures.values():
        keep &= np.isfinite(g)
    if J is not None and J.size:
        keep &= np.all(np.isfinite(J), axis=1)
    return keep


def _beyond(q: float, d: int, df: float) -> tuple[float, float]:
    """F and p of the residual beyond re-calibration, |r_p|^2 / d on (d, df) (chi-square on d when df is infinite)."""
    from scipy import stats

    beyond_F = q / d if d > 0 else math.nan
    beyond_p = float(stats.f.sf(beyond_F, d, df)) if d > 0 and math.isfinite(df) else \
        (float(stats.chi2.sf(q, d)) if d > 0 else math.nan)
    return beyond_F, beyond_p


def _dimension_statements(d: int) -> list[str]:
    """Why candidates cannot be told apart when re-calibration leaves no or one residual dimension."""
    if d <= 0:
        return ["no residual dimension is left after re-calibration (as many calibrated parameters as "
                "conditions): nothing to attribute"]
    if d == 1:
        return ["one residual dimension is left after re-calibration: every candidate with a signature "
                "explains it fully, so candidates cannot be discriminated (add conditions)"]
    return []


def _obstacle(plan: Candidate, testable: bool, sig_p: float, beta: float, est: float) -> str:
    """Why a scored candidate may not be chosen (untestable, wrong sign, beyond its range); empty if none."""
    if not testable:
        return f"signature not distinct from replicate noise (p {sig_p:.2g})"
    if beta <= 0 and not plan.two_sided:
        return "the residual asks for the reverse of this effect (strength on the wrong side of off)"
    lo, hi = plan.domain
    if not min(lo, hi) <= est <= max(lo, hi):
        return f"linear estimate {plan.strength} = {est:.4g} is beyond the declared range {lo:g}..{hi:g}"
    return ""


def _score(name: str, plan: Candidate, g: np.ndarray, space: _Space, alpha: float, note: str | None) -> CandidateScore:
    """One candidate's projected signature ``g`` (kept conditions) against the projected residual; ``note``: the
    reason it was not simulated (score 0)."""
    from scipy import stats

    if note:
        return CandidateScore(name, plan.strength, 0.0, 0.0, plan.off, note=note, kind=plan.kind)
    gp = space.M @ (space.W * g)
    gg = float(gp @ gp)
    scale = float(np.sqrt((space.W * g) @ (space.W * g)))
    if space.d <= 0 or gg <= (1e-6 * scale) ** 2 or gg == 0:
        return CandidateScore(name, plan.strength, 0.0, 0.0, plan.off, signature_norm=math.sqrt(gg),
                              note="its signature is absorbed by re-calibrating the calibrated "
                                   "parameters (no pattern of its own across these conditions)",
                              kind=plan.kind)
    sig_p = float(stats.chi2.sf(gg / space.sig_noise, space.d)) if space.sig_noise > 0 else 0.0
    rg = float(gp @ space.rp)
    q, df = space.q, space.df
    ef = rg ** 2 / (gg * q) if q > 0 else 0.0
    beta = rg / gg
    F = ef * q
    p = float(stats.f.sf(F, 1, df)) if math.isfinite(df) else float(stats.chi2.sf(F, 1))
    est = plan.strength_at(beta)
    testable = sig_p < alpha
    return CandidateScore(name, plan.strength, ef, beta, est, F, 1.0, df, p, math.nan, sig_p, math.sqrt(gg),
                          testable, False, _obstacle(plan, testable, sig_p, beta, est), plan.kind)


def _rank(scores: Sequence[CandidateScore], plans: Mapping[str, Candidate], alpha: float) -> list[CandidateScore]:
    """Holm-adjust the testable candidates' p-values, mark the selectable ones and sort by explained fraction."""
    adj = holm([s.p_value if s.testable else math.nan for s in scores])
    final = []
    for s, a in zip(scores, adj):
        sign_ok = s.beta > 0 or (s.beta < 0 and plans[s.name].two_sided)
        selectable = bool(s.testable and sign_ok and math.isfinite(a) and a < alpha)
        final.append(CandidateScore(**{**s.__dict__, "p_holm": float(a), "selectable": selectable}))
    final.sort(key=lambda s: (-s.explained_fraction if math.isfinite(s.explained_fraction) else 0.0, s.name))
    return final


def _choose(ranked: Sequence[CandidateScore], structured: bool, beyond_p: float, alpha: float,
            ambiguity_margin: float) -> tuple[str | None, str]:
    """The chosen candidate (None when the residual is not structured, none is selectable or the best two explain
    alike) and the sentence that says why."""
    sel = [s for s in ranked if s.selectable]
    if not structured:
        return None, "the residual is not significantly structured (covariate tests): no effect is added"
    if not sel:
        if math.isfinite(beyond_p) and beyond_p >= alpha:
            return None, (f"the structured residual is absorbed by re-calibrating the calibrated parameters "
                          f"(beyond re-calibration p {beyond_p:.3g}): no effect is needed")
        return None, ("no candidate explains the structured residual: the missing physics is not in the "
                      "effect library (or not at these conditions)")
    if len(sel) > 1 and sel[1].explained_fraction >= sel[0].explained_fraction - ambiguity_margin:
        return None, (f"ambiguous: {sel[0].name} (EF {sel[0].explained_fraction:.3f}) and {sel[1].name} (EF "
                      f"{sel[1].explained_fraction:.3f}) explain the residual alike; add conditions that separate "
                      f"them. None chosen")
    best = sel[0]
    return best.name, (f"{best.name} explains {100 * best.explained_fraction:.1f} % of the residual beyond "
                       f"re-calibration (F {best.F:.3g}, p {best.p_value:.3g}, Holm {best.p_holm:.3g})")


def attribute(r: np.ndarray, v: np.ndarray, df: float, J: np.ndarray | None, signatures: Mapping[str, np.ndarray],
              plans: Mapping[str, Candidate], signature_var: np.ndarray, structured: bool = True,
              alpha: float = 0.05, ambiguity_margin: float = 0.1,
              notes: Mapping[str, str] | None = None) -> Attribution:
    """Rank the candidates by the fraction of the projected residual their projected signature explains;
    ``notes`` give the candidates that were not simulated (inert) a score of 0 and the reason."""
    keep = _usable(r, v, J, signatures)
    statements: list[str] = []
    if (~keep).any():
        statements.append(f"{int((~keep).sum())} condition(s) left out of the attribution (failed runs or no noise)")
    r, v, sv = r[keep], v[keep], signature_var[keep]
    W, M, d = projector(v, J[keep] if J is not None and J.size else None)
    rp = M @ (W * r)
    q = float(rp @ rp)
    beyond_F, beyond_p = _beyond(q, d, df)
    statements += _dimension_statements(d)
    space = _Space(W, M, d, rp, q, df, float(np.mean(W ** 2 * sv)) if len(sv) else math.nan)
    scores = [_score(name, plans[name], g[keep], space, alpha, (notes or {}).get(name))
              for name, g in signatures.items()]
    ranked = _rank(scores, plans, alpha)
    chosen, why = _choose(ranked, structured, beyond_p, alpha, ambiguity_margin)
    statements.append(why)
    return Attribution(tuple(ranked), chosen, d, beyond_F, beyond_p, tuple(statements),
                       {k: np.asarray(g) for k, g in signatures.items()}, rp)


__all__ = ["DEFAULT_STRENGTH", "Candidate", "candidate", "candidates", "moderate_value", "inert", "neutral",
           "paired_difference", "projector", "CandidateScore", "Attribution", "attribute"]
