"""What a packing costs against the cut it feeds, for each packing method, side by side in one run.

    python bench/bench_pack.py [--spec campaigns/tiny.toml --seeds 10 --cut-seeds 10] [--jobs 2] [--out DIR]

For each method ([straw].pack_method: grow-settle, carve) the packings of seeds 1..N are computed in a fresh cache
(so the carve's block is paid for in full, none taken from calib's shipped blocks: a block serves
calib.model.block.CELLS^2 seeds) and the first --cut-seeds of
them are cut (fresh store). Prints per method the packing wall per seed (mean over the N seeds), the median cut
wall and their ratio, the packing facts (solid fraction, largest overlap, bond fabric anisotropy), F_max over the
cut seeds, and for the carve the correlation of F_max with the carve position (Pearson, Holm-adjusted p: seeds
are independent when no p is small). The last line is `packing/cut <ratio>` of the carve.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import stats

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from calib.io import write_csv_atomic  # noqa: E402
from calib.loop.residuals import holm  # noqa: E402
from calib.model import block, simulate, spec  # noqa: E402
from calib.model.pack import fabric_anisotropy, make_packing  # noqa: E402
from calib.run import run_jobs  # noqa: E402
from calib.stages.run import load_model  # noqa: E402

METHODS = ("grow-settle", "carve")


def pack_rows(s: spec.RunSpec, method: str, n_seeds: int, cache: Path) -> tuple[list[dict], dict]:
    """Pack seeds 1..n in `cache` (timed, one after another) and measure each packing."""
    rows, packings = [], {}
    gap = s.params["gap"] * s.params["particle_diameter_mm"] * 1e-3
    for seed in range(1, n_seeds + 1):
        p = {**s.params, "pack_method": method, "seed": seed}
        t0 = time.perf_counter()
        pk = make_packing(p, cache)
        wall = time.perf_counter() - t0
        pk = simulate.crop_packing(pk, p)
        aniso, _ = fabric_anisotropy(pk.x, pk.radius, gap)
        carve = pk.info.get("carve", {})
        rows.append({"method": method, "seed": seed, "pack_wall_s": wall, "particles": len(pk.radius),
                     "solid_fraction": pk.info["solid_fraction"], "max_overlap_rel": pk.info["max_overlap_rel"],
                     "fabric_anisotropy": aniso, "carve_x_m": (carve.get("axis_m") or [np.nan] * 3)[0],
                     "carve_y_m": (carve.get("axis_m") or [np.nan] * 3)[1],
                     "carve_z_m": (carve.get("axis_m") or [np.nan] * 3)[2],
                     "carve_roll_rad": carve.get("roll_rad", np.nan)})
        packings[seed] = pk
    return rows, packings


def cut_walls(s: spec.RunSpec, method: str, packings: dict, n_cut: int, store: Path, jobs: int) -> pd.DataFrame:
    specs = [s.with_values({"pack_method": method, "seed": seed}) for seed in range(1, n_cut + 1)]
    job_list = [simulate.build_job(sp, stage="bench-pack", label={"method": method}, packing=packings[sp.seed])
                for sp in specs]
    rep = run_jobs(job_list, store, n_jobs=jobs, quiet=True).rows
    return pd.DataFrame({"method": method, "seed": [sp.seed for sp in specs], "f_max_N": rep["f_max_N"].values,
                         "cut_wall_s": rep["wall_s"].values, "status": rep["status"].values})


def independence(df: pd.DataFrame) -> list[str]:
    """Pearson r of F_max with each carve coordinate, Holm-adjusted."""
    cols = ["carve_x_m", "carve_y_m", "carve_z_m", "carve_roll_rad"]
    res = [(c, *stats.pearsonr(df[c], df["f_max_N"])) for c in cols]
    adj = holm([p for _, _, p in res])
    return [f"  F_max vs {c}: r = {r:+.2f}, p = {p:.2f}, p_Holm = {a:.2f}" for (c, r, p), a in zip(res, adj)]


def bench_spec(path: str, n_seeds: int, n_cut: int, jobs: int, root: Path,
               methods: tuple[str, ...] = METHODS) -> tuple[pd.DataFrame, list[str]]:
    s = load_model(Path(path))
    lines, frames = [f"== {path}: {n_seeds} packings per method, {n_cut} cut"], []
    for method in methods:
        rows, packings = pack_rows(s, method, n_seeds, root / f"cache-{method}")
        cuts = cut_walls(s, method, packings, n_cut, root / "store", jobs)
        df = pd.DataFrame(rows).merge(cuts, on=["method", "seed"], how="left")
        frames.append(df)
        pack, cut = df["pack_wall_s"].mean(), df["cut_wall_s"].median()
        f = df["f_max_N"].dropna()
        lines += [f"{method:12s} packing {pack:8.2f} s/seed (first {df['pack_wall_s'].iloc[0]:.2f} s), "
                  f"cut {cut:8.2f} s, packing/cut {pack / cut:.3f}",
                  f"{'':12s} solid fraction {df['solid_fraction'].min():.3f}-{df['solid_fraction'].max():.3f}, "
                  f"largest overlap {df['max_overlap_rel'].max() * 100:.3f} % dp, fabric anisotropy "
                  f"{df['fabric_anisotropy'].mean():.3f} (max {df['fabric_anisotropy'].max():.3f}), F_max "
                  f"{f.mean():.4g} N (cv {f.std(ddof=1) / f.mean() * 100 if len(f) > 1 else float('nan'):.1f} %, "
                  f"n {len(f)})"]
    both = pd.concat(frames, ignore_index=True)
    carved = both[(both["method"] == "carve") & both["f_max_N"].notna()]
    if len(carved) >= 5:
        lines += ["independence of carved seeds:", *independence(carved)]
    return both, lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", action="append", default=None, help="spec file (repeatable)")
    ap.add_argument("--seeds", type=int, action="append", default=None, help="packings per method, per --spec")
    ap.add_argument("--cut-seeds", type=int, action="append", default=None, help="cuts per method, per --spec")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--block-fraction", type=float, default=None,
                    help=f"solid fraction of the carve's blocks (default calib.model.block's {block.BLOCK_FRACTION})")
    ap.add_argument("--methods", default=",".join(METHODS), help="comma-separated packing methods")
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.block_fraction:
        block.BLOCK_FRACTION = args.block_fraction  # part of the block's cache key
    specs = args.spec or ["campaigns/tiny.toml"]
    n = args.seeds or [10] * len(specs)
    cut = args.cut_seeds or n
    if not len(specs) == len(n) == len(cut):
        ap.error("give --seeds and --cut-seeds once per --spec")
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    ratios, frames = [], []
    with tempfile.TemporaryDirectory(prefix="bench-pack-") as tmp:
        block.SHIPPED_DIR = Path(tmp) / "no-shipped-blocks"  # every block is computed here, and paid for
        block.shipped_blocks.cache_clear()
        for path, k, c in zip(specs, n, cut):
            df, lines = bench_spec(path, k, c, args.jobs, Path(tmp) / Path(path).stem,
                                   tuple(args.methods.split(",")))
            print("\n".join(lines), flush=True)
            frames.append(df.assign(spec=path))
            new = df[df["method"] == "carve"]
            if len(new):
                ratios.append(new["pack_wall_s"].mean() / new["cut_wall_s"].median())
    if args.out:
        write_csv_atomic(pd.concat(frames, ignore_index=True), args.out / "bench_pack.csv")
    if ratios:
        print(f"packing/cut {max(ratios):.3f}")
    return 0


if __name__ == "__main__":
    from calib.cli import script_main

    sys.exit(script_main(main))
