"""The loop's steps in order (calib.loop's docstring): the calibrated model at the measured conditions, its
residuals and their structure, attribution to an effect, the effect re-calibrated, the errors before and after.

Each step takes the frozen Setup, the Runner (the simulations) and the results of the steps before it; statements
and run counts go to the Runner's Journal in the order they arise.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd

from ..errors import SpecError, StatsError
from . import recalibrate as _recalibrate, residuals as _residuals
from .attribution import Candidate, candidate, candidates, inert, neutral
from .compare import (Comparison, Effect, Level, Signature, Structure, compare, decide, eiv_fit, level_test,
                      paired_change, separating_condition, signature_noise, structure)
from ..run.rows import Simulate
from .config import LoopConfig
from .measured import FEATURES, Measured, load_measured
from .packings import add_packings
from .power import Detectability, Packings, detectability
from .recalibrate import Recalibration, StrengthResponse, errors, fit, grid_strengths, loco, strength_interval
from .residuals import CovariateTests, Residuals, condition_values, covariate_tests, yardstick
from .result import LoopResult, write_outputs
from .runner import Journal, Runner
from .validate import Inputs as ValidationInputs, Validation, nested_loo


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
    level: Level
    structure: Structure

    @property
    def structured(self) -> bool:
        return self.structure.structured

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
    plans: dict[str, Candidate] = {}
    comp, probes, rec = None, Probes(), None
    J = jrel = uJ = None
    explain = bl.structured or cfg.attribute_always
    if explain or bl.level.off:
        J, jrel, uJ = _sensitivity(setup, run, bl, nuis)
    if explain:
        comp, plans, probes, run = _attribute(setup, run, bl, J, uJ)
    else:
        run.journal.statements.append(_not_attributed(bl))
    v_fit = _fit_variances(bl.primary)
    nuis_vals = {k: float(base[k]) for k in nuis} if J is not None else {}
    if comp is not None and comp.best:
        rec = _recalibrated(setup, run, bl, plans[comp.best], comp, probes, jrel, nuis_vals, v_fit)
        rec = _kept(rec, plans[comp.best], v_fit, run.journal.statements)
    eb = _error_before(setup.labels, bl.primary, rec, jrel, v_fit)
    val = _validation(setup, bl, plans, probes, comp, J, uJ, jrel, v_fit)
    noise = _noise_summary(setup, bl, plans, probes, comp, J, uJ)
    result = LoopResult(cfg.feature, setup.meas, bl.residuals, bl.tests, bl.yardstick, rec, plans,
                        dict(setup.calibrated), setup.cal_src, tuple(nuis_vals), eb,
                        tuple(dict.fromkeys(run.journal.statements)), run.journal.runs, cfg.covariates,
                        tuple(run.conditions), dict(cfg.measured.resolution), bl.packings, bl.power,
                        bl.level, bl.structure, comp, val, noise)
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
        meas = dataclasses.replace(meas, source=_shown_path(meas.source))
    if cfg.feature not in meas.features:
        raise SpecError(f"loop: feature {cfg.feature!r} is not in the measured data ({', '.join(meas.features)})")
    return meas


def _shown_path(path: str) -> str:
    """A path as the user would type it: relative to the working folder when it lies below it."""
    rel = os.path.relpath(path) if os.path.isabs(path) else os.path.normpath(path)
    return path if rel.startswith("..") else rel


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
    lev, struct = gate(res[cfg.feature], tests[cfg.feature], cfg.alpha)
    yard, power, power_notes = _significance(res[cfg.feature], tests[cfg.feature], cfg, struct.structured)
    run.journal.statements.extend([packings.statement(), *_no_peak_notes(table), *test_notes, *power_notes,
                                   lev.sentence(), struct.sentence()])
    return Baseline(cfg.feature, table, packings, res, tests, yard, power, lev, struct)


def gate(primary: Residuals, tests: CovariateTests, alpha: float, mask: np.ndarray | None = None,
         ) -> tuple[Level, Structure]:
    """Level first (is the model off everywhere?), then the structure beyond it: an omnibus test and every tested
    covariate's trend beyond the level, Holm over all (on the conditions in ``mask``)."""
    m = np.ones(len(primary.r), bool) if mask is None else mask
    r, v, sbar, df = primary.r[m], primary.noise.v[m], primary.simulated[m], primary.noise.df
    lev = level_test(r, v, sbar, df, alpha)  # undefined (NaN) without a noise estimate
    covs = {t.covariate: (primary.covariates[t.covariate].to_numpy()[m], t.kind) for t in tests.tested}
    return lev, structure(r, v, sbar, df, lev, covs, alpha, tests.tested)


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


