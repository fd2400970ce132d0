"""LoopResult: everything the loop found, as loop.json (``to_dict``), tables, Markdown lines and figures;
``write_outputs`` writes them to OUT/loop/."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence, cast

import numpy as np
import pandas as pd

from .attribution import Candidate
from .compare import Comparison, Level, Structure
from .measured import LABELS, Measured, unit_of
from .power import Detectability, Packings
from .recalibrate import Recalibration
from .residuals import CovariateMap, CovariateTests, Residuals
from .validate import Validation, best_baseline


@dataclass(frozen=True)
class LoopResult:
    """Everything the loop found; ``to_dict()`` is loop.json."""

    feature: str
    measured: Measured
    residuals: Mapping[str, Residuals]
    tests: Mapping[str, CovariateTests]
    yardstick: Mapping[str, Any]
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
    level: Level | None = None
    structure: Structure | None = None
    comparison: Comparison | None = None
    validation: Validation | None = None
    noise: Mapping[str, Any] = field(default_factory=dict)

    @property
    def chosen(self) -> str | None:
        """The effect added: the comparison's best, when its re-calibration was kept (calib.loop.driver._kept)."""
        return self.comparison.best if self.comparison is not None and self.recalibration is not None else None

    @property
    def structured(self) -> bool:
        return self.structure.structured if self.structure is not None else self.tests[self.feature].structured

    def decision(self) -> str:
        """The conclusion in one sentence: what was added, or why nothing was, with the errors before and after."""
        eb = self.error_before
        before = _fmt(eb.get("rmse"))
        comp = self.comparison
        rec = self.recalibration
        if self.chosen and rec is not None:
            ea = rec.error_after()
            lo, hi = rec.ci95 or (math.nan, math.nan)
            after = ea.get("simulated", ea)
            return (f"added {self.chosen} ({rec.strength} = {rec.estimate:.4g}, 95 % CI {lo:.4g} .. {hi:.4g}): RMSE "
                    f"{before} -> {_fmt(after.get('rmse'))}" + self._tie_clause() + self._validation_clause())
        alone = eb.get("recalibrated_without_effect", {}).get("rmse")
        why = "the residual is not structured beyond its level"
        if comp is not None and comp.ambiguous_with:
            why = f"ambiguous between {' and '.join(comp.ambiguous_with)}"
        elif comp is not None and self.structured:
            why = "the structure is not explained by any testable effect" + (
                f" ({', '.join(comp.untested)} could not be tested)" if comp.untested else "")
            top = min(comp.models, key=lambda m: m.aic)
            if top.kind == "offsets":
                r = self.residuals[self.feature].r
                ok = np.isfinite(r)
                rmse = float(np.sqrt(np.mean((r[ok] - np.asarray(top.fitted)) ** 2)))
                why += (f"; {top.note.split(':')[0]} describes it (Akaike weight {top.weight:.2f}, RMSE {before} -> "
                        f"{rmse:.4g})")
        elif not (self.structure and self.structure.testable):
            why = "the residual structure could not be tested"
        lev = self.level
        if alone is not None and lev is not None and (lev.off or self.structured):
            return (f"no effect added ({why}); the model is {100 * lev.relative_level:+.1f} % off on average (95 % CI "
                    f"{100 * lev.ci95[0]:+.1f} .. {100 * lev.ci95[1]:+.1f} %), re-calibration alone: RMSE {before} -> "
                    f"{_fmt(alone)}" + self._validation_clause())
        return f"no effect added ({why}); RMSE of the calibrated model {before}"

    def _tie_clause(self) -> str:
        """The trends the chosen effect cannot be told from, with their Akaike weights."""
        comp = self.comparison
        if comp is None or not comp.indistinct_from:
            return ""
        w = {m.name: m.weight for m in comp.models}
        return (f"; the data cannot tell it (Akaike weight {w.get(self.chosen or '', math.nan):.2f}) from "
                + " or ".join(f"{n} ({w.get(n, math.nan):.2f})" for n in comp.indistinct_from)
                + ", a trend along the structured covariate")

    def _validation_clause(self) -> str:
        return f"; {self.validation.headline}" if self.validation is not None else ""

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
            "chosen": self.chosen,
            "chosen_kind": self.plans[self.chosen].kind if self.chosen else None,
            "parameters": {"calibrated": dict(self.calibrated), "calibrated_source": self.calibrated_source,
                           "recalibrated_parameters": list(self.nuisance),
                           "effect": self.plans[self.chosen].to_dict() if self.chosen else None,
                           "after": (None if rec is None else
                                     {**dict(self.plans[cast(str, self.chosen)].on_values), **dict(rec.parameters)}),
                           "strength_grid": list(rec.grid) if rec else None},
            "error_before": _with_ci(self.error_before, self._rel_se()),
            "error_after": _with_ci(rec.error_after(), self._rel_se()) if rec else None,
            "decision": self.decision(),
            "level": self.level.to_dict() if self.level else None,
            "structure": self.structure.to_dict() if self.structure else None,
            "comparison": self.comparison.to_dict() if self.comparison else None,
            "strength_ci95": list(rec.ci95) if rec is not None and rec.ci95 else None,
            "noise": dict(self.noise),
            "validation": self.validation.to_dict() if self.validation else None,
            "packings": self.packings.to_dict() if self.packings else None,
            "power": self.power.to_dict() if self.power else None,
            "statements": list(self.statements),
            "runs": dict(self.runs),
        })

    def _rel_se(self) -> np.ndarray:
        r = self.residuals[self.feature]
        return np.sqrt(r.noise.v) / r.measured

    def summary_lines(self) -> list[str]:
        """Short Markdown lines for `calib report`: the decision first."""
        lines = [f"- decision: {self.decision()}", *self._structure_lines()]
        if self.level is not None:
            lines.append(f"- {self.level.sentence()}")
        if self.structure is not None:
            lines.append(f"- {self.structure.sentence()}")
        lines += self._noise_lines()
        if self.comparison is not None:
            lines += _comparison_lines(self.comparison)
        kind = " (EMPIRICAL: describes the trend, explains nothing)" \
            if self.chosen and self.plans[self.chosen].kind == "empirical" else ""
        lines.append(f"- chosen effect: **{self.chosen or 'none'}**{kind}")
        eb = self.error_before
        if self.recalibration is not None:
            ea = self.recalibration.error_after()
            p = ", ".join(f"{k} = {v:.4g}" for k, v in self.recalibration.parameters.items())
            lines.append(f"- re-calibrated: {p}")
            lines.append(f"- RMSE {eb['rmse']:.4g} -> {ea['rmse']:.4g} (fitted on every condition)"
                         + (f"; confirmation runs RMSE {_fmt(ea['simulated']['rmse'])}" if "simulated" in ea else "")
                         + f"; leave-one-condition-out refit, the effect chosen on every condition (not nested): "
                         f"{_fmt(eb['cv']['rmse'])} -> {_fmt(ea['cv']['rmse'])}")
        elif eb.get("rmse") is not None:
            lines.append(f"- RMSE of the calibrated model: {eb['rmse']:.4g}")
        notes = [s for s in self.statements if not s.startswith(("power:", "packings:"))]
        lines += [f"- note: {s}" for s in notes[:6]]
        return lines

    def _noise_lines(self) -> list[str]:
        """Where the measurement noise comes from; without one, how the decision moves with an assumed one."""
        m = self.noise.get("measurement") or {}
        if m.get("source") == "assumed":
            return [f"- noise: the measurement's is ASSUMED (cv {100 * m['cv']:.3g} %, n {m.get('n')})"]
        sc = self.noise.get("scenarios") or []
        if m.get("source") != "none" or not sc:
            return []
        parts = [f"cv {100 * x['assumed_cv']:g} % n {x['assumed_n']}: "
                 + (f"structured, best {x['best'] or 'none'}" if x["structured"] else "not structured") for x in sc]
        return ["- noise: no measurement noise is given, so the decision rests on the simulation's scatter alone; "
                "with an assumed specimen scatter: " + "; ".join(parts)]

    def _structure_lines(self) -> list[str]:
        """The summary's lines on the measured data, the residual structure, packings, power and what was not
        tested."""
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
        return lines

    def plot_residuals(self, fig):
        """Residual vs each tested covariate (primary feature)."""
        tests = self.tests[self.feature]
        axes = fig.subplots(1, max(1, len(tests.tested)), squeeze=False)[0]
        tests.plot(axes, self.residuals[self.feature])
        return fig

    def plot_parity(self, ax):
        """Measured vs simulated, each with its noise: the calibrated model (± se of its replicate mean), after
        re-calibration when an effect was chosen (the interpolant and the confirmation runs), and the nested
        leave-one-condition-out predictions of the loop and of the best data-only baseline."""
        r = self.residuals[self.feature]
        y, se = np.asarray(r.measured, float), np.sqrt(np.asarray(r.noise.vs, float))
        ax.errorbar(y, r.simulated, yerr=se, fmt="o", capsize=3, label="calibrated model (± se of the replicate mean)")
        rec = self.recalibration
        if rec is not None:
            ax.plot(y, rec.after, "s", mfc="none", label=f"after (+{rec.effect}, interpolant)")
            if rec.confirmed is not None:
                ax.errorbar(y, rec.confirmed, yerr=se, fmt="^", capsize=3, label="after, confirmation runs (± se)")
        val = self.validation
        if val is not None and len(val.folds):
            f = val.folds
            ax.plot(f["measured"], f["loop"], "x", c="k", label="nested leave-one-condition-out: the loop")
            k = best_baseline(val.rmse)
            if k is not None:
                ax.plot(f["measured"], f[k], "+", c="tab:gray", ms=9,
                        label=f"nested leave-one-condition-out: {k.replace('_', ' ')} (no DEM)")
        sim = np.asarray(r.simulated, float)
        allv = np.concatenate([y, sim + np.nan_to_num(se), sim - np.nan_to_num(se)])
        lo, hi = float(np.nanmin(allv)), float(np.nanmax(allv))
        lim = [max(0.0, lo - 0.1 * (hi - lo)), hi + 0.1 * (hi - lo)]
        ax.plot(lim, lim, "k--", lw=1)
        ax.set_xlabel("measured")
        ax.set_ylabel("simulated")
        ax.legend(fontsize=7)
        return ax


