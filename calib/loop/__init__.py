"""Close the loop: measured data -> residuals of the calibrated model -> attribution to a missing effect by
simulation -> the effect added and re-calibrated -> errors before/after (and cross-validated).

    camp, cfg = calib.loop.load("campaigns/loop_tiny.toml")       # a campaign with a [loop] section
    result = calib.loop.run_loop(camp, "measured/", "out/", cfg)   # writes out/loop/loop.json, manifest.json, figures
    result.chosen, result.to_dict()["error_after"]

Steps (each a pure function of plain data in the submodules):
1. ``measured``: testing-machine exports or a summary table -> per-condition mean/sd/n/CI of F_max, x at F_max,
   initial stiffness, energy.
2. ``residuals``: every condition simulated with the calibrated model (replicates = seeds); residual per condition
   and feature; OLS / one-way ANOVA of the residual on every covariate, Holm-corrected, with replicate noise +
   measurement standard error as the yardstick.
   ``power``: before the tests, packings added per condition (replicate seeds, in batches) until se_sim <=
   power_ratio x se_meas or the packing budget is spent; when nothing is structured, the minimum detectable residual
   of every test and the specimens or packings per condition that would detect a given one.
3. ``attribution``: each candidate effect of calib.effects simulated at a moderate strength; its signature and
   the residual projected off the sensitivity of the calibrated parameters; ranked by explained fraction with an
   F-test; none chosen when the residual is not structured or nothing explains it. When no physical effect
   explains a structured residual, the empirical effect along the most significant numeric covariate is tried
   and, if chosen, reported as empirical.
4. ``recalibrate``: the chosen effect's strength (1-D, PCHIP interpolant of a few simulated strengths) and the
   calibrated parameters re-fitted; errors per condition, RMSE, and leave-one-condition-out.

``run_loop(..., simulate=f)`` takes any ``f(rows, stage) -> table`` (rows: ``condition``, flat spec keys, ``seed``;
table: the rows plus ``status`` and feature columns such as ``f_max_N``); the default runs the engine through
calib.stages.workflow.simulate_rows, content-addressed and cached.
"""
from __future__ import annotations

import dataclasses
import json
import logging
import math
import re
import tempfile
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from ..errors import SpecError, StatsError
from .attribution import Attribution, Candidate, attribute, candidate, candidates, inert, paired_difference
from .measured import (DEFAULT_RESOLUTION, FEATURES, LABELS, Measured, MeasuredConfig, curve_features, load_measured,
                       unit_of)
from . import power as _power, recalibrate as _recalibrate, residuals as _residuals
from .power import Detectability, Packings
from .recalibrate import Recalibration, StrengthResponse, errors, fit, grid_strengths, loco
from .residuals import CovariateMap, CovariateTests, Residuals, condition_values, covariate_tests, yardstick

Simulate = Callable[[pd.DataFrame, str], pd.DataFrame]
log = logging.getLogger(__name__)


# ------------------------------------------------------------------ configuration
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
        from ..spec import FLAT

        data = dict(data or {})
        kw: dict[str, Any] = {}
        meas = data.pop("measured", {})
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
        kw["measured"] = MeasuredConfig.from_mapping(meas, where=f"{where}.measured")
        res = data.pop("resolution", {})
        if not isinstance(res, Mapping) or not all(
                isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0 for v in res.values()):
            raise SpecError(f"{where}.resolution must be a table of covariate = resolution >= 0 (e.g. "
                            f"{{ diameter_mm = 0.1 }}; 0 = any change is resolved)")
        kw["measured"] = dataclasses.replace(kw["measured"], resolution={**DEFAULT_RESOLUTION,
                                                                          **{k: float(v) for k, v in res.items()}})
        kw["covariates"] = CovariateMap.from_mapping(data.pop("covariates", {}), where=f"{where}.covariates")
        eff = data.pop("effect", {})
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
        kw["effect_overrides"], kw["strengths"] = overrides, strengths
        cal = data.pop("calibrated", {})
        if not isinstance(cal, Mapping) or any(k not in FLAT for k in cal):
            raise SpecError(f"{where}.calibrated must be a table of spec keys (e.g. {{ pb_ten = 3e4 }})")
        kw["calibrated"] = dict(cal)
        types = {"feature": str, "seeds": "ints", "signature_seeds": "ints", "confirm_seeds": "ints",
                 "recalibrate": "strs", "fd_step": float, "alpha": float, "effects": "strs", "grid_points": int,
                 "confirm": bool, "ambiguity_margin": float, "attribute_always": bool, "empirical": bool,
                 "power_ratio": float, "max_packings": int, "packing_budget": int, "power": float,
                 "detect_residual": float}
        for key, val in data.items():
            if key not in types:
                known = [*types, "measured", "covariates", "effect", "calibrated", "resolution"]
                raise SpecError(f"{where}: unknown key {key!r}; known: {', '.join(known)}")
            t = types[key]
            if t == "ints":
                if not isinstance(val, list) or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 1
                                                        for s in val):
                    raise SpecError(f"{where}.{key} must be a list of positive integers")
                val = tuple(val)
            elif t == "strs":
                if not isinstance(val, list) or not all(isinstance(s, str) for s in val):
                    raise SpecError(f"{where}.{key} must be a list of names")
                val = tuple(val)
            elif t is float:
                if isinstance(val, bool) or not isinstance(val, (int, float)):
                    raise SpecError(f"{where}.{key} must be a number")
                val = float(val)
            elif t is int:
                if isinstance(val, bool) or not isinstance(val, int) or val < 0:
                    raise SpecError(f"{where}.{key} must be a whole number >= 0")
            elif not isinstance(val, t):
                raise SpecError(f"{where}.{key} has the wrong type: got {val!r}")
            kw[key] = val
        cfg = cls(**kw)
        if cfg.feature not in FEATURES:
            raise SpecError(f"{where}.feature must be one of {', '.join(FEATURES)}")
        if cfg.seeds and len(cfg.seeds) < 2:
            raise SpecError(f"{where}.seeds needs at least 2 seeds: the seed-to-seed scatter is the yardstick")
        if not 0 < cfg.alpha < 1 or not 0 < cfg.fd_step < 1:
            raise SpecError(f"{where}: alpha and fd_step must be between 0 and 1")
        for k in cfg.recalibrate or ():
            if k not in FLAT:
                raise SpecError(f"{where}.recalibrate: {k!r} is not a spec key")
        _check_power_keys(cfg, where)
        return cfg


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


