"""F_max against particle size at fixed macroscopic stiffness and strength (PFC 5's deformability method).

    python bench/convergence.py [--spec campaigns/tiny.toml] [--dp 1.0,0.75,0.6] [--seeds 5]
                                [--set KEY=VALUE ...] [--jobs 2] [--out DIR]

The spec's stiffnesses at its own particle size are restated as moduli (calib.model.spec.MODULI: E* = kn L / (pi R^2)
for contacts, E*_bond = pb_kn L for bonds, and the kn/ks ratios), so that the coarsest size reproduces the spec
exactly, and every size of --dp is cut with those moduli: contact springs scale with R, pb_kn with 1/R, strengths
(stresses), density, blade and fixture stay. Each size gets --seeds packings (seeds 1..N). Prints per size the
particles, steps, median wall per run, mean F_max with its standard error and the change of the mean against the
next coarser size; the last line is `convergence <pct> % from <dp> to <dp> mm` for the two finest sizes (the
criterion: <= 5 %).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from calib.io import write_csv_atomic, write_json  # noqa: E402
from calib.model import simulate, spec  # noqa: E402
from calib.run import run_jobs  # noqa: E402
from calib.run.execution import default_store  # noqa: E402
from calib.stages.run import load_with_overrides  # noqa: E402


def as_moduli(p) -> dict[str, float]:
    """The moduli and ratios that give the spec's own stiffnesses at its particle size (inverse of
    calib.model.spec.derive_stiffnesses)."""
    R = p["particle_diameter_mm"] * 1e-3 / 2
    out = {}
    for mod, (ratio, (kn, ks), _) in spec.MODULI.items():
        out[mod] = p[kn] / spec.stiffness_per_modulus(mod, R)
        out[ratio] = p[kn] / p[ks]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="campaigns/tiny.toml")
    ap.add_argument("--dp", default="1.0,0.75,0.6", help="particle diameters (mm), coarse to fine")
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--set", action="append", default=None, metavar="KEY=VALUE")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    try:
        sizes = [float(x) for x in args.dp.split(",")]
    except ValueError:
        ap.error("--dp is a comma-separated list of particle diameters in mm")
    base = load_with_overrides(Path(args.spec), args.set)
    moduli = as_moduli(base.params)
    kn_keys = {k for _, ks, _ in spec.MODULI.values() for k in ks}
    stripped = spec.RunSpec({**base.params, **moduli}, base.base_dir)  # stiffnesses now follow the moduli
    todo = [(dp, seed) for dp in sizes for seed in range(1, args.seeds + 1)]
    jobs = []
    for dp, seed in todo:
        s = stripped.with_values({"particle_diameter_mm": dp, "seed": seed})
        jobs.append(simulate.build_job(s, stage="bench-convergence", label={"dp_mm": dp}))
    rep = run_jobs(jobs, default_store(), n_jobs=args.jobs)
    runs = pd.DataFrame([{"dp_mm": dp, "seed": seed, "f_max_N": m and m["f_max_N"], "particles": m and m["particles"],
                          "steps": m and m["steps"], "wall_s": m and m["wall_s"],
                          "cut_complete": m and m["cut_complete"], "reason": why,
                          **({k: m["params"][k] for k in sorted(kn_keys)} if m else {})}
                         for (dp, seed), m, why in zip(todo, rep.summaries, rep.rows["reason"])])
    print(runs.drop(columns=sorted(kn_keys)).to_string(index=False))
    table = runs.groupby("dp_mm", sort=False).agg(
        particles=("particles", "median"), steps=("steps", "median"), wall_s=("wall_s", "median"),
        f_mean_N=("f_max_N", "mean"), f_sd_N=("f_max_N", "std"), n=("f_max_N", "count"))
    table["f_se_N"] = table["f_sd_N"] / np.sqrt(table["n"])
    table["change_pct"] = 100 * table["f_mean_N"].pct_change()
    print()
    print(table.to_string(float_format=lambda v: f"{v:.4g}"))
    if args.out:
        write_csv_atomic(runs, args.out / "convergence_runs.csv")
        write_csv_atomic(table.reset_index(), args.out / "convergence.csv")
        write_json(args.out / "convergence.json", {"spec": args.spec, "set": args.set or [], "moduli": moduli,
                                                   "sizes_mm": sizes, "seeds": args.seeds})
    if len(sizes) > 1:
        print(f"convergence {table['change_pct'].iloc[-1]:+.2f} % from {sizes[-2]:g} to {sizes[-1]:g} mm")
    return 0


if __name__ == "__main__":
    from calib.cli import script_main

    sys.exit(script_main(main))