def _significance(primary: Residuals, tests: CovariateTests, cfg: LoopConfig,
                  structured: bool) -> tuple[dict[str, Any], Detectability | None, list[str]]:
    """(yardstick, power statement when nothing is structured, their notes)."""
    yard = yardstick(primary)
    power, notes = None, []
    if not structured and tests.testable and primary.noise.known:
        power = detectability(primary, tests, cfg.alpha, cfg.power, cfg.detect_residual)
        notes += power.statements()
    elif not structured and tests.testable:
        notes.append("power: not computed (no noise estimate: the test uses the residuals' own scatter)")
    if tests.structured and yard.get("p_value") is not None and yard["p_value"] >= cfg.alpha:
        notes.append(f"a covariate test is significant but the residual spread is within the yardstick "
                     f"(Cochran Q p {yard['p_value']:.3g})")
    return yard, power, notes


def _not_attributed(bl: Baseline) -> str:
    if bl.structure.testable:
        return "the residual is not significantly structured beyond its level: no candidate was simulated and no " \
               "effect is added"
    return "attribution skipped (the residual structure could not be tested)"


# ------------------------------------------------------------------ 3. attribution
def _sensitivity(setup: Setup, run: Runner, bl: Baseline, nuis: Sequence[str]) -> tuple[np.ndarray | None, ...]:
    """(J, J relative to the simulated means, J's paired variance): the feature's finite-difference sensitivity to
    each parameter that re-calibration re-fits, paired to the baseline on at least 3 of its seeds (the signature
    seeds, then [loop].seeds) so that its noise is measured: the unpaired bound on one packing would outweigh the
    measurement's and hide any structure beyond the level; Nones when there is none."""
    if not nuis:
        return None, None, None
    cfg, base, h = setup.cfg, setup.base, setup.cfg.fd_step
    seeds = [*setup.sig_seeds, *_more_seeds(setup)][:max(3, len(setup.sig_seeds))]
    fd = run("sensitivity", [({"parameter": k}, {k: base[k] * (1 + h)}) for k in nuis], seeds)
    parts = [paired_change(fd[fd["parameter"] == k], bl.table, cfg.feature, setup.labels) for k in nuis]
    J = np.column_stack([p[0] / h for p in parts])
    fallback = _unpaired_var(bl, len(seeds))
    uJ = np.column_stack([signature_noise(p[1], p[2], fallback)[0] / h ** 2 for p in parts])
    return J, J / bl.primary.simulated[:, None], uJ


def _unpaired_var(bl: Baseline, m: int) -> np.ndarray:
    """The variance of a change measured on m packings without pairing: 2 cv_s^2 sbar^2 / m (an upper bound)."""
    cv_s = bl.primary.noise.cv_s if math.isfinite(bl.primary.noise.cv_s) else 0.0
    return 2 * cv_s ** 2 * bl.primary.simulated ** 2 / max(m, 1)


@dataclass
class Probes:
    """Every simulated strength of every candidate: name -> [(strength, change, variance, packings)]."""

    runs: dict[str, list[tuple[float, np.ndarray, np.ndarray, np.ndarray]]] = dataclasses.field(default_factory=dict)
    tables: dict[tuple[str, float], pd.DataFrame | None] = dataclasses.field(default_factory=dict)
    empirical_x: str | None = None  # the covariate the empirical trend follows

    def add(self, name: str, s: float, g: tuple[np.ndarray, np.ndarray, np.ndarray, pd.DataFrame | None]) -> None:
        """The runs of ``name`` at strength s (replacing those at the same strength: a probe extended)."""
        self.runs[name] = [p for p in self.runs.get(name, []) if not math.isclose(p[0], s)] + [(float(s), *g[:3])]
        self.tables[(name, float(s))] = g[3]

    def seeds(self, name: str) -> list[int]:
        """The packings of the candidate's probe simulated on most of them (its later strengths use the same, so
        that their noise is paired alike); empty when none was simulated."""
        sets = [sorted(set(t["seed"].astype(int))) for (n, _), t in self.tables.items() if n == name and t is not None]
        return max(sets, key=len, default=[])

    def strongest(self, name: str) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
        return max(self.runs[name], key=lambda p: float(np.nansum(np.abs(p[1]))))

    def response(self, plan: Candidate, sbar: np.ndarray) -> StrengthResponse:
        """The simulated feature against strength through off and every simulated strength (none discarded)."""
        pts = {plan.off: (sbar, np.zeros(len(sbar)))}
        for s, g, u, _ in self.runs.get(plan.name, []):
            pts[s] = (sbar + g, np.nan_to_num(u))
        grid = tuple(sorted(pts))
        return StrengthResponse(grid, np.vstack([pts[s][0] for s in grid]), np.vstack([pts[s][1] for s in grid]))