_HEADER = re.compile(r"^\s*\[\[?\s*([^\]]+?)\s*\]\]?\s*(#.*)?$")


def _strip_loop(text: str) -> str:
    """The TOML text without its [loop] and [loop.*] tables (so calib.campaign can read the rest)."""
    out, skip = [], False
    for line in text.splitlines():
        m = _HEADER.match(line)
        if m:
            name = m.group(1).strip().strip('"')
            skip = name == "loop" or name.startswith("loop.")
        if not skip:
            out.append(line)
    return "\n".join(out) + "\n"


def load(path: Path) -> tuple[Any, LoopConfig]:
    """A campaign TOML with a [loop] section -> (Campaign, LoopConfig)."""
    from .. import campaign as campmod, spec as specmod

    path = Path(path)
    data = specmod.read_toml(path)
    rest = _strip_loop(path.read_text())
    expected = {k: v for k, v in data.items() if k != "loop"}
    if tomllib.loads(rest) != expected:
        raise SpecError(f"{path}: could not separate the [loop] tables from the rest; write [loop] and its "
                        f"sub-tables as ordinary [loop] / [loop.x] headers")
    with tempfile.TemporaryDirectory() as tmp:
        tp = Path(tmp) / path.name
        tp.write_text(rest)
        try:
            camp = campmod.load(tp)
        except SpecError as exc:
            raise SpecError(str(exc).replace(str(tp), str(path))) from None
    camp = dataclasses.replace(camp, path=path)
    return camp, LoopConfig.from_mapping(data.get("loop", {}), where=f"{path}: [loop]")


# ------------------------------------------------------------------ engine simulation
def engine_simulator(camp, out: Path, n_jobs: int = 0, store: Path | None = None, quiet: bool = True,
                     scheduler: str | None = None) -> Simulate:
    """simulate(rows, stage) on the engine: calib.stages.workflow.simulate_rows, plus the curve features of each
    run's force series (calib.simulate.force_table)."""
    from ..simulate import force_table
    from ..run.rows import simulate_rows

    def simulate(rows: pd.DataFrame, stage: str) -> pd.DataFrame:
        table = simulate_rows(camp, rows, stage, Path(out), {}, n_jobs, store, quiet, scheduler)
        feats = []
        for _, r in table.iterrows():
            row = {k: math.nan for k in FEATURES[1:]}
            row["has_peak"] = None
            if r["status"] != "failed" and isinstance(r["run_dir"], str):
                rd = Path(r["run_dir"])
                meta = json.loads((rd / "params.json").read_text())
                ft = force_table(rd, meta)
                cf = curve_features(ft["displacement_mm"], ft["force_N"], where=str(rd), require_peak=False)
                row.update({k: getattr(cf, k) for k in FEATURES[1:]})
                row["has_peak"] = cf.has_peak
            feats.append(row)
        for k in (*FEATURES[1:], "has_peak"):
            table[k] = [f[k] for f in feats]
        return table

    return simulate


