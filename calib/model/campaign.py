"""Campaign spec: the model (run-spec sections) plus factors, seeds, target and per-stage settings, validated on load.

    [campaign]  name, seeds = [1, 2, 3], jobs, target_f_max_N
    [[factor]]  name (a run-spec key), low, high, scale = "log" | "linear", base (optional)
    [single_factor] levels = 5, alpha = 0.05
    [steepest]  n_steps = 5, step (coded units), start, factors, direction = {name = weight}
    [ccd]       n_center = 5, scale ("auto" = each factor's own scale), elimination, alpha_out = 0.10 (elimination's
                alpha), verify_replicates
    [verify]    measured (CSV path), condition (a run-spec key, e.g. diameter_mm), measured_column
"""
from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..design.factors import Factor
from ..errors import SpecError
from . import spec as specmod
from .schema import REQUIRED, Field, validate_table

# section -> key -> Field(default, kind, description), checked by calib.model.schema.validate_table ("number": kept as
# written, an integer stays one; "list"/"table": their items are checked below or by the stage)
STAGE_SCHEMA: dict[str, dict[str, Field]] = {
    "campaign": {
        "name": Field("campaign", "str", "the campaign's name"),
        "seeds": Field([1, 2, 3], "list", "packing replicate seeds of every run (positive integers)"),
        "jobs": Field(0, "int", "engines at once when --jobs is not given (0 = every core)"),
        "target_f_max_N": Field(199.0, "number", "measured peak cutting force the calibration aims at (N)"),
    },
    "single_factor": {
        "levels": Field(5, "int", "levels of each factor (at least 2)"),
        "alpha": Field(0.05, "number", "significance level of each factor's test"),
    },
    "steepest": {
        "n_steps": Field(5, "int", "steps along the path"),
        "step": Field(0.25, "number", "step length (coded units)"),
        "start": Field(-2, "int", "offset of the first step (< 0 puts the base inside the path)"),
        "factors": Field([], "list", "factors along the path (names of [[factor]]s)"),
        "direction": Field({}, "table", "the path's direction, factor name = weight (else from single-factor)"),
    },
    "ccd": {
        "n_center": Field(5, "int", "centre points of the central composite design"),
        "scale": Field("auto", "str", "factor scale of the design (auto = each factor's own scale)"),
        "elimination": Field(False, "bool", "backward elimination of the quadratic model's terms"),
        "alpha_out": Field(0.10, "number", "elimination's alpha (between 0 and 1)"),
        "verify_replicates": Field(3, "int", "replicate runs at the optimum"),
        "factors": Field([], "list", "factors of the design (names of [[factor]]s)"),
    },
    "verify": {
        "measured": Field("", "str", "measured data CSV (path)"),
        "condition": Field("diameter_mm", "str", "the run-spec key the measured conditions vary"),
        "measured_column": Field("f_max_N", "str", "the measured data's column compared"),
        "replicates": Field(3, "int", "runs (seeds) at each measured condition"),
    },
}
# the keys of one [[factor]] table, in the order its unknown-key message lists them; low and high are required too,
# checked below with the factor's name in the message; the checks across keys are from_mapping's
FACTOR_FIELDS: dict[str, Field] = {
    "base": Field(None, "real", "the value held while other factors vary (default: the model's)"),
    "high": Field(None, "real", "the top of the range"),
    "low": Field(None, "real", "the bottom of the range (> 0 on a log scale)"),
    "name": Field(REQUIRED, "str", "the run-spec key the factor varies, e.g. pb_ten"),
    "scale": Field("log", "str", "log or linear"),
}
# sections only a campaign has ([loop] belongs to `calib loop`, calib.loop.load validates it)
CAMPAIGN_SECTIONS = frozenset({*STAGE_SCHEMA, "factor", "loop"})


def is_campaign(data: Mapping[str, Any]) -> bool:
    """True if a parsed TOML has campaign sections (else it is a plain run spec)."""
    return any(k in CAMPAIGN_SECTIONS for k in data)


