"""The ``[loop]`` section of a campaign: LoopConfig, its validation, and ``load(path) -> (Campaign, LoopConfig)``.

Every error is a SpecError of one line naming the file, the key and the fix.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

from ..errors import SpecError
from .measured import DEFAULT_RESOLUTION, FEATURES, MeasuredConfig
from .residuals import CovariateMap

# the plain keys of [loop] and their kinds ("ints": positive integers, "strs": names)
_PLAIN: dict[str, Any] = {
    "feature": str, "seeds": "ints", "signature_seeds": "ints", "confirm_seeds": "ints", "recalibrate": "strs",
    "fd_step": float, "alpha": float, "effects": "strs", "grid_points": int, "confirm": bool,
    "ambiguity_margin": float, "attribute_always": bool, "empirical": bool, "power_ratio": float,
    "max_packings": int, "packing_budget": int, "power": float, "detect_residual": float}
_TABLES = ("measured", "covariates", "effect", "calibrated", "resolution")


@dataclass(frozen=True)
class LoopConfig:
    """The ``[loop]`` section of a campaign (every key optional)."""

    feature: str = "f_max_N"
    seeds: tuple[int, ...] = ()
    signature_seeds: tuple[int, ...] = ()
    confirm_seeds: tuple[int, ...] = ()
    recalibrate: tuple[str, ...] | None = None
    fd_step: float = 0.2
    alpha: float = 0.05
    effects: tuple[str, ...] = ()
    effect_overrides: Mapping[str, Mapping[str, Any]] = field(default_factory=dict)
    strengths: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    grid_points: int = 2
    confirm: bool = True
    ambiguity_margin: float = 0.1
    attribute_always: bool = False
    empirical: bool = True
    power_ratio: float = 0.5
    max_packings: int = 16
    packing_budget: int | None = None
    power: float = 0.8
    detect_residual: float | None = None
    calibrated: Mapping[str, Any] = field(default_factory=dict)
    covariates: CovariateMap = field(default_factory=CovariateMap)
    measured: MeasuredConfig = field(default_factory=MeasuredConfig)
    measured_path: str = ""

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None, where: str = "[loop]") -> "LoopConfig":
        """The parsed ``[loop]`` table, validated; ``where`` starts every error message."""
        from ..spec import FLAT

        data = dict(data or {})
        kw = _measured_keys(data.pop("measured", {}), data.pop("resolution", {}), where)
        kw["covariates"] = CovariateMap.from_mapping(data.pop("covariates", {}), where=f"{where}.covariates")
        kw["effect_overrides"], kw["strengths"] = _effect_keys(data.pop("effect", {}), where)
        cal = data.pop("calibrated", {})
        if not isinstance(cal, Mapping) or any(k not in FLAT for k in cal):
            raise SpecError(f"{where}.calibrated must be a table of spec keys (e.g. {{ pb_ten = 3e4 }})")
        kw["calibrated"] = dict(cal)
        for key, val in data.items():
            kw[key] = _plain_key(key, val, where)
        cfg = cls(**kw)
        _check(cfg, FLAT, where)
        return cfg


def _measured_keys(meas: Any, res: Any, where: str) -> dict[str, Any]:
    """measured_path and measured (with its resolution) from [loop].measured (a path or a table) and
    [loop].resolution."""
    kw: dict[str, Any] = {}
    if isinstance(meas, str):
        kw["measured_path"] = meas
        meas = {}
    elif isinstance(meas, Mapping):
        if "path" in meas:
            if not isinstance(meas["path"], str):
                raise SpecError(f"{where}.measured.path must be a string")
            kw["measured_path"] = meas["path"]
    else:
        raise SpecError(f"{where}.measured must be a path or a table")
    mc = MeasuredConfig.from_mapping(meas, where=f"{where}.measured")
    if not isinstance(res, Mapping) or not all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0 for v in res.values()):
        raise SpecError(f"{where}.resolution must be a table of covariate = resolution >= 0 (e.g. "
                        f"{{ diameter_mm = 0.1 }}; 0 = any change is resolved)")
    kw["measured"] = dataclasses.replace(mc, resolution={**DEFAULT_RESOLUTION, **{k: float(v) for k, v in res.items()}})
    return kw


def _effect_keys(eff: Any, where: str) -> tuple[dict[str, dict[str, Any]], dict[str, tuple[float, ...]]]:
    """(overrides, strengths) from the [loop.effect.NAME] tables."""
    if not isinstance(eff, Mapping):
        raise SpecError(f"{where}.effect must be a table of tables ([loop.effect.rind] ...)")
    overrides, strengths = {}, {}
    for name, t in eff.items():
        if not isinstance(t, Mapping) or set(t) - {"strength", "moderate", "on", "strengths"}:
            raise SpecError(f"{where}.effect.{name}: keys are strength, moderate, on, strengths")
        overrides[name] = {k: t[k] for k in ("strength", "moderate", "on") if k in t}
        if "strengths" in t:
            if not isinstance(t["strengths"], list) or not all(
                    isinstance(s, (int, float)) and not isinstance(s, bool) for s in t["strengths"]):
                raise SpecError(f"{where}.effect.{name}.strengths must be a list of numbers")
            strengths[name] = tuple(float(s) for s in t["strengths"])
    return overrides, strengths


def _plain_key(key: str, val: Any, where: str) -> Any:
    """One plain [loop] key, checked against its kind and converted (lists to tuples, numbers to float)."""
    if key not in _PLAIN:
        raise SpecError(f"{where}: unknown key {key!r}; known: {', '.join([*_PLAIN, *_TABLES])}")
    t = _PLAIN[key]
    if t == "ints":
        if not isinstance(val, list) or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1
                                                for s in val):
            raise SpecError(f"{where}.{key} must be a list of positive integers")
        return tuple(val)
    if t == "strs":
        if not isinstance(val, list) or not all(isinstance(s, str) for s in val):
            raise SpecError(f"{where}.{key} must be a list of names")
        return tuple(val)
    if t is float:
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            raise SpecError(f"{where}.{key} must be a number")
        return float(val)
    if t is int:
        if isinstance(val, bool) or not isinstance(val, int) or val < 0:
            raise SpecError(f"{where}.{key} must be a whole number >= 0")
    elif not isinstance(val, t):
        raise SpecError(f"{where}.{key} has the wrong type: got {val!r}")
    return val


def _check(cfg: LoopConfig, flat: Mapping[str, Any], where: str) -> None:
    """The checks across keys, once every key has its kind."""
    if cfg.feature not in FEATURES:
        raise SpecError(f"{where}.feature must be one of {', '.join(FEATURES)}")
    if cfg.seeds and len(cfg.seeds) < 2:
        raise SpecError(f"{where}.seeds needs at least 2 seeds: the seed-to-seed scatter is the yardstick")
    if not 0 < cfg.alpha < 1 or not 0 < cfg.fd_step < 1:
        raise SpecError(f"{where}: alpha and fd_step must be between 0 and 1")
    for k in cfg.recalibrate or ():
        if k not in flat:
            raise SpecError(f"{where}.recalibrate: {k!r} is not a spec key")
    _check_power_keys(cfg, where)


def _check_power_keys(cfg: LoopConfig, where: str) -> None:
    """One-line errors for the keys of the packings stage and the power statement."""
    if not cfg.power_ratio > 0:
        raise SpecError(f"{where}.power_ratio must be > 0 (e.g. 0.5: se_sim at most half of se_meas)")
    if cfg.max_packings < 2:
        raise SpecError(f"{where}.max_packings must be at least 2 (packings per condition), got {cfg.max_packings}")
    if cfg.seeds and cfg.max_packings < len(cfg.seeds):
        raise SpecError(f"{where}.max_packings = {cfg.max_packings} is below the {len(cfg.seeds)} [loop].seeds; give "
                        f"at least {len(cfg.seeds)}")
    if not cfg.alpha < cfg.power < 1:
        raise SpecError(f"{where}.power must be between alpha ({cfg.alpha:g}) and 1 (e.g. 0.8)")
    if cfg.detect_residual is not None and not cfg.detect_residual > 0:
        raise SpecError(f"{where}.detect_residual must be > 0 (a fraction of the mean measured feature, e.g. 0.1)")


def load(path: Path) -> tuple[Any, LoopConfig]:
    """A campaign TOML with a [loop] section -> (Campaign, LoopConfig), from one parse of the file."""
    from .. import campaign as campmod, spec as specmod

    path = Path(path)
    data = specmod.read_toml(path)
    table = data.get("loop", {})
    camp = campmod.from_mapping({k: v for k, v in data.items() if k != "loop"}, path)
    if not isinstance(table, Mapping):
        raise SpecError(f"{path}: [loop] must be a table; write it as a [loop] header with key = value lines")
    return camp, LoopConfig.from_mapping(table, where=f"{path}: [loop]")
