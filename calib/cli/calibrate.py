"""``calib calibrate``: sequential GP calibration of F_max (parse, call calib.calibrate, print its summary)."""
from __future__ import annotations

import contextlib
import logging
from pathlib import Path
from typing import Iterator, List, Optional

import typer

from .options import JOBS, QUIET, SCHED, STORE, check_jobs, execution


class _Progress(logging.Handler):
    """The library's progress records as ``calib calibrate: ...`` lines on stderr."""

    def emit(self, record: logging.LogRecord) -> None:
        typer.echo(f"calib calibrate: {record.getMessage()}", err=True)


@contextlib.contextmanager
def progress(quiet: bool) -> Iterator[None]:
    """Show the ``calib.calibrate`` logger's INFO records on stderr while the block runs (nothing when quiet)."""
    if quiet:
        yield
        return
    logger, handler = logging.getLogger("calib.calibrate"), _Progress(logging.INFO)
    level = logger.level
    logger.addHandler(handler)
    logger.setLevel(logging.INFO)
    try:
        yield
    finally:
        logger.removeHandler(handler)
        logger.setLevel(level)


def calibrate(
    spec: Path = typer.Argument(..., help="campaign TOML (model + [[factor]] + [campaign] seeds/target)"),
    out: Path = typer.Option(..., "--out", help="output folder (writes OUT/calibrate/)"),
    jobs: int = JOBS,
    budget: int = typer.Option(20, "--budget", help="at most this many DEM runs"),
    tol: float = typer.Option(0.02, "--tol", help="relative tolerance on F_max, e.g. 0.02 = 2 %"),
    target: Optional[float] = typer.Option(None, "--target", help="target F_max (N); default "
                                                                   "[campaign].target_f_max_N"),
    confidence: float = typer.Option(0.9, "--confidence",
                                     help="stop when P(within tol) at the best point reaches this"),
    batch: Optional[int] = typer.Option(None, "--batch", help="runs proposed at once (default: --jobs)"),
    n_init: Optional[int] = typer.Option(None, "--n-init", help="runs in the space-filling start"),
    factor: Optional[List[str]] = typer.Option(None, "--factor",
                                               help="NAME (a campaign [[factor]]) or NAME:LOW:HIGH[:log|linear]"
                                                    " (repeatable; default: every campaign factor)"),
    measured_sd: Optional[float] = typer.Option(None, "--measured-sd",
                                                help="sd of the measured F_max (N), widens the consistent set"),
    fresh_seeds: bool = typer.Option(False, "--fresh-seeds",
                                     help="a new seed (packing) for every run instead of cycling [campaign].seeds"),
    one_packing: bool = typer.Option(False, "--one-packing",
                                     help="every run on the first seed's packing (deterministic; no replicates; "
                                          "stops at the first run within --tol)"),
    store: Optional[Path] = STORE,
    quiet: bool = QUIET,
    scheduler: Optional[str] = SCHED,
) -> None:
    """Calibrate F_max to the target in a fraction of the runs (Gaussian process + batch acquisition), with the
    set of parameter values consistent with the target."""
    from ..calibrate import calibrate as run_calibration, parse_factor
    from ..calibrate.settings import build
    from ..model.campaign import load

    check_jobs(jobs)
    camp = load(spec)
    ex = execution(camp, jobs, store, quiet, scheduler)
    facs = [parse_factor(f, camp) for f in factor] if factor else None
    settings = build(camp, out, factors=facs, target=target, tol=tol, confidence=confidence, budget=budget,
                     batch=batch, n_init=n_init, execution=ex, measured_sd=measured_sd, fresh_seeds=fresh_seeds,
                     one_packing=one_packing)
    with progress(quiet):
        res = run_calibration(settings)
    for line in res.summary_lines():
        typer.echo(line)
    typer.echo(f"-> {out}/calibrate/ (calibrate.json, calibrate.csv, calibrate.png, manifest.json)")


def register(app: typer.Typer) -> None:
    """Add ``calibrate`` to ``app``."""
    app.command("calibrate")(calibrate)