def _attribute(setup: Setup, run: Runner, bl: Baseline, J: np.ndarray | None, uJ: np.ndarray | None,
               ) -> tuple[Comparison, dict[str, Candidate], Probes, Runner]:
    """Every candidate effect's signature (probed again toward the residual's sign and on more paired packings
    while too noisy to test), the empirical trend along the most significant numeric covariate, all scored as
    models of the residual (calib.loop.compare) beside re-calibration alone."""
    cfg = setup.cfg
    measured_keys = {k for cv in run.conditions for k in cv}
    plans = {c.name: c for c in candidates(setup.base, cfg.effects or None, cfg.effect_overrides, measured_keys)}
    probes, idle = Probes(), _idle(plans, run)
    for n, p in plans.items():
        if n not in idle:
            probes.add(n, p.moderate, _paired_run(setup, run, bl, f"signature/{n}", {"candidate": n}, p, p.moderate))
    if not plans:
        run.journal.statements.append("no candidate effects (all already on in the model, or none listed)")
    if bl.structured and cfg.empirical:
        run = _empirical_probe(setup, run, bl, plans, probes)
    for n in [n for n in plans if n not in idle]:
        _strengthen(setup, run, bl, plans, probes, n, J, uJ)
    models, comp = _compare(setup, bl, plans, probes, idle, J, uJ)
    if _pair_contenders(setup, run, bl, plans, probes, models, comp):
        models, comp = _compare(setup, bl, plans, probes, idle, J, uJ)
    best = [f"{comp.best} is {comp.verdict(comp.model(comp.best))}"] if comp.best else []
    run.journal.statements.extend([*_scope(bl, J), *best, *comp.statements])
    if comp.best and plans[comp.best].kind == "empirical":
        plan = plans[comp.best]
        cov = probes.empirical_x
        run.journal.statements.append(
            f"the residual is structured along {cov} and no library effect explains it; the EMPIRICAL effect (bond "
            f"{plan.strength.split('_')[1]} x exp({plan.strength} ({cov} - {plan.on_values['empirical_ref']:.4g}) / "
            f"{plan.on_values['empirical_scale']:.4g})) describes the trend, it is not a physical explanation")
    return comp, plans, probes, run


def _scored(primary: Residuals) -> np.ndarray:
    """The conditions the comparison scores: a finite residual and a positive noise."""
    return np.isfinite(primary.r) & (primary.noise.v > 0)


def _scope(bl: Baseline, J: np.ndarray | None) -> list[str]:
    """What limits the comparison: conditions left out, and no or one residual dimension beyond re-calibration
    (as many calibrated parameters as conditions, or one fewer: the candidates cannot be discriminated)."""
    keep = _scored(bl.primary)
    out = [f"{int((~keep).sum())} condition(s) left out of the attribution (failed runs or no noise)"] \
        if (~keep).any() else []
    Jk = J[keep & np.all(np.isfinite(J), axis=1)] if J is not None and J.size else np.zeros((0, 0))
    d = int(keep.sum()) - (int(np.linalg.matrix_rank(Jk)) if Jk.size else 0)
    if d <= 0:
        out.append("no residual dimension is left after re-calibration (as many calibrated parameters as "
                   "conditions): nothing to attribute")
    elif d == 1:
        out.append("one residual dimension is left after re-calibration: every candidate with a signature "
                   "explains it fully, so candidates cannot be discriminated (add conditions)")
    return out


def _idle(plans: Mapping[str, Candidate], run: Runner) -> dict[str, str]:
    conds = run.spec_values()
    return {n: "no effect at these conditions: switched on, it changes no bond at any condition (e.g. every "
               "condition at its reference); not simulated" for n, p in plans.items() if inert(p, conds)}


def _effect(name: str, plan: Candidate, probes: Probes, bl: Baseline, note: str = "") -> Effect:
    """The comparison's view of a candidate: its strongest probe with that probe's paired noise (what its test
    uses) and every other simulated strength whose noise is of the same kind (measured over paired packings, or
    all bounded): a probe on one packing, whose noise is only bounded, beside measured ones would dilute them. The
    re-calibration's strength response uses every probe."""
    if note or name not in probes.runs:
        z = np.zeros(len(bl.primary.r))
        return Effect(name, plan.strength, plan.off, plan.moderate, 0, plan.kind, Signature(plan.moderate, z, z, 0),
                      note or "not simulated")
    strongest = probes.strongest(name)

    def signature(s: float, g: np.ndarray, var: np.ndarray, m: np.ndarray) -> Signature:
        neutral_at = np.isclose(g, 0) & (m == 0)
        u, df, paired = signature_noise(var, m, _unpaired_var(bl, int(max(m.max(), 1))), neutral_at)
        return Signature(s, np.nan_to_num(g), u, df, paired)

    top = signature(*strongest)
    others = tuple(o for o in (signature(*p) for p in probes.runs[name] if not math.isclose(p[0], strongest[0])
                               and not math.isclose(p[0], plan.off)) if o.paired == top.paired)
    sign = 0 if plan.two_sided else 1
    return Effect(name, plan.strength, plan.off, strongest[0], sign, plan.kind, top, others=others)