# ------------------------------------------------------------------ result
@dataclass(frozen=True)
class LoopResult:
    """Everything the loop found; ``to_dict()`` is loop.json."""

    feature: str
    measured: Measured
    residuals: Mapping[str, Residuals]
    tests: Mapping[str, CovariateTests]
    yardstick: Mapping[str, Any]
    attribution: Attribution | None
    recalibration: Recalibration | None
    plans: Mapping[str, Candidate]
    calibrated: Mapping[str, Any]
    calibrated_source: str
    nuisance: tuple[str, ...]
    error_before: Mapping[str, Any]
    statements: tuple[str, ...]
    runs: Mapping[str, int]
    covariate_map: CovariateMap
    condition_values: tuple[Mapping[str, float], ...]
    resolution: Mapping[str, float] = field(default_factory=dict)
    packings: Packings | None = None
    power: Detectability | None = None

    @property
    def chosen(self) -> str | None:
        return self.attribution.chosen if self.attribution else None

    @property
    def structured(self) -> bool:
        return self.tests[self.feature].structured

    def untested(self) -> list[dict[str, Any]]:
        """The covariates of the primary feature that were not tested, each with why (and, for those below their
        resolution, the spread and the resolution)."""
        out = []
        for t in self.tests[self.feature].tests:
            if math.isfinite(t.p_value):
                continue
            row: dict[str, Any] = {"covariate": t.covariate, "reason": t.note}
            row.update(self.measured.unresolved.get(t.covariate, {}))
            out.append(row)
        return out

    def to_frame(self) -> pd.DataFrame:
        """Residuals of every feature, one row per condition and feature."""
        return pd.concat([r.to_frame() for r in self.residuals.values()], ignore_index=True)

    def to_dict(self) -> dict[str, Any]:
        rec = self.recalibration
        tests = [t for f in [self.feature, *[f for f in self.tests if f != self.feature]]
                 for t in self.tests[f].to_list()]
        return _clean({
            "feature": self.feature,
            "measured": {"source": self.measured.source, "kind": self.measured.kind,
                         "covariates": {k: self.measured.kinds[k] for k in self.measured.covariates},
                         "conditions": self.measured.conditions.to_dict(orient="records")},
            "covariate_map": self.covariate_map.to_dict(),
            "resolution": dict(self.resolution),
            "untested_covariates": self.untested(),
            "simulated_conditions": [{"condition": c, **v} for c, v in
                                     zip(self.measured.conditions["condition"], self.condition_values)],
            "residuals": self.residuals[self.feature].to_frame().to_dict(orient="records"),
            "yardstick": dict(self.yardstick),
            "covariate_tests": tests,
            "structured": self.structured,
            "candidates": self.attribution.to_list() if self.attribution else [],
            "beyond_recalibration": None if self.attribution is None else {
                "dimension": self.attribution.dimension, "F": self.attribution.beyond_F,
                "p_value": self.attribution.beyond_p},
            "chosen": self.chosen,
            "chosen_kind": self.plans[self.chosen].kind if self.chosen else None,
            "parameters": {"calibrated": dict(self.calibrated), "calibrated_source": self.calibrated_source,
                           "recalibrated_parameters": list(self.nuisance),
                           "effect": self.plans[self.chosen].to_dict() if self.chosen else None,
                           "after": (None if rec is None else
                                     {**dict(self.plans[self.chosen].on_values), **dict(rec.parameters)}),
                           "strength_grid": list(rec.grid) if rec else None},
            "error_before": self.error_before,
            "error_after": rec.error_after() if rec else None,
            "packings": self.packings.to_dict() if self.packings else None,
            "power": self.power.to_dict() if self.power else None,
            "statements": list(self.statements),
            "runs": dict(self.runs),
        })

    def summary_lines(self) -> list[str]:
        """Short Markdown lines for `calib report`."""
        m = self.measured
        lines = [f"- measured: {len(m.conditions)} conditions"
                 + (f", {len(m.specimens)} specimens" if m.specimens is not None else " (summary table)")
                 + f" from `{m.source}`; feature {LABELS.get(self.feature, self.feature)}"]
        sig = [t for t in self.tests[self.feature].tests if math.isfinite(t.p_value)]
        if sig:
            lines.append("- residual structure: " + "; ".join(
                f"{t.covariate} ({t.method}) p_Holm {t.p_holm:.3g}" for t in sig)
                + f" -> {'**structured**' if self.structured else 'not structured'}")
        else:
            lines.append("- residual structure: no covariate could be tested")
        if self.packings is not None:
            lines.append(f"- {self.packings.statement()}")
        if self.power is not None:
            lines += [f"- {s}" for s in self.power.statements()]
        below = [u for u in self.untested() if "spread" in u]
        if below:
            lines.append("- not tested (varies below its resolution): " + "; ".join(
                f"{u['covariate']} varies by {u['spread']:.2g}{unit_of(u['covariate'])} < resolution "
                f"{u['resolution']:g}{unit_of(u['covariate'])}" for u in below))
        if self.attribution and self.attribution.candidates:
            lines.append("- candidates: " + "; ".join(
                f"{c.name}{' (empirical)' if c.kind == 'empirical' else ''} EF {c.explained_fraction:.3f}"
                + (f" (p_Holm {c.p_holm:.3g})" if math.isfinite(c.p_holm) else "")
                for c in self.attribution.candidates))
        kind = " (EMPIRICAL: describes the trend, explains nothing)" \
            if self.chosen and self.plans[self.chosen].kind == "empirical" else ""
        lines.append(f"- chosen effect: **{self.chosen or 'none'}**{kind}")
        eb = self.error_before
        if self.recalibration is not None:
            ea = self.recalibration.error_after()
            p = ", ".join(f"{k} = {v:.4g}" for k, v in self.recalibration.parameters.items())
            lines.append(f"- re-calibrated: {p}")
            lines.append(f"- RMSE {eb['rmse']:.4g} -> {ea['rmse']:.4g}; leave-one-condition-out RMSE "
                         f"{_fmt(eb['cv']['rmse'])} -> {_fmt(ea['cv']['rmse'])}"
                         + (f"; confirmation runs RMSE {_fmt(ea['simulated']['rmse'])}" if "simulated" in ea else ""))
        elif eb.get("rmse") is not None:
            lines.append(f"- RMSE of the calibrated model: {eb['rmse']:.4g}")
        notes = [s for s in self.statements if not s.startswith(("power:", "packings:"))]
        lines += [f"- note: {s}" for s in notes[:6]]
        return lines

    def plot_residuals(self, fig):
        """Residual vs each tested covariate (primary feature)."""
        tests = self.tests[self.feature]
        axes = fig.subplots(1, max(1, len(tests.tested)), squeeze=False)[0]
        tests.plot(axes, self.residuals[self.feature])
        return fig

    def plot_parity(self, ax):
        """Measured vs simulated: before, and after re-calibration when an effect was chosen."""
        if self.recalibration is not None:
            return self.recalibration.plot(ax)
        r = self.residuals[self.feature]
        ax.errorbar(r.measured, r.simulated, yerr=np.sqrt(r.noise.vs), fmt="o", capsize=3,
                    label="calibrated model (± se of the replicate mean)")
        lim = [0, 1.1 * float(np.nanmax(np.concatenate([r.measured, r.simulated])))]
        ax.plot(lim, lim, "k--", lw=1)
        ax.set_xlabel("measured")
        ax.set_ylabel("simulated")
        ax.legend(fontsize=8)
        return ax


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.4g}"