def _comparison_lines(comp: Comparison) -> list[str]:
    """The models with their weights and strengths, and why each candidate not chosen was set aside (candidates
    with the same reason on one entry)."""
    scored = [m for m in comp.models if m.scored]
    lines = ["- models (Akaike weight; strength, 95 % CI): " + "; ".join(
        f"{m.name} {m.weight:.2f}" + (f" ({m.strength:.3g}, {m.ci95[0]:.3g} .. {m.ci95[1]:.3g})" if m.ci95 else "")
        + ("" if m.testable else " (not testable)") for m in scored)]
    why: dict[str, list[str]] = {}  # verdict -> the candidates it sets aside, in the comparison's order
    for m in comp.models:
        if m.kind in ("physical", "empirical") and m.name != comp.best and comp.verdict(m):
            why.setdefault(comp.verdict(m), []).append(m.name + (" (empirical)" if m.kind == "empirical" else ""))
    return lines + (["- set aside: " + "; ".join(f"{', '.join(n)}: {v}" for v, n in why.items())] if why else [])


WARN = ("ASSUMPTION", "could not be tested", "overstates", "failed", "not valid", "edge of the simulated",
        "beyond the linear", "cannot be told", "ambiguous", "not added", "unknown", "cannot be", "not distinct")


def warnings(statements: Sequence[str]) -> list[str]:
    """The statements a reader must not miss (assumptions, untestable or ambiguous results, failed runs, limits);
    the rest are the loop's record of what it did."""
    return [s for s in statements if any(w in s for w in WARN)]