def _compare(setup: Setup, bl: Baseline, plans: Mapping[str, Candidate], probes: Probes, idle: Mapping[str, str],
             J, uJ) -> tuple[list, Comparison]:
    primary = bl.primary
    keep = _scored(primary)
    effs = [_effect(n, p, probes, bl, idle.get(n, "")) for n, p in plans.items()]
    cat = {t.covariate: primary.covariates[t.covariate].to_numpy()[keep] for t in bl.primary_tests.tested
           if t.kind == "categorical"}
    models = compare(primary.r[keep], primary.noise.v[keep], primary.noise.df,
                     None if J is None else J[keep], None if uJ is None else uJ[keep], [e.sliced(keep) for e in effs],
                     setup.cfg.alpha, primary.simulated[keep], cat)
    comp = decide(models, setup.cfg.alpha, structured=bl.structured)
    if comp.ambiguous_with:
        comp = dataclasses.replace(comp, separate=_separate(setup, bl, comp, effs, J))
    return models, comp


def _separate(setup: Setup, bl: Baseline, comp: Comparison, effs: Sequence[Effect], J) -> str:
    """Where the two best ambiguous models' fitted patterns differ most, and how many specimens would tell them."""
    a, b = (comp.model(n) for n in comp.ambiguous_with[:2])
    by = {e.name: e for e in effs}

    def fitted(m) -> np.ndarray:
        base = np.zeros(len(bl.primary.r)) if J is None else J @ np.asarray(m.delta)
        return base + m.beta * by[m.name].signature.g

    p = bl.primary
    return separating_condition(setup.labels, fitted(a), fitted(b), p.measured, p.noise.cv_m, p.noise.vs)


def _strengthen(setup: Setup, run: Runner, bl: Baseline, plans: dict[str, Candidate], probes: Probes, name: str,
                J, uJ) -> None:
    """A signature too noisy to test is measured before it is set aside: one that rests on one packing's unpaired
    noise bound is first simulated at its moderate strength on more paired packings (up to
    [loop].max_signature_seeds), where the response is still near linear; one still not distinct then at the end of
    its range on the side the residual asks for, on the same packings, and on more paired packings there if it has
    not had them."""
    plan = plans[name]
    e = _effect(name, plan, probes, bl)
    if _testable(e, setup.cfg.alpha):
        return
    if not e.signature.paired and _more_seeds(setup):
        p0 = e.signature.test()[1]
        n = _extend(setup, run, bl, plan, probes, plan.moderate, f"signature/{name}/more")
        e = _effect(name, plan, probes, bl)
        run.journal.statements.append(
            f"{name}: its signature at {plan.strength} = {plan.moderate:g} rested on one packing's unpaired noise "
            f"bound (p {p0:.2g}); simulated on {n} paired packings per condition: p {e.signature.test()[1]:.2g}")
        if _testable(e, setup.cfg.alpha):
            return
    far = _far_toward(plan, e, bl, J, uJ)
    if far is not None and all(not math.isclose(far, s) for s, *_ in probes.runs[name]):
        probes.add(name, far, _paired_run(setup, run, bl, f"signature/{name}/far", {"candidate": name}, plan, far,
                                          probes.seeds(name) or None))
        run.journal.statements.append(
            f"{name}: its signature at {plan.strength} = {plan.moderate:g} was not distinct from its paired noise "
            f"(p {e.signature.test()[1]:.2g}); simulated again at {far:g}, the end of its declared range on the side "
            f"the residual asks for")
        e = _effect(name, plan, probes, bl)
    if not _testable(e, setup.cfg.alpha) and len(probes.seeds(name)) <= len(setup.sig_seeds) and _more_seeds(setup):
        n = _extend(setup, run, bl, plan, probes, e.signature.strength, f"signature/{name}/more")
        run.journal.statements.append(f"{name}: still not distinct at {e.signature.strength:g}; simulated on {n} "
                                      f"paired packings per condition")
        e = _effect(name, plan, probes, bl)
    if not _testable(e, setup.cfg.alpha):
        run.journal.statements.append(f"{name}: could not be tested (signature p {e.signature.test()[1]:.2g} on its "
                                      f"paired noise): set aside, not ruled out")