def _clean(obj: Any) -> Any:
    """JSON-ready: numpy scalars to Python, NaN/inf to None."""
    if isinstance(obj, Mapping):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_clean(v) for v in obj.tolist()]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


# ------------------------------------------------------------------ the loop
def calibrated_parameters(camp, out: Path, cfg: LoopConfig) -> tuple[dict[str, Any], str]:
    """The calibrated model's values: 'calibrated' of OUT/ccd/manifest.json (calib ccd --optimize, as calib verify)
    or OUT/calibrate/manifest.json (calib calibrate), the newer when both exist, then [loop].calibrated on top."""
    cal: dict[str, Any] = {}
    src = "the campaign's model values"
    found = [m for m in (Path(out) / "ccd" / "manifest.json", Path(out) / "calibrate" / "manifest.json") if m.exists()]
    if found:
        man = max(found, key=lambda m: m.stat().st_mtime)
        cal.update(json.loads(man.read_text()).get("calibrated") or {})
        src = f"{man} (calibrated)"
    if cfg.calibrated:
        cal.update(cfg.calibrated)
        src += " + [loop].calibrated"
    return cal, src


def _frame(records: list[dict[str, Any]], base: Mapping[str, Any]) -> pd.DataFrame:
    """Rows with a common set of columns; a key missing from a row takes the model's value."""
    keys: dict[str, None] = {}
    for r in records:
        keys.update(dict.fromkeys(r))
    rows = [{k: r.get(k, base.get(k)) for k in keys} for r in records]
    return pd.DataFrame(rows, columns=list(keys))


def _check_table(table: pd.DataFrame, rows: pd.DataFrame, stage: str, feature: str) -> pd.DataFrame:
    if len(table) != len(rows) or feature not in table.columns:
        raise StatsError(f"loop {stage}: the simulate function must return one row per input row with a "
                         f"{feature!r} column")
    table = table.reset_index(drop=True).copy()
    for col in ("condition", "seed"):
        table[col] = rows[col].to_numpy()
    if "status" not in table:
        table["status"] = np.where(np.isfinite(table[feature].astype(float)), "ok", "failed")
    return table


