"""Straw packings: a dense random packing of spheres filling the straw cylinder, one per (geometry, dp, seed).

Two methods ([straw].pack_method):
- "carve" (default, calib.model.block): each specimen is carved out of a dense periodic block that is computed once per
  particle size class and cached; a new seed costs a carve (milliseconds), not a packing.
- "grow-settle" (templates/pack.in.j2, LIGGGHTS): insert N spheres at 1/1.5 of their size in a closed cylinder of
  height H, grow them to size (frictionless, damped), release the top and settle under gravity, keep the slab of
  length L starting one diameter above the floor, remove the walls and relax. N is chosen for a solid fraction of
  0.60 over H so the slab is jammed. Cached under $CALIB_CACHE/packings/<hash of the rendered deck + LIGGGHTS
  version>/.
Either way the packing facts are *measured* (not assumed): solid fraction over the nominal cylinder and over its core
(one dp in from every surface), the largest overlap, the bond-orientation fabric anisotropy and the residual kinetic
energy. The packing's axis is x, centred at the origin.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import math
import os
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from scipy.spatial import cKDTree

from ..errors import EngineError
from . import block, deck, engine, seeds
from .geometry import box, write_stl

TARGET_FRACTION = 0.60
GROW = 1.5
MIN_SOLID_FRACTION = 0.55
PACK_DENSITY = 1000.0  # packing dynamics only; the run sets the real density


def cache_root() -> Path:
    return Path(os.environ.get("CALIB_CACHE", Path.home() / ".cache" / "calib"))


@dataclass(frozen=True)
class Packing:
    """Particle centres (m, straw axis = x, centred), radii (m) and the measured packing facts; `source` holds each
    particle's index in its block (carved packings) so that replicates can be checked to share none."""

    x: np.ndarray
    radius: np.ndarray
    info: Mapping[str, Any]
    folder: Path
    source: np.ndarray | None = None

    def z_extent(self, diameter_mm: float) -> tuple[float, float]:
        """Lowest and highest particle surface (mm), never inside the nominal cylinder: the fixture rests on the
        straw's own extremes (a grow-settle packing lies within its wall, so these are -d/2 and d/2)."""
        r = diameter_mm / 2
        if self.source is None or not len(self.radius):  # grown inside a wall of radius d/2
            return -r, r
        z = self.x[:, 2] * 1e3
        rad = self.radius * 1e3
        return min(-r, float((z - rad).min())), max(r, float((z + rad).max()))

    def data_file(self, density: float, box: tuple[float, ...] | None = None, types: int = 2) -> str:
        """LIGGGHTS read_data text (atom_style granular: id type diameter density x y z) in `box`
        (xlo, xhi, ylo, yhi, zlo, zhi; default: the packing plus 10 diameters)."""
        if box is None:
            m = 10 * 2 * float(self.radius.max())
            lo, hi = self.x.min(axis=0) - m, self.x.max(axis=0) + m
            box = (lo[0], hi[0], lo[1], hi[1], lo[2], hi[2])
        xlo, xhi, ylo, yhi, zlo, zhi = box
        lines = ["calib straw packing", "", f"{len(self.radius)} atoms", f"{types} atom types", "",
                 f"{xlo:.9g} {xhi:.9g} xlo xhi", f"{ylo:.9g} {yhi:.9g} ylo yhi", f"{zlo:.9g} {zhi:.9g} zlo zhi",
                 "", "Atoms", ""]
        for i, (p, r) in enumerate(zip(self.x, self.radius), start=1):
            lines.append(f"{i} 1 {2 * r:.12g} {density:.9g} {p[0]:.12g} {p[1]:.12g} {p[2]:.12g}")
        return "\n".join(lines) + "\n"