def _pair_contenders(setup: Setup, run: Runner, bl: Baseline, plans: Mapping[str, Candidate], probes: Probes,
                     models, comp: Comparison) -> bool:
    """The effects in contention (Akaike weight at least a tenth of the best effect's) whose signature rests on an
    unpaired noise bound (fewer than 2 signature packings) are simulated on more paired packings, up to
    [loop].max_signature_seeds from [loop].seeds, at every strength simulated so far: their noise is then measured,
    not bounded, and every probe enters the fit (_effect). True if any was."""
    eff = [m for m in models if m.kind in ("physical", "empirical") and m.name in probes.runs]
    top = max((m.weight for m in eff), default=0.0)
    done = False
    for m in eff:
        e = _effect(m.name, plans[m.name], probes, bl)
        if m.weight < 0.1 * top or e.signature.paired or not _more_seeds(setup):
            continue
        strengths = sorted((p[0] for p in probes.runs[m.name]), key=lambda s: -abs(s - e.off))
        for k, s in enumerate(strengths):
            n = _extend(setup, run, bl, plans[m.name], probes, s, f"signature/{m.name}/paired" + (f"/{k}" if k else ""))
        run.journal.statements.append(f"{m.name}: in contention (Akaike weight {m.weight:.2f}) on an unpaired noise "
                                      f"bound; simulated on {n} paired packings per condition"
                                      + (f" at each of its {len(strengths)} strengths" if len(strengths) > 1 else ""))
        done = True
    return done


def _more_seeds(setup: Setup) -> list[int]:
    """The seeds of [loop].seeds a signature may add to its own, up to [loop].max_signature_seeds in all (their
    baseline runs exist, so the new runs are paired)."""
    room = max(0, setup.cfg.max_signature_seeds - len(setup.sig_seeds))
    return [s for s in setup.seeds if s not in setup.sig_seeds][:room]


def _extend(setup: Setup, run: Runner, bl: Baseline, plan: Candidate, probes: Probes, strength: float,
            name: str) -> int:
    """The candidate's probe at ``strength`` simulated on _more_seeds too (only those are run; the probe's earlier
    runs are kept); returns the paired packings per condition it then rests on."""
    more = _more_seeds(setup)
    probes.add(plan.name, strength, _paired_run(setup, run, bl, name, {"candidate": plan.name}, plan, strength, more,
                                                probes.tables.get((plan.name, strength))))
    return len(setup.sig_seeds) + len(more)


def _testable(e: Effect, alpha: float) -> bool:
    p = e.signature.test()[1]
    return bool(math.isfinite(p) and p < alpha)


def _far_toward(plan: Candidate, e: Effect, bl: Baseline, J, uJ) -> float | None:
    """The end of the declared range on the side of off that the residual asks for (the fitted beta's sign)."""
    lo, hi = sorted(plan.domain)
    if not plan.two_sided:
        return plan.far
    keep = _scored(bl.primary)
    beta = eiv_fit(bl.primary.r[keep], bl.primary.noise.v[keep], None if J is None else J[keep],
                   None if uJ is None else uJ[keep], e.signature.g[keep], e.signature.u[keep])[1]
    up = (plan.moderate - plan.off) * beta >= 0
    return hi if up else lo


def _empirical_probe(setup: Setup, run: Runner, bl: Baseline, plans: dict[str, Candidate], probes: Probes) -> Runner:
    """The empirical trend along the most significant numeric covariate, simulated like a candidate (it is scored
    beside them); later runs carry the covariate as empirical_x."""
    emp = _empirical(bl.primary_tests, setup.meas, setup.base, setup.cfg)
    if isinstance(emp, str):
        run.journal.statements.append(emp)
        return run
    cov, plan = emp
    xs = setup.meas.conditions[cov].astype(float).to_numpy()
    run = dataclasses.replace(run, conditions=[{**cv, "empirical_x": float(x)} for cv, x in zip(run.conditions, xs)])
    plans[plan.name] = plan
    probes.empirical_x = cov
    probes.add(plan.name, plan.moderate,
               _paired_run(setup, run, bl, "empirical", {"candidate": plan.name}, plan, plan.moderate))
    run.journal.statements.append(f"the empirical trend along {cov} is scored beside the library's effects: it "
                                  f"describes a trend, it explains nothing")
    return run


def _empirical(tests: CovariateTests, meas: Measured, base: Mapping[str, Any],
               cfg: LoopConfig) -> tuple[str, Candidate] | str:
    """(covariate, plan) of the empirical effect along the numeric covariate with the smallest trend p (empirical_ref its
    mean, empirical_scale its spread over the conditions), or a statement why there is none. Its probe goes the way
    the residual trends (a residual falling along the covariate asks for a strength that falls with it), unless
    [loop.effects.empirical] sets one."""
    from .. import effects

    sig = sorted((t for t in tests.tests if math.isfinite(t.p_value)), key=lambda t: t.p_value)
    num = [t for t in sig if t.kind == "numeric"]
    if not num:
        names = ", ".join(t.covariate for t in sig)
        return (f"the residual is structured along {names} (categorical) and no library effect explains it; the "
                f"empirical effect follows numeric covariates only")
    cov = num[0].covariate
    x = meas.conditions[cov].astype(float)
    o = dict(cfg.effect_overrides.get("empirical", {}))
    on = {"empirical_ref": float(x.mean()), "empirical_scale": float(x.max() - x.min()), **(o.get("on") or {})}
    plan = candidate(effects.registry()["empirical"], base, o.get("strength"), o.get("moderate"), on)
    if o.get("moderate") is None and math.isfinite(num[0].slope) and num[0].slope != 0:
        plan = dataclasses.replace(plan, moderate=plan.off + math.copysign(abs(plan.moderate - plan.off),
                                                                           num[0].slope))
    return cov, plan