def _empirical(tests: CovariateTests, meas: Measured, base: Mapping[str, Any],
               cfg: LoopConfig) -> tuple[str, Candidate] | str:
    """(covariate, plan) of the empirical effect along the most significant numeric covariate (empirical_ref its
    mean, empirical_scale its spread over the conditions), or a statement why there is none."""
    from .. import effects

    sig = sorted((t for t in tests.tests if t.significant), key=lambda t: t.p_holm)
    num = [t for t in sig if t.kind == "numeric"]
    if not num:
        names = ", ".join(t.covariate for t in sig)
        return (f"the residual is structured along {names} (categorical) and no library effect explains it; the "
                f"empirical effect follows numeric covariates only")
    cov = num[0].covariate
    x = meas.conditions[cov].astype(float)
    o = dict(cfg.effect_overrides.get("empirical", {}))
    on = {"empirical_ref": float(x.mean()), "empirical_scale": float(x.max() - x.min()), **(o.get("on") or {})}
    return cov, candidate(effects.registry()["empirical"], base, o.get("strength"), o.get("moderate"), on)


def _new_seeds(seeds: Sequence[int], used: set[int], k: int) -> list[int]:
    """The next k replicate seeds (calib.seeds.replicate_seed) not yet used at a condition; ``used`` is updated."""
    from ..seeds import replicate_seed

    out, j = [], 0
    while len(out) < k:
        s = replicate_seed(seeds, j)
        if s not in used:
            used.add(s)
            out.append(s)
        j += 1
    return out


def _add_packings(run, table: pd.DataFrame, meas: Measured, cfg: LoopConfig, labels: Sequence[str],
                  seeds: Sequence[int]) -> tuple[pd.DataFrame, Packings]:
    """Add packings in batches until se_sim <= power_ratio x se_meas at every condition, the packing budget is spent
    or max_packings is reached (calib.loop.power); one simulate call per batch, every condition that needs more in
    it."""
    if cfg.max_packings < len(seeds):
        raise SpecError(f"[loop].max_packings = {cfg.max_packings} is below the {len(seeds)} seeds; give at least "
                        f"{len(seeds)}")
    ybar, _, n = meas.values(cfg.feature)
    used = [set(table.loc[table["condition"] == c, "seed"].astype(int)) for c in labels]
    attempted = np.array([len(u) for u in used])

    def state(t: pd.DataFrame):
        res = _residuals.residuals(cfg.feature, meas, t)
        se = _power.standard_errors(ybar, n, res.simulated, res.simulated_n, res.noise.cv_m, res.noise.cv_s)
        return (*se, res.simulated_n)

    se_m, se_s0, m0 = state(table)
    se_s, m = se_s0, m0
    runs = batches = 0
    while True:
        left = None if cfg.packing_budget is None else cfg.packing_budget - runs
        k = _power.next_batch(se_m, se_s, m, attempted, cfg.power_ratio, cfg.max_packings, left)
        if not k.any():
            break
        batches += 1
        new = {i: _new_seeds(seeds, used[i], int(k[i])) for i in range(len(labels)) if k[i]}
        log.info("packings batch %d: %d run(s) at %d condition(s)", batches, int(k.sum()), len(new))
        table = pd.concat([table, run("packings", [({}, {})], new, name=f"packings/{batches}")], ignore_index=True)
        attempted += k
        runs += int(k.sum())
        se_m, se_s, m = state(table)
    return table, _power.packings_report(labels, n, se_m, se_s0, m0, se_s, m, cfg.power_ratio, cfg.max_packings,
                                         cfg.packing_budget, runs, batches, attempted)


