"""How F_max grows with the straw diameter: the exponent b of F_max ~ d^b, per bond law, on the same packings seeds.

    python bench/diameter_scaling.py [--spec campaigns/bench_paper.toml] [--diameters 13,15,17] [--seeds 1,2,3]
        [--variant NAME:KEY=VALUE,KEY=VALUE ...] [--measured 13:151,15:199,17:241] [--jobs 2] [--out DIR]

Every variant (default: the spec as it is, "spec") is cut at every diameter with every seed. The exponent is the
least-squares slope of log F_max on log d over all runs, with its 95 % t interval; F/d^2 per diameter shows
whether F follows the cross-section, error_pct the mean's relative error against the measured series. --measured
gives the measured series (default: the paper's Table 8, 151 / 199 / 241 N at 13 / 15 / 17 mm, exponent 1.74). The last line is
`exponent <variant> <b> (95 % CI lo .. hi), measured <b>` for each variant.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from calib.io import write_csv_atomic  # noqa: E402
from calib.model import simulate, spec  # noqa: E402
from calib.run import run_jobs  # noqa: E402
from calib.run.execution import default_store  # noqa: E402
from calib.stages.run import load_model  # noqa: E402


def exponent(d: np.ndarray, f: np.ndarray) -> tuple[float, float, float]:
    """Slope of log f on log d and its 95 % t interval."""
    res = stats.linregress(np.log(d), np.log(f))
    t = stats.t.ppf(0.975, len(d) - 2) if len(d) > 2 else float("nan")
    return res.slope, res.slope - t * res.stderr, res.slope + t * res.stderr


def parse_variant(text: str) -> tuple[str, dict]:
    name, _, body = text.partition(":")
    return name, spec.parse_set([kv for kv in body.split(",") if kv])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="campaigns/bench_paper.toml")
    ap.add_argument("--diameters", default="13,15,17")
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--variant", action="append", default=None, metavar="NAME:KEY=VALUE,...")
    ap.add_argument("--measured", default="13:151,15:199,17:241")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    try:
        diameters = [float(x) for x in args.diameters.split(",")]
        seeds = [int(x) for x in args.seeds.split(",")]
        measured = {float(k): float(v) for k, v in (kv.split(":") for kv in args.measured.split(",") if kv)}
    except ValueError:
        ap.error("--diameters, --seeds and --measured are comma-separated numbers (measured: D:F pairs)")
    base = load_model(Path(args.spec))
    variants = [parse_variant(v) for v in (args.variant or ["spec:"])]
    todo = [(name, d, seed, {**vals, "diameter_mm": d, "seed": seed})
            for name, vals in variants for d in diameters for seed in seeds]
    jobs = [simulate.build_job(base.with_values(v), stage="bench-diameter", label={"variant": name})
            for name, _, _, v in todo]
    rep = run_jobs(jobs, default_store(), n_jobs=args.jobs)
    runs = pd.DataFrame([{"variant": name, "diameter_mm": d, "seed": seed, "f_max_N": m and m["f_max_N"],
                          "cut_complete": m and m["cut_complete"], "bonds_broken": m and m["bonds_broken"],
                          "wall_s": m and m["wall_s"], "reason": why}
                         for (name, d, seed, _), m, why in zip(todo, rep.summaries, rep.rows["reason"])])
    print(runs.to_string(index=False))
    if args.out:
        write_csv_atomic(runs, args.out / "diameter_scaling.csv")
    lines = []
    bm = exponent(np.array(list(measured)), np.array(list(measured.values())))[0] if len(measured) > 1 else np.nan
    for name, grp in runs.dropna(subset=["f_max_N"]).groupby("variant", sort=False):
        per = grp.groupby("diameter_mm")["f_max_N"].agg(["mean", "std", "count"])
        per["F_over_d2"] = per["mean"] / per.index.to_numpy() ** 2
        per["error_pct"] = [100 * (m / measured[d] - 1) if d in measured else np.nan for d, m in per["mean"].items()]
        print(f"\n{name}:\n{per.to_string(float_format=lambda v: f'{v:.4g}')}")
        b, lo, hi = exponent(grp["diameter_mm"].to_numpy(), grp["f_max_N"].to_numpy())
        lines.append(f"exponent {name} {b:.2f} (95 % CI {lo:.2f} .. {hi:.2f}), measured {bm:.2f}")
    print("\n" + "\n".join(lines))
    return 0


if __name__ == "__main__":
    from calib.cli import script_main

    sys.exit(script_main(main))
