"""The candidate effects of the loop: each effect of calib.effects as a 1-D family in its strength parameter.

A candidate is switched on at a moderate strength (a quarter of the way from its off value to the far end of its
declared range, unless given); calib.loop.compare scores the paired change it makes at every condition as a model of
the residual. For an effect whose off value lies inside its declared range (size: exponent -2..2) both signs are
physical. A candidate that changes no bond at any condition (``inert``: e.g. rate when every condition is at the
reference loading rate) is not simulated: its change is exactly zero. The empirical effect (calib.effects.empirical)
is not a candidate; the loop scores it beside them along the structured covariate.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Collection, Mapping, Sequence

import numpy as np

from ..errors import SpecError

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


__all__ = ["DEFAULT_STRENGTH", "Candidate", "candidate", "candidates", "moderate_value", "inert", "neutral"]
