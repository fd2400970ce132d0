"""One calibration in progress: the runs so far, the seed cycle, the latest surrogate and the history per batch.

``Search`` proposes a batch, runs it, refits the surrogate and decides whether to stop; ``result`` turns it into a
``CalibrationResult``. Progress goes to the ``calib.calibrate`` logger (INFO), never to a stream.
"""
from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any, Sequence, cast

import numpy as np
import pandas as pd

from ..design.factors import Factor, coded_to_actual
from ..model.seeds import rng as seeded_rng
from ..run.rows import Simulate
from . import acquisition as acq
from .base import RESPONSE, STOP_BUDGET, STOP_MET, CalibrationInputError, coded_row, fmt, point_key
from .consistent import consistent_set
from .result import CalibrationResult
from .seeding import lhs, next_seed, sobol, start_design
from .settings import Settings
from .simulator import call_simulate
from .surrogate import NOISE_PRIOR_REL_SD, Surrogate

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Batch:
    """Coded points to run together, each with its role and the prediction made when it was proposed."""

    index: int
    points: list[np.ndarray]
    roles: list[str]
    preds: list[dict[str, float]]


def closest_run_within(runs: list[dict], facs: Sequence[Factor], target: float, tol: float) -> np.ndarray | None:
    """The coded point of the successful run closest to ``target`` if it is within ``tol``, else None."""
    ok = [r for r in runs if r["status"] != "failed" and np.isfinite(r[RESPONSE])]
    if not ok:
        return None
    best = min(ok, key=lambda r: abs(r[RESPONSE] - target))
    return coded_row(best, facs) if abs(best[RESPONSE] - target) <= tol * target else None