# ------------------------------------------------------------------ 4. add and re-calibrate
def _fit_variances(primary: Residuals) -> np.ndarray:
    """The fit weights: the noise of a model that matches the data (relative variances at the measured level), not
    of the baseline model (whose sim noise scales with its own, wrong, level); the noise where undefined."""
    y, sbar = primary.measured, primary.simulated
    with np.errstate(divide="ignore", invalid="ignore"):
        v_fit = (primary.noise.vm / y ** 2 + primary.noise.vs / sbar ** 2) * y ** 2
    return np.where(np.isfinite(v_fit) & (v_fit > 0), v_fit, primary.noise.v)


def _recalibrated(setup: Setup, run: Runner, bl: Baseline, plan: Candidate, comp: Comparison, probes: Probes,
                  jrel: np.ndarray | None, nuis_vals: Mapping[str, float], v_fit: np.ndarray) -> Recalibration:
    """The chosen effect's strength and the calibrated parameters re-fitted on the strength response (off and every
    simulated strength, a few more around the comparison's estimate on the packings of its most-paired probe), with
    the strength's profile-likelihood interval; then confirmed by simulation when [loop].confirm."""
    primary, m = bl.primary, comp.model(plan.name)
    probe = probes.strongest(plan.name)[0]
    linear = dataclasses.replace(plan, moderate=probe)
    existing = [plan.off, *(s for s, *_ in probes.runs[plan.name])]
    for s in _extra_strengths(linear, m.beta, setup.cfg, existing):
        probes.add(plan.name, s, _paired_run(setup, run, bl, f"strength/{s:g}", {"strength": float(s)}, plan, s,
                                             probes.seeds(plan.name) or None))
    resp = probes.response(plan, primary.simulated)
    rec, _ = _recalibrate.recalibrate(plan.name, plan.strength, plan.off, setup.labels, primary.measured, v_fit,
                                      primary.simulated, resp, jrel, nuis_vals, plan.domain)
    rec = dataclasses.replace(rec, ci95=strength_interval(primary.measured, v_fit, resp, jrel, primary.noise.df))
    run.journal.statements.extend(rec.statements)
    if not setup.cfg.confirm:
        return rec
    rec = _confirmed(setup, run, bl, plan, rec, nuis_vals)
    return _secant_step(setup, run, bl, plan, rec, resp, jrel, nuis_vals, v_fit)


SECANT_FROM = 0.25  # the relative change of a calibrated parameter from which a missed confirmation takes a secant step


def _secant_step(setup: Setup, run: Runner, bl: Baseline, plan: Candidate, rec: Recalibration,
                 resp: StrengthResponse, jrel: np.ndarray | None, nuis_vals: Mapping[str, float],
                 v_fit: np.ndarray) -> Recalibration:
    """When the confirmation runs miss the interpolant beyond the simulation's noise (sum (c - a)^2 / u above its
    chi-square 95 % point on the conditions; u = the confirmation's paired variance (confirmed on one packing: the
    response's per-packing paired scatter) + the strength response's at s*, v_fit where neither is known) because
    the calibrated parameters moved beyond the linear range of their finite-difference sensitivities: one secant step (`secant_sensitivity`), the (s, delta) fit and its interval redone on
    the updated J and confirmed again; the confirmation nearer the data (weighted SSE) is kept, and both are stated.
    Both sides of c - a are simulations on the same packings, so the measurement's noise is not part of u. Only when
    some |delta| >= SECANT_FROM: below it the tangent's error (second order in delta) is small, a miss is the strength
    interpolant's, and a secant through a short delta would be ill-conditioned."""
    from scipy import stats

    if rec.confirmed is None or jrel is None or not jrel.size:
        return rec
    c, a, y = rec.confirmed, rec.after, rec.measured
    vr = resp.variance(rec.estimate)  # of the response's mean change over the signature packings
    cv = rec.confirmed_var if rec.confirmed_var is not None else np.full(len(c), np.nan)
    cv = np.where(np.isfinite(cv), cv, vr * len(setup.sig_seeds))  # one packing: the per-packing paired scatter
    u = cv + vr
    u = np.where(np.isfinite(u) & (u > 0), u, v_fit)
    ok = np.isfinite(c) & np.isfinite(a) & np.isfinite(u)
    miss = float(np.sum((c - a)[ok] ** 2 / u[ok]))
    delta = np.array([rec.delta[k] for k in nuis_vals], float)
    if not ok.any() or miss <= stats.chi2.ppf(0.95, int(ok.sum())) or np.abs(delta).max() < SECANT_FROM:
        return rec
    j1 = _recalibrate.secant_sensitivity(jrel, delta, resp.predict(rec.estimate), c)
    new, _ = _recalibrate.recalibrate(plan.name, plan.strength, plan.off, setup.labels, y, v_fit,
                                      bl.primary.simulated, resp, j1, nuis_vals, plan.domain)
    new = dataclasses.replace(new, ci95=strength_interval(y, v_fit, resp, j1, bl.primary.noise.df))
    new = _confirmed(setup, run, bl, plan, new, nuis_vals)
    if new.confirmed is None:
        return rec

    def sse(x: np.ndarray) -> float:
        m = np.isfinite(x) & np.isfinite(v_fit)
        return float(np.sum((y - x)[m] ** 2 / v_fit[m]))

    keep = new if sse(new.confirmed) < sse(c) else rec
    moved = ", ".join(f"{k} {100 * rec.delta[k]:+.0f} % -> {100 * new.delta[k]:+.0f} %" for k in nuis_vals)
    note = (f"the confirmation runs missed the interpolant (chi-square {miss:.3g} on {int(ok.sum())} conditions): "
            f"one secant step on the sensitivities through them ({moved}; {plan.strength} {rec.estimate:.4g} -> "
            f"{new.estimate:.4g}) and confirmed again: weighted SSE {sse(c):.3g} -> {sse(new.confirmed):.3g}; "
            f"{'the second' if keep is new else 'the first'} is kept")
    run.journal.statements.append(note)
    return dataclasses.replace(keep, statements=(*keep.statements, note))