def _with_ci(err: Mapping[str, Any], rel_se: np.ndarray) -> dict[str, Any]:
    """The errors with a 95 % interval on each condition's relative error (+- 1.96 se of the residual / measured)."""
    out = dict(err)
    rows = []
    for row, se in zip(err.get("per_condition", []), rel_se):
        e = row.get("relative_error")
        rows.append({**row, "ci95": None if e is None or not math.isfinite(se) else [e - 1.96 * se, e + 1.96 * se]})
    out["per_condition"] = rows
    return out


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



def write_outputs(result: LoopResult, camp, out: Path) -> Path:
    """OUT/loop/: loop.json, manifest.json (with summary_lines), CSV tables and PNG figures."""
    from ..io import write_csv_atomic, write_json
    from ..model.manifest import base_manifest as _base_manifest

    d = Path(out) / "loop"
    d.mkdir(parents=True, exist_ok=True)
    tables = _tables(result)
    for name, df in tables.items():
        write_csv_atomic(df, d / name)
    figs = _figures(result, d)
    loop = result.to_dict()
    loop["figures"] = figs
    write_json(d / "loop.json", loop)
    man = _base_manifest(camp, "loop")
    man.update({"loop": "loop.json", "chosen": result.chosen, "structured": result.structured,
                "measured": result.measured.source, "tables": list(tables), "figures": figs,
                "summary_lines": result.summary_lines(), "warnings": warnings(result.statements),
                "statements": list(result.statements),
                "untested_covariates": result.untested(),
                "packings": loop["packings"], "power": loop["power"],
                "runs": dict(result.runs)})
    write_json(d / "manifest.json", man)
    return d


