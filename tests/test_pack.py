"""Carved packings (calib.model.block): geometry of the carve, replicate independence, packing facts, fixture placement."""
from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from calib.model import block, simulate, spec
from calib.model.pack import Packing, fabric_anisotropy, make_packing

TINY = {"diameter_mm": 6.0, "length_mm": 16.0, "particle_diameter_mm": 1.0}
SMALL = {"diameter_mm": 4.0, "length_mm": 8.0, "particle_diameter_mm": 1.0}  # blocks of ~1100 spheres, not ~4000


@pytest.fixture(scope="module")
def tiny_spec(tmp_path_factory):
    return spec.defaults() | TINY | {"section_mm": 0.0}


@pytest.fixture(scope="module")
def small_spec():
    return spec.defaults() | SMALL | {"section_mm": 0.0}


@pytest.fixture(scope="module")
def small_cache(tmp_path_factory):
    """A packing cache of this test run for the small straw's blocks: computed once, by the first test needing one."""
    return tmp_path_factory.mktemp("packings")


def test_fabric_anisotropy_analytic():
    # a chain along x: every bond parallel -> 1; a simple cubic lattice: <n n> = I/3 -> 0
    chain = np.column_stack([np.arange(6.0), np.zeros(6), np.zeros(6)])
    assert fabric_anisotropy(chain, np.full(6, 0.5), 0.01)[0] == pytest.approx(1.0)
    cube = np.array(list(itertools.product(range(4), repeat=3)), float)
    a, n = fabric_anisotropy(cube, np.full(len(cube), 0.5), 0.01)
    assert n == 3 * 4 * 4 * 3 and a == pytest.approx(0.0, abs=1e-12)
    # bonds along x and y only (a square lattice): eigenvalues (1/2, 1/2, 0) -> sqrt(3/2 * 1/6) = 1/2
    sq = np.array([(i, j, 0.0) for i in range(5) for j in range(5)])
    assert fabric_anisotropy(sq, np.full(len(sq), 0.5), 0.01)[0] == pytest.approx(0.5)


def test_carve_keeps_exactly_the_particles_inside(tiny_spec):
    """Against a brute-force carve over the 27 periodic images of the block."""
    g = block.BlockGeometry.of(tiny_spec)
    rng = np.random.default_rng(3)
    x = rng.random((4000, 3)) * g.box
    radius = np.full(len(x), 0.5e-3)
    where = block.Carve((1, 0), (0.001, 0.011, 0.004), 0.7, True)
    xyz, rad, src = block.carve(x, radius, g.box, where, 3e-3, 16e-3)
    images = [x + g.box * np.array(s) for s in itertools.product((-1, 0, 1), repeat=3)]
    inside = set()
    for im in images:
        d = im - np.array(where.centre)
        ok = (d[:, 1] ** 2 + d[:, 2] ** 2 <= 9e-6) & (np.abs(d[:, 0]) <= 8e-3)
        inside |= set(np.flatnonzero(ok))
    assert set(src) == inside and len(src) == len(inside)
    # the rotation (roll 0.7 rad, flip) keeps the distance to the axis and |x|
    assert np.hypot(xyz[:, 1], xyz[:, 2]).max() <= 3e-3 + 1e-15
    assert np.abs(xyz[:, 0]).max() <= 8e-3 + 1e-15
    assert np.allclose(rad, 0.5e-3)


def test_seeds_share_no_particle_and_are_reproducible(small_spec, small_cache):
    packs = {s: make_packing(small_spec | {"seed": s}, cache=small_cache) for s in range(1, 6)}
    g = block.BlockGeometry.of(small_spec)
    assert [block.BlockGeometry.of(small_spec | {"seed": s}).index for s in range(1, 6)] == [0, 0, 0, 0, 1]
    for a, b in itertools.combinations(range(1, 5), 2):  # seeds 1-4: the four cells of block 0
        assert not set(packs[a].source) & set(packs[b].source)
    assert {tuple(packs[s].info["carve"]["cell"]) for s in range(1, 5)} == {(0, 0), (0, 1), (1, 0), (1, 1)}
    assert packs[5].info["key"] != packs[1].info["key"] and g.key() == packs[1].info["key"]
    again = make_packing(small_spec | {"seed": 2}, cache=small_cache)
    assert np.array_equal(again.x, packs[2].x) and np.array_equal(again.radius, packs[2].radius)


