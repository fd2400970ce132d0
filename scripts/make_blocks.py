"""Compute the blocks calib ships (calib/data/blocks/): the first block (seeds 1-4) of every straw of campaigns/*.toml
and of the spec's defaults, one per particle size and size spread there.

    python scripts/make_blocks.py            # the missing ones
    python scripts/make_blocks.py --force    # all of them again

Each block is computed in a child process whose OpenBLAS runs its Haswell kernel (OPENBLAS_CORETYPE=Haswell, set
for that child only; the CPU needs AVX2 and FMA): the kernel the shipped blocks were computed with, and that calib
made every AVX2 machine use before the blocks shipped, so the shipped blocks are the blocks existing caches and run
stores hold under the same keys.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from calib.model import block, spec  # noqa: E402

KERNEL = "Haswell"


def shipped_straws() -> list[block.BlockGeometry]:
    """The first block of every straw calib ships a spec for (carved packings only), distinct."""
    from calib.stages.run import load_model

    params = [spec.defaults()] + [dict(load_model(f).params) for f in sorted((REPO / "campaigns").glob("*.toml"))]
    found = {}
    for p in params:
        if p.get("pack_method", "carve") == "carve":
            g = block.BlockGeometry.of({**p, "seed": 1})
            found[json.dumps(g.recipe(), sort_keys=True)] = g
    return list(found.values())


def compute(recipe: dict) -> None:
    """In the child: compute one block and write it into calib/data/blocks/<its key>/."""
    g = block.BlockGeometry(recipe["dp"], recipe["spread"], recipe["cell_dp"], recipe["period_dp"], recipe["index"])
    kernels = block.blas_kernels()
    if not kernels or not all(k.endswith("-" + KERNEL) for k in kernels):
        raise SystemExit(f"BLAS kernels {kernels}, not OpenBLAS {KERNEL}: run this on a CPU with AVX2 and FMA")
    x, radius, info = block.pack_block(g)
    key = g.computed_key()
    shutil.rmtree(block.SHIPPED_DIR / key, ignore_errors=True)
    block.write_block(g, x, radius, info, key, block.SHIPPED_DIR / key, compressed=True)
    print(f"{key}: {len(radius)} particles, {info['iterations']} iterations, {info['block_wall_s']} s, "
          f"{(block.SHIPPED_DIR / key / 'block.npz').stat().st_size} bytes")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--force", action="store_true", help="compute the shipped blocks again")
    ap.add_argument("--one", help=argparse.SUPPRESS)  # the child: one recipe as JSON
    args = ap.parse_args()
    if args.one:
        return compute(json.loads(args.one))
    block.SHIPPED_DIR.mkdir(parents=True, exist_ok=True)
    for g in shipped_straws():
        if not args.force and json.dumps(g.recipe(), sort_keys=True) in block.shipped_blocks():
            print(f"shipped already: {g}")
            continue
        subprocess.run([sys.executable, __file__, "--one", json.dumps(g.recipe())], check=True,
                       env={**os.environ, "OPENBLAS_CORETYPE": KERNEL})


if __name__ == "__main__":
    main()