def run_loop(camp, measured: Path | str | Measured | None, out: Path, config: LoopConfig | None = None,
             simulate: Simulate | None = None, n_jobs: int = 0, store: Path | None = None, quiet: bool = True,
             scheduler: str | None = None, write: bool = True) -> LoopResult:
    """The whole loop (module docstring); writes OUT/loop/ (loop.json, manifest.json, tables, figures)."""
    cfg = config or LoopConfig()
    out = Path(out)
    if isinstance(measured, Measured):
        meas = measured
    else:
        src = measured or cfg.measured_path
        if not src:
            raise SpecError("loop: give the measured data (--measured PATH or [loop].measured)")
        meas = load_measured(camp.resolve(src) if camp is not None else Path(src), cfg.measured)
    if cfg.feature not in meas.features:
        raise SpecError(f"loop: feature {cfg.feature!r} is not in the measured data ({', '.join(meas.features)})")
    statements: list[str] = list(meas.statements)
    calibrated, cal_src = calibrated_parameters(camp, out, cfg)
    model = camp.model.with_values(calibrated, where="loop calibrated values: ")
    base = dict(model.params)
    cond_vals, st = condition_values(meas, cfg.covariates, validate=model.with_values, model=base)
    statements += st
    labels = list(meas.conditions["condition"])
    L = len(labels)
    seeds = list(cfg.seeds or camp.seeds)
    if len(seeds) < 2:
        raise SpecError("loop: at least 2 seeds are needed (the seed-to-seed scatter is the yardstick); set "
                        "[loop].seeds or [campaign].seeds")
    sig_seeds = list(cfg.signature_seeds or seeds[:1])
    sim = simulate or engine_simulator(camp, out / "loop" / "runs", n_jobs, store, quiet, scheduler)
    runs: dict[str, int] = {}
    fixed = {k: base[k] for k in calibrated}

    def run(stage: str, variants: Sequence[tuple[dict[str, Any], dict[str, Any]]],
            seed_list: Sequence[int] | Mapping[int, Sequence[int]], name: str | None = None):
        """Every condition x seed for each variant (tag columns, spec values); one simulate call per variant, so
        a call only carries the keys it changes (some off values, e.g. rind_thickness_mm = 0, cannot be set).
        ``seed_list`` is one list for every condition, or {condition index: its seeds}."""
        per = seed_list if isinstance(seed_list, Mapping) else dict.fromkeys(range(L), seed_list)
        parts = []
        for tag, vals in variants:
            recs = [{"condition": labels[i], **tag, **fixed, **cond_vals[i], **vals, "seed": int(s)}
                    for i in range(L) for s in per.get(i, ())]
            rows = _frame(recs, base)
            call = name or (stage if len(variants) == 1 else f"{stage}/{'-'.join(str(t) for t in tag.values())}")
            parts.append(_check_table(sim(rows, call), rows, call, cfg.feature))
        table = pd.concat(parts, ignore_index=True)
        runs[stage] = runs.get(stage, 0) + len(table)
        nfail = int((table["status"] == "failed").sum())
        if nfail:
            statements.append(f"{stage}: {nfail} of {len(table)} run(s) failed and are left out")
        return table

    # 2. residuals
    baseline = run("baseline", [({}, {})], seeds)
    baseline, packings = _add_packings(run, baseline, meas, cfg, labels, seeds)
    statements.append(packings.statement())
    no_peak = int(baseline["has_peak"].map(lambda b: isinstance(b, (bool, np.bool_)) and not b).sum()) \
        if "has_peak" in baseline else 0
    if no_peak:
        statements.append(f"{no_peak} baseline run(s) have no force peak (still rising at the end of the stroke: not "
                          f"cut); their F_max is the end-of-stroke force")
    feats = [f for f in FEATURES if f in meas.features and f in baseline.columns
             and pd.to_numeric(baseline[f], errors="coerce").notna().any()]
    if cfg.feature not in feats:
        raise StatsError(f"loop: no simulated {cfg.feature} (every baseline run failed?)")
    res = {f: _residuals.residuals(f, meas, baseline) for f in feats}
    primary = res[cfg.feature]
    if not np.isfinite(primary.simulated).all():
        bad = [c for c, s in zip(labels, primary.simulated) if not math.isfinite(s)]
        raise StatsError(f"loop: every simulation of condition(s) {', '.join(bad)} failed; see "
                         f"{out / 'loop' / 'runs' / 'baseline' / 'results.csv'}")
    untested = {k: meas.untested_note(k) for k in meas.unresolved}
    tests = {f: covariate_tests(res[f], meas.kinds, cfg.alpha, untested) for f in feats}
    for t in tests[cfg.feature].tests:
        if t.note and t.covariate not in untested:  # those are in the measured data's statements
            statements.append(f"{t.covariate}: {t.note}")
    if not tests[cfg.feature].testable:
        statements.append("no covariate could be tested (every covariate has one value, or there is no noise "
                          "estimate): the residual structure is unknown, so no effect is added")
    yard = yardstick(primary)
    structured = tests[cfg.feature].structured
    power = None
    if not structured and tests[cfg.feature].testable and primary.noise.known:
        power = _power.detectability(primary, tests[cfg.feature], cfg.alpha, cfg.power, cfg.detect_residual)
        statements += power.statements()
    elif not structured and tests[cfg.feature].testable:
        statements.append("power: not computed (no noise estimate: the test uses the residuals' own scatter)")
    if structured and yard.get("p_value") is not None and yard["p_value"] >= cfg.alpha:
        statements.append(f"a covariate test is significant but the residual spread is within the yardstick "
                          f"(Cochran Q p {yard['p_value']:.3g})")

    # 3. attribution
    nuis = list(cfg.recalibrate) if cfg.recalibrate is not None else \
        (list(calibrated) if calibrated else [f.name for f in camp.factors])
    for k in nuis:
        if not isinstance(base.get(k), (int, float)) or isinstance(base.get(k), bool) or base[k] == 0:
            raise SpecError(f"loop: cannot re-calibrate {k!r} (needs a non-zero numeric value)")
    attribution, plans, J, jrel = None, {}, None, None
    rec = None
    sbar = primary.simulated
    v = primary.noise.v
    if structured or cfg.attribute_always:
        if nuis:
            h = cfg.fd_step
            fd = run("sensitivity", [({"parameter": k}, {k: base[k] * (1 + h)}) for k in nuis], sig_seeds)
            J = np.column_stack([paired_difference(fd[fd["parameter"] == k], baseline, cfg.feature, labels) / h
                                 for k in nuis])
            jrel = J / sbar[:, None]
        plans = {c.name: c for c in candidates(base, cfg.effects or None, cfg.effect_overrides)}
        conds = [{**base, **fixed, **cv} for cv in cond_vals]
        idle = {n: "no effect at these conditions: switched on, it changes no bond at any condition (e.g. every "
                   "condition at its reference); not simulated" for n, p in plans.items() if inert(p, conds)}
        live = {n: p for n, p in plans.items() if n not in idle}
        signatures = {n: np.zeros(L) for n in idle}
        if live:
            sig = run("signature", [({"candidate": n}, p.values(p.moderate)) for n, p in live.items()], sig_seeds)
            signatures.update({n: paired_difference(sig[sig["candidate"] == n], baseline, cfg.feature, labels)
                               for n in live})
        elif not plans:
            statements.append("no candidate effects (all already on in the model, or none listed)")
        signatures = {n: signatures[n] for n in plans}
        cv_s = primary.noise.cv_s if math.isfinite(primary.noise.cv_s) else 0.0
        sig_var = 2 * cv_s ** 2 * sbar ** 2 / len(sig_seeds)
        attribution = attribute(primary.r, v, primary.noise.df, J, signatures, plans, sig_var, structured,
                                cfg.alpha, cfg.ambiguity_margin, idle)
        statements += list(attribution.statements)
        if structured and cfg.empirical and not any(c.selectable for c in attribution.candidates):
            emp = _empirical(tests[cfg.feature], meas, base, cfg)
            if isinstance(emp, str):
                statements.append(emp)
            else:
                cov, plan = emp
                xs = meas.conditions[cov].astype(float).to_numpy()
                cond_vals = [{**cv, "empirical_x": float(x)} for cv, x in zip(cond_vals, xs)]
                et = run("empirical", [({"candidate": plan.name}, plan.values(plan.moderate))], sig_seeds)
                g = paired_difference(et, baseline, cfg.feature, labels)
                ea = attribute(primary.r, v, primary.noise.df, J, {plan.name: g}, {plan.name: plan}, sig_var,
                               structured, cfg.alpha, cfg.ambiguity_margin)
                plans = {**plans, plan.name: plan}
                score = ea.candidates[0]
                if ea.chosen:
                    what = (f"the residual is structured along {cov} and no library effect explains it; the "
                            f"EMPIRICAL effect (bond {plan.strength.split('_')[1]} x exp({plan.strength} ({cov} - "
                            f"{plan.on_values['empirical_ref']:.4g}) / {plan.on_values['empirical_scale']:.4g})) "
                            f"explains {100 * score.explained_fraction:.1f} % of it (p {score.p_value:.3g}): it "
                            f"describes the trend, it is not a physical explanation")
                else:
                    what = (f"the residual is structured along {cov} and no library effect explains it; an "
                            f"empirical trend along {cov} does not explain it either"
                            + (f" ({score.note})" if score.note else f" (p {score.p_value:.3g})"))
                statements.append(what)
                attribution = dataclasses.replace(
                    attribution, candidates=(*attribution.candidates, score), chosen=ea.chosen,
                    statements=(*attribution.statements, what),
                    signatures={**attribution.signatures, plan.name: np.asarray(g)})
    else:
        statements.append("the residual is not significantly structured: no candidate was simulated and no effect "
                          "is added" if tests[cfg.feature].testable else
                          "attribution skipped (the residual structure could not be tested)")

    # 4. add and re-calibrate; the fit weights are the noise of a model that matches the data (relative variances
    # at the measured level), not of the baseline model (whose sim noise scales with its own, wrong, level)
    y = primary.measured
    with np.errstate(divide="ignore", invalid="ignore"):
        v_fit = (primary.noise.vm / y ** 2 + primary.noise.vs / sbar ** 2) * y ** 2
    v_fit = np.where(np.isfinite(v_fit) & (v_fit > 0), v_fit, v)
    nuis_vals = {k: float(base[k]) for k in nuis} if J is not None else {}
    if attribution is not None and attribution.chosen:
        plan = plans[attribution.chosen]
        score = next(c for c in attribution.candidates if c.name == plan.name)
        existing = [plan.off, plan.moderate]
        extra = [s for s in cfg.strengths.get(plan.name, ()) if all(not math.isclose(s, e) for e in existing)] \
            if plan.name in cfg.strengths else grid_strengths(plan, score.beta, existing, cfg.grid_points)
        lo, hi = sorted(plan.domain)
        for s in extra:
            if not lo <= s <= hi:
                raise SpecError(f"[loop.effect.{plan.name}].strengths: {s:g} is outside {lo:g}..{hi:g}")
        table = None
        if extra:
            table = run("strength", [({"strength": float(s)}, plan.values(s)) for s in extra], sig_seeds)
        grid, values = [plan.off], [sbar]
        g_mod = attribution.signatures[plan.name]
        grid.append(plan.moderate)
        values.append(sbar + g_mod)
        for s in extra:
            d = paired_difference(table[np.isclose(table["strength"].astype(float), s)], baseline, cfg.feature,
                                  labels)
            grid.append(float(s))
            values.append(sbar + d)
        resp = StrengthResponse(tuple(grid), np.vstack(values))
        rec, f = _recalibrate.recalibrate(plan.name, plan.strength, plan.off, labels, y, v_fit, sbar, resp, jrel,
                                          nuis_vals,
                             plan.domain)
        statements += list(rec.statements)
        if cfg.confirm:
            after_vals = {**plan.values(rec.estimate), **{k: rec.parameters[k] for k in nuis_vals}}
            try:
                model.with_values(after_vals)
                ok = True
            except SpecError as exc:
                statements.append(f"confirmation runs skipped: the re-calibrated values are not valid ({exc})")
                ok = False
            if ok:
                cseeds = list(cfg.confirm_seeds or seeds)
                conf = run("confirm", [({}, after_vals)], cseeds)
                if set(cseeds) <= set(seeds):  # paired to the baseline seeds, as the interpolant
                    cm = sbar + paired_difference(conf, baseline, cfg.feature, labels)
                else:
                    cm = conf[conf["status"] != "failed"].groupby("condition")[cfg.feature].mean() \
                        .reindex(labels).to_numpy(float)
                rec = dataclasses.replace(rec, confirmed=np.asarray(cm, float))
    # error before (and, where sensitivities exist, the re-calibration without the effect)
    eb = errors(labels, y, sbar)
    if rec is not None:
        eb = rec.error_before()
    elif jrel is not None:
        resp0 = StrengthResponse((0.0,), sbar[None, :])
        eb["recalibrated_without_effect"] = errors(labels, y, fit(y, v_fit, resp0, jrel, strength=0.0).predicted)
        eb["cv"] = errors(labels, y, loco(y, v_fit, resp0, jrel, strength=0.0))
    else:
        eb["cv"] = errors(labels, y, sbar)
        eb["cv"]["note"] = "nothing is re-fitted: the cross-validated error is the error itself"
    result = LoopResult(cfg.feature, meas, res, tests, yard, attribution, rec, plans, dict(calibrated), cal_src,
                        tuple(nuis_vals), eb, tuple(dict.fromkeys(statements)), runs, cfg.covariates,
                        tuple(cond_vals), dict(cfg.measured.resolution), packings, power)
    if write:
        write_outputs(result, camp, out)
    return result