def test_carved_packing_facts(tiny_spec):
    """The carved packing's requirements: solid fraction >= 0.58, largest overlap <= 0.5 % dp, fabric anisotropy <= 0.05; and the block
    itself is at BLOCK_FRACTION with no overlap above its tolerance (checked here, not read from its json). On the
    tiny straw's block in the shared packing cache (the block every tiny run is carved from)."""
    from calib.model.pack import cache_root

    pk = make_packing(tiny_spec | {"seed": 1})
    assert pk.info["solid_fraction"] >= 0.58
    assert pk.info["max_overlap_rel"] <= 0.005
    assert pk.info["bond_fabric_anisotropy"] <= 0.05
    g = block.BlockGeometry.of(tiny_spec)
    x, radius, _, _ = block.load_block(g, cache_root())
    assert (4 / 3 * math.pi * radius ** 3).sum() / np.prod(g.box) == pytest.approx(block.BLOCK_FRACTION, rel=1e-3)
    from scipy.spatial import cKDTree

    pairs = cKDTree(x, boxsize=g.box).query_pairs(2 * radius.max(), output_type="ndarray")
    d = x[pairs[:, 1]] - x[pairs[:, 0]]
    d -= g.box * np.round(d / g.box)
    overlap = (radius[pairs[:, 0]] + radius[pairs[:, 1]] - np.linalg.norm(d, axis=1)).max()
    assert overlap < block.OVERLAP_TOL * g.dp


def test_size_class_shares_blocks():
    """Diameters that differ by caliper jitter fall in one block class; a new particle size is a new block."""
    p = spec.defaults() | TINY
    k = block.BlockGeometry.of(p).key()
    assert block.BlockGeometry.of(p | {"diameter_mm": 6.0167}).key() == k
    assert block.BlockGeometry.of(p | {"particle_diameter_mm": 0.9}).key() != k
    assert block.BlockGeometry.of(p | {"size_spread": 0.1}).key() != k


def test_fixture_rests_on_the_straw_extremes(tiny_spec):
    """Supports' top at the lowest particle surface, blade edge clearance above the highest; a packing inside the
    nominal cylinder (grow-settle) keeps the fixture at -d/2 and d/2."""
    x = np.array([[0.0, 0.0, -3.2e-3], [1e-3, 0.0, 3.1e-3], [2e-3, 0.0, 0.0]])
    r = np.full(3, 0.5e-3)
    carved = Packing(x, r, {}, None, source=np.arange(3))
    assert carved.z_extent(6.0) == pytest.approx((-3.7, 3.6))
    assert Packing(x, r, {}, None).z_extent(6.0) == (-3.0, 3.0)
    s = spec.from_mapping({"straw": {k: v for k, v in TINY.items()}, "fixture": {"clamp_mm": 3.0}})
    supports = simulate.supports_stl_text(s, -3.7)
    zs = [float(ln.split()[3]) for ln in supports.splitlines() if ln.strip().startswith("vertex")]
    assert max(zs) == pytest.approx(-3.7e-3)
    blade, _ = simulate.blade_stl_text(s, 3.6)
    zb = [float(ln.split()[3]) for ln in blade.splitlines() if ln.strip().startswith("vertex")]
    assert min(zb) == pytest.approx((3.6 + s.params["clearance_mm"]) * 1e-3)


def test_packings_of_a_campaign_are_computed_in_parallel_and_equal_serial(small_spec, small_cache, tmp_path):
    """Two blocks (seeds 1 and 5) computed by two processes give the packings a serial call gives (the serial
    blocks: this run's small cache, computed in this process)."""
    from calib.model.pack import make_packings

    params = [small_spec | {"seed": s} for s in (1, 5, 2)]
    par = make_packings(params, n_jobs=2, cache=tmp_path / "par")
    ser = [make_packing(p, cache=small_cache) for p in params]
    assert len(list((tmp_path / "par" / "packings").glob("block-*/block.json"))) == 2
    for a, b in zip(par, ser):
        assert np.array_equal(a.x, b.x) and a.info == b.info


def _brute_overlap(x, radius, box):
    """E and dE/dx by a loop over every pair at its minimum image."""
    e, grad = 0.0, np.zeros_like(x)
    for a, b in itertools.combinations(range(len(x)), 2):
        d = x[b] - x[a]
        d -= box * np.round(d / box)
        r = np.linalg.norm(d)
        ov = radius[a] + radius[b] - r
        if ov > 0:
            e += ov ** 2 / 2
            grad[a] += ov / r * d
            grad[b] -= ov / r * d
    return e, grad


def test_block_overlap_energy_matches_a_pairwise_loop_through_list_rebuilds():
    """The block minimiser's energy and gradient (pair list with skin, fixed image shifts) equal a brute-force
    minimum-image sum, across the periodic boundary and after moves that force the list to be rebuilt."""
    rng = np.random.default_rng(7)
    box = np.array([5e-3, 4e-3, 4e-3])
    radius = rng.choice([0.45e-3, 0.5e-3, 0.55e-3], 150)
    x = rng.random((150, 3)) * box
    energy = block._Overlap(radius, box)
    for step in range(4):
        e, g = energy(x.ravel())
        e_ref, g_ref = _brute_overlap(x, radius, box)
        assert e == pytest.approx(e_ref, rel=1e-12) and e_ref > 0
        assert np.allclose(g.reshape(-1, 3), g_ref, rtol=1e-10, atol=1e-18)
        assert energy.max_overlap > 0
        x = x + rng.normal(0, 0.2e-3 * step, x.shape)  # step 0 keeps the list; larger moves rebuild it
