"""What a calibration found, as a table, a summary, a figure and the files in OUT/calibrate/."""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, cast

import numpy as np
import pandas as pd

from ..design.factors import Factor, actual_to_coded
from .base import STAGE
from .consistent import consistent_mask
from .plot import plot
from .settings import Settings
from .surrogate import Surrogate


@dataclass
class CalibrationResult:
    """What ``calibrate`` found: chosen point, every run, the history per batch and the consistent set, under the
    ``settings`` it ran with (their factors, target, tol, confidence, budget, batch and n_init read through)."""

    settings: Settings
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
    def factors(self) -> tuple[Factor, ...]:
        return self.settings.factors

    @property
    def target(self) -> float:
        return self.settings.target

    @property
    def tol(self) -> float:
        return float(self.settings.tol)

    @property
    def confidence(self) -> float:
        return float(self.settings.confidence)

    @property
    def budget(self) -> int:
        return self.settings.budget

    @property
    def batch(self) -> int:
        return self.settings.batch

    @property
    def n_init(self) -> int:
        return self.settings.n_init

    @property
    def names(self) -> list[str]:
        return self.settings.names

    def _coded(self, points) -> np.ndarray:
        if isinstance(points, pd.DataFrame):
            return np.column_stack([actual_to_coded(points[f.name].to_numpy(float), f) for f in self.factors])
        if isinstance(points, Mapping):
            return np.array([[actual_to_coded(float(points[f.name]), f) for f in self.factors]])
        return np.atleast_2d(np.asarray(points, dtype=float))

    def predict(self, actual) -> tuple[np.ndarray, np.ndarray]:
        """Predicted seed-averaged F_max (N) and its sd (N) at actual values (DataFrame or dict)."""
        sur = cast(Surrogate, self.surrogate)  # set by Search.result()
        mu, sd = sur.predict(self._coded(actual))
        f = sur.untransform(mu)
        return f, (f * sd if self.log_response else sd)

    def is_consistent(self, actual) -> np.ndarray:
        """True where the parameter values (DataFrame or dict, actual units) are consistent with the target."""
        return consistent_mask(cast(Surrogate, self.surrogate), self._coded(actual), self.target, self.confidence,
                               self.measured_sd)

    def to_frame(self) -> pd.DataFrame:
        """Every run, one row each (what calibrate.csv holds)."""
        return self.runs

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

    def summary_lines(self) -> list[str]:
        """The runs per batch, the stop reason, the chosen point, the consistent extent and the statement."""
        per_batch = self.runs.groupby("batch").agg(runs=("run", "size"), f_min=("f_max_N", "min"),
                                                   f_max=("f_max_N", "max"))
        err = "n/a" if self.final_error is None else f"{100 * self.final_error:.2f}%"
        sim = ("not simulated" if self.simulated_mean_N is None
               else f"{self.simulated_mean_N:.4g} N (n={self.simulated_n})")
        return [*per_batch.to_string().splitlines(),
                f"{self.stopped_because} after {self.runs_used} of {self.budget} runs",
                "chosen: " + ", ".join(f"{k}={v:.4g}" for k, v in self.chosen_actual.items())
                + f"  predicted {self.predicted_f_max_N:.4g} ± {self.predicted_sd_N:.2g} N, "
                  f"P(within {100 * self.tol:g}%) {self.probability:.3f}; simulated {sim}, error {err}",
                *(f"consistent {name}: [{e['min']:.4g}, {e['max']:.4g}]"
                  for name, e in self.consistent.get("extent", {}).items()),
                self.statement]

    def plot(self, ax) -> None:
        """GP mean contours, the target band, the consistent set, the evaluated points and the chosen point."""
        plot(self, ax)


def write_outputs(res: CalibrationResult, camp, out: Path | str) -> Path:
    """OUT/calibrate/: calibrate.json, calibrate.csv, calibrate.png, manifest.json."""
    from ..io import write_csv_atomic, write_json
    from ..model.manifest import base_manifest
    from ..plots import pyplot, save

    d = Path(out) / STAGE
    d.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(res.to_frame(), d / "calibrate.csv")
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
