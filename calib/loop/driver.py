"""The loop's steps in order (calib.loop's docstring): the calibrated model at the measured conditions, its
residuals and their structure, attribution to an effect, the effect re-calibrated, the errors before and after.

Each step takes the frozen Setup, the Runner (the simulations) and the results of the steps before it; statements
and run counts go to the Runner's Journal in the order they arise.
"""
from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from ..errors import SpecError, StatsError
from . import recalibrate as _recalibrate, residuals as _residuals
from .attribution import (Attribution, Candidate, CandidateScore, attribute, candidate, candidates, inert, neutral,
                          paired_difference)
from .config import LoopConfig
from .measured import FEATURES, Measured, load_measured
from .packings import add_packings
from .power import Detectability, Packings, detectability
from .recalibrate import Recalibration, StrengthResponse, errors, fit, grid_strengths, loco
from .residuals import CovariateTests, Residuals, condition_values, covariate_tests, yardstick
from .result import LoopResult, write_outputs
from .runner import Journal, Runner
from .simulator import Simulate


@dataclass(frozen=True)
class Setup:
    """The calibrated model and the measured data: what every step starts from."""

    cfg: LoopConfig
    out: Path
    meas: Measured
    calibrated: Mapping[str, Any]
    cal_src: str
    model: Any
    base: dict[str, Any]
    labels: list[str]
    seeds: list[int]
    sig_seeds: list[int]


@dataclass(frozen=True)
class Baseline:
    """The calibrated model's runs at every condition, the residuals of every feature and their tests."""

    feature: str
    table: pd.DataFrame
    packings: Packings
    residuals: Mapping[str, Residuals]
    tests: Mapping[str, CovariateTests]
    yardstick: Mapping[str, Any]
    power: Detectability | None

    @property
    def primary(self) -> Residuals:
        return self.residuals[self.feature]

    @property
    def primary_tests(self) -> CovariateTests:
        return self.tests[self.feature]


def drive(camp, measured: Path | str | Measured | None, out: Path, config: LoopConfig | None,
          simulator: Callable[[], Simulate], write: bool = True) -> LoopResult:
    """The whole loop; ``simulator()`` gives the simulate function once the inputs are checked. Writes OUT/loop/
    when ``write``."""
    cfg = config or LoopConfig()
    out = Path(out)
    setup, conditions, notes = _setup(camp, _measured(camp, measured, cfg), out, cfg)
    base = setup.base
    run = Runner(simulator(), cfg.feature, base, {k: base[k] for k in setup.calibrated}, setup.labels, conditions,
                 Journal(notes))
    bl = _baseline(setup, run)
    nuis = _nuisance(camp, setup)
    plans: dict[str, Candidate]
    attribution, plans, J, jrel, rec = None, {}, None, None, None
    if bl.primary_tests.structured or cfg.attribute_always:
        J, jrel = _sensitivity(setup, run, bl, nuis)
        attribution, plans, run = _attribute(setup, run, bl, J)
    else:
        run.journal.statements.append(_not_attributed(bl.primary_tests))
    v_fit = _fit_variances(bl.primary)
    nuis_vals = {k: float(base[k]) for k in nuis} if J is not None else {}
    if attribution is not None and attribution.chosen:
        rec = _recalibrated(setup, run, bl, plans[attribution.chosen], attribution, jrel, nuis_vals, v_fit)
    eb = _error_before(setup.labels, bl.primary, rec, jrel, v_fit)
    result = LoopResult(cfg.feature, setup.meas, bl.residuals, bl.tests, bl.yardstick, attribution, rec, plans,
                        dict(setup.calibrated), setup.cal_src, tuple(nuis_vals), eb,
                        tuple(dict.fromkeys(run.journal.statements)), run.journal.runs, cfg.covariates,
                        tuple(run.conditions), dict(cfg.measured.resolution), bl.packings, bl.power)
    if write:
        write_outputs(result, camp, out)
    return result


# ------------------------------------------------------------------ setup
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


