"""The calibration's settings, built from the arguments and the campaign, and checked in one place."""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping, Sequence

from ..design.factors import Factor
from ..errors import SpecError
from ..run import engines_at_once
from ..run.execution import Execution
from ..run.rows import EngineSimulator, Simulate
from .base import CalibrationInputError


@dataclass(frozen=True)
class Settings:
    """Everything a calibration needs, checked: the factors, the target and stop rule, the budget, the seeds, and
    the execution of its engine runs (``execution.jobs`` resolved: the engines at once, the default batch)."""

    camp: Any
    out: Path | None
    factors: tuple[Factor, ...]
    target: float
    tol: float
    confidence: float
    budget: int
    batch: int
    n_init: int
    measured_sd: float | None
    seeds: tuple[int, ...]
    design_seed: int
    log_response: bool
    fresh_seeds: bool
    one_packing: bool
    simulate: Simulate | None
    fixed: Mapping[str, Any] | None
    execution: Execution

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.factors]

    def simulator(self) -> Simulate:
        """The ``simulate`` given, else the engine (one run per row, records kept in OUT/calibrate/)."""
        if self.simulate is not None:
            return self.simulate
        return EngineSimulator(self.camp, self.out or Path("."), self.execution, self.fixed)


def resolve_factors(camp, factors) -> tuple[Factor, ...]:
    """Factors from names (the campaign's [[factor]]s), Factor objects, or None (every campaign factor)."""
    if factors is None:
        if camp is None or not camp.factors:
            raise CalibrationInputError("calibrate: no factors: add [[factor]] tables to the campaign or give "
                                        "--factor NAME:LOW:HIGH")
        return tuple(camp.factors)
    out = []
    for f in factors:
        if isinstance(f, Factor):
            out.append(f)
            continue
        name = str(f)
        if camp is None:
            raise CalibrationInputError(f"calibrate: factor {name!r} needs a campaign [[factor]] or a range "
                                        f"(NAME:LOW:HIGH)")
        known = [g.name for g in camp.factors]
        if name not in known:
            raise CalibrationInputError(f"calibrate: unknown factor {name!r}; the campaign's factors are "
                                        f"{', '.join(known) or 'none'} (or give NAME:LOW:HIGH[:log|linear])")
        out.append(camp.factor(name))
    if not out:
        raise CalibrationInputError("calibrate: give at least one factor")
    if len({f.name for f in out}) != len(out):
        raise CalibrationInputError("calibrate: a factor is given twice")
    return tuple(out)


def parse_factor(text: str, camp=None) -> Factor | str:
    """``NAME`` (a campaign factor) or ``NAME:LOW:HIGH[:log|linear]`` (a model parameter with a range)."""
    from ..model import spec as specmod

    parts = text.split(":")
    name = parts[0].strip()
    if len(parts) == 1:
        return name
    if len(parts) not in (3, 4):
        raise CalibrationInputError(f"--factor {text!r}: use NAME or NAME:LOW:HIGH[:log|linear]")
    if name not in specmod.FLAT:
        raise CalibrationInputError(f"--factor {text!r}: unknown factor {name!r}: not a model parameter")
    try:
        lo, hi = float(parts[1]), float(parts[2])
    except ValueError:
        raise CalibrationInputError(f"--factor {text!r}: LOW and HIGH must be numbers") from None
    scale = parts[3].strip() if len(parts) == 4 else "log"
    try:
        fac = Factor(name, lo, hi, scale=scale)
    except SpecError as exc:
        raise CalibrationInputError(f"--factor {text!r}: {exc}") from None
    if camp is not None:
        try:
            camp.model.with_values({name: lo}, f"--factor {name}: ")
            camp.model.with_values({name: hi}, f"--factor {name}: ")
        except SpecError as exc:
            raise CalibrationInputError(str(exc)) from None
    return fac


def _check_engine_factors(camp, facs: Sequence[Factor], simulate: Simulate | None) -> None:
    """The engine needs a campaign, and can only vary model parameters."""
    if simulate is not None:
        return
    if camp is None:
        raise CalibrationInputError("calibrate: give a campaign (or a simulate function)")
    from ..model import spec as specmod

    for f in facs:
        if f.name not in specmod.FLAT:
            raise CalibrationInputError(f"calibrate: unknown factor {f.name!r}: not a model parameter")


