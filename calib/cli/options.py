"""The command-line options every verb shares (typer Option objects) and their one check."""
from __future__ import annotations

import typer

from ..errors import SpecError

JOBS = typer.Option(0, "--jobs", help="engines at once (default: [campaign].jobs or every core)")
STORE = typer.Option(None, "--store", help="run store folder (default $CALIB_STORE or ~/.cache/calib/store)")
QUIET = typer.Option(False, "--quiet", help="no progress bar: one log line per finished run")
SCHED = typer.Option(None, "--scheduler", help="tcp://HOST:PORT of an existing Dask cluster")


def check_jobs(jobs: int) -> int:
    """``--jobs`` as given: a count of engines, or 0 for the default ([campaign].jobs, else every core)."""
    if jobs < 0:
        raise SpecError(f"--jobs must be >= 1 (or 0: [campaign].jobs, else every core), got {jobs}")
    return jobs


def campaign_jobs(camp, jobs: int) -> int:
    """``--jobs`` checked, with 0 replaced by the campaign's [campaign].jobs (still 0, every core, when unset)."""
    return check_jobs(jobs) or (camp.settings["campaign"]["jobs"] if camp else 0)