def pack_params(p: Mapping[str, Any]) -> dict[str, Any]:
    """Template variables of the packing deck (pure)."""
    dp = p["particle_diameter_mm"] * 1e-3
    R = p["diameter_mm"] * 1e-3 / 2
    L = p["length_mm"] * 1e-3
    s = p["size_spread"]
    sizes = [dp] if s == 0 else [dp * (1 - s), dp, dp * (1 + s)]
    v_mean = float(np.mean([math.pi / 6 * d ** 3 for d in sizes]))
    height = 1.25 * L + 4 * dp
    n = int(math.ceil(TARGET_FRACTION * math.pi * R * R * height / v_mean))
    d_max = max(sizes)
    m = PACK_DENSITY * math.pi / 6 * dp ** 3
    kn = 1000.0 * (dp / 1.8e-3)
    dt = 0.15 * math.sqrt(m / 2 / kn)
    gamma = 0.3 * 2 * math.sqrt(kn / (m / 2))  # 30 % of critical, per effective mass
    tmpl = [{"seed": seeds.engine_seed(p["seed"], f"pack-template-{k}"), "r0": d / 2 / GROW,
             "frac": round(1.0 / len(sizes), 6)} for k, d in enumerate(sizes)]
    if len(tmpl) > 1:  # fractions must sum to exactly 1
        tmpl[-1]["frac"] = round(1.0 - sum(t["frac"] for t in tmpl[:-1]), 6)
    return {
        "box_r": R + 10 * d_max, "margin": 10 * d_max, "height": height, "radius": R, "skin": 0.5 * d_max,
        "kn": kn, "gamma": gamma, "dt": dt, "density": PACK_DENSITY, "templates": tmpl,
        "dist_seed": seeds.engine_seed(p["seed"], "pack-distribution"),
        "ins_seed": seeds.engine_seed(p["seed"], "pack-insert"), "n": n,
        "ins_radius": R - 1.01 * d_max / 2 / GROW, "ins_lo": 1.01 * d_max / 2 / GROW,
        "ins_hi": height - 1.01 * d_max / 2 / GROW, "grow": GROW,
        "grow_steps": 30000, "lift_steps": 20000, "lift_speed": 0.2 * height / (20000 * dt),
        "settle_steps": 20000, "relax_steps": 5000, "thermo": 5000,
        "gravity": 9.81, "z_lo": dp, "z_hi": dp + L,
    }


def fabric_anisotropy(xyz: np.ndarray, radius: np.ndarray, gap_m: float) -> tuple[float, int]:
    """Anisotropy of the bond-orientation fabric F = <n n> over pairs with surface gap <= gap_m: a = sqrt(3/2 F':F'),
    F' = F - tr(F) I/3 (0 isotropic, 1 all bonds parallel; = lambda_max - lambda_min for an axisymmetric fabric),
    and the number of such pairs."""
    if len(radius) < 2:
        return float("nan"), 0
    pairs = cKDTree(xyz).query_pairs(2 * float(radius.max()) + gap_m, output_type="ndarray")
    d = xyz[pairs[:, 1]] - xyz[pairs[:, 0]]
    r = np.linalg.norm(d, axis=1)
    bonded = r - radius[pairs[:, 0]] - radius[pairs[:, 1]] <= gap_m
    n = d[bonded] / r[bonded, None]
    if not len(n):
        return float("nan"), 0
    f = n.T @ n / len(n)
    dev = f - np.trace(f) / 3 * np.eye(3)
    return float(math.sqrt(1.5 * float((dev * dev).sum()))), int(len(n))


def measure(xyz: np.ndarray, radius: np.ndarray, vel: np.ndarray, p: Mapping[str, Any]) -> dict[str, Any]:
    """Solid fraction (nominal cylinder and core), overlaps, residual kinetic energy of a packing (axis x)."""
    R = p["diameter_mm"] * 1e-3 / 2
    L = p["length_mm"] * 1e-3
    dp = p["particle_diameter_mm"] * 1e-3
    vol = 4 / 3 * math.pi * radius ** 3
    rad = np.hypot(xyz[:, 1], xyz[:, 2])
    core = (rad < R - dp) & (np.abs(xyz[:, 0]) < L / 2 - dp)
    core_vol = math.pi * (R - dp) ** 2 * (L - 2 * dp)
    tree = cKDTree(xyz)
    pairs = tree.query_pairs(2 * radius.max() * 1.001, output_type="ndarray")
    if len(pairs):
        gap = np.linalg.norm(xyz[pairs[:, 0]] - xyz[pairs[:, 1]], axis=1) - radius[pairs[:, 0]] - radius[pairs[:, 1]]
        overlap = np.clip(-gap, 0, None)
        contacts = int((gap < 0).sum())
    else:
        overlap, contacts = np.zeros(1), 0
    mass = p["density"] * vol
    return {
        "particles": int(len(radius)),
        "solid_fraction": float(vol.sum() / (math.pi * R * R * L)),
        "solid_fraction_core": float(vol[core].sum() / core_vol) if core_vol > 0 else float("nan"),
        "max_overlap_rel": float(overlap.max() / dp),
        "contacts_per_particle": 2.0 * contacts / max(len(radius), 1),
        "kinetic_energy_J": float(0.5 * (mass * (vel ** 2).sum(axis=1)).sum()),
        "kinetic_energy_per_particle_J": float(0.5 * (mass * (vel ** 2).sum(axis=1)).mean()),
    }


