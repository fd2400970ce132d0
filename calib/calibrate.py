"""Calibrate in a fraction of the runs, with uncertainty: sequential Gaussian-process calibration of F_max.

The workflow of the paper (screening -> steepest ascent -> CCD -> verification) spends its runs on a fixed design.
``calibrate`` spends them where they help: in coded units (``Factor``'s coded <-> actual map, so log factors are
searched in log space), it

1. runs a space-filling start (a Latin hypercube seeded through ``calib.seeds.rng``);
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
results.csv (every run's full record). ``simulate`` maps a DataFrame of actual parameter values plus ``seed`` to
F_max (an array, or a DataFrame with ``f_max_N`` and ``status``); by default it runs the engine through
``calib.run.rows.simulate_rows``.
"""
from __future__ import annotations

import math
import os
import sys
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import pandas as pd
from scipy import optimize, stats
from scipy.stats import qmc

from .design.factors import Factor, actual_to_coded, coded_to_actual
from .errors import CalibError, SpecError
from .seeds import replicate_seed, rng as seeded_rng

RESPONSE = "f_max_N"
STAGE = "calibrate"
STOP_MET = "target met"
STOP_BUDGET = "budget spent"

Simulate = Callable[[pd.DataFrame], Any]


class CalibrationInputError(CalibError):
    """Bad input to ``calibrate``: unknown factor, tol <= 0, budget < n_init, ... (one line, names the fix)."""


# ------------------------------------------------------------------ surrogate
NOISE_PRIOR_REL_SD = 0.03   # median of the weak prior on the seed scatter (relative sd of one run)
NOISE_PRIOR_LOG_SD = 1.0    # its spread in natural-log units (95 % between ~0.4 % and ~21 %)


