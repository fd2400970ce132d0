"""Calibrate in a fraction of the runs, with uncertainty: sequential Gaussian-process calibration of F_max.

The workflow of the paper (screening -> steepest ascent -> CCD -> verification) spends its runs on a fixed design.
``calibrate`` spends them where they help: in coded units (``Factor``'s coded <-> actual map, so log factors are
searched in log space), it

1. runs a space-filling start (a Latin hypercube seeded through ``calib.model.seeds.rng``);
2. fits a Gaussian process (scikit-learn, Matern 5/2 + WhiteKernel so seed noise is modelled, ``normalize_y``) to
   log F_max;
3. picks the next ``batch`` points at once by maximising the probability that the seed-averaged F_max lies within
   ``tol`` of the target, each later point of a batch penalised by its distance to the points already picked (and
   to failed runs), so every core is busy and a batch spreads along the target contour;
4. stops when the best point's predicted probability of being within ``tol`` is >= ``confidence`` AND the run (or
   the mean of the replicate runs) simulated there is within ``tol``; or when ``budget`` runs are spent.

Uncertainty: on a dense sample of the region, the set of parameter values consistent with the target given the noise,
``|mu(x) - target| <= z * sqrt(sd_gp(x)^2 + sd_noise^2 + sd_measured^2)`` (log space), its extent per factor, the
correlation between factors within it and a plain statement ("unidentifiable along a contour, r = -0.95").

Outputs in OUT/calibrate/: calibrate.json, calibrate.csv (every run), calibrate.png, manifest.json and the runner's
results.csv (every run's full record). ``simulate`` is a ``calib.run.rows.Simulate``: it maps a DataFrame of actual
parameter values plus ``seed`` (and the stage, "calibrate") to the rows with ``f_max_N``, ``status`` and ``reason``;
by default ``calib.run.rows.EngineSimulator`` runs the engine.

Modules: ``settings`` (arguments checked into frozen ``Settings``), ``seeding`` (start design, seed per run),
``surrogate`` (the GP), ``acquisition`` (where to run next), ``search`` (the state of one calibration),
``consistent`` (the consistent set and what it identifies), ``result`` (``CalibrationResult`` and its files),
``plot`` (its figure), ``simulator`` (reading a ``simulate``'s answer), ``driver`` (``calibrate``).
"""
from .acquisition import RERUN_RADIUS
from .base import RESPONSE, STAGE, STOP_BUDGET, STOP_MET, CalibrationInputError
from .driver import calibrate
from .result import CalibrationResult, write_outputs
from .search import Search
from .settings import Settings, parse_factor, resolve_factors
from .simulator import call_simulate
from .surrogate import NOISE_PRIOR_LOG_SD, NOISE_PRIOR_REL_SD, Surrogate

__all__ = ["RESPONSE", "STAGE", "STOP_MET", "STOP_BUDGET", "CalibrationInputError", "NOISE_PRIOR_REL_SD",
           "NOISE_PRIOR_LOG_SD", "Surrogate", "CalibrationResult", "resolve_factors", "parse_factor",
           "call_simulate", "calibrate", "write_outputs", "RERUN_RADIUS", "Settings", "Search"]