def read_dump(path: Path) -> np.ndarray:
    lines = path.read_text().splitlines()
    try:
        start = next(i for i, ln in enumerate(lines) if ln.startswith("ITEM: ATOMS")) + 1
    except StopIteration:
        raise EngineError(f"{path}: no atoms in the packing dump") from None
    return np.loadtxt(lines[start:], ndmin=2)


def _load(folder: Path) -> Packing:
    data = np.load(folder / "packing.npz")
    info = json.loads((folder / "packing.json").read_text())
    return Packing(data["x"], data["radius"], info, folder)


def make_packing(p: Mapping[str, Any], cache: Path | None = None) -> Packing:
    """The packing of this straw and seed by [straw].pack_method (computed only if not cached)."""
    if p.get("pack_method", "carve") == "carve":
        return carved_packing(p, cache)
    return grow_settle_packing(p, cache)


def carved_packing(p: Mapping[str, Any], cache: Path | None = None) -> Packing:
    """Specimen `seed` of the whole straw (length_mm; a section is cropped from it as from any packing), carved out
    of its cached block (calib.model.block); the facts of the carve are measured here (milliseconds)."""
    length_mm = float(p["length_mm"])
    g = block.BlockGeometry.of(p)
    bx, brad, binfo, folder = block.load_block(g, cache or cache_root())
    radius_m = p["diameter_mm"] * 1e-3 / 2
    where = block.Carve.of(g, int(p["seed"]), radius_m)
    xyz, radius, source = block.carve(bx, brad, g.box, where, radius_m, length_mm * 1e-3)
    info = measure(xyz, radius, np.zeros_like(xyz), {**p, "density": PACK_DENSITY})
    aniso, n_bonds = fabric_anisotropy(xyz, radius, p["gap"] * p["particle_diameter_mm"] * 1e-3)
    info.update({"seed": int(p["seed"]), "method": block.METHOD, "key": binfo["key"],
                 "bond_fabric_anisotropy": aniso, "bonds_per_particle_at_gap": 2.0 * n_bonds / max(len(radius), 1),
                 "block": {k: binfo[k] for k in ("particles", "max_overlap_rel")},
                 "carve": {"cell": list(where.cell), "axis_m": list(where.centre), "roll_rad": where.roll,
                           "flip": where.flip}})
    if info["solid_fraction"] < MIN_SOLID_FRACTION:
        raise EngineError(f"carved packing has solid fraction {info['solid_fraction']:.3f} < {MIN_SOLID_FRACTION}: "
                          f"straw too thin for dp? ([straw] diameter_mm / particle_diameter_mm)")
    return Packing(xyz, radius, info, folder, source)


def _grow_settle_folder(p: Mapping[str, Any], cache: Path) -> tuple[dict[str, Any], str, str, Path]:
    """Deck variables, deck text, cache key and folder of a grow-settle packing."""
    params = pack_params(p)
    text = deck.render("pack.in.j2", params)
    key = hashlib.sha256((text + engine.liggghts_version()).encode()).hexdigest()[:20]
    return params, text, key, cache / "packings" / key


def _missing(p: Mapping[str, Any], cache: Path) -> tuple[str, Any, tuple] | None:
    """(key, function, args) of what packing p still needs computed (a block or a grow-settle packing), or None."""
    if p.get("pack_method", "carve") == "carve":
        g = block.BlockGeometry.of(p)
        done = (block.block_folder(g, cache) / "block.json").exists()
        return None if done else (g.key(), block.load_block, (g, cache))
    _, _, key, folder = _grow_settle_folder(p, cache)
    return None if (folder / "packing.json").exists() else (key, grow_settle_packing, (dict(p), cache))