def _measured(camp, measured: Path | str | Measured | None, cfg: LoopConfig) -> Measured:
    """The measured data: given, or read from ``measured`` or [loop].measured; it must have the feature."""
    if isinstance(measured, Measured):
        meas = measured
    else:
        src = measured or cfg.measured_path
        if not src:
            raise SpecError("loop: give the measured data (--measured PATH or [loop].measured)")
        meas = load_measured(camp.resolve(src) if camp is not None else Path(src), cfg.measured)
    if cfg.feature not in meas.features:
        raise SpecError(f"loop: feature {cfg.feature!r} is not in the measured data ({', '.join(meas.features)})")
    return meas


def _setup(camp, meas: Measured, out: Path, cfg: LoopConfig) -> tuple[Setup, list[dict[str, Any]], list[str]]:
    """(Setup, the spec values of every measured condition, the statements so far)."""
    calibrated, cal_src = calibrated_parameters(camp, out, cfg)
    model = camp.model.with_values(calibrated, where="loop calibrated values: ")
    base = dict(model.params)
    cond_vals, st = condition_values(meas, cfg.covariates, validate=model.with_values, model=base)
    seeds = list(cfg.seeds or camp.seeds)
    if len(seeds) < 2:
        raise SpecError("loop: at least 2 seeds are needed (the seed-to-seed scatter is the yardstick); set "
                        "[loop].seeds or [campaign].seeds")
    setup = Setup(cfg, out, meas, calibrated, cal_src, model, base, list(meas.conditions["condition"]), seeds,
                  list(cfg.signature_seeds or seeds[:1]))
    return setup, cond_vals, [*meas.statements, *st]


def _nuisance(camp, setup: Setup) -> list[str]:
    """The calibrated parameters that re-calibration may re-fit: [loop].recalibrate, else the calibrated values,
    else the campaign's factors; each needs a non-zero number."""
    cfg, base = setup.cfg, setup.base
    nuis = list(cfg.recalibrate) if cfg.recalibrate is not None else \
        (list(setup.calibrated) if setup.calibrated else [f.name for f in camp.factors])
    for k in nuis:
        if not isinstance(base.get(k), (int, float)) or isinstance(base.get(k), bool) or base[k] == 0:
            raise SpecError(f"loop: cannot re-calibrate {k!r} (needs a non-zero numeric value)")
    return nuis


# ------------------------------------------------------------------ 2. residuals
def _baseline(setup: Setup, run: Runner) -> Baseline:
    """The calibrated model at every condition (packings added on demand), residuals, covariate tests, yardstick
    and, when nothing is structured, what could have been detected."""
    cfg = setup.cfg
    table = run("baseline", [({}, {})], setup.seeds)
    table, packings = add_packings(run, table, setup.meas, cfg, setup.labels, setup.seeds)
    res, tests, test_notes = _residuals_and_tests(setup, table)
    yard, power, power_notes = _significance(res[cfg.feature], tests[cfg.feature], cfg)
    run.journal.statements.extend([packings.statement(), *_no_peak_notes(table), *test_notes, *power_notes])
    return Baseline(cfg.feature, table, packings, res, tests, yard, power)


def _no_peak_notes(table: pd.DataFrame) -> list[str]:
    no_peak = int(table["has_peak"].map(lambda b: isinstance(b, (bool, np.bool_)) and not b).sum()) \
        if "has_peak" in table else 0
    if not no_peak:
        return []
    return [(f"{no_peak} baseline run(s) have no force peak (still rising at the end of the stroke: not cut); "
             f"their F_max is the end-of-stroke force")]


