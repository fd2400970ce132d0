"""Runner overhead benchmark: how much of the campaign's wall time the engines actually run.

    python bench/bench_runner.py --jobs 2 --n 8
    python bench/bench_runner.py --jobs 2 --factory bench.runner_jobs:tiny   # real tiny LIGGGHTS runs
    python bench/bench_runner.py --scheduler tcp://head:8786 --jobs 8 # on a dask cluster

efficiency = sum(engine wall of every run, as timed by the runner around the subprocess)
             / (jobs x campaign wall)
where ``jobs`` is the number of engine slots (--jobs). 1.0 means the slots were never idle.
A factory is ``module:function`` called as ``function(n, workdir)`` and returning a list of
calib.run.Job (bench/runner_jobs.py has the default stand-in runs and the tiny straw's); every run happens in a
fresh temp root, so nothing is reused.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import pandas  # noqa: E402,F401  (imported up front: a one-off import is not runner overhead)

from bench.runner_jobs import sleepers  # noqa: E402
from calib.run import Job, run_jobs  # noqa: E402


def load_factory(spec: str):
    """Import a 'module:function' job factory."""
    module, _, func = spec.partition(":")
    if not func:
        raise SystemExit(f"--factory must be module:function, got {spec!r}")
    return getattr(importlib.import_module(module), func)


def measure(jobs: list[Job], slots: int, scheduler: str | None = None, quiet: bool = True) -> dict:
    """Run ``jobs`` in a fresh root and return wall times and efficiency."""
    with tempfile.TemporaryDirectory(prefix="calib-bench-") as root:
        t0 = time.perf_counter()
        report = run_jobs(jobs, Path(root), n_jobs=slots, scheduler=scheduler, quiet=quiet)
        wall = time.perf_counter() - t0
    engine = float(report.rows.loc[report.rows["status"] != "reused", "wall_s"].sum())
    return {"runs": len(jobs), "slots": slots, "campaign_wall_s": wall, "engine_wall_s": engine,
            "efficiency": engine / (slots * wall) if wall > 0 else float("nan"), "counts": report.counts}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--jobs", type=int, default=2, help="engine slots (n_jobs, or dask worker threads)")
    ap.add_argument("--n", type=int, default=None, help="number of runs (default 4 x jobs)")
    ap.add_argument("--sleep", type=float, default=1.0, help="seconds each stand-in run sleeps")
    ap.add_argument("--factory", default=None, help="module:function(n, workdir) -> list[Job]")
    ap.add_argument("--scheduler", default=None, help="dask scheduler address (default: local pool)")
    ap.add_argument("--progress", action="store_true", help="show the progress bar")
    args = ap.parse_args(argv)
    n = args.n or 4 * args.jobs
    with tempfile.TemporaryDirectory(prefix="calib-bench-work-") as work:
        if args.factory:
            jobs = list(load_factory(args.factory)(n, Path(work)))
        else:
            jobs = sleepers(n, Path(work), args.sleep)
        res = measure(jobs, args.jobs, args.scheduler, quiet=not args.progress)
    print(f"runs={res['runs']} slots={res['slots']} campaign_wall={res['campaign_wall_s']:.2f}s "
          f"engine_wall_sum={res['engine_wall_s']:.2f}s counts={res['counts']}")
    print(f"runner efficiency = {res['efficiency']:.3f}")
    return 0


if __name__ == "__main__":
    from calib.cli import script_main

    sys.exit(script_main(main))