def make_packings(params: Sequence[Mapping[str, Any]], n_jobs: int = 1, cache: Path | None = None) -> list[Packing]:
    """The packing of every p in params; what is not cached yet (blocks, grow-settle packings) is computed first,
    n_jobs processes at a time, as cuts are."""
    cache = cache or cache_root()
    todo = {m[0]: m[1:] for m in (_missing(p, cache) for p in params) if m}
    if len(todo) > 1 and n_jobs > 1:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=min(n_jobs, len(todo)), initializer=engine.die_with_parent,
                                 initargs=(os.getpid(),)) as pool:
            for fut in [pool.submit(fn, *args) for fn, args in todo.values()]:
                fut.result()
    return [make_packing(p, cache) for p in params]


def grow_settle_packing(p: Mapping[str, Any], cache: Path | None = None) -> Packing:
    """The grow-settle packing for these parameters, computing it (LIGGGHTS, 10-200 s) only if not cached."""
    params, text, key, folder = _grow_settle_folder(p, cache or cache_root())
    if (folder / "packing.json").exists():
        return _load(folder)
    folder.parent.mkdir(parents=True, exist_ok=True)
    with open(folder.parent / f"{key}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # one process computes, the others wait and reuse
        if (folder / "packing.json").exists():
            return _load(folder)
        tmp = folder.parent / f".tmp-{key}-{os.getpid()}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        (tmp / "pack.in").write_text(text)
        write_stl(box(-params["box_r"], params["box_r"], -params["box_r"], params["box_r"], params["height"],
                      params["height"] + params["margin"] / 5), tmp / "lid.stl")
        t0 = time.time()
        with open(tmp / "log.txt", "w") as log, engine.private_mpi_session() as env:
            try:
                code = engine.run([str(engine.liggghts_exe()), "-in", "pack.in"], timeout=float(p["timeout_s"]),
                                  cwd=tmp, stdout=log, stderr=subprocess.STDOUT, env=env)
            except subprocess.TimeoutExpired:
                raise EngineError(f"packing took longer than [run].timeout_s = {p['timeout_s']} s "
                                  f"(in {tmp}): raise timeout_s or use pack_method = \"carve\"") from None
        log_text = (tmp / "log.txt").read_text(errors="replace")
        err = next((ln for ln in log_text.splitlines() if ln.startswith("ERROR")), None)
        if code != 0 or err or not (tmp / "packing.dump").exists():
            raise EngineError(f"packing failed in {tmp}: {err or f'exit code {code}'}")
        a = read_dump(tmp / "packing.dump")
        z_mid = (params["z_lo"] + params["z_hi"]) / 2
        # pack axis z -> straw axis x (cyclic permutation, a proper rotation), centred
        xyz = np.column_stack([a[:, 4] - z_mid, a[:, 2], a[:, 3]])
        radius, vel = a[:, 5], np.column_stack([a[:, 8], a[:, 6], a[:, 7]])
        order = np.argsort(a[:, 0])
        xyz, radius, vel = xyz[order], radius[order], vel[order]
        info = measure(xyz, radius, vel, {**p, "density": PACK_DENSITY})
        info.update({"seed": p["seed"], "inserted": params["n"], "pack_wall_s": round(time.time() - t0, 2),
                     "key": key, "method": "grow-settle-trim (calib.model.pack)"})
        if info["solid_fraction"] < MIN_SOLID_FRACTION:
            raise EngineError(f"packing reached solid fraction {info['solid_fraction']:.3f} < "
                              f"{MIN_SOLID_FRACTION}: straw too thin for dp? ([straw] diameter_mm / "
                              f"particle_diameter_mm)")
        np.savez(tmp / "packing.npz", x=xyz, radius=radius)
        (tmp / "packing.json").write_text(json.dumps(info, indent=2))
        (tmp / "packing.dump").unlink()
        os.replace(tmp, folder)
    return _load(folder)