def _tables(result: LoopResult) -> dict[str, pd.DataFrame]:
    """The CSV tables of OUT/loop/ by file name; those of a step that did not run are left out."""
    tables = {"measured_conditions.csv": result.measured.to_frame(), "residuals.csv": result.to_frame(),
              "covariate_tests.csv": pd.concat([t.to_frame() for t in result.tests.values()], ignore_index=True)}
    if result.measured.specimens is not None:
        tables["specimens.csv"] = result.measured.specimens
    if result.comparison is not None:
        tables["candidates.csv"] = _candidates(result.comparison)
    if result.recalibration is not None:
        tables["recalibration.csv"] = result.recalibration.to_frame()
    if result.comparison is not None:
        tables["models.csv"] = result.comparison.to_frame()
    if result.structure is not None:
        tables["structure.csv"] = result.structure.to_frame()
    if result.validation is not None:
        tables["validation.csv"] = result.validation.to_frame()
    if result.packings is not None:
        tables["packings.csv"] = result.packings.to_frame()
    if result.power is not None:
        tables["power.csv"] = result.power.to_frame()
    return tables


CANDIDATE_COLUMNS = ("name", "kind", "weight", "likelihood_ratio", "p_value", "p_holm", "strength_key", "strength",
                     "ci95", "testable", "note", "verdict")


def _candidates(comp: Comparison) -> pd.DataFrame:
    """candidates.csv: the candidate effects of the comparison (models.csv without the other models), each with its
    weight, test, strength interval and why it was chosen or set aside."""
    df = comp.to_frame()
    if df.empty:
        return pd.DataFrame(columns=list(CANDIDATE_COLUMNS))
    return df.loc[df["kind"].isin(["physical", "empirical"]), list(CANDIDATE_COLUMNS)].reset_index(drop=True)


def _figures(result: LoopResult, d: Path) -> list[str]:
    """The PNG figures saved into ``d``: residuals, parity and, when models were compared, their weights."""
    from ..plots import pyplot as _fig, save as _save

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
    if result.comparison is not None and result.comparison.models:
        fig, ax = plt.subplots(figsize=(5.2, 3.6))
        result.comparison.plot(ax)
        fig.tight_layout()
        _save(fig, d / "weights.png")
        figs.append("weights.png")
    return figs