def _residuals_and_tests(setup: Setup,
                         table: pd.DataFrame) -> tuple[dict[str, Residuals], dict[str, CovariateTests], list[str]]:
    """(residuals, covariate tests, notes on the tests) of every simulated feature."""
    cfg, meas, labels = setup.cfg, setup.meas, setup.labels
    feats = [f for f in FEATURES if f in meas.features and f in table.columns
             and pd.to_numeric(table[f], errors="coerce").notna().any()]
    if cfg.feature not in feats:
        raise StatsError(f"loop: no simulated {cfg.feature} (every baseline run failed?)")
    res = {f: _residuals.residuals(f, meas, table) for f in feats}
    primary = res[cfg.feature]
    if not np.isfinite(primary.simulated).all():
        bad = [c for c, s in zip(labels, primary.simulated) if not math.isfinite(s)]
        raise StatsError(f"loop: every simulation of condition(s) {', '.join(bad)} failed; see "
                         f"{setup.out / 'loop' / 'runs' / 'baseline' / 'results.csv'}")
    untested = {k: meas.untested_note(k) for k in meas.unresolved}
    tests = {f: covariate_tests(res[f], meas.kinds, cfg.alpha, untested) for f in feats}
    # the untested covariates are in the measured data's statements
    notes = [f"{t.covariate}: {t.note}" for t in tests[cfg.feature].tests if t.note and t.covariate not in untested]
    if not tests[cfg.feature].testable:
        notes.append("no covariate could be tested (every covariate has one value, or there is no noise estimate): "
                     "the residual structure is unknown, so no effect is added")
    return res, tests, notes


def _significance(primary: Residuals, tests: CovariateTests,
                  cfg: LoopConfig) -> tuple[dict[str, Any], Detectability | None, list[str]]:
    """(yardstick, power statement when nothing is structured, their notes)."""
    yard = yardstick(primary)
    power, notes = None, []
    if not tests.structured and tests.testable and primary.noise.known:
        power = detectability(primary, tests, cfg.alpha, cfg.power, cfg.detect_residual)
        notes += power.statements()
    elif not tests.structured and tests.testable:
        notes.append("power: not computed (no noise estimate: the test uses the residuals' own scatter)")
    if tests.structured and yard.get("p_value") is not None and yard["p_value"] >= cfg.alpha:
        notes.append(f"a covariate test is significant but the residual spread is within the yardstick "
                     f"(Cochran Q p {yard['p_value']:.3g})")
    return yard, power, notes


def _not_attributed(tests: CovariateTests) -> str:
    if tests.testable:
        return "the residual is not significantly structured: no candidate was simulated and no effect is added"
    return "attribution skipped (the residual structure could not be tested)"


