"""Packings are the same on every machine without touching the process's BLAS: the first block of every shipped straw
ships with calib (calib/data/blocks/, checked by its sha256), whatever BLAS kernel the process runs; any other block
is keyed by the kernels that compute it; importing calib changes no environment variable."""
from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from calib.errors import EngineError
from calib.model import block, spec

ROOT = Path(__file__).resolve().parents[1]
TINY = {"diameter_mm": 6.0, "length_mm": 16.0, "particle_diameter_mm": 1.0, "seed": 1}

# OpenBLAS's x86-64 kernels (OPENBLAS_CORETYPE, DYNAMIC_ARCH builds) and the CPU flags each one's code needs
KERNEL_FLAGS = {
    "Prescott": {"pni"}, "Core2": {"ssse3"}, "Nehalem": {"sse4_2"}, "Barcelona": {"sse4a"},
    "Sandybridge": {"avx"}, "Bulldozer": {"avx", "fma4", "xop"}, "Piledriver": {"fma4", "fma"},
    "Steamroller": {"fma4", "fma"}, "Excavator": {"fma4", "avx2"}, "Haswell": {"avx2", "fma"},
    "Zen": {"avx2", "fma"}, "SkylakeX": {"avx512f", "avx512cd", "avx512bw", "avx512dq", "avx512vl"},
    "Cooperlake": {"avx512f", "avx512bw", "avx512vl", "avx512_bf16"},
    "SapphireRapids": {"avx512f", "avx512bw", "avx512vl", "avx512_bf16", "avx512_fp16", "amx_tile"},
}


def cpu_flags() -> set[str]:
    try:
        with open("/proc/cpuinfo") as f:
            return set(next((ln.split(":", 1)[1] for ln in f if ln.startswith("flags")), "").split())
    except OSError:
        return set()


def kernels_in(env: dict[str, str]) -> list[str]:
    """The BLAS kernels numpy and scipy load in a fresh interpreter with this environment."""
    code = "import calib.model.block as b; print(' '.join(b.blas_kernels()))"
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                          check=True).stdout.split()


def without_kernel_choice() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}


def shipped_straws() -> list[block.BlockGeometry]:
    spec_ = importlib.util.spec_from_file_location("make_blocks", ROOT / "scripts" / "make_blocks.py")
    assert spec_ and spec_.loader
    mod = importlib.util.module_from_spec(spec_)
    spec_.loader.exec_module(mod)
    return mod.shipped_straws()


def test_importing_calib_changes_no_environment_variable():
    """Every module of calib imported in a fresh interpreter (numpy, scipy, dask and matplotlib with it): os.environ
    is what it was, also where no OPENBLAS_CORETYPE was set."""
    code = ("import os, pkgutil, importlib\nbefore = dict(os.environ)\nimport calib\n"
            "names = [m.name for m in pkgutil.walk_packages(calib.__path__, 'calib.') if '__main__' not in m.name]\n"
            "for n in names:\n    importlib.import_module(n)\n"
            "after = dict(os.environ)\n"
            "print(len(names), sorted(set(before.items()) ^ set(after.items())))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=without_kernel_choice(), capture_output=True,
                         text=True, check=True).stdout.split(" ", 1)
    assert int(out[0]) > 50 and out[1].strip() == "[]", out


def test_every_shipped_straw_has_its_first_block_and_each_is_whole():
    """The spec's default straw and every straw of campaigns/ (one per particle size and size spread) has its
    first block shipped, and nothing else is shipped; each block has the particles of its geometry, its recorded
    sha256 and key, and is what load_block and block_folder give, from any cache."""
    straws = shipped_straws()
    assert sorted((round(g.dp, 12), g.spread) for g in straws) == [(1e-3, 0.0), (1.8e-3, 0.0)]
    assert sorted(block.shipped_blocks()) == sorted(json.dumps(g.recipe(), sort_keys=True) for g in straws)
    for g in straws:
        folder = block.SHIPPED_DIR / g.key()
        info = json.loads((folder / "block.json").read_text())
        assert hashlib.sha256((folder / "block.npz").read_bytes()).hexdigest() == info["sha256"]
        assert info["key"] == g.key() == folder.name and info["recipe"] == g.recipe()
        assert block.block_folder(g, Path("/nonexistent")) == folder
        x, radius, _, got = block.load_block(g, Path("/nonexistent"))
        assert got == folder and len(radius) == block.block_count(g) == info["particles"]
        assert x.shape == (len(radius), 3) and (x >= 0).all() and (x < g.box).all()