@dataclass(frozen=True)
class Campaign:
    model: specmod.RunSpec
    factors: tuple[Factor, ...]
    settings: Mapping[str, Mapping[str, Any]]
    path: Path
    raw_model: Mapping[str, Any] = field(default_factory=dict)

    @property
    def seeds(self) -> list[int]:
        return list(self.settings["campaign"]["seeds"])

    @property
    def target(self) -> float:
        return float(self.settings["campaign"]["target_f_max_N"])

    def stage(self, name: str) -> Mapping[str, Any]:
        return self.settings[name]

    def factor(self, name: str) -> Factor:
        for f in self.factors:
            if f.name == name:
                return f
        raise SpecError(f"{self.path}: no [[factor]] named {name!r}")

    def resolve(self, path: str | Path) -> Path:
        """A file named in the campaign: absolute, or relative to the working folder, the campaign's folder or
        calib's repository, first found (else as given, for the error message)."""
        p = Path(path)
        if p.is_absolute():
            return p
        for root in (Path.cwd(), self.path.resolve().parent, Path(__file__).resolve().parents[2]):
            if (root / p).exists():
                return root / p
        return p

    def manifest(self) -> dict[str, Any]:
        return {"campaign": str(self.path), "seeds": self.seeds, "target_f_max_N": self.target,
                "factors": [{"name": f.name, "low": f.low, "high": f.high, "scale": f.scale, "base": f.base}
                            for f in self.factors],
                "model": dict(self.model.params), "settings": {k: dict(v) for k, v in self.settings.items()}}


def load(path: Path) -> Campaign:
    path = Path(path)
    return from_mapping(specmod.read_toml(path), path)


def from_mapping(data: Mapping[str, Any], path: Path) -> Campaign:
    """A parsed campaign file (``path`` names it in errors and anchors its relative paths), validated."""
    path = Path(path)
    where = f"{path}: "
    model_sections = {k: v for k, v in data.items() if k in specmod.SCHEMA}
    model = specmod.from_mapping(model_sections, where=where, base_dir=path.resolve().parent)
    settings = {sec: validate_table(data.get(sec, {}), fields, where, sec, fill_defaults=True)
                for sec, fields in STAGE_SCHEMA.items()}
    unknown_sections = set(data) - set(specmod.SCHEMA) - CAMPAIGN_SECTIONS
    if unknown_sections:
        name = sorted(unknown_sections)[0]
        known = [*specmod.SCHEMA, *STAGE_SCHEMA, "[factor]", "loop"]
        near = difflib.get_close_matches(name, known, n=1)
        hint = f"did you mean [{near[0]}]? " if near else ""
        raise SpecError(f"{where}unknown section [{name}]; {hint}known sections: "
                        f"{', '.join(f'[{k}]' for k in known)}")
    seeds = settings["campaign"]["seeds"]
    if not seeds or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1 for s in seeds):
        raise SpecError(f"{where}[campaign].seeds must be a list of positive integers, e.g. [1, 2, 3]")
    if settings["single_factor"]["levels"] < 2:
        raise SpecError(f"{where}[single_factor].levels must be at least 2 (a factor with one level cannot be "
                        f"tested)")
    if not 0 < settings["ccd"]["alpha_out"] < 1:
        raise SpecError(f"{where}[ccd].alpha_out must be between 0 and 1, got {settings['ccd']['alpha_out']}; give "
                        f"e.g. alpha_out = 0.10 (Design-Expert's default for backward elimination)")
    factors = []
    for i, table in enumerate(data.get("factor", [])):
        ft = validate_table(table, FACTOR_FIELDS, f"{where}[[factor]] #{i + 1}", fill_defaults=True)
        name = ft["name"]
        if name not in specmod.FLAT:
            near = difflib.get_close_matches(str(name), list(specmod.FLAT), n=1)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise SpecError(f"{where}[[factor]] #{i + 1}: name {name!r} is not a model parameter; {hint}use a key "
                            f"of the model sections (e.g. pb_ten, ball_facet_kn; docs/physics.md)")
        lo, hi = ft["low"], ft["high"]
        if lo is None or hi is None:
            raise SpecError(f"{where}[[factor]] {name}: give numeric low and high")
        if not lo < hi:
            raise SpecError(f"{where}[[factor]] {name}: low ({lo}) must be below high ({hi}); swap them or widen "
                            f"the range")
        scale = ft["scale"]
        if scale not in ("log", "linear"):
            raise SpecError(f"{where}[[factor]] {name}: scale must be 'log' or 'linear', got {scale!r}")
        if scale == "log" and lo <= 0:
            raise SpecError(f"{where}[[factor]] {name}: a log-scale factor needs low > 0; give low > 0 or "
                            f"scale = \"linear\"")
        model.with_values({name: lo}, where)  # the range must be valid model values
        model.with_values({name: hi}, where)
        base = float(model.params[name]) if ft["base"] is None else ft["base"]
        factors.append(Factor(name, lo, hi, scale=scale, base=base))
    names = [f.name for f in factors]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise SpecError(f"{where}[[factor]] {', '.join(twice)} appears more than once; give each factor once")
    return Campaign(model, tuple(factors), settings, path, model_sections)
