"""The ``[loop]`` section of a campaign: LoopConfig, its validation, and ``load(path) -> (Campaign, LoopConfig)``.

Every error is a SpecError of one line naming the file, the key and the fix.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..errors import SpecError
from ..model.schema import Field, validate_table
from .measured import DEFAULT_RESOLUTION, FEATURES, MeasuredConfig
from .residuals import CovariateMap

# the sub-tables of [loop], each checked by its own function below (the plain keys: PLAIN, after LoopConfig)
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
    max_signature_seeds: int = 8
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
        from ..model.spec import FLAT

        data = dict(data or {})
        kw = _measured_keys(data.pop("measured", {}), data.pop("resolution", {}), where)
        kw["covariates"] = CovariateMap.from_mapping(data.pop("covariates", {}), where=f"{where}.covariates")
        kw["effect_overrides"], kw["strengths"] = _effect_keys(data.pop("effect", {}), where)
        cal = data.pop("calibrated", {})
        if not isinstance(cal, Mapping) or any(k not in FLAT for k in cal):
            raise SpecError(f"{where}.calibrated must be a table of spec keys (e.g. {{ pb_ten = 3e4 }})")
        kw["calibrated"] = dict(cal)
        kw.update(validate_table(data, PLAIN, where, more_known=_TABLES))
        cfg = cls(**kw)
        _check(cfg, FLAT, where)
        return cfg

    def with_cli(self, map_items: Sequence[str] | None = None, feature: str | None = None) -> "LoopConfig":
        """This config with ``calib loop``'s options: each ``--map COVARIATE=KEY`` over [loop].covariates (an empty
        KEY removes a default), then ``--feature`` (one of FEATURES); None or empty leaves a key as it is."""
        cfg = self
        if map_items:
            current = {c: {"key": k, "factor": f} for c, (k, f) in cfg.covariates.mapping.items()}
            merged = CovariateMap.from_mapping({**current, **_parse_maps(map_items)}, where="--map")
            cfg = dataclasses.replace(cfg, covariates=merged)
        if feature:
            if feature not in FEATURES:
                raise SpecError(f"--feature must be one of {', '.join(FEATURES)}, got {feature!r}")
            cfg = dataclasses.replace(cfg, feature=feature)
        return cfg


def _parse_maps(items: Sequence[str] | None) -> dict[str, str]:
    """``--map COVARIATE=SPEC_KEY`` items -> {covariate: key} (the key stripped; empty removes a default)."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise SpecError(f"--map {item!r}: expected COVARIATE=SPEC_KEY, e.g. --map blade_speed_mm_min=speed_m_s")
        cov, key = (s.strip() for s in item.split("=", 1))
        out[cov] = key
    return out


def _plain_fields() -> dict[str, Field]:
    """The plain keys of [loop] (LoopConfig's fields but those of the sub-tables), at LoopConfig's defaults; the
    checks across keys are _check's."""
    default = {f.name: f.default for f in dataclasses.fields(LoopConfig)}
    return {key: Field(default[key], kind, doc) for key, kind, doc in (
        ("feature", "str", "the measured feature compared (calib.loop.measured.FEATURES)"),
        ("seeds", "ints", "replicate seeds of every measured condition (at least 2: the yardstick)"),
        ("signature_seeds", "ints", "seeds of the signature, sensitivity and strength runs (paired)"),
        ("confirm_seeds", "ints", "seeds of the confirmation runs at the re-calibrated values"),
        ("recalibrate", "names", "the calibrated spec keys re-calibration can absorb (default: the CCD's or the "
                                 "campaign's factors)"),
        ("fd_step", "real", "relative finite-difference step of their sensitivities (0..1)"),
        ("alpha", "real", "significance level of the structure tests (0..1)"),
        ("effects", "names", "the candidate effects (default: every effect of the registry)"),
        ("grid_points", "int0", "extra strengths simulated for the chosen effect (besides off and moderate)"),
        ("confirm", "bool", "confirmation runs at the re-calibrated values"),
        ("max_signature_seeds", "int0", "paired packings a too-noisy signature may be simulated on (taken from "
                                        "[loop].seeds) before it is set aside as untestable"),
        ("attribute_always", "bool", "simulate the candidates even when the residual is not structured"),
        ("empirical", "bool", "the empirical fallback when no candidate is selectable"),
        ("power_ratio", "real", "packings are added while se_sim > power_ratio x se_meas"),
        ("max_packings", "int0", "packings per condition at most (>= 2 and >= the number of seeds)"),
        ("packing_budget", "int0", "extra runs the packings stage may spend in all (none: no limit)"),
        ("power", "real", "target power of the detectability statement (between alpha and 1)"),
        ("detect_residual", "real", "the residual to detect, as a fraction of the mean measured feature (none: "
                                    "the largest condition miss)"),
    )}


PLAIN = _plain_fields()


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
    from ..model import campaign as campmod, spec as specmod

    path = Path(path)
    data = specmod.read_toml(path)
    table = data.get("loop", {})
    camp = campmod.from_mapping({k: v for k, v in data.items() if k != "loop"}, path)
    if not isinstance(table, Mapping):
        raise SpecError(f"{path}: [loop] must be a table; write it as a [loop] header with key = value lines")
    return camp, LoopConfig.from_mapping(table, where=f"{path}: [loop]")