def _kept(rec: Recalibration, plan: Candidate, v_fit: np.ndarray, statements: list[str]) -> Recalibration | None:
    """The re-calibrated effect, or None when its strength's interval holds its off value or its confirmation runs
    are no better than re-calibration alone within the noise (weighted chi-square gain < 2, the AIC price of its
    parameter)."""
    lo, hi = rec.ci95 or (math.nan, math.nan)
    if min(lo, hi) <= plan.off <= max(lo, hi):
        statements.append(f"{plan.name}: its re-calibrated {plan.strength} = {rec.estimate:.4g} has a 95 % interval "
                          f"{lo:.4g} .. {hi:.4g} that holds its off value {plan.off:g}: not added (re-calibration "
                          f"alone stands)")
        return None
    if rec.confirmed is not None:
        y = rec.measured
        ok = np.isfinite(rec.confirmed) & np.isfinite(rec.nuisance_only)
        gain = float(np.sum((y - rec.nuisance_only)[ok] ** 2 / v_fit[ok]) - np.sum((y - rec.confirmed)[ok] ** 2
                                                                                      / v_fit[ok]))
        if gain < 2:
            statements.append(f"{plan.name}: the confirmation runs are no better than re-calibration alone within "
                              f"the noise (weighted chi-square gain {gain:.3g} < 2): not added")
            return None
    return rec


def _extra_strengths(plan: Candidate, beta: float, cfg: LoopConfig, existing: Sequence[float]) -> list[float]:
    """The strengths simulated besides those already run: [loop.effect.NAME].strengths, else a grid around the
    comparison's estimate; each within the effect's domain."""
    extra = [s for s in cfg.strengths.get(plan.name, ()) if all(not math.isclose(s, e) for e in existing)] \
        if plan.name in cfg.strengths else grid_strengths(plan, beta, existing, cfg.grid_points)
    lo, hi = sorted(plan.domain)
    for s in extra:
        if not lo <= s <= hi:
            raise SpecError(f"[loop.effect.{plan.name}].strengths: {s:g} is outside {lo:g}..{hi:g}")
    return extra


def _paired_run(setup: Setup, run: Runner, bl: Baseline, name: str, tag: dict[str, Any], plan: Candidate,
                strength: float, seeds: Sequence[int] | None = None,
                prior: pd.DataFrame | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray, pd.DataFrame | None]:
    """The candidate at ``strength`` on the signature seeds (or ``seeds``, added to the ``prior`` runs), as its
    paired change from the baseline per condition with that change's variance, the packings it rests on and the
    runs; not simulated where it is neutral (e.g. the size effect at its reference diameter): change 0 there."""
    conds = run.spec_values()
    L = len(setup.labels)
    skip = neutral(plan, conds, strength)
    if skip.all():
        return np.zeros(L), np.zeros(L), np.zeros(L), None
    if skip.any() and prior is None:
        where = ", ".join(lab for lab, k in zip(setup.labels, skip) if k)
        run.journal.statements.append(f"{name}: not simulated at {where}, where it changes no bond (the baseline "
                                      f"runs stand for it; change 0)")
    use = list(seeds or setup.sig_seeds)
    table = run(name.split("/")[0], [(tag, plan.values(strength))], {i: use for i in range(L) if not skip[i]},
                name=name)
    if prior is not None:
        table = pd.concat([prior, table], ignore_index=True)
    d, var, m = paired_change(table, bl.table, setup.cfg.feature, setup.labels)
    return np.where(skip, 0.0, d), np.where(skip, 0.0, var), np.where(skip, 0.0, m), table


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
        d, var, _ = paired_change(conf, bl.table, cfg.feature, setup.labels)
        cm = bl.primary.simulated + d
    else:
        g = conf[conf["status"] != "failed"].groupby("condition")[cfg.feature]
        cm = g.mean().reindex(setup.labels).to_numpy(float)
        var = (g.var(ddof=1) / g.count()).reindex(setup.labels).to_numpy(float)
    return dataclasses.replace(rec, confirmed=np.asarray(cm, float), confirmed_var=np.asarray(var, float))