class Surrogate:
    """GP on (coded X, transformed F_max): latent mean/sd, the noise sd and the band probability.

    Kernel ``C * Matern(nu=2.5, one length scale per factor) + White``, ``normalize_y``. The hyperparameters are the
    maximum a posteriori under a weak log-normal prior on the noise sd (median ``noise_median``): with a handful of
    runs the marginal likelihood alone happily interpolates the seed scatter (noise -> 0, an overconfident GP).
    """

    def __init__(self, X: np.ndarray, y: np.ndarray, log: bool, random_state: int, n_restarts: int = 2,
                 noise_median: float | None = NOISE_PRIOR_REL_SD, noise_log_sd: float = NOISE_PRIOR_LOG_SD,
                 warm: "Surrogate | None" = None):
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import ConstantKernel, Matern, WhiteKernel

        self.log = log
        self.d = X.shape[1]
        t = self.transform(y)
        y_std = float(np.std(t)) or 1.0
        kernel = (ConstantKernel(1.0, (1e-2, 1e2))
                  * Matern(length_scale=np.full(self.d, 0.8), length_scale_bounds=(0.2, 20.0), nu=2.5)
                  + WhiteKernel(1e-2, (1e-8, 1.0)))
        if warm is not None and warm.d == self.d:  # start from the previous fit's hyperparameters
            kernel = warm.gp.kernel_

        def map_optimizer(obj_func, initial_theta, bounds):
            # theta[-1] = log(noise variance / y_std^2); prior on log(noise sd) ~ N(log median, log_sd^2)
            def f(theta):
                val, grad = obj_func(theta, eval_gradient=True)
                if noise_median:
                    u = 0.5 * theta[-1] + math.log(y_std) - math.log(noise_median)
                    val = val + 0.5 * (u / noise_log_sd) ** 2
                    grad = np.array(grad, dtype=float)
                    grad[-1] += 0.5 * u / noise_log_sd ** 2
                return val, grad

            r = optimize.minimize(f, initial_theta, jac=True, method="L-BFGS-B", bounds=bounds)
            return r.x, r.fun

        self.gp = GaussianProcessRegressor(kernel, normalize_y=True, n_restarts_optimizer=n_restarts,
                                           random_state=random_state, optimizer=map_optimizer)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            warnings.simplefilter("ignore", UserWarning)
            self.gp.fit(X, t)
        k = self.gp.kernel_
        scale = float(np.atleast_1d(self.gp._y_train_std)[0])
        self.noise_var = float(k.k2.noise_level) * scale ** 2
        self.length_scales = np.atleast_1d(k.k1.k2.length_scale).astype(float)
        self.kernel_text = str(k)

    def transform(self, f):
        f = np.asarray(f, dtype=float)
        return np.log(f) if self.log else f

    def untransform(self, t):
        t = np.asarray(t, dtype=float)
        return np.exp(t) if self.log else t

    @property
    def noise_sd(self) -> float:
        return math.sqrt(max(self.noise_var, 0.0))

    def predict(self, Xc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Latent (seed-averaged) mean and sd, in transformed units (log F for a log response)."""
        Xc = np.atleast_2d(np.asarray(Xc, dtype=float))
        mu, sd = self.gp.predict(Xc, return_std=True)
        var = np.maximum(np.asarray(sd) ** 2 - self.noise_var, 1e-18)
        return np.asarray(mu, dtype=float), np.sqrt(var)

    def band_probability(self, Xc: np.ndarray, lo: float, hi: float) -> np.ndarray:
        mu, sd = self.predict(Xc)
        return stats.norm.cdf((hi - mu) / sd) - stats.norm.cdf((lo - mu) / sd)


# ------------------------------------------------------------------ result
@dataclass
class CalibrationResult:
    """What ``calibrate`` found: chosen point, every run, the history per batch and the consistent set."""

    factors: tuple[Factor, ...]
    target: float
    tol: float
    confidence: float
    budget: int
    batch: int
    n_init: int
    runs: pd.DataFrame
    history: list[dict[str, Any]]
    chosen_coded: dict[str, float]
    chosen_actual: dict[str, float]
    predicted_f_max_N: float
    predicted_sd_N: float
    probability: float
    simulated_mean_N: float | None
    simulated_n: int
    final_error: float | None
    stopped_because: str
    runs_used: int
    consistent: dict[str, Any]
    statement: str
    measured_sd: float | None = None
    noise_sd_rel: float | None = None
    kernel: str = ""
    log_response: bool = True
    one_packing: bool = False
    warnings: list[str] = field(default_factory=list)
    surrogate: Surrogate | None = field(default=None, repr=False)

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.factors]

    def _coded(self, points) -> np.ndarray:
        if isinstance(points, pd.DataFrame):
            return np.column_stack([actual_to_coded(points[f.name].to_numpy(float), f) for f in self.factors])
        if isinstance(points, Mapping):
            return np.array([[actual_to_coded(float(points[f.name]), f) for f in self.factors]])
        return np.atleast_2d(np.asarray(points, dtype=float))

    def predict(self, actual) -> tuple[np.ndarray, np.ndarray]:
        """Predicted seed-averaged F_max (N) and its sd (N) at actual values (DataFrame or dict)."""
        mu, sd = self.surrogate.predict(self._coded(actual))
        f = self.surrogate.untransform(mu)
        return f, (f * sd if self.log_response else sd)

    def is_consistent(self, actual) -> np.ndarray:
        """True where the parameter values (DataFrame or dict, actual units) are consistent with the target."""
        return _consistent_mask(self.surrogate, self._coded(actual), self.target, self.confidence,
                                self.measured_sd)

    def to_dict(self) -> dict[str, Any]:
        return {
            "factors": [{"name": f.name, "low": f.low, "high": f.high, "scale": f.scale} for f in self.factors],
            "target_f_max_N": self.target, "tol": self.tol, "confidence": self.confidence, "budget": self.budget,
            "batch": self.batch, "n_init": self.n_init, "runs_used": self.runs_used,
            "stopped_because": self.stopped_because, "one_packing": self.one_packing,
            "chosen": {"coded": self.chosen_coded, "actual": self.chosen_actual,
                       "predicted_f_max_N": self.predicted_f_max_N, "predicted_sd_N": self.predicted_sd_N,
                       "probability_within_tol": self.probability, "simulated_mean_N": self.simulated_mean_N,
                       "simulated_n": self.simulated_n, "relative_error": self.final_error},
            "noise_sd_relative": self.noise_sd_rel, "measured_sd_N": self.measured_sd,
            "response": "log" if self.log_response else "linear", "kernel": self.kernel,
            "consistent_set": self.consistent, "statement": self.statement, "history": self.history,
            "warnings": self.warnings,
        }

    def plot(self, ax) -> None:
        """GP mean contours, the target band, the consistent set, the evaluated points and the chosen point."""
        _plot(self, ax)


# ------------------------------------------------------------------ helpers
def _qmc_engine(cls, d: int, gen: np.random.Generator, **kw):
    try:
        return cls(d, rng=gen, **kw)
    except TypeError:  # scipy < 1.15
        return cls(d, seed=gen, **kw)


def _lhs(d: int, n: int, gen: np.random.Generator) -> np.ndarray:
    if n <= 0:
        return np.empty((0, d))
    return 2.0 * _qmc_engine(qmc.LatinHypercube, d, gen).random(n) - 1.0


def _sobol(d: int, n: int, gen: np.random.Generator) -> np.ndarray:
    m = int(math.ceil(math.log2(max(n, 2))))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return 2.0 * _qmc_engine(qmc.Sobol, d, gen, scramble=True).random_base2(m) - 1.0


def _dense(d: int, gen: np.random.Generator) -> np.ndarray:
    """The dense sample of the region the consistent set is read from (a grid for 1-2 factors, Sobol above)."""
    if d == 1:
        return np.linspace(-1, 1, 2001)[:, None]
    if d == 2:
        g = np.linspace(-1, 1, 121)
        a, b = np.meshgrid(g, g)
        return np.column_stack([a.ravel(), b.ravel()])
    return _sobol(d, 8192, gen)


def _z(confidence: float) -> float:
    return float(stats.norm.ppf(0.5 + confidence / 2.0))


def _meas_sd_t(sur: Surrogate, target: float, measured_sd: float | None) -> float:
    if not measured_sd:
        return 0.0
    return float(measured_sd) / target if sur.log else float(measured_sd)


def _consistent_mask(sur: Surrogate, Xc: np.ndarray, target: float, confidence: float,
                     measured_sd: float | None) -> np.ndarray:
    mu, sd = sur.predict(Xc)
    t = float(sur.transform(target))
    width = _z(confidence) * np.sqrt(sd ** 2 + sur.noise_var + _meas_sd_t(sur, target, measured_sd) ** 2)
    return np.abs(mu - t) <= width


def _coded_row(row: Mapping[str, Any], factors: Sequence[Factor]) -> np.ndarray:
    return np.array([float(row[f"{f.name}_coded"]) for f in factors])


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
    from . import spec as specmod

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


class EngineSimulator:
    """The default ``simulate``: one engine run per row via ``calib.run.rows.simulate_rows`` (stage "calibrate").

    Keeps the runner's full record of every run and rewrites OUT/calibrate/results.csv with all of them after each
    batch (``simulate_rows`` alone would leave only the last batch there).
    """

    def __init__(self, camp, out: Path, n_jobs: int = 0, store: Path | None = None, quiet: bool = False,
                 fixed: Mapping[str, Any] | None = None, scheduler: str | None = None):
        self.camp, self.out, self.n_jobs, self.store, self.quiet = camp, Path(out), n_jobs, store, quiet
        self.fixed = dict(fixed or {})
        self.scheduler = scheduler
        self.records: list[pd.DataFrame] = []

    def __call__(self, rows: pd.DataFrame) -> pd.DataFrame:
        from .run import write_results
        from .run.rows import simulate_rows

        table = simulate_rows(self.camp, rows, STAGE, self.out, self.fixed, self.n_jobs, self.store,
                              self.quiet, self.scheduler)
        d = self.out / STAGE
        try:
            self.records.append(pd.read_csv(d / "results.csv"))
            write_results(pd.concat(self.records, ignore_index=True), d)
        except Exception:  # the full record is a convenience; the calibration itself only needs `table`
            pass
        return table


def _call_simulate(simulate: Simulate, rows: pd.DataFrame) -> tuple[np.ndarray, list[str], list[str]]:
    """F_max, status and reason per row from a simulate callable's answer (array or DataFrame)."""
    res = simulate(rows.copy())
    if isinstance(res, pd.DataFrame):
        if RESPONSE not in res.columns:
            raise CalibrationInputError(f"calibrate: simulate returned a table without {RESPONSE!r}")
        f = res[RESPONSE].to_numpy(dtype=float)
        status = (res["status"].astype(str).tolist() if "status" in res.columns
                  else ["ok" if np.isfinite(v) else "failed" for v in f])
        reason = (res["reason"].fillna("").astype(str).tolist() if "reason" in res.columns else [""] * len(f))
    else:
        f = np.asarray(res, dtype=float).ravel()
        status = ["ok" if np.isfinite(v) else "failed" for v in f]
        reason = [""] * len(f)
    if len(f) != len(rows):
        raise CalibrationInputError(f"calibrate: simulate returned {len(f)} values for {len(rows)} rows")
    status = ["failed" if not np.isfinite(v) else s for v, s in zip(f, status)]
    return f, status, reason


# ------------------------------------------------------------------ the loop
def calibrate(camp, out: Path | str | None, factors=None, target: float | None = None, tol: float = 0.02,
              confidence: float = 0.9, budget: int = 20, batch: int | None = None, n_init: int | None = None,
              simulate: Simulate | None = None, n_jobs: int = 0, store: Path | None = None, quiet: bool = False,
              measured_sd: float | None = None, seeds: Sequence[int] | None = None, design_seed: int | None = None,
              log_response: bool = True, fixed: Mapping[str, Any] | None = None,
              scheduler: str | None = None, fresh_seeds: bool = False,
              one_packing: bool = False) -> CalibrationResult:
    """Sequential GP calibration of F_max to ``target`` within ``tol``; see the module docstring.

    ``batch`` defaults to ``n_jobs`` (or [campaign].jobs, else every core). ``n_init`` defaults to
    ``max(3 * n_factors, batch)`` rounded up to a multiple of ``batch`` (at most ``budget``). Runs cycle through the
    campaign seeds; a replicate at an already-run point takes a seed not yet used there (seed + 1000 k beyond the
    list); ``fresh_seeds`` gives every run its own seed instead (the GP then sees the packing scatter of the
    population, not of the campaign's few packings). ``one_packing`` runs every point on the first seed's packing
    only, as the paper calibrated on fixed straw models: the response is then deterministic, a replicate would repeat
    a run, so none is made, and it stops at the first run within ``tol`` (that run *is* the answer on this packing;
    the packing-to-packing scatter is not in the uncertainty). ``out=None`` writes nothing.
    """
    facs = resolve_factors(camp, factors)
    d = len(facs)
    if simulate is None:
        if camp is None:
            raise CalibrationInputError("calibrate: give a campaign (or a simulate function)")
        from . import spec as specmod

        for f in facs:
            if f.name not in specmod.FLAT:
                raise CalibrationInputError(f"calibrate: unknown factor {f.name!r}: not a model parameter")
    target = float(target if target is not None else (camp.target if camp is not None else float("nan")))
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
    if int(budget) != budget or budget < 1:
        raise CalibrationInputError(f"calibrate: --budget must be a whole number of runs >= 1, got {budget}")
    budget = int(budget)
    jobs = int(n_jobs or (camp.settings["campaign"]["jobs"] if camp is not None else 0) or (os.cpu_count() or 1))
    batch = int(batch if batch is not None else jobs)
    if batch < 1:
        raise CalibrationInputError(f"calibrate: --batch must be >= 1, got {batch}")
    min_init = d + 1
    if n_init is None:
        n_init = min(int(math.ceil(max(3 * d, batch) / batch) * batch), budget)
        if n_init < min_init:
            raise CalibrationInputError(f"calibrate: --budget {budget} is too small for {d} factor(s): the start "
                                        f"design needs at least {min_init} runs")
    else:
        n_init = int(n_init)
        if n_init < min_init:
            raise CalibrationInputError(f"calibrate: --n-init must be at least {min_init} for {d} factor(s), "
                                        f"got {n_init}")
        if budget < n_init:
            raise CalibrationInputError(f"calibrate: --budget ({budget}) is below --n-init ({n_init}); raise the "
                                        f"budget or lower n_init")
    seeds = list(seeds if seeds is not None else (camp.seeds if camp is not None else [1, 2, 3]))
    if one_packing:
        seeds = seeds[:1]
    design_seed = int(design_seed if design_seed is not None else seeds[0])
    out = Path(out) if out is not None else None
    if simulate is None:
        simulate = EngineSimulator(camp, out or Path("."), n_jobs=jobs, store=store, quiet=quiet, fixed=fixed,
                                   scheduler=scheduler)

    def say(msg: str) -> None:
        if not quiet:
            print(f"calib calibrate: {msg}", file=sys.stderr, flush=True)

    gen = seeded_rng(design_seed, "calibrate:design")
    cand = _sobol(d, 1024 if d <= 3 else 4096, seeded_rng(design_seed, "calibrate:candidates"))
    lo_t = math.log(target * (1 - tol)) if log_response else target * (1 - tol)
    hi_t = math.log(target * (1 + tol)) if log_response else target * (1 + tol)
    names = [f.name for f in facs]
    runs: list[dict[str, Any]] = []
    history: list[dict[str, Any]] = []
    notes: list[str] = []
    seed_counter = [0]

    def point_key(x: np.ndarray) -> tuple:
        return tuple(np.round(np.asarray(x, float), 9))

    def next_seed(x: np.ndarray, planned: set[tuple]) -> int:
        """The next campaign seed for a new point; for a replicate, a seed not yet used at that point.

        With ``fresh_seeds`` every run takes the next seed of seeds + 1000 k (a new packing for every run)."""
        if one_packing:
            return seeds[0]
        if fresh_seeds:
            j = seed_counter[0]
            seed_counter[0] += 1
            return replicate_seed(seeds, j)
        used = {r["seed"] for r in runs if point_key(_coded_row(r, facs)) == point_key(x)}
        used |= {s for k, s in planned if k == point_key(x)}
        if not used:
            s = seeds[seed_counter[0] % len(seeds)]
            seed_counter[0] += 1
            return s
        j = 0
        while True:
            s = replicate_seed(seeds, j)
            if s not in used:
                return s
            j += 1

    def run_batch(points: list[np.ndarray], roles: list[str], bidx: int, preds: list[dict]) -> None:
        rows, meta = [], []
        planned: set[tuple] = set()
        for x, role, pr in zip(points, roles, preds):
            x = np.clip(np.asarray(x, float), -1, 1)
            s = next_seed(x, planned)
            planned.add((point_key(x), s))
            actual = {f.name: float(coded_to_actual(float(v), f)) for f, v in zip(facs, x)}
            rows.append({**actual, "seed": int(s)})
            meta.append((x, role, s, actual, pr))
        f, status, reason = _call_simulate(simulate, pd.DataFrame(rows, columns=[*names, "seed"]))
        for (x, role, s, actual, pr), fv, st, why in zip(meta, f, status, reason):
            runs.append({"run": len(runs) + 1, "batch": bidx, "role": role,
                         **{f"{n}_coded": float(v) for n, v in zip(names, x)}, **actual, "seed": int(s),
                         RESPONSE: float(fv) if np.isfinite(fv) else float("nan"), "status": st, "reason": why,
                         **pr})

    last: list[Surrogate] = []

    def fit() -> Surrogate | None:
        ok = [r for r in runs if r["status"] != "failed" and np.isfinite(r[RESPONSE])]
        if len(ok) < 2:
            return None
        X = np.array([_coded_row(r, facs) for r in ok])
        y = np.array([r[RESPONSE] for r in ok], dtype=float)
        use_log = log_response
        if use_log and np.any(y <= 0):
            y = np.maximum(y, 1e-6 * target)
            if "non-positive F_max clipped" not in " ".join(notes):
                notes.append("non-positive F_max clipped to 1e-6 x target for the log-response GP")
        sur = Surrogate(X, y, use_log, random_state=int(gen.integers(2 ** 31 - 1)),
                        noise_median=NOISE_PRIOR_REL_SD * (1.0 if use_log else target),
                        warm=last[-1] if last else None)
        last[:] = [sur]
        return sur

    def score(sur: Surrogate, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Acquisition (positive): P(within tol), plus a tiny closest-to-target term when P underflows."""
        mu, sd = sur.predict(X)
        p = stats.norm.cdf((hi_t - mu) / sd) - stats.norm.cdf((lo_t - mu) / sd)
        t = sur.transform(target)
        z = np.abs(mu - t) / np.sqrt(sd ** 2 + sur.noise_var)
        return p + 1e-6 / (1.0 + z), p

    def evaluated_points() -> list[np.ndarray]:
        seen, pts = set(), []
        for r in runs:
            if r["status"] == "failed":
                continue
            x = _coded_row(r, facs)
            if point_key(x) not in seen:
                seen.add(point_key(x))
                pts.append(x)
        return pts

    def penalty(X: np.ndarray, centres: list[np.ndarray], radius: float) -> np.ndarray:
        pen = np.ones(len(X))
        for c in centres:
            d2 = np.sum((X - c) ** 2, axis=1)
            pen *= 1.0 - np.exp(-d2 / (2 * radius ** 2))
        return pen

    def maximise(sur: Surrogate, centres: list[np.ndarray], radius: float) -> np.ndarray:
        def obj(X):
            s, _ = score(sur, np.atleast_2d(X))
            return s * penalty(np.atleast_2d(X), centres, radius)

        vals = obj(cand)
        best = cand[int(np.argmax(vals))]
        best_v = float(vals.max())
        for i in np.argsort(vals)[::-1][:3]:
            r = optimize.minimize(lambda x: -float(obj(x)[0]), cand[i], method="L-BFGS-B",
                                  bounds=[(-1, 1)] * d, options={"maxiter": 60})
            if -r.fun > best_v:
                best, best_v = np.clip(r.x, -1, 1), -float(r.fun)
        return best

    def choose(sur: Surrogate) -> tuple[np.ndarray, bool]:
        """The best point: the continuous maximum of P(within tol), snapped to an evaluated point nearly as good."""
        cont = maximise(sur, [], 1.0)
        s_cont = float(score(sur, cont[None])[0][0])
        pts = evaluated_points()
        if pts:
            P = np.array(pts)
            s_ev = score(sur, P)[0]
            i = int(np.argmax(s_ev))
            near = np.max(np.abs(P - cont), axis=1) <= 0.05
            if s_ev[i] >= s_cont - 0.02 or near.any():
                j = i if s_ev[i] >= s_cont - 0.02 else int(np.flatnonzero(near)[np.argmax(s_ev[near])])
                return P[j], True
        return cont, False

    def runs_at(x: np.ndarray) -> list[float]:
        return [r[RESPONSE] for r in runs if r["status"] != "failed"
                and point_key(_coded_row(r, facs)) == point_key(x)]

    def describe(sur: Surrogate, x: np.ndarray) -> dict[str, Any]:
        mu, sd = sur.predict(x[None])
        _, p = score(sur, x[None])
        f = float(sur.untransform(mu)[0])
        return {"coded": {n: float(v) for n, v in zip(names, x)},
                "actual": {fa.name: float(coded_to_actual(float(v), fa)) for fa, v in zip(facs, x)},
                "predicted_f_max_N": f, "predicted_sd_N": float(f * sd[0]) if sur.log else float(sd[0]),
                "probability_within_tol": float(p[0])}

    def pred_cols(sur: Surrogate | None, x: np.ndarray) -> dict[str, float]:
        if sur is None:
            return {"pred_f_max_N": float("nan"), "pred_sd_N": float("nan"), "pred_p_within_tol": float("nan")}
        dd = describe(sur, x)
        return {"pred_f_max_N": dd["predicted_f_max_N"], "pred_sd_N": dd["predicted_sd_N"],
                "pred_p_within_tol": dd["probability_within_tol"]}

    # ---- the start design
    # a Latin hypercube, plus (when there is room) a replicate of its most central point with another seed, so
    # the GP sees the seed noise from the start instead of interpolating it
    n_rep = 1 if n_init >= d + 2 and not one_packing else 0
    X0 = list(_lhs(d, n_init - n_rep, gen))
    roles0 = ["initial"] * len(X0)
    if n_rep:
        X0.append(X0[int(np.argmin([np.sum(x ** 2) for x in X0]))])
        roles0.append("initial-replicate")
    say(f"start design: {n_init} runs ({d} factor(s): {', '.join(names)}), budget {budget}, batch {batch}")
    run_batch(X0, roles0, 0, [pred_cols(None, x) for x in X0])
    stopped, sur, chosen, bidx = STOP_BUDGET, None, None, 0
    while True:
        sur = fit()
        used = len(runs)
        if sur is None:
            if used >= budget:
                break
            notes.append(f"batch {bidx}: fewer than 2 successful runs; the next batch is space-filling")
            k = min(batch, budget - used)
            bidx += 1
            run_batch(list(_lhs(d, k, gen)), ["space-filling"] * k, bidx, [pred_cols(None, np.zeros(d))] * k)
            continue
        x_best, evaluated = choose(sur)
        info = describe(sur, x_best)
        at = runs_at(x_best) if evaluated else []
        mean_at = float(np.mean(at)) if at else None
        err_at = abs(mean_at - target) / target if at else None
        entry = {"batch": bidx, "runs_used": used, "best": info, "best_evaluated": evaluated,
                 "best_runs": len(at), "best_simulated_mean_N": mean_at, "best_relative_error": err_at,
                 "noise_sd": sur.noise_sd, "kernel": sur.kernel_text}
        history.append(entry)
        say(f"batch {bidx}: {used}/{budget} runs; best P(within {100 * tol:g}%) = "
            f"{info['probability_within_tol']:.3f} at {_fmt(info['actual'])}, predicted "
            f"{info['predicted_f_max_N']:.4g} N" + (f", simulated {mean_at:.4g} N (n={len(at)})" if at else ""))
        if (evaluated and info["probability_within_tol"] >= confidence and err_at is not None and err_at <= tol):
            stopped, chosen = STOP_MET, x_best
            break
        if one_packing:  # deterministic: a run within tol is the answer on this packing, whatever the GP says
            hit = _closest_run_within(runs, facs, target, tol)
            if hit is not None:
                stopped, chosen = STOP_MET, hit
                entry.update({"stop": "a run within tol on the one packing",
                              "chosen_run": {n: float(v) for n, v in zip(names, hit)}})
                break
        if used >= budget:
            break
        k = min(batch, budget - used)
        radius = float(np.clip(0.3 * np.min(sur.length_scales), 0.05, 0.3))
        failed = [_coded_row(r, facs) for r in runs if r["status"] == "failed"]
        run_pts = evaluated_points() if one_packing else []  # one packing: never propose a run again
        picks, roles = [x_best], ["replicate" if evaluated else "best"]
        if one_packing and evaluated:  # a replicate would repeat the same run: the best unrun point instead
            picks, roles = [maximise(sur, failed + run_pts, RERUN_RADIUS)], ["best"]
        while len(picks) < k:
            picks.append(maximise(sur, picks + failed + run_pts, radius))
            roles.append("explore")
        entry["proposed"] = [{"coded": {n: float(v) for n, v in zip(names, x)}, "role": r}
                             for x, r in zip(picks, roles)]
        bidx += 1
        run_batch(picks, roles, bidx, [pred_cols(sur, x) for x in picks])

    table = pd.DataFrame(runs)
    if sur is None:
        raise CalibrationInputError(f"calibrate: fewer than 2 of {len(runs)} runs succeeded; nothing to fit "
                                    f"(see {out}/calibrate/results.csv)" if out else
                                    "calibrate: fewer than 2 runs succeeded; nothing to fit")
    if chosen is None:  # budget spent: the best evaluated point (a simulated error is always reported)
        pts = evaluated_points()
        s_ev = score(sur, np.array(pts))[0]
        chosen = pts[int(np.argmax(s_ev))]
    info = describe(sur, chosen)
    at = runs_at(chosen)
    mean_at = float(np.mean(at)) if at else None
    consistent, statement = _consistent_set(sur, facs, target, confidence, measured_sd,
                                            seeded_rng(design_seed, "calibrate:dense"))
    if one_packing:
        notes.append(f"one packing (seed {seeds[0]}): the answer and its consistent set hold for this packing; the "
                     f"packing-to-packing scatter is not in them")
    n_failed = int((table["status"] == "failed").sum())
    if n_failed:
        notes.append(f"{n_failed} run(s) failed and were left out of the fit")
    res = CalibrationResult(
        factors=facs, target=target, tol=float(tol), confidence=float(confidence), budget=budget, batch=batch,
        n_init=n_init, runs=table, history=history, chosen_coded=info["coded"], chosen_actual=info["actual"],
        predicted_f_max_N=info["predicted_f_max_N"], predicted_sd_N=info["predicted_sd_N"],
        probability=info["probability_within_tol"], simulated_mean_N=mean_at, simulated_n=len(at),
        final_error=abs(mean_at - target) / target if mean_at is not None else None, stopped_because=stopped,
        runs_used=len(runs), consistent=consistent, statement=statement, measured_sd=measured_sd,
        noise_sd_rel=sur.noise_sd if sur.log else sur.noise_sd / target, kernel=sur.kernel_text,
        log_response=sur.log, one_packing=bool(one_packing), warnings=notes, surrogate=sur)
    say(f"{stopped} after {len(runs)} runs: {_fmt(res.chosen_actual)}, simulated "
        f"{mean_at if mean_at is None else round(mean_at, 6)} N (n={len(at)}), error "
        f"{'n/a' if res.final_error is None else f'{100 * res.final_error:.2f}%'}; {statement}")
    if out is not None:
        write_outputs(res, camp, out)
    return res


RERUN_RADIUS = 0.01  # coded: one packing, points this close to a run are (nearly) that run again


def _closest_run_within(runs: list[dict], facs: Sequence[Factor], target: float, tol: float) -> np.ndarray | None:
    """The coded point of the successful run closest to ``target`` if it is within ``tol``, else None."""
    ok = [r for r in runs if r["status"] != "failed" and np.isfinite(r[RESPONSE])]
    if not ok:
        return None
    best = min(ok, key=lambda r: abs(r[RESPONSE] - target))
    return _coded_row(best, facs) if abs(best[RESPONSE] - target) <= tol * target else None


def _fmt(actual: Mapping[str, float]) -> str:
    return ", ".join(f"{k}={v:.4g}" for k, v in actual.items())


# ------------------------------------------------------------------ uncertainty
def _consistent_set(sur: Surrogate, facs: Sequence[Factor], target: float, confidence: float,
                    measured_sd: float | None, gen: np.random.Generator) -> tuple[dict[str, Any], str]:
    X = _dense(len(facs), gen)
    mask = _consistent_mask(sur, X, target, confidence, measured_sd)
    S = X[mask]
    names = [f.name for f in facs]
    info: dict[str, Any] = {"n_sample": int(len(X)), "n_consistent": int(mask.sum()),
                            "fraction_of_region": float(mask.mean()), "z": _z(confidence),
                            "criterion": "|mu - target| <= z sqrt(sd_gp^2 + sd_noise^2 + sd_measured^2) in log F"
                            if sur.log else "|mu - target| <= z sqrt(sd_gp^2 + sd_noise^2 + sd_measured^2)"}
    if len(S) == 0:
        mu, _ = sur.predict(X)
        f = sur.untransform(mu)
        info.update({"extent": {}, "correlation": {}, "elongation": None})
        return info, (f"no parameter values in the region are consistent with the target {target:g} N: the "
                      f"predicted F_max spans {f.min():.4g} to {f.max():.4g} N; widen the factor ranges or check "
                      f"the target")
    extent = {}
    for j, f in enumerate(facs):
        lo_c, hi_c = float(S[:, j].min()), float(S[:, j].max())
        extent[f.name] = {"min": float(coded_to_actual(lo_c, f)), "max": float(coded_to_actual(hi_c, f)),
                          "min_coded": lo_c, "max_coded": hi_c, "coverage": (hi_c - lo_c) / 2.0}
    corr: dict[str, float] = {}
    elong = None
    parts: list[str] = []
    paired: set[str] = set()
    if len(facs) >= 2 and len(S) >= 3:
        sd = S.std(axis=0)
        C = np.corrcoef(S.T) if np.all(sd > 0) else np.full((len(facs), len(facs)), np.nan)
        ev = np.linalg.eigvalsh(np.cov(S.T))
        elong = float(math.sqrt(ev[-1] / max(ev[0], 1e-12)))
        for i in range(len(facs)):
            for j in range(i + 1, len(facs)):
                r = float(C[i, j])
                corr[f"{names[i]}~{names[j]}"] = r
                sub = np.linalg.eigvalsh(np.cov(S[:, [i, j]].T))
                el2 = math.sqrt(sub[-1] / max(sub[0], 1e-12))
                if (math.isfinite(r) and abs(r) >= 0.6 and el2 >= 3 and extent[names[i]]["coverage"] >= 0.3
                        and extent[names[j]]["coverage"] >= 0.3):
                    parts.append(f"{names[i]} and {names[j]} are unidentifiable along a contour: correlated "
                                 f"(r={r:+.2f}) within the consistent set, so F_max fixes a combination of them, "
                                 f"not each value; fix one (or add a second measurement) to pin the other")
                    paired.update((names[i], names[j]))
    info.update({"extent": extent, "correlation": corr, "elongation": elong})
    for f in facs:
        e = extent[f.name]
        if f.name in paired:
            continue
        if e["coverage"] >= 0.9:
            parts.append(f"{f.name} is not identified by F_max: consistent over its whole range "
                         f"[{e['min']:.4g}, {e['max']:.4g}]")
        else:
            parts.append(f"{f.name} identified to [{e['min']:.4g}, {e['max']:.4g}]")
    return info, "; ".join(parts)


# ------------------------------------------------------------------ outputs
def _plot(res: CalibrationResult, ax) -> None:
    sur, facs = res.surrogate, res.factors
    t = res.runs
    ok = t[t["status"] != "failed"] if len(t) else t
    bad = t[t["status"] == "failed"] if len(t) else t
    lo, hi = res.target * (1 - res.tol), res.target * (1 + res.tol)
    if len(facs) == 1:
        f = facs[0]
        xc = np.linspace(-1, 1, 301)
        mu, sd = sur.predict(xc[:, None])
        xa = coded_to_actual(xc, f)
        m = sur.untransform(mu)
        z = _z(res.confidence)
        ax.fill_between(xa, sur.untransform(mu - z * sd), sur.untransform(mu + z * sd), color="C0", alpha=0.25,
                        label=f"GP {100 * res.confidence:g}% band")
        ax.plot(xa, m, "C0-", label="GP mean")
        ax.axhspan(lo, hi, color="C2", alpha=0.3, label=f"target ±{100 * res.tol:g}%")
        ax.scatter(ok[f.name], ok[RESPONSE], c=ok["batch"], cmap="viridis", edgecolor="k", zorder=3, label="runs")
        ax.plot([res.chosen_actual[f.name]], [res.predicted_f_max_N], "r*", ms=16, zorder=4, label="chosen")
        ax.set_xlabel(f.name)
        ax.set_ylabel("F_max (N)")
        if f.is_log:
            ax.set_xscale("log")
        ax.legend(fontsize=7)
        return
    fa, fb = facs[0], facs[1]
    g = np.linspace(-1, 1, 121)
    A, B = np.meshgrid(g, g)
    Xc = np.tile(np.array([res.chosen_coded[f.name] for f in facs]), (A.size, 1))
    Xc[:, 0], Xc[:, 1] = A.ravel(), B.ravel()
    mu, _ = sur.predict(Xc)
    M = sur.untransform(mu).reshape(A.shape)
    cons = _consistent_mask(sur, Xc, res.target, res.confidence, res.measured_sd).reshape(A.shape)
    XA, XB = coded_to_actual(A, fa), coded_to_actual(B, fb)
    pos = M[np.isfinite(M) & (M > 0)]
    if len(pos) and pos.max() > pos.min():
        levels = (np.geomspace(pos.min(), pos.max(), 12) if res.log_response
                  else np.linspace(float(np.nanmin(M)), float(np.nanmax(M)), 12))[1:-1]
        cs = ax.contour(XA, XB, M, levels=levels, colors="0.45", linewidths=0.7)
        ax.clabel(cs, fontsize=6, fmt="%.3g")
    ax.contourf(XA, XB, cons.astype(float), levels=[0.5, 1.5], colors=["C0"], alpha=0.18)
    ax.contour(XA, XB, cons.astype(float), levels=[0.5], colors=["C0"], linestyles="--", linewidths=1)
    if M.min() < hi and M.max() > lo:
        ax.contourf(XA, XB, M, levels=[lo, hi], colors=["C2"], alpha=0.55)
    if M.min() < res.target < M.max():
        ax.contour(XA, XB, M, levels=[res.target], colors=["C2"], linewidths=1.5)
    sc = ax.scatter(ok[fa.name], ok[fb.name], c=ok["batch"], cmap="viridis", edgecolor="k", s=28, zorder=3,
                    clip_on=False)
    if len(bad):
        ax.scatter(bad[fa.name], bad[fb.name], marker="x", c="r", s=30, zorder=3, label="failed")
    ax.plot([res.chosen_actual[fa.name]], [res.chosen_actual[fb.name]], "r*", ms=16, mec="k", zorder=4,
            label="chosen", clip_on=False)
    for f, setscale, setlim in ((fa, ax.set_xscale, ax.set_xlim), (fb, ax.set_yscale, ax.set_ylim)):
        if f.is_log:
            setscale("log")
            setlim(f.low / (f.high / f.low) ** 0.03, f.high * (f.high / f.low) ** 0.03)
        else:
            pad = 0.03 * (f.high - f.low)
            setlim(f.low - pad, f.high + pad)
    ax.set_xlabel(fa.name)
    ax.set_ylabel(fb.name)
    title = (f"F_max GP mean (N); green: target {res.target:g} N ±{100 * res.tol:g}%;\n"
             f"blue dashed: consistent set; dots: runs by batch ({res.runs_used} runs, {res.stopped_because})")
    if len(facs) > 2:
        title += "\nslice through the chosen point"
    ax.set_title(title, fontsize=8)
    try:
        ax.figure.colorbar(sc, ax=ax, label="batch")
    except Exception:
        pass
    ax.legend(fontsize=7, loc="best")


def write_outputs(res: CalibrationResult, camp, out: Path | str) -> Path:
    """OUT/calibrate/: calibrate.json, calibrate.csv, calibrate.png, manifest.json."""
    from .io import write_csv_atomic, write_json
    from .manifest import base_manifest
    from .plots import pyplot, save

    d = Path(out) / STAGE
    d.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(res.runs, d / "calibrate.csv")
    write_json(d / "calibrate.json", res.to_dict())
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.2, 5.0))
    res.plot(ax)
    save(fig, d / "calibrate.png")
    try:
        man = base_manifest(camp, STAGE)
    except Exception as exc:  # no campaign / no templates: keep what is known
        man = {"stage": STAGE, "error": str(exc)}
    man.update({"calibrated": res.chosen_actual, "stopped_because": res.stopped_because,
                "runs_used": res.runs_used, "relative_error": res.final_error, "statement": res.statement,
                "consistent_extent": res.consistent.get("extent"),
                "results": str(d / "calibrate.csv"), "summary": str(d / "calibrate.json")})
    write_json(d / "manifest.json", man)
    return d
