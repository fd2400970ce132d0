"""Carved packings: one dense periodic block per particle size class, each straw specimen carved out of it.

A block is a periodic box (period P along the straw axis x, a square cross-section of CELLS x CELLS cells of side c)
filled with N spheres at solid fraction BLOCK_FRACTION (N = phi V / v_mean; sizes dp (1 - s), dp, dp (1 + s) in
equal numbers). The spheres start at uniform random positions and are moved to a state without overlaps by
minimising the harmonic overlap energy E = sum_pairs (r_i + r_j - |x_i - x_j|)^2 / 2 under minimum-image
periodicity (L-BFGS, scipy): below jamming (phi_J ~ 0.64 for monodisperse spheres) the minimum is E = 0, a random
dense packing with no preferred direction (no gravity, no walls), as in O'Hern et al. (2003), Phys. Rev. E 68,
011306. The minimisation stops once the largest overlap is below OVERLAP_TOL dp.

Specimen `seed` s takes cell (s - 1) mod CELLS^2 of block (s - 1) // CELLS^2, so two seeds of one geometry never
share a particle; inside its cell the straw axis is placed at a seeded random offset (y, z within the cell's
slack, x anywhere in the period), the particles whose centres lie within the straw's radius and half-length are
kept, and the specimen is rotated by a seeded random roll about its axis and end-for-end flip. The straw's material
cross-section is then phi pi R^2 and surface particles stand out of the nominal cylinder by up to one radius: the
fixture rests on the specimen's own lowest and highest points (`Packing.z_extent`).

The cell side and period are whole numbers of dp (c = floor(d/dp + 1/2) + 1 >= d/dp + 1/2, P likewise from L), so
straws whose diameters differ by caliper jitter share blocks (and, for one seed, the same particles: common random
numbers).

The minimisation's ~1700 L-BFGS steps amplify the last bits of BLAS's sums, whose order the BLAS kernel sets, so
two kernels reach different blocks. The first block of every shipped straw (the spec's default, campaigns/) ships
with calib (calib/data/blocks/<key>/, its sha256 checked on load; scripts/make_blocks.py) and is the same on every
machine, whatever BLAS the process loaded. Any other block is computed once and cached under
$CALIB_CACHE/packings/<key>/, the key hashing the method, the block's geometry and index, and the numpy/scipy
versions and the BLAS kernels that compute it: a block computed with another kernel is another block, under another
key.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import logging
import math
import os
import shutil
import time
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import scipy
from scipy.optimize import minimize
from scipy.spatial import cKDTree

from ..errors import EngineError
from . import seeds

log = logging.getLogger(__name__)

METHOD = "carve-1"
BLOCK_FRACTION = 0.635
CELLS = 2             # cells per side of the block's cross-section: CELLS^2 specimens per block
OVERLAP_TOL = 4e-3    # largest overlap left in a block, in dp
MAX_ITER = 20000


@dataclass(frozen=True)
class BlockGeometry:
    """A block's size class: particle sizes, cell side and period (both in dp), and its index."""

    dp: float          # m
    spread: float
    cell_dp: int
    period_dp: int
    index: int

    @classmethod
    def of(cls, p: Mapping[str, Any]) -> "BlockGeometry":
        """The block that specimen p (its whole length_mm) is carved from."""
        dp_mm = p["particle_diameter_mm"]
        return cls(dp_mm * 1e-3, float(p["size_spread"]), math.floor(p["diameter_mm"] / dp_mm + 0.5) + 1,
                   math.floor(p["length_mm"] / dp_mm + 0.5) + 1, (int(p["seed"]) - 1) // CELLS ** 2)

    @property
    def box(self) -> np.ndarray:
        """Periodic box (x, y, z) in metres."""
        side = CELLS * self.cell_dp * self.dp
        return np.array([self.period_dp * self.dp, side, side])

    def recipe(self) -> dict[str, Any]:
        """What the block is, whoever computes it: the method and the geometry."""
        return {"method": METHOD, "fraction": BLOCK_FRACTION, "cells": CELLS, "dp": self.dp, "spread": self.spread,
                "cell_dp": self.cell_dp, "period_dp": self.period_dp, "index": self.index}

    def computed_key(self) -> str:
        """The key of this block computed here: the recipe, numpy's and scipy's versions, the BLAS kernels."""
        text = json.dumps({**self.recipe(), "numpy": np.__version__, "scipy": scipy.__version__,
                           "blas": blas_kernels()}, sort_keys=True)
        return "block-" + hashlib.sha256(text.encode()).hexdigest()[:20]

    def key(self) -> str:
        """The shipped block's key where calib ships this block, else `computed_key`."""
        folder = shipped_blocks().get(_recipe_text(self.recipe()))
        return folder.name if folder else self.computed_key()


SHIPPED_DIR = Path(__file__).resolve().parents[1] / "data" / "blocks"


def _recipe_text(recipe: Mapping[str, Any]) -> str:
    return json.dumps(dict(recipe), sort_keys=True)


@lru_cache(maxsize=1)
def shipped_blocks() -> dict[str, Path]:
    """The blocks shipped with calib: recipe (as JSON text) -> folder (block.npz, block.json)."""
    return {_recipe_text(json.loads((f / "block.json").read_text())["recipe"]): f
            for f in sorted(SHIPPED_DIR.glob("block-*")) if (f / "block.json").exists()}


@lru_cache(maxsize=1)
def blas_kernels() -> tuple[str, ...]:
    """The BLAS libraries numpy and scipy loaded, with their kernel: the kernel orders BLAS's sums, and so which
    block the minimisation reaches."""
    from threadpoolctl import threadpool_info  # scipy.optimize, imported above, has loaded scipy's BLAS

    return tuple(sorted({f"{i.get('internal_api')}-{i.get('version')}-{i.get('architecture')}"
                         for i in threadpool_info() if i.get("user_api") == "blas"}))


def block_radii(g: BlockGeometry, n: int, rng: np.random.Generator) -> np.ndarray:
    """n radii: dp/2, or dp (1 - s)/2, dp/2, dp (1 + s)/2 in equal numbers, in random order."""
    if g.spread == 0:
        return np.full(n, g.dp / 2)
    sizes = g.dp / 2 * np.array([1 - g.spread, 1.0, 1 + g.spread])
    return rng.permutation(np.resize(sizes, n))


def block_count(g: BlockGeometry) -> int:
    """N = phi V / mean sphere volume (equal numbers of each size)."""
    sizes = [g.dp] if g.spread == 0 else [g.dp * (1 - g.spread), g.dp, g.dp * (1 + g.spread)]
    v_mean = float(np.mean([math.pi / 6 * d ** 3 for d in sizes]))
    return int(round(BLOCK_FRACTION * float(np.prod(g.box)) / v_mean))


class _Overlap:
    """E(x) = sum (r_i + r_j - |x_ij|)^2 / 2 over overlapping pairs (minimum image) and its gradient; the pair list
    is rebuilt (with a skin of 0.3 d_max) whenever a particle has moved more than half the skin. While a list
    stands no pair can change its periodic image, so each pair's image shift is fixed when the list is built."""

    def __init__(self, radius: np.ndarray, box: np.ndarray):
        self.radius, self.box = radius, box
        self.skin = 0.6 * float(radius.max())
        self.ref: np.ndarray | None = None
        self.max_overlap = math.inf

    def _pairs(self, x: np.ndarray) -> None:
        if self.ref is not None and np.abs(x - self.ref).max() <= self.skin / 2:
            return
        tree = cKDTree(x % self.box, boxsize=self.box)
        pairs = tree.query_pairs(2 * float(self.radius.max()) + self.skin, output_type="ndarray")
        self.i, self.j = pairs[:, 0], pairs[:, 1]
        self.shift = -self.box * np.round((x[self.j] - x[self.i]) / self.box)
        self.rsum = self.radius[self.i] + self.radius[self.j]
        self.ref = x.copy()

    def __call__(self, v: np.ndarray) -> tuple[float, np.ndarray]:
        x = v.reshape(-1, 3)
        self._pairs(x)
        d = np.take(x, self.j, axis=0) - np.take(x, self.i, axis=0)  # np.take: about 3x a fancy index here
        d += self.shift
        r = np.sqrt(np.einsum("ij,ij->i", d, d))
        ov = self.rsum - r
        m = np.flatnonzero(ov > 0)
        ov, d, r, i, j = ov[m], d[m], r[m], self.i[m], self.j[m]
        self.max_overlap = float(ov.max()) if len(ov) else 0.0
        f = (ov / r)[:, None] * d  # dE/dx_i = +f, dE/dx_j = -f
        n = len(x)
        grad = np.empty((n, 3))
        for c in range(3):
            grad[:, c] = np.bincount(i, f[:, c], n) - np.bincount(j, f[:, c], n)
        return 0.5 * float(ov @ ov), grad.ravel()


def pack_block(g: BlockGeometry) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Centres (wrapped into the box) and radii of block g, and what it took (pure, seeded by g.index)."""
    from threadpoolctl import threadpool_limits

    rng = seeds.rng(g.index, f"block-{g.dp:.9g}-{g.spread:.9g}-{g.cell_dp}-{g.period_dp}")
    n = block_count(g)
    radius = block_radii(g, n, rng)
    x0 = rng.random((n, 3)) * g.box
    energy = _Overlap(radius, g.box)
    tol = OVERLAP_TOL * g.dp

    def stop(intermediate_result: Any) -> None:
        if energy.max_overlap < tol:
            raise StopIteration

    t0 = time.perf_counter()
    with threadpool_limits(1):  # BLAS threads only contend on a vector this size
        res = minimize(energy, x0.ravel(), jac=True, method="L-BFGS-B", callback=stop,
                       options={"maxiter": MAX_ITER, "maxcor": 20, "ftol": 0.0, "gtol": 0.0})
    if energy.max_overlap >= tol:
        raise EngineError(f"block packing did not converge: largest overlap {energy.max_overlap / g.dp:.2e} dp "
                          f"after {res.nit} iterations (size_spread too wide?)")
    info = {"particles": n, "iterations": int(res.nit), "max_overlap_rel": energy.max_overlap / g.dp,
            "block_wall_s": round(time.perf_counter() - t0, 3), "box_m": g.box.tolist()}
    return res.x.reshape(-1, 3) % g.box, radius, info


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@lru_cache(maxsize=8)
def _load_block(folder: Path) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """A block's arrays and facts; block.npz is checked against the sha256 its block.json records, if any."""
    info = json.loads((folder / "block.json").read_text())
    if "sha256" in info and file_sha256(folder / "block.npz") != info["sha256"]:
        raise EngineError(f"{folder / 'block.npz'} is damaged (its sha256 is not the {info['sha256'][:12]}... "
                          f"block.json records): " + ("reinstall calib" if folder.parent == SHIPPED_DIR else
                                                      f"delete {folder} and it is computed again"))
    data = np.load(folder / "block.npz")
    return data["x"], data["radius"], info


def block_folder(g: BlockGeometry, cache: Path) -> Path:
    """Where block g is: shipped with calib, or cached (there once block.json exists)."""
    return shipped_blocks().get(_recipe_text(g.recipe())) or cache / "packings" / g.key()


def write_block(g: BlockGeometry, x: np.ndarray, radius: np.ndarray, info: Mapping[str, Any], key: str,
                folder: Path, compressed: bool = False) -> None:
    """Block g into folder (made whole, by a rename): block.npz (zip-compressed if `compressed`: a shipped block)
    and block.json, which records its key, recipe, BLAS kernels and the sha256 of block.npz."""
    tmp = folder.parent / f".tmp-{key}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    (np.savez_compressed if compressed else np.savez)(tmp / "block.npz", x=x, radius=radius)
    (tmp / "block.json").write_text(json.dumps({**info, "key": key, "method": METHOD, "recipe": g.recipe(),
                                                "blas": list(blas_kernels()),
                                                "sha256": file_sha256(tmp / "block.npz")}, indent=2))
    os.replace(tmp, folder)


def load_block(g: BlockGeometry, cache: Path) -> tuple[np.ndarray, np.ndarray, dict[str, Any], Path]:
    """Block g: the shipped one, or from the cache, computing it first if needed (one process computes, the
    others wait)."""
    key = g.key()
    folder = block_folder(g, cache)
    if not (folder / "block.json").exists():
        folder.parent.mkdir(parents=True, exist_ok=True)
        with open(folder.parent / f"{key}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not (folder / "block.json").exists():
                x, radius, info = pack_block(g)
                log.info("packed block %s: %d particles in %.1f s (BLAS %s)", key, len(radius),
                         info["block_wall_s"], ", ".join(blas_kernels()))
                write_block(g, x, radius, info, key, folder)
    return (*_load_block(folder), folder)


@dataclass(frozen=True)
class Carve:
    """Where specimen `seed` lies in its block: cell, axis offset (m), roll angle (rad), end-for-end flip."""

    cell: tuple[int, int]
    centre: tuple[float, float, float]
    roll: float
    flip: bool

    @classmethod
    def of(cls, g: BlockGeometry, seed: int, radius_m: float) -> "Carve":
        k = (seed - 1) % CELLS ** 2
        cell = (k // CELLS, k % CELLS)
        rng = seeds.rng(seed, "carve")
        c = g.cell_dp * g.dp
        slack = max(0.0, c / 2 - radius_m)
        y, z = ((np.array(cell) + 0.5) * c + rng.uniform(-slack, slack, 2)).tolist()
        x = float(rng.uniform(0, g.box[0]))
        return cls(cell, (x, y, z), float(rng.uniform(0, 2 * math.pi)), bool(rng.integers(2)))


def carve(x: np.ndarray, radius: np.ndarray, box: np.ndarray, where: Carve, radius_m: float,
          length_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The block particles whose centres lie within radius_m of the axis through where.centre and within length_m/2
    of it along x; returns (centres in the straw frame, radii, block indices). Pure."""
    d = x - np.asarray(where.centre)
    d -= box * np.round(d / box)  # minimum image: the straw's frame wraps around the periodic block
    keep = np.flatnonzero((d[:, 1] ** 2 + d[:, 2] ** 2 <= radius_m ** 2) & (np.abs(d[:, 0]) <= length_m / 2))
    d = d[keep]
    c, s = math.cos(where.roll), math.sin(where.roll)
    xyz = np.column_stack([d[:, 0], c * d[:, 1] - s * d[:, 2], s * d[:, 1] + c * d[:, 2]])
    if where.flip:  # a half turn about z: x -> -x, y -> -y
        xyz[:, :2] *= -1
    return xyz, radius[keep], keep