def _validation(setup: Setup, bl: Baseline, plans: Mapping[str, Candidate], probes: Probes,
                comp: Comparison | None, J, uJ, jrel, v_fit: np.ndarray) -> Validation | None:
    """The nested leave-one-condition-out of calib.loop.validate on this run's simulations (None when a condition
    has no finite residual)."""
    p = bl.primary
    if not (np.isfinite(p.r).all() and np.all(p.noise.v > 0)):
        return None
    num = sorted((t for t in bl.primary_tests.tested if t.kind == "numeric"), key=lambda t: t.p_value)
    cov = num[0].covariate if num else None
    x = setup.meas.conditions[cov].astype(float).to_numpy() if cov else None
    names = [n for n in plans if n in probes.runs] if comp is not None else []

    def fold_gate(m: np.ndarray):
        return gate(p, bl.primary_tests, setup.cfg.alpha, m)

    inp = ValidationInputs(tuple(setup.labels), p.measured, p.simulated, p.noise.v, p.noise.df, v_fit, J, uJ, jrel,
                           tuple(_effect(n, plans[n], probes, bl) for n in names),
                           {n: probes.response(plans[n], p.simulated) for n in names}, x, cov, fold_gate,
                           setup.cfg.alpha)
    return nested_loo(inp)


SCENARIOS = ((0.05, 10), (0.05, 30), (0.10, 10), (0.10, 30), (0.20, 10), (0.20, 30))


def _noise_summary(setup: Setup, bl: Baseline, plans: Mapping[str, Candidate], probes: Probes,
                   comp: Comparison | None, J, uJ) -> dict[str, Any]:
    """Where every noise comes from; without a measurement noise, how the decision changes for an assumed specimen
    cv at n specimens per condition (SCENARIOS), on the same simulations."""
    p, cfg = bl.primary, setup.cfg
    has_vm = bool(np.any(p.noise.vm > 0))
    source = "assumed" if cfg.measured.assumed_cv is not None else ("given" if has_vm else "none")
    sigs = [_effect(n, plans[n], probes, bl).signature for n in plans if n in probes.runs]
    out: dict[str, Any] = {
        "measurement": {"source": source, "cv": p.noise.cv_m, "n": _nan_none(np.nanmean(p.measured_n))
                        if np.isfinite(p.measured_n).any() else None, "df": p.noise.df_m},
        "simulation": {"cv": p.noise.cv_s, "df": p.noise.df_s},
        "signatures": {"paired": all(s.paired for s in sigs) if sigs else None,
                       "df": min((s.df for s in sigs), default=None)},
        "df": p.noise.df, "scenarios": []}
    if source == "none" and np.isfinite(p.r).all():
        out["scenarios"] = [_scenario(setup, bl, plans, probes, J, uJ, cv, n) for cv, n in SCENARIOS]
    return out


def _nan_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _scenario(setup: Setup, bl: Baseline, plans, probes: Probes, J, uJ, cv: float, n: int) -> dict[str, Any]:
    """The level, structure and comparison with a measurement noise (cv ybar)^2 / n added (df infinite)."""
    p = bl.primary
    vm = (cv * p.measured) ** 2 / n
    noise = dataclasses.replace(p.noise, vm=vm, cv_m=cv, df_m=math.inf)
    res = dataclasses.replace(p, noise=noise)
    tests = covariate_tests(res, setup.meas.kinds, setup.cfg.alpha,
                            {k: setup.meas.untested_note(k) for k in setup.meas.unresolved})
    lev, st = gate(res, tests, setup.cfg.alpha)
    best, weight = None, None
    if st.structured and probes.runs:
        effs = [_effect(n, plans[n], probes, bl) for n in plans if n in probes.runs]
        models = compare(p.r, noise.v, noise.df, J, uJ, effs, setup.cfg.alpha)
        best = decide(models, setup.cfg.alpha).best
        weight = next((m.weight for m in models if m.name == best), None)
    return {"assumed_cv": cv, "assumed_n": n, "level_p": lev.p_value, "structured": st.structured, "best": best,
            "weight": weight}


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
