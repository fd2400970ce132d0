"""Job factories of the runner benchmark (bench/bench_runner.py), each ``function(n, workdir) -> list[Job]``.

``sleepers``: n stand-in runs (a Python process that sleeps, then writes out.json), distinct keys, no engine.
``tiny``: n distinct real tiny-straw runs (campaigns/tiny.toml, pb_ten varied) on one packing.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from calib.errors import EngineError
from calib.model import simulate, spec
from calib.model.pack import make_packing
from calib.run import Job

TINY = Path(__file__).resolve().parents[1] / "campaigns" / "tiny.toml"
SLEEPER = ("import json, time; p = json.load(open('params.json')); time.sleep(p['sleep']); "
           "json.dump({'f_max_N': 1.0}, open('out.json', 'w'))")


def sleepers(n: int, workdir: Path, sleep_s: float = 1.0) -> list[Job]:
    """``n`` stand-in runs that each sleep ``sleep_s`` (the runner's overhead without an engine)."""
    return [Job(stage="bench", label={"k": k}, seed=1, files={"params.json": json.dumps({"k": k, "sleep": sleep_s})},
                argv=(sys.executable, "-c", SLEEPER), parser="bench.runner_jobs:parse", engine_id="sleeper")
            for k in range(n)]


def parse(run_dir: Path) -> dict:
    """The stand-in's result (out.json); EngineError when it wrote none."""
    try:
        return json.loads((Path(run_dir) / "out.json").read_text())
    except (FileNotFoundError, ValueError) as exc:
        raise EngineError(f"out.json missing or not JSON ({exc})") from None


def tiny(n: int, workdir: Path) -> list[Job]:
    """``n`` real tiny-straw runs, pb_ten varied by 1 % each, all on one packing."""
    base = spec.load(TINY)
    packing = make_packing(base.params)
    return [simulate.build_job(base.with_values({"pb_ten": 5e4 * (1 + 0.01 * k)}), stage="bench",
                               label={"k": k}, packing=packing) for k in range(n)]