def _check_rule(target, tol, confidence, measured_sd, fresh_seeds: bool, one_packing: bool) -> None:
    """The target, the stop rule and the measurement: numbers in their ranges, options that agree."""
    if not math.isfinite(target) or target <= 0:
        raise CalibrationInputError(f"calibrate: the target F_max must be a positive number (N), got {target}")
    if not (isinstance(tol, (int, float)) and math.isfinite(tol)) or tol <= 0 or tol >= 1:
        raise CalibrationInputError(f"calibrate: --tol must be a fraction in (0, 1), e.g. 0.02; got {tol}")
    if not 0 < confidence < 1:
        raise CalibrationInputError(f"calibrate: --confidence must be in (0, 1), e.g. 0.9; got {confidence}")
    if measured_sd is not None and (not math.isfinite(measured_sd) or measured_sd < 0):
        raise CalibrationInputError(f"calibrate: the measured sd must be >= 0 N, got {measured_sd}")
    if fresh_seeds and one_packing:
        raise CalibrationInputError("calibrate: --fresh-seeds and --one-packing contradict each other; pick one")


def _start_size(n_init: int | None, budget: int, batch: int, d: int) -> int:
    """The start design's size: given, or ``max(3 d, batch)`` rounded up to whole batches (at most the budget)."""
    min_init = d + 1
    if n_init is None:
        n_init = min(int(math.ceil(max(3 * d, batch) / batch) * batch), budget)
        if n_init < min_init:
            raise CalibrationInputError(f"calibrate: --budget {budget} is too small for {d} factor(s): the start "
                                        f"design needs at least {min_init} runs")
        return n_init
    n_init = int(n_init)
    if n_init < min_init:
        raise CalibrationInputError(f"calibrate: --n-init must be at least {min_init} for {d} factor(s), "
                                    f"got {n_init}")
    if budget < n_init:
        raise CalibrationInputError(f"calibrate: --budget ({budget}) is below --n-init ({n_init}); raise the "
                                    f"budget or lower n_init")
    return n_init


def _sizes(camp, budget, batch: int | None, n_init: int | None, jobs: int, d: int) -> tuple[int, int, int, int]:
    """(budget, engines at once, batch, n_init): batch defaults to the engines, engines to the campaign or cores."""
    if int(budget) != budget or budget < 1:
        raise CalibrationInputError(f"calibrate: --budget must be a whole number of runs >= 1, got {budget}")
    budget = int(budget)
    jobs = engines_at_once(jobs or (camp.settings["campaign"]["jobs"] if camp is not None else 0))
    batch = int(batch if batch is not None else jobs)
    if batch < 1:
        raise CalibrationInputError(f"calibrate: --batch must be >= 1, got {batch}")
    return budget, jobs, batch, _start_size(n_init, budget, batch, d)


def build(camp, out: Path | str | None, *, factors=None, target: float | None = None, tol: float = 0.02,
          confidence: float = 0.9, budget: int = 20, batch: int | None = None, n_init: int | None = None,
          simulate: Simulate | None = None, execution: Execution = Execution(), measured_sd: float | None = None,
          seeds: Sequence[int] | None = None, design_seed: int | None = None, log_response: bool = True,
          fixed: Mapping[str, Any] | None = None, fresh_seeds: bool = False, one_packing: bool = False) -> Settings:
    """A calibration's settings, checked and completed from the campaign (a CalibrationInputError names the fix).

    ``batch`` defaults to ``execution.jobs`` (or [campaign].jobs, else every core). ``n_init`` defaults to
    ``max(3 * n_factors, batch)`` rounded up to a multiple of ``batch`` (at most ``budget``). Runs cycle through
    ``seeds`` (default the campaign's); ``fresh_seeds`` gives every run its own seed instead, ``one_packing`` runs
    every point on the first seed's packing (calib.calibrate's docstring). ``simulate`` replaces the engine;
    ``out=None`` writes nothing."""
    facs = resolve_factors(camp, factors)
    _check_engine_factors(camp, facs, simulate)
    target = float(target if target is not None else (camp.target if camp is not None else float("nan")))
    _check_rule(target, tol, confidence, measured_sd, fresh_seeds, one_packing)
    budget, jobs, batch, n_init = _sizes(camp, budget, batch, n_init, execution.jobs, len(facs))
    seeds = list(seeds if seeds is not None else (camp.seeds if camp is not None else [1, 2, 3]))
    if one_packing:
        seeds = seeds[:1]
    return Settings(camp=camp, out=Path(out) if out is not None else None, factors=facs, target=target, tol=tol,
                    confidence=confidence, budget=budget, batch=batch, n_init=n_init,
                    measured_sd=measured_sd, seeds=tuple(seeds),
                    design_seed=int(design_seed if design_seed is not None else seeds[0]),
                    log_response=log_response, fresh_seeds=fresh_seeds, one_packing=one_packing, simulate=simulate,
                    fixed=fixed, execution=replace(execution, jobs=jobs))