class Search:
    """The mutable state of one calibration, advanced batch by batch."""

    def __init__(self, settings: Settings, simulate: Simulate):
        s = self.s = settings
        self.simulate = simulate
        self.d = len(s.factors)
        self.gen = seeded_rng(s.design_seed, "calibrate:design")
        self.cand = sobol(self.d, 1024 if self.d <= 3 else 4096, seeded_rng(s.design_seed, "calibrate:candidates"))
        self.band = acq.Band.around(s.target, s.tol, s.log_response)
        self.runs: list[dict[str, Any]] = []
        self.history: list[dict[str, Any]] = []
        self.notes: list[str] = []
        self.seed_count = 0               # position in the campaign's seed cycle
        self.surrogate: Surrogate | None = None
        self.batch_index = 0
        self.best: tuple[np.ndarray, bool] | None = None   # the latest best point, and whether it was run
        self.chosen: np.ndarray | None
        self.stopped, self.chosen = STOP_BUDGET, None

    # ---- the runs
    def evaluated_points(self) -> list[np.ndarray]:
        """The distinct coded points with a successful run, in run order."""
        seen, pts = set(), []
        for r in self.runs:
            if r["status"] == "failed":
                continue
            x = coded_row(r, self.s.factors)
            if point_key(x) not in seen:
                seen.add(point_key(x))
                pts.append(x)
        return pts

    def runs_at(self, x: np.ndarray) -> list[float]:
        """F_max of the successful runs at the coded point ``x``."""
        return [r[RESPONSE] for r in self.runs if r["status"] != "failed"
                and point_key(coded_row(r, self.s.factors)) == point_key(x)]

    def _seed(self, x: np.ndarray, planned: set[tuple]) -> int:
        key = point_key(x)
        used = {r["seed"] for r in self.runs if point_key(coded_row(r, self.s.factors)) == key}
        used |= {s for k, s in planned if k == key}
        seed, self.seed_count = next_seed(used, self.s.seeds, self.seed_count, self.s.fresh_seeds,
                                          self.s.one_packing)
        return seed

    def run(self, batch: Batch) -> None:
        """Give each point its seed, simulate the batch at once and record every run."""
        facs, names = self.s.factors, self.s.names
        rows, meta = [], []
        planned: set[tuple] = set()
        for x, role, pr in zip(batch.points, batch.roles, batch.preds):
            x = np.clip(np.asarray(x, float), -1, 1)
            s = self._seed(x, planned)
            planned.add((point_key(x), s))
            actual = {f.name: float(coded_to_actual(float(v), f)) for f, v in zip(facs, x)}
            rows.append({**actual, "seed": int(s)})
            meta.append((x, role, s, actual, pr))
        f, status, reason = call_simulate(self.simulate, pd.DataFrame(rows, columns=[*names, "seed"]))
        for (x, role, s, actual, pr), fv, st, why in zip(meta, f, status, reason):
            self.runs.append({"run": len(self.runs) + 1, "batch": batch.index, "role": role,
                              **{f"{n}_coded": float(v) for n, v in zip(names, x)}, **actual, "seed": int(s),
                              RESPONSE: float(fv) if np.isfinite(fv) else float("nan"), "status": st,
                              "reason": why, **pr})
        self.batch_index = batch.index

    # ---- proposing
    def _nan_preds(self, k: int) -> list[dict[str, float]]:
        return [acq.prediction_columns(None, self.band, self.s.factors, np.zeros(self.d))] * k

    def start(self) -> Batch:
        """The space-filling start design (batch 0)."""
        s = self.s
        X0, roles = start_design(self.d, s.n_init, s.one_packing, self.gen)
        log.info(f"start design: {s.n_init} runs ({self.d} factor(s): {', '.join(s.names)}), budget {s.budget}, "
                 f"batch {s.batch}")
        return Batch(0, X0, roles, self._nan_preds(len(X0)))

    def propose(self) -> Batch:
        """The next batch: the best point and explorers spread along the target contour (space-filling unfitted)."""
        s, sur = self.s, self.surrogate
        k = min(s.batch, s.budget - len(self.runs))
        if sur is None:
            self.notes.append(f"batch {self.batch_index}: fewer than 2 successful runs; the next batch is "
                              f"space-filling")
            return Batch(self.batch_index + 1, list(lhs(self.d, k, self.gen)), ["space-filling"] * k,
                         self._nan_preds(k))
        x_best, evaluated = cast("tuple[np.ndarray, bool]", self.best)  # update() sets it with the surrogate
        failed = [coded_row(r, s.factors) for r in self.runs if r["status"] == "failed"]
        run_pts = self.evaluated_points() if s.one_packing else []  # one packing: never propose a run again
        picks, roles = acq.propose(sur, self.band, self.cand, x_best, evaluated, k, failed + run_pts, s.one_packing)
        self.history[-1]["proposed"] = [{"coded": {n: float(v) for n, v in zip(s.names, x)}, "role": r}
                                        for x, r in zip(picks, roles)]
        return Batch(self.batch_index + 1, picks, roles,
                     [acq.prediction_columns(sur, self.band, s.factors, x) for x in picks])

    # ---- learning and stopping
    def fit(self) -> Surrogate | None:
        """Refit the GP to the successful runs (warm-started from the last fit); None below two runs."""
        s = self.s
        ok = [r for r in self.runs if r["status"] != "failed" and np.isfinite(r[RESPONSE])]
        if len(ok) < 2:
            return None
        X = np.array([coded_row(r, s.factors) for r in ok])
        y = np.array([r[RESPONSE] for r in ok], dtype=float)
        if s.log_response and np.any(y <= 0):
            y = np.maximum(y, 1e-6 * s.target)
            if "non-positive F_max clipped" not in " ".join(self.notes):
                self.notes.append("non-positive F_max clipped to 1e-6 x target for the log-response GP")
        self.surrogate = Surrogate(X, y, s.log_response, random_state=int(self.gen.integers(2 ** 31 - 1)),
                                   noise_median=NOISE_PRIOR_REL_SD * (1.0 if s.log_response else s.target),
                                   warm=self.surrogate)
        return self.surrogate

    def update(self) -> bool:
        """Refit, record the best point in the history, and say whether to stop (target met or budget spent)."""
        s, used = self.s, len(self.runs)
        sur = self.fit()
        if sur is None:
            return used >= s.budget
        x_best, evaluated = self.best = acq.choose(sur, self.band, self.cand, self.evaluated_points())
        entry = self._record(sur, x_best, evaluated)
        if (evaluated and entry["best"]["probability_within_tol"] >= s.confidence
                and entry["best_relative_error"] is not None and entry["best_relative_error"] <= s.tol):
            self.stopped, self.chosen = STOP_MET, x_best
            return True
        if s.one_packing:  # deterministic: a run within tol is the answer on this packing, whatever the GP says
            hit = closest_run_within(self.runs, s.factors, s.target, s.tol)
            if hit is not None:
                self.stopped, self.chosen = STOP_MET, hit
                entry.update({"stop": "a run within tol on the one packing",
                              "chosen_run": {n: float(v) for n, v in zip(s.names, hit)}})
                return True
        return used >= s.budget

    def _record(self, sur: Surrogate, x_best: np.ndarray, evaluated: bool) -> dict[str, Any]:
        """Append this batch's entry to the history (and log it): the best point, its runs and the noise."""
        s, used = self.s, len(self.runs)
        info = acq.describe(sur, self.band, s.factors, x_best)
        at = self.runs_at(x_best) if evaluated else []
        mean_at = float(np.mean(at)) if at else None
        err_at = abs(cast(float, mean_at) - s.target) / s.target if at else None
        entry = {"batch": self.batch_index, "runs_used": used, "best": info, "best_evaluated": evaluated,
                 "best_runs": len(at), "best_simulated_mean_N": mean_at, "best_relative_error": err_at,
                 "noise_sd": sur.noise_sd, "kernel": sur.kernel_text}
        self.history.append(entry)
        log.info(f"batch {self.batch_index}: {used}/{s.budget} runs; best P(within {100 * s.tol:g}%) = "
                 f"{info['probability_within_tol']:.3f} at {fmt(info['actual'])}, predicted "
                 f"{info['predicted_f_max_N']:.4g} N" + (f", simulated {mean_at:.4g} N (n={len(at)})" if at else ""))
        return entry

    # ---- the answer
    def result(self) -> CalibrationResult:
        """The chosen point (the best evaluated one if the budget ran out), its runs and the consistent set."""
        s, sur = self.s, self.surrogate
        table = pd.DataFrame(self.runs)
        if sur is None:
            raise CalibrationInputError(f"calibrate: fewer than 2 of {len(self.runs)} runs succeeded; nothing to fit "
                                        f"(see {s.out}/calibrate/results.csv)" if s.out else
                                        "calibrate: fewer than 2 runs succeeded; nothing to fit")
        chosen = self.chosen if self.chosen is not None else acq.best_evaluated(sur, self.band,
                                                                               self.evaluated_points())
        info = acq.describe(sur, self.band, s.factors, chosen)
        at = self.runs_at(chosen)
        mean_at = float(np.mean(at)) if at else None
        consistent, statement = consistent_set(sur, s.factors, s.target, s.confidence, s.measured_sd,
                                               seeded_rng(s.design_seed, "calibrate:dense"))
        self._final_notes(table)
        res = CalibrationResult(
            settings=s, runs=table, history=self.history, chosen_coded=info["coded"], chosen_actual=info["actual"],
            predicted_f_max_N=info["predicted_f_max_N"], predicted_sd_N=info["predicted_sd_N"],
            probability=info["probability_within_tol"],
            simulated_mean_N=mean_at, simulated_n=len(at),
            final_error=abs(mean_at - s.target) / s.target if mean_at is not None else None,
            stopped_because=self.stopped, runs_used=len(self.runs), consistent=consistent, statement=statement,
            measured_sd=s.measured_sd, noise_sd_rel=sur.noise_sd if sur.log else sur.noise_sd / s.target,
            kernel=sur.kernel_text, log_response=sur.log, one_packing=bool(s.one_packing), warnings=self.notes,
            surrogate=sur)
        log.info(f"{res.stopped_because} after {res.runs_used} runs: {fmt(res.chosen_actual)}, simulated "
                 f"{mean_at if mean_at is None else round(mean_at, 6)} N (n={len(at)}), error "
                 f"{'n/a' if res.final_error is None else f'{100 * res.final_error:.2f}%'}; {statement}")
        return res

    def _final_notes(self, table: pd.DataFrame) -> None:
        if self.s.one_packing:
            self.notes.append(f"one packing (seed {self.s.seeds[0]}): the answer and its consistent set hold for "
                              f"this packing; the packing-to-packing scatter is not in them")
        n_failed = int((table["status"] == "failed").sum())
        if n_failed:
            self.notes.append(f"{n_failed} run(s) failed and were left out of the fit")
