"""Does simulating only a centred section of the straw change F_max? Paired check on the same packings.

    python bench/section_check.py [--spec campaigns/zheng2021.toml] [--sections 60,40] [--seeds 1,2,3]
                                  [--set KEY=VALUE ...] [--out DIR]

Each packing (seed) is cut whole (`section_mm` = 0, the reference) and cropped to each section (`section_mm`:
the same particles near the cut, clamped section_mm/2 - clamp_mm from the cut plane). A section is valid when the
mean F_max is within 3 % of the whole straw's (the quasi-static criterion of docs/quasi-static.md), and shown so
with 95 % confidence when the paired t interval lies inside +-3 %. Prints the per-run table, the verdicts and the
cost ratio (steps x particles), and with --out writes DIR/section_check.csv and .json. Runs go through the store.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import pandas as pd

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.quasi_static import CRITERION, paired_runs, verdict_text, verdicts  # noqa: E402
from calib.stages.run import load_with_overrides  # noqa: E402
from calib.io import write_csv_atomic, write_json  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="campaigns/zheng2021.toml")
    ap.add_argument("--sections", default="60,40", help="comma-separated section lengths in mm")
    ap.add_argument("--seeds", default="1,2,3", help="comma-separated packing seeds")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], dest="sets", metavar="KEY=VALUE")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    s = load_with_overrides(Path(args.spec), args.sets)
    try:
        sections = [float(x) for x in args.sections.split(",")]
        seeds = [int(x) for x in args.seeds.split(",")]
    except ValueError:
        ap.error("--sections and --seeds are comma-separated numbers, e.g. --sections 60,40 --seeds 1,2,3")
    rows = []
    for seed, sec, summ in paired_runs(s, "section_mm", [0.0, *sections], seeds, "section-check", args.jobs):
        rows.append({"seed": seed, "section_mm": sec or s.params["length_mm"], "f_max_N": summ["f_max_N"],
                     "displacement_at_f_max_mm": summ["displacement_at_f_max_mm"],
                     "severed_at_mm": summ.get("severed_at_mm"), "cut_complete": summ["cut_complete"],
                     "particles": summ["particles"], "steps": summ["steps"], "wall_s": summ["wall_s"],
                     "bonds_broken": summ["bonds_broken"]})
    runs = pd.DataFrame(rows)
    print(runs.to_string(index=False))
    whole = float(s.params["length_mm"])
    res = verdicts(runs, col="section_mm", pairs=[(sec, whole) for sec in sections])
    cost = runs.assign(cost=runs["steps"] * runs["particles"]).groupby("section_mm")["cost"].mean()
    for r in res:
        sec = r.pop("v_m_s")
        r.pop("v_half_m_s")
        r["section_mm"] = sec
        r["cost_ratio"] = float(cost[sec] / cost[whole])
        print(verdict_text(r, f"section {sec:g} mm vs the whole {whole:g} mm", "valid")
              + f"\n  cost {r['cost_ratio']:.2f} x the whole straw's (steps x particles)")
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
        write_csv_atomic(runs, args.out / "section_check.csv")
        write_json(args.out / "section_check.json", {"spec": str(args.spec), "set": args.sets,
                                                    "criterion": CRITERION, "runs": rows, "verdicts": res})
    return 0


if __name__ == "__main__":
    from calib.cli import script_main

    sys.exit(script_main(main))