def test_a_damaged_shipped_block_is_refused(tmp_path, monkeypatch):
    g = block.BlockGeometry.of(spec.defaults() | TINY)
    shutil.copytree(block.block_folder(g, tmp_path), tmp_path / "blocks" / g.key())
    npz = tmp_path / "blocks" / g.key() / "block.npz"
    data = bytearray(npz.read_bytes())
    data[len(data) // 2] ^= 1
    npz.write_bytes(bytes(data))
    monkeypatch.setattr(block, "SHIPPED_DIR", tmp_path / "blocks")
    block.shipped_blocks.cache_clear()
    block._load_block.cache_clear()
    try:
        with pytest.raises(EngineError, match=r"block.npz is damaged .*reinstall calib"):
            block.load_block(g, tmp_path / "cache")
    finally:
        monkeypatch.undo()
        block.shipped_blocks.cache_clear()
        block._load_block.cache_clear()


def test_computed_blocks_keep_the_key_they_were_cached_under():
    """A block calib does not ship is keyed as it was before blocks shipped (method, geometry, numpy and scipy
    versions, BLAS kernels), so a cache finds the blocks it holds; the shipped tiny block's key is the one the
    same block computed here gets."""
    g = block.BlockGeometry.of(spec.defaults() | TINY | {"seed": 5})
    legacy = json.dumps({"method": block.METHOD, "fraction": block.BLOCK_FRACTION, "cells": block.CELLS, "dp": g.dp,
                         "spread": g.spread, "cell_dp": g.cell_dp, "period_dp": g.period_dp, "index": g.index,
                         "numpy": np.__version__, "scipy": __import__("scipy").__version__,
                         "blas": block.blas_kernels()}, sort_keys=True)
    assert g.key() == g.computed_key() == "block-" + hashlib.sha256(legacy.encode()).hexdigest()[:20]
    tiny = block.BlockGeometry.of(spec.defaults() | TINY)
    info = json.loads((block.block_folder(tiny, Path("/nonexistent")) / "block.json").read_text())
    if tuple(info["blas"]) == block.blas_kernels():
        assert tiny.computed_key() == tiny.key()


@pytest.mark.slow
def test_the_shipped_tiny_block_is_what_calib_computes_with_its_kernel():
    """The tiny straw's shipped block, computed again (in a process running the kernel it records): bit for bit."""
    info = json.loads((block.SHIPPED_DIR / block.BlockGeometry.of(spec.defaults() | TINY).key() /
                       "block.json").read_text())
    kernel = info["blas"][0].rsplit("-", 1)[1]
    if not KERNEL_FLAGS.get(kernel, {"?"}) <= cpu_flags():
        pytest.skip(f"this CPU cannot run OpenBLAS's {kernel} kernel")
    code = ("import sys, numpy as np\nfrom calib.model import block, spec\n"
            f"g = block.BlockGeometry.of(spec.defaults() | {TINY!r})\n"
            "x, r, _ = block.pack_block(g)\nx0, r0, _, _ = block.load_block(g, None)\n"
            "print(g.computed_key() == g.key(), np.array_equal(x, x0) and np.array_equal(r, r0))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env={**os.environ, "OPENBLAS_CORETYPE": kernel},
                         capture_output=True, text=True, check=True).stdout.split()
    if out[0] != "True":
        pytest.skip("numpy or scipy is not the version the shipped block was computed with")
    assert out[1] == "True"


@pytest.mark.engine
@pytest.mark.slow
def test_golden_tiny_run_under_every_blas_kernel_this_cpu_runs(exe, tmp_path):
    """tests/test_golden.py's tiny straw on the engine passes with OPENBLAS_CORETYPE set to every kernel this CPU
    can run (one pytest per kernel OpenBLAS actually loads, each with an empty packing cache); and without the
    shipped block the kernels would have given different blocks (their computed keys differ)."""
    base = without_kernel_choice()
    if not any(k.startswith("openblas-") for k in kernels_in(base)):
        pytest.skip("numpy does not use OpenBLAS here")
    flags = cpu_flags()
    loaded: dict[str, list[str]] = {}
    for name, need in KERNEL_FLAGS.items():
        if need <= flags:
            arch = {k.rsplit("-", 1)[1] for k in kernels_in({**base, "OPENBLAS_CORETYPE": name})}
            loaded.setdefault(" ".join(sorted(arch)), []).append(name)
    if not loaded:
        pytest.skip("no x86-64 OpenBLAS kernel this CPU runs")
    keys = set()
    for arch, names in loaded.items():
        env = {**base, "OPENBLAS_CORETYPE": names[0], "CALIB_CACHE": str(tmp_path / arch)}
        res = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                              "tests/test_golden.py::test_tiny_straw_on_the_engine"], cwd=ROOT, env=env,
                             capture_output=True, text=True)
        assert res.returncode == 0, f"OPENBLAS_CORETYPE={names[0]} (loads {arch}): {res.stdout[-2000:]}"
        assert not (tmp_path / arch / "packings").exists()  # the block came from calib, nothing was computed
        code = ("from calib.model import block, spec\n"
                f"print(block.BlockGeometry.of(spec.defaults() | {TINY!r}).computed_key())")
        keys.add(subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                                check=True).stdout.strip())
        print(f"golden tiny run passes with OPENBLAS_CORETYPE={names[0]} ({', '.join(names)} load {arch})")
    assert len(keys) == len(loaded)
