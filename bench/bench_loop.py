"""The loop's cost (`make bench-loop`): `calib loop` on one fixed lab-like data set of the tiny straw, today's
scheme against cheaper ones.

    python bench/bench_loop.py [--set KEY=VALUE ...] [--variant NAME:KEY=VALUE,...] [--specimens 8] [--store DIR]
                               [--out DIR]

The bench makes its data set with the engine, the way tests/test_loop_twins.py makes its twins: 4 moisture levels
(10 / 17 / 24 / 30 %), --specimens specimens each, every specimen its own packing (seeds the loop never simulates),
caliper jitter and a 3 % instrument scatter, and a moisture effect nobody declares (moisture_strength_slope
-0.06 /%). "Today" is campaigns/loop_tiny.toml after --set (`make bench-loop` sets the explicit dashpots there); the
truth is cut with today's scheme, so every scheme's loop meets the same data. The loop then runs on it with today's
scheme and with each --variant on top of it,
buying packings on demand up to its max_packings (16) per condition. Every loop starts from an empty run store
(--store DIR/<setting>, default a temporary folder), so its wall time is its own. Two engines at a time.

Printed per setting: wall time, runs (per stage), packings per condition, engine steps, the runs' own wall summed
(one engine each), the chosen effect with its strength and 95 % interval, and the RMSE before and of the
confirmation runs; the last line is `loop speedup <ratio>` (wall of today over wall of the last variant). --out DIR
writes bench_loop.json and keeps each loop's outputs (DIR/<setting>/loop/loop.json, its tables and figures).
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pandas as pd

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.bench_run import parse_variant  # noqa: E402
from calib import loop  # noqa: E402
from calib.model import spec  # noqa: E402
from calib.io import write_json  # noqa: E402
from calib.run.execution import Execution  # noqa: E402
from bench.twins import lab_twin  # noqa: E402

SPEC = REPO / "campaigns" / "loop_tiny.toml"
SLOPE = -0.06
TWIN = ("moisture_pct", (10.0, 17.0, 24.0, 30.0), lambda x: {"moisture_pct": x, "moisture_strength_slope": SLOPE}, 700)


def summed(out: Path) -> dict[str, float]:
    """The engine steps and the runs' own wall time (engine start to parsed result; the loop's wall exceeds it by
    its own work and by the engines it left idle), summed over every run the loop used: each stage's results.csv,
    the signature stages one and two folders down."""
    frames = [pd.read_csv(f, usecols=["steps", "wall_s"]) for f in (out / "loop" / "runs").rglob("results.csv")]
    return {c: float(sum(d[c].fillna(0).sum() for d in frames)) for c in ("steps", "wall_s")}


def one_loop(camp, cfg, data: Path, out: Path, store: Path) -> dict[str, Any]:
    """Run the loop once from an empty store; what it cost and what it found."""
    t0 = time.perf_counter()
    loop.run_loop(camp, data, out, cfg, execution=Execution(jobs=2, store=store, quiet=True))
    wall = time.perf_counter() - t0
    j = json.loads((out / "loop" / "loop.json").read_text())
    after = (j.get("error_after") or {}).get("simulated") or {}
    key = ((j["parameters"].get("effect") or {}).get("strength")) if j.get("chosen") else None
    used = summed(out)
    return {"wall_s": wall, "runs": j["runs"], "total_runs": sum(j["runs"].values()),
            "steps": int(used["steps"]), "run_wall_s": used["wall_s"],
            "packings_per_condition": [c["packings"] for c in j["packings"]["per_condition"]],
            "packings_stopped": j["packings"]["stopped"], "chosen": j["chosen"],
            "strength_key": key, "strength": (j["parameters"].get("after") or {}).get(key) if key else None,
            "strength_ci95": j.get("strength_ci95"), "rmse_before": j["error_before"]["rmse"],
            "rmse_confirmed": after.get("rmse"), "decision": j.get("decision")}


def line(name: str, r: dict[str, Any]) -> str:
    ci = r["strength_ci95"]
    strength = (f"{r['strength_key']} {r['strength']:.3g} (95 % CI {ci[0]:.3g} .. {ci[1]:.3g}; planted "
                f"moisture_strength_slope {SLOPE:g})" if r["strength"] is not None and ci else "no strength")
    rm = "n/a" if r["rmse_confirmed"] is None else f"{r['rmse_confirmed']:.3g}"
    return (f"{name:>8}: wall {r['wall_s'] / 60:.1f} min, {r['total_runs']} runs "
            f"({', '.join(f'{k} {v}' for k, v in r['runs'].items())}), packings per condition "
            f"{'/'.join(map(str, r['packings_per_condition']))} ({r['packings_stopped']}), "
            f"{r['steps'] / 1e6:.2f} M steps, runs' own wall {r['run_wall_s'] / 60:.1f} min; "
            f"chosen {r['chosen']}, "
            f"{strength}; RMSE {r['rmse_before']:.3g} -> confirmed {rm} N")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--set", dest="sets", action="append", default=None, metavar="KEY=VALUE",
                    help="today's settings: the campaign's model with these values (truth and every loop)")
    ap.add_argument("--variant", action="append", default=None, metavar="NAME:KEY=VALUE,...")
    ap.add_argument("--specimens", type=int, default=8)
    ap.add_argument("--store", type=Path, default=None, help="run stores per setting (default: a temporary folder)")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    variants = dict(parse_variant(v) for v in args.variant or [])
    camp, cfg = loop.load(SPEC)
    if args.sets:
        camp = dataclasses.replace(camp, model=camp.model.with_values(spec.parse_set(args.sets)))
    cfg = dataclasses.replace(cfg, packing_budget=None)
    with tempfile.TemporaryDirectory(prefix="bench-loop-") as tmp:
        root = Path(tmp)
        stores = args.store or root / "store"
        data, n_truth = lab_twin(camp, "bench-moisture", root / "data", stores / "truth", TWIN, args.specimens)
        print(f"data: {len(TWIN[1])} moisture levels x {args.specimens} specimens, {n_truth} truth runs "
              f"(today's scheme), moisture_strength_slope {SLOPE:g} planted", flush=True)
        rows = {}
        for name, values in {"today": {}, **variants}.items():
            c = dataclasses.replace(camp, model=camp.model.with_values(values)) if values else camp
            out = args.out / name if args.out else root / "out" / name  # the loop's own outputs kept with --out
            rows[name] = {"values": values, **one_loop(c, cfg, data, out, stores / name)}
            print(line(name, rows[name]), flush=True)
    last = list(rows)[-1]
    speedup = rows["today"]["wall_s"] / rows[last]["wall_s"]
    if args.out:
        write_json(args.out / "bench_loop.json", {"spec": str(SPEC.relative_to(REPO)), "set": args.sets or [],
                                                  "specimens": args.specimens,
                                                  "planted_moisture_strength_slope": SLOPE, "truth_runs": n_truth,
                                                  "settings": rows, "speedup": speedup})
    print(f"loop speedup {speedup:.2f} ({last} against today)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
