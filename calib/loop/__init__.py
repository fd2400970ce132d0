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
3. ``attribution`` and ``compare``: each candidate effect of calib.effects simulated at a moderate strength; its
   paired change and re-calibration alone scored as models of the residual under the propagated noise (Akaike
   weights, likelihood ratios, profile-likelihood intervals, one-sided tests with Holm); the best eligible effect
   is chosen, none when the data are ambiguous or nothing explains the residual. The empirical trend along the most
   significant numeric covariate is scored beside them and, if chosen, reported as empirical.
4. ``recalibrate``: the chosen effect's strength (1-D, PCHIP interpolant of a few simulated strengths) and the
   calibrated parameters re-fitted; errors per condition, RMSE, and leave-one-condition-out.

``run_loop(..., simulate=f)`` takes any ``calib.run.rows.Simulate``, ``f(rows, stage) -> table`` (rows:
``condition``, flat spec keys, ``seed``; table: the rows plus ``status`` and feature columns such as ``f_max_N``);
the default runs the engine through calib.run.rows.EngineSimulator, content-addressed and cached.

Modules: ``config`` (LoopConfig, load), ``driver`` (the steps in order), ``runner`` (simulations at the measured
conditions), ``packings`` (packings on demand), ``simulator`` (the engine's simulate), ``result`` (LoopResult,
write_outputs).
"""
from __future__ import annotations

from pathlib import Path

from ..run.execution import Execution
from ..run.rows import Simulate
from . import driver
from .attribution import Candidate, candidate, candidates, inert
from .config import LoopConfig, load
from .driver import calibrated_parameters
from .measured import (DEFAULT_RESOLUTION, FEATURES, LABELS, Measured, MeasuredConfig, curve_features, load_measured,
                       unit_of)
from .power import Detectability, Packings
from .recalibrate import Recalibration, StrengthResponse, errors, fit, grid_strengths, loco
from .residuals import CovariateMap, CovariateTests, Residuals, condition_values, covariate_tests, yardstick
from .result import LoopResult, write_outputs
from .simulator import engine_simulator


def run_loop(camp, measured: Path | str | Measured | None, out: Path, config: LoopConfig | None = None,
             simulate: Simulate | None = None, execution: Execution = Execution(quiet=True),
             write: bool = True) -> LoopResult:
    """The whole loop (module docstring); writes OUT/loop/ (loop.json, manifest.json, tables, figures). Without
    ``simulate``, this module's ``engine_simulator`` runs the engine with ``execution`` (replace it here to run
    something else)."""

    def simulator() -> Simulate:
        return simulate or engine_simulator(camp, Path(out) / "loop" / "runs", execution)

    return driver.drive(camp, measured, out, config, simulator, write)


__all__ = ["LoopConfig", "LoopResult", "load", "run_loop", "engine_simulator", "write_outputs",
           "calibrated_parameters", "MeasuredConfig", "load_measured", "CovariateMap",
           "Candidate", "candidate", "candidates", "inert",
           "DEFAULT_RESOLUTION", "FEATURES", "LABELS", "Measured", "curve_features", "unit_of",
           "Detectability", "Packings", "Recalibration", "StrengthResponse", "errors", "fit", "grid_strengths",
           "loco", "CovariateTests", "Residuals", "condition_values", "covariate_tests", "yardstick"]
