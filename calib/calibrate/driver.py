"""``calibrate``: settings from the arguments, a ``Search`` advanced batch by batch, the result and its files."""
from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from . import settings as settings_mod
from .base import Simulate
from .result import CalibrationResult, write_outputs
from .search import Search


def calibrate(camp, out: Path | str | None, factors=None, target: float | None = None, tol: float = 0.02,
              confidence: float = 0.9, budget: int = 20, batch: int | None = None, n_init: int | None = None,
              simulate: Simulate | None = None, n_jobs: int = 0, store: Path | None = None, quiet: bool = False,
              measured_sd: float | None = None, seeds: Sequence[int] | None = None, design_seed: int | None = None,
              log_response: bool = True, fixed: Mapping[str, Any] | None = None,
              scheduler: str | None = None, fresh_seeds: bool = False,
              one_packing: bool = False) -> CalibrationResult:
    """Sequential GP calibration of F_max to ``target`` within ``tol``; see the package docstring.

    ``batch`` defaults to ``n_jobs`` (or [campaign].jobs, else every core). ``n_init`` defaults to
    ``max(3 * n_factors, batch)`` rounded up to a multiple of ``batch`` (at most ``budget``). Runs cycle through the
    campaign seeds; a replicate at an already-run point takes a seed not yet used there (seed + 1000 k beyond the
    list); ``fresh_seeds`` gives every run its own seed instead (the GP then sees the packing scatter of the
    population, not of the campaign's few packings). ``one_packing`` runs every point on the first seed's packing
    only, as the paper calibrated on fixed straw models: the response is then deterministic, a replicate would repeat
    a run, so none is made, and it stops at the first run within ``tol`` (that run *is* the answer on this packing;
    the packing-to-packing scatter is not in the uncertainty). ``quiet`` quiets the engine runner; progress goes to
    the ``calib.calibrate`` logger at INFO. ``out=None`` writes nothing.
    """
    s = settings_mod.build(camp, out, factors=factors, target=target, tol=tol, confidence=confidence,
                           budget=budget, batch=batch, n_init=n_init, simulate=simulate, n_jobs=n_jobs, store=store,
                           quiet=quiet, measured_sd=measured_sd, seeds=seeds, design_seed=design_seed,
                           log_response=log_response, fixed=fixed, scheduler=scheduler, fresh_seeds=fresh_seeds,
                           one_packing=one_packing)
    search = Search(s, s.simulator())
    search.run(search.start())
    while not search.update():
        search.run(search.propose())
    res = search.result()
    if s.out is not None:
        write_outputs(res, s.camp, s.out)
    return res
