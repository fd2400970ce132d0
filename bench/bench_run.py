"""The paper-size cut, today's settings against cheaper ones, on the same packings, with the quasi-static check.

    python bench/bench_run.py [--spec campaigns/bench_paper.toml] [--set KEY=VALUE ...] [--seeds 1,2,3,4,5]
                              [--new speed_m_s=0.4 --new facet_shear_damping=0] [--diameters 13,15,17] [--out DIR]

At the spec's diameter and at every diameter of --diameters, every packing (seed) is cut with the spec's settings
(today, after --set), with the --new settings and with the --new settings at half the blade speed (the
quasi-static check: F_max must not change when the loading rate halves). All runs of one call share the machine
(--jobs engines at once, one core each), so their wall times compare side by side. Prints per diameter the mean
F_max of each setting and the paired relative differences (95 % t intervals): new vs half speed (quasi-static),
new at half speed vs today (the scheme's physics at one speed, when --new doubles today's speed) and new vs today,
and the median wall time per run; the last line is `speedup <ratio> at quasi-static error <pct>` at the spec's
diameter (ratio of median wall times, today / new; error = |mean F(new) - mean F(new, v/2)| / mean F(v/2)).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.quasi_static import mean_ci  # noqa: E402
from calib import simulate, spec  # noqa: E402
from calib.io import write_csv_atomic  # noqa: E402
from calib.run import run_jobs  # noqa: E402
from calib.stages.run import default_store, load_with_overrides  # noqa: E402


def cases(s: spec.RunSpec, new: dict, seeds: list[int], diameters: list[float]) -> list[tuple[str, float, int, dict]]:
    """(setting, diameter, seed, values) of every run: today, new and new at half speed at every diameter, the
    spec's first."""
    d0 = float(s.params["diameter_mm"])
    half = {**new, "speed_m_s": new.get("speed_m_s", s.params["speed_m_s"]) / 2}
    out = []
    for d in [d0, *sorted(set(diameters) - {d0})]:
        for seed in seeds:
            base = {"diameter_mm": d, "seed": seed}
            out += [("today", d, seed, base), ("new", d, seed, {**base, **new}),
                    ("new_half_speed", d, seed, {**base, **half})]
    return out


def paired(wide: pd.DataFrame, a: str, b: str) -> str:
    pair = wide[[a, b]].dropna()
    rel = ((pair[a] - pair[b]) / pair[b]).to_numpy()
    m, _, lo, hi = mean_ci(rel)
    diff = abs(pair[a].mean() - pair[b].mean()) / pair[b].mean()
    return (f"{a} vs {b}: means {pair[a].mean():.4g} vs {pair[b].mean():.4g} N ({100 * diff:.2f} %), paired "
            f"{100 * m:+.2f} % (95 % CI {100 * lo:+.2f} .. {100 * hi:+.2f} %), n {len(pair)}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="campaigns/bench_paper.toml")
    ap.add_argument("--set", dest="sets", action="append", default=None, metavar="KEY=VALUE",
                    help="today's settings: the spec with these values")
    ap.add_argument("--seeds", default="1,2,3,4,5")
    ap.add_argument("--new", action="append", default=None, metavar="KEY=VALUE",
                    help="the cheaper settings (default speed_m_s=0.4, facet_shear_damping=0)")
    ap.add_argument("--diameters", default="", help="comma-separated diameters (mm) for the quasi-static check")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    s = load_with_overrides(Path(args.spec), args.sets)
    new = spec.parse_set(args.new or ["speed_m_s=0.4", "facet_shear_damping=0"])
    try:
        seeds = [int(x) for x in args.seeds.split(",")]
        diameters = [float(x) for x in args.diameters.split(",") if x]
    except ValueError:
        ap.error("--seeds and --diameters are comma-separated numbers")
    todo = cases(s, new, seeds, diameters)
    jobs = [simulate.build_job(s.with_values(v), stage="bench-run", label={"setting": k, "diameter_mm": d})
            for k, d, _, v in todo]
    rep = run_jobs(jobs, default_store(), n_jobs=args.jobs)
    runs = pd.DataFrame([{"setting": k, "diameter_mm": d, "seed": seed, "f_max_N": summ and summ["f_max_N"],
                          "steps": summ and summ["steps"], "wall_s": summ and summ["wall_s"], "reason": reason}
                         for (k, d, seed, _), summ, reason in zip(todo, rep.summaries, rep.rows["reason"])])
    print(runs.to_string(index=False))
    if args.out:
        write_csv_atomic(runs, args.out / "bench_run.csv")
    d0 = float(s.params["diameter_mm"])
    for d, grp in runs.groupby("diameter_mm"):
        wide = grp.pivot(index="seed", columns="setting", values="f_max_N")
        wall = grp.groupby("setting")["wall_s"].median()
        print(f"\n{d:g} mm: median wall per run " + ", ".join(f"{k} {v:.1f} s" for k, v in wall.items()))
        for a, b in (("new", "new_half_speed"), ("new_half_speed", "today"), ("new", "today")):
            print("  " + paired(wide, a, b))
    at = runs[runs["diameter_mm"] == d0]
    wall = at.groupby("setting")["wall_s"].median()
    means = at.groupby("setting")["f_max_N"].mean()
    err = abs(means["new"] - means["new_half_speed"]) / means["new_half_speed"]
    steps = at.groupby("setting")["steps"].median()
    print(f"median steps per run at {d0:g} mm: today {steps['today']:.0f}, new {steps['new']:.0f} "
          f"(ratio {steps['today'] / steps['new']:.2f})")
    print(f"speedup {wall['today'] / wall['new']:.2f} at quasi-static error {100 * err:.2f} %")
    return 0


if __name__ == "__main__":
    from calib.cli import script_main

    sys.exit(script_main(main))