# ------------------------------------------------------------------ 3. attribution
def _sensitivity(setup: Setup, run: Runner, bl: Baseline,
                 nuis: Sequence[str]) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(J, J relative to the simulated means): the feature's finite-difference sensitivity to each parameter that
    re-calibration re-fits (paired to the baseline seeds); (None, None) when there is none."""
    if not nuis:
        return None, None
    cfg, base, h = setup.cfg, setup.base, setup.cfg.fd_step
    fd = run("sensitivity", [({"parameter": k}, {k: base[k] * (1 + h)}) for k in nuis], setup.sig_seeds)
    J = np.column_stack([paired_difference(fd[fd["parameter"] == k], bl.table, cfg.feature, setup.labels) / h
                         for k in nuis])
    return J, J / bl.primary.simulated[:, None]


def _attribute(setup: Setup, run: Runner, bl: Baseline,
               J: np.ndarray | None) -> tuple[Attribution, dict[str, Candidate], Runner]:
    """Every candidate effect's signature, scored against the residual; the empirical effect when no physical
    one can be selected. Returns the Runner to simulate on (with empirical_x when the empirical one was tried)."""
    cfg, primary = setup.cfg, bl.primary
    measured_keys = {k for cv in run.conditions for k in cv}
    plans = {c.name: c for c in candidates(setup.base, cfg.effects or None, cfg.effect_overrides, measured_keys)}
    signatures, idle = _signatures(setup, run, bl, plans)
    cv_s = primary.noise.cv_s if math.isfinite(primary.noise.cv_s) else 0.0
    sig_var = 2 * cv_s ** 2 * primary.simulated ** 2 / len(setup.sig_seeds)

    def score() -> Attribution:
        return attribute(primary.r, primary.noise.v, primary.noise.df, J, signatures, plans, sig_var,
                         bl.primary_tests.structured, cfg.alpha, cfg.ambiguity_margin, idle)

    attribution = score()
    if bl.primary_tests.structured:
        weak = [c for c in attribution.candidates if _too_weak(c, plans[c.name])]
        for c in weak:
            plans[c.name], signatures[c.name] = _probe_far(setup, run, bl, plans[c.name], c)
        attribution = score() if weak else attribution
    run.journal.statements.extend(attribution.statements)
    if bl.primary_tests.structured and cfg.empirical and not any(c.selectable for c in attribution.candidates):
        return _attribute_empirical(setup, run, bl, J, sig_var, attribution, plans)
    return attribution, plans, run


def _signatures(setup: Setup, run: Runner, bl: Baseline,
                plans: Mapping[str, Candidate]) -> tuple[dict[str, np.ndarray], dict[str, str]]:
    """(signature of each candidate at its moderate strength, {inert candidate: why}); inert candidates change no
    bond at any condition and are not simulated (signature 0)."""
    conds = run.spec_values()
    idle = {n: "no effect at these conditions: switched on, it changes no bond at any condition (e.g. every "
               "condition at its reference); not simulated" for n, p in plans.items() if inert(p, conds)}
    live = {n: p for n, p in plans.items() if n not in idle}
    signatures = {n: np.zeros(len(setup.labels)) for n in idle}
    for n, p in live.items():
        signatures[n] = _paired_run(setup, run, bl, f"signature/{n}", {"candidate": n}, p, p.moderate)
    if not plans:
        run.journal.statements.append("no candidate effects (all already on in the model, or none listed)")
    return {n: signatures[n] for n in plans}, idle


def _too_weak(score: CandidateScore, plan: Candidate) -> bool:
    """A simulated signature (not absorbed by re-calibration) that did not stand out of the replicate noise at the
    moderate strength, where a stronger probe inside the declared range is left."""
    return (math.isfinite(score.signature_p) and not score.testable and score.signature_norm > 0
            and not math.isclose(plan.far, plan.moderate))


def _probe_far(setup: Setup, run: Runner, bl: Baseline, plan: Candidate, score: CandidateScore,
               name: str | None = None) -> tuple[Candidate, np.ndarray]:
    """The candidate simulated again at the far end of its declared range, which becomes its probe strength: a
    signature too small for the replicate noise at the moderate strength is measured where it is largest (the
    paired noise stays the same)."""
    far = dataclasses.replace(plan, moderate=plan.far)
    g = _paired_run(setup, run, bl, name or f"signature/{plan.name}/far", {"candidate": plan.name}, far, far.moderate)
    run.journal.statements.append(
        f"{plan.name}: its signature at {plan.strength} = {plan.moderate:g} was not distinct from replicate noise "
        f"(p {score.signature_p:.2g}); simulated again at {far.moderate:g}, the end of its declared range")
    return far, g


def _attribute_empirical(setup: Setup, run: Runner, bl: Baseline, J: np.ndarray | None, sig_var: np.ndarray,
                         attribution: Attribution,
                         plans: dict[str, Candidate]) -> tuple[Attribution, dict[str, Candidate], Runner]:
    """The empirical effect along the most significant numeric covariate, simulated and scored, appended to the
    attribution (chosen if it explains the residual); later runs carry the covariate as empirical_x."""
    cfg, primary = setup.cfg, bl.primary
    emp = _empirical(bl.primary_tests, setup.meas, setup.base, cfg)
    if isinstance(emp, str):
        run.journal.statements.append(emp)
        return attribution, plans, run
    cov, plan = emp
    xs = setup.meas.conditions[cov].astype(float).to_numpy()
    run = dataclasses.replace(run, conditions=[{**cv, "empirical_x": float(x)} for cv, x in zip(run.conditions, xs)])

    def scored(plan: Candidate, g: np.ndarray) -> Attribution:
        return attribute(primary.r, primary.noise.v, primary.noise.df, J, {plan.name: g}, {plan.name: plan},
                         sig_var, bl.primary_tests.structured, cfg.alpha, cfg.ambiguity_margin)

    g = _paired_run(setup, run, bl, "empirical", {"candidate": plan.name}, plan, plan.moderate)
    ea = scored(plan, g)
    if _too_weak(ea.candidates[0], plan):
        plan, g = _probe_far(setup, run, bl, plan, ea.candidates[0], "empirical/far")
        ea = scored(plan, g)
    score = ea.candidates[0]
    what = _empirical_statement(cov, plan, score, ea.chosen)
    if ea.chosen and math.isfinite(attribution.beyond_p) and attribution.beyond_p >= cfg.alpha:
        what += (f"; the omnibus test beyond re-calibration (all directions, p {attribution.beyond_p:.3g}) is not "
                 f"significant, this one-direction test along {cov} is")
    run.journal.statements.append(what)
    attribution = dataclasses.replace(
        attribution, candidates=(*attribution.candidates, score), chosen=ea.chosen,
        statements=(*attribution.statements, what), signatures={**attribution.signatures, plan.name: np.asarray(g)})
    return attribution, {**plans, plan.name: plan}, run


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


def _empirical_statement(cov: str, plan: Candidate, score, chosen: str | None) -> str:
    if chosen:
        return (f"the residual is structured along {cov} and no library effect explains it; the EMPIRICAL effect "
                f"(bond {plan.strength.split('_')[1]} x exp({plan.strength} ({cov} - "
                f"{plan.on_values['empirical_ref']:.4g}) / {plan.on_values['empirical_scale']:.4g})) explains "
                f"{100 * score.explained_fraction:.1f} % of it (p {score.p_value:.3g}): it describes the trend, it "
                f"is not a physical explanation")
    return (f"the residual is structured along {cov} and no library effect explains it; an empirical trend along "
            f"{cov} does not explain it either" + (f" ({score.note})" if score.note else f" (p {score.p_value:.3g})"))


# ------------------------------------------------------------------ 4. add and re-calibrate
def _fit_variances(primary: Residuals) -> np.ndarray:
    """The fit weights: the noise of a model that matches the data (relative variances at the measured level), not
    of the baseline model (whose sim noise scales with its own, wrong, level); the noise where undefined."""
    y, sbar = primary.measured, primary.simulated
    with np.errstate(divide="ignore", invalid="ignore"):
        v_fit = (primary.noise.vm / y ** 2 + primary.noise.vs / sbar ** 2) * y ** 2
    return np.where(np.isfinite(v_fit) & (v_fit > 0), v_fit, primary.noise.v)


def _recalibrated(setup: Setup, run: Runner, bl: Baseline, plan: Candidate, attribution: Attribution,
                  jrel: np.ndarray | None, nuis_vals: Mapping[str, float], v_fit: np.ndarray) -> Recalibration:
    """The chosen effect's strength and the calibrated parameters re-fitted on the strength response (off,
    moderate and a few more strengths simulated), then confirmed by simulation when [loop].confirm."""
    primary = bl.primary
    score = next(c for c in attribution.candidates if c.name == plan.name)
    extra = _extra_strengths(plan, score.beta, setup.cfg)
    resp = _strength_response(setup, run, bl, plan, attribution.signatures[plan.name], extra)
    rec, _ = _recalibrate.recalibrate(plan.name, plan.strength, plan.off, setup.labels, primary.measured, v_fit,
                                      primary.simulated, resp, jrel, nuis_vals, plan.domain)
    run.journal.statements.extend(rec.statements)
    return _confirmed(setup, run, bl, plan, rec, nuis_vals) if setup.cfg.confirm else rec


def _extra_strengths(plan: Candidate, beta: float, cfg: LoopConfig) -> list[float]:
    """The strengths simulated besides off and moderate: [loop.effect.NAME].strengths, else a grid around the
    attribution's estimate; each within the effect's domain."""
    existing = [plan.off, plan.moderate]
    extra = [s for s in cfg.strengths.get(plan.name, ()) if all(not math.isclose(s, e) for e in existing)] \
        if plan.name in cfg.strengths else grid_strengths(plan, beta, existing, cfg.grid_points)
    lo, hi = sorted(plan.domain)
    for s in extra:
        if not lo <= s <= hi:
            raise SpecError(f"[loop.effect.{plan.name}].strengths: {s:g} is outside {lo:g}..{hi:g}")
    return extra


def _strength_response(setup: Setup, run: Runner, bl: Baseline, plan: Candidate, g_mod: np.ndarray,
                       extra: Sequence[float]) -> StrengthResponse:
    """The simulated feature at every condition against the effect's strength: off (the baseline), moderate (its
    signature) and each extra strength (paired to the baseline seeds)."""
    sbar = bl.primary.simulated
    grid, values = [plan.off, plan.moderate], [sbar, sbar + g_mod]
    for s in extra:
        grid.append(float(s))
        values.append(sbar + _paired_run(setup, run, bl, f"strength/{s:g}", {"strength": float(s)}, plan, s))
    return StrengthResponse(tuple(grid), np.vstack(values))


def _paired_run(setup: Setup, run: Runner, bl: Baseline, name: str, tag: dict[str, Any], plan: Candidate,
                strength: float) -> np.ndarray:
    """The candidate at ``strength`` on the signature seeds, as its change from the baseline per condition (paired
    seeds); not simulated where it is neutral (e.g. the size effect at its reference diameter): 0 there."""
    conds = run.spec_values()
    skip = neutral(plan, conds, strength)
    if skip.all():
        return np.zeros(len(skip))
    if skip.any():
        where = ", ".join(lab for lab, k in zip(setup.labels, skip) if k)
        run.journal.statements.append(f"{name}: not simulated at {where}, where it changes no bond (the baseline "
                                      f"runs stand for it; change 0)")
    seeds = {i: setup.sig_seeds for i in range(len(setup.labels)) if not skip[i]}
    table = run(name.split("/")[0], [(tag, plan.values(strength))], seeds, name=name)
    d = paired_difference(table, bl.table, setup.cfg.feature, setup.labels)
    return np.where(skip, 0.0, d)


def _confirmed(setup: Setup, run: Runner, bl: Baseline, plan: Candidate, rec: Recalibration,
               nuis_vals: Mapping[str, float]) -> Recalibration:
    """``rec`` with the simulated feature at the re-calibrated values (paired to the baseline when the confirmation
    seeds are baseline seeds), or unchanged with a statement when those values are not valid."""
    cfg = setup.cfg
    after_vals = {**plan.values(rec.estimate), **{k: rec.parameters[k] for k in nuis_vals}}
    try:
        setup.model.with_values(after_vals)
    except SpecError as exc:
        run.journal.statements.append(f"confirmation runs skipped: the re-calibrated values are not valid ({exc})")
        return rec
    cseeds = list(cfg.confirm_seeds or setup.seeds)
    conf = run("confirm", [({}, after_vals)], cseeds)
    if set(cseeds) <= set(setup.seeds):
        cm = bl.primary.simulated + paired_difference(conf, bl.table, cfg.feature, setup.labels)
    else:
        cm = conf[conf["status"] != "failed"].groupby("condition")[cfg.feature].mean() \
            .reindex(setup.labels).to_numpy(float)
    return dataclasses.replace(rec, confirmed=np.asarray(cm, float))


def _error_before(labels: Sequence[str], primary: Residuals, rec: Recalibration | None, jrel: np.ndarray | None,
                  v_fit: np.ndarray) -> dict[str, Any]:
    """The calibrated model's errors; with sensitivities, also re-calibrated without an effect, and cross-validated
    (leave one condition out)."""
    if rec is not None:
        return rec.error_before()
    y, sbar = primary.measured, primary.simulated
    eb = errors(labels, y, sbar)
    if jrel is not None:
        resp0 = StrengthResponse((0.0,), sbar[None, :])
        eb["recalibrated_without_effect"] = errors(labels, y, fit(y, v_fit, resp0, jrel, strength=0.0).predicted)
        eb["cv"] = errors(labels, y, loco(y, v_fit, resp0, jrel, strength=0.0))
    else:
        eb["cv"] = errors(labels, y, sbar)
        eb["cv"]["note"] = "nothing is re-fitted: the cross-validated error is the error itself"
    return eb