def write_outputs(result: LoopResult, camp, out: Path) -> Path:
    """OUT/loop/: loop.json, manifest.json (with summary_lines), CSV tables and PNG figures."""
    from ..io import write_csv_atomic, write_json
    from ..manifest import base_manifest as _base_manifest
    from ..plots import pyplot as _fig, save as _save

    d = Path(out) / "loop"
    d.mkdir(parents=True, exist_ok=True)
    tables = {"measured_conditions.csv": result.measured.to_frame(), "residuals.csv": result.to_frame(),
              "covariate_tests.csv": pd.concat([t.to_frame() for t in result.tests.values()], ignore_index=True)}
    if result.measured.specimens is not None:
        tables["specimens.csv"] = result.measured.specimens
    if result.attribution is not None:
        tables["candidates.csv"] = result.attribution.to_frame()
    if result.recalibration is not None:
        tables["recalibration.csv"] = result.recalibration.to_frame()
    if result.packings is not None:
        tables["packings.csv"] = result.packings.to_frame()
    if result.power is not None:
        tables["power.csv"] = result.power.to_frame()
    for name, df in tables.items():
        write_csv_atomic(df, d / name)
    plt = _fig()
    figs = []
    fig = plt.figure(figsize=(4.2 * max(1, len(result.tests[result.feature].tested)), 3.6))
    result.plot_residuals(fig)
    fig.tight_layout()
    _save(fig, d / "residuals.png")
    figs.append("residuals.png")
    fig, ax = plt.subplots(figsize=(4.8, 4.5))
    result.plot_parity(ax)
    _save(fig, d / "parity.png")
    figs.append("parity.png")
    if result.attribution is not None and result.attribution.candidates:
        fig, ax = plt.subplots(figsize=(4.8, 3.6))
        result.attribution.plot(ax)
        _save(fig, d / "attribution.png")
        figs.append("attribution.png")
    loop = result.to_dict()
    loop["figures"] = figs
    write_json(d / "loop.json", loop)
    man = _base_manifest(camp, "loop")
    man.update({"loop": "loop.json", "chosen": result.chosen, "structured": result.structured,
                "measured": result.measured.source, "tables": list(tables), "figures": figs,
                "summary_lines": result.summary_lines(), "warnings": list(result.statements),
                "untested_covariates": result.untested(),
                "packings": loop["packings"], "power": loop["power"],
                "runs": dict(result.runs)})
    write_json(d / "manifest.json", man)
    return d


__all__ = ["LoopConfig", "LoopResult", "load", "run_loop", "engine_simulator", "write_outputs",
           "calibrated_parameters", "MeasuredConfig", "load_measured", "CovariateMap"]
