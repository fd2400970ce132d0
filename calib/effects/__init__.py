"""The effect library: physics a bonded straw model commonly lacks, each switchable and parameterised.

An effect is one small module defining ``EFFECT = Effect(...)``: its name, its parameters (spec keys in the
[effects] section, each with the value that switches it off and a plausible range) and ``apply(params)``, which
returns bond-stiffness and bond-strength multipliers (global) and per-bond options for the engine's
``calib_bond create`` (outer shell, axial anisotropy). Effects compose by multiplying. Adding an effect is a new
module plus its line in ``MODULES``.

``anchors`` name the parameters that are a reference condition (e.g. size_ref_mm -> diameter_mm): the loop sets
them to the calibrated model's value, so switching the effect on leaves the calibrated condition unchanged.
An ``empirical`` effect describes a trend along a covariate without a physical explanation; the loop tries it
only when no physical effect explains a structured residual, and reports it as empirical.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any, Callable, Mapping

MODULES = ("rind", "rate", "moisture", "anisotropy", "size", "empirical")


@dataclass(frozen=True)
class Applied:
    """What an effect does to the bonds: global multipliers and per-bond options (see engine/calib_lmp.cpp)."""

    kmul: float = 1.0
    smul: float = 1.0
    bond_options: Mapping[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class Effect:
    name: str
    doc: str
    parameters: Mapping[str, tuple[float, float, float]]  # key -> (off value, low, high)
    apply: Callable[[Mapping[str, Any]], Applied]
    switches: tuple[str, ...]  # parameters that turn it on (all at their off values = no effect)
    anchors: Mapping[str, str] = field(default_factory=dict)  # reference parameter -> spec key of the model
    notes: Mapping[str, str] = field(default_factory=dict)  # parameter -> its description in the spec
    empirical: bool = False

    def is_on(self, params: Mapping[str, Any]) -> bool:
        return any(params[k] != self.parameters[k][0] for k in self.switches)


def registry() -> dict[str, Effect]:
    return {m: importlib.import_module(f"{__name__}.{m}").EFFECT for m in MODULES}


def physical() -> list[str]:
    """Names of the effects with a physical meaning (the loop's default candidates)."""
    return [n for n, e in registry().items() if not e.empirical]


def spec_keys() -> dict[str, tuple[float, str, str]]:
    """[effects] keys for calib.model.spec: key -> (default = off value, kind, description)."""
    out = {}
    for eff in registry().values():
        for key, (off, lo, hi) in eff.parameters.items():
            least = min(lo, off)
            kind = "pos" if least > 0 else ("nonneg" if least == 0 else "real")
            what = eff.notes.get(key, eff.doc.splitlines()[0])
            out[key] = (off, kind, f"{eff.name} effect (range {lo:g}..{hi:g}); {what}")
    return out


def combine(params: Mapping[str, Any]) -> Applied:
    """All effects that are on, composed: multipliers multiply, bond options merge."""
    opts: dict[str, float]
    kmul, smul, opts = 1.0, 1.0, {}
    for eff in registry().values():
        if eff.is_on(params):
            a = eff.apply(params)
            kmul *= a.kmul
            smul *= a.smul
            opts.update(a.bond_options)
    return Applied(kmul, smul, opts)


def active(params: Mapping[str, Any]) -> list[str]:
    return [name for name, eff in registry().items() if eff.is_on(params)]
