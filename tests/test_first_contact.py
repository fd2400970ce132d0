"""calib.model.geometry.first_contact_travel against analytic contacts and a brute-force sampling of the mesh."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from calib.model import geometry


def wedge_triangles(width_mm: float = 40.0, shank_mm: float = 10.0) -> np.ndarray:
    """The default 3 mm, 30 degree wedge (edge on the y axis at z = 0, 40 mm wide), as (T, 3, 3) mm."""
    mesh = geometry.wedge_blade(width_mm=width_mm, shank_mm=shank_mm)
    return mesh.points[mesh.cells[0].data]


def test_a_sphere_under_the_edge_meets_it_after_its_gap():
    travel = geometry.first_contact_travel(wedge_triangles(), np.array([[0.0, 3.0, -5.0]]), np.array([1.0]))
    assert travel == pytest.approx(4.0, abs=1e-12)


def test_a_sphere_beside_the_edge_meets_the_bevel_face():
    """The face rises at 15 degrees from the vertical, normal n = (cos 15, 0, -sin 15): the centre (x0, z0 + t) is
    r from it when x0 cos a - (z0 + t) sin a = r."""
    a = math.radians(15.0)
    x0, z0, r = 1.5, -5.0, 1.0
    expect = (x0 * math.cos(a) - r) / math.sin(a) - z0
    for x in (x0, -x0):
        travel = geometry.first_contact_travel(wedge_triangles(), np.array([[x, -2.0, z0]]), np.array([r]))
        assert travel == pytest.approx(expect, rel=1e-12)


def test_a_sphere_outside_the_blade_is_never_met():
    travel = geometry.first_contact_travel(wedge_triangles(), np.array([[0.0, 30.0, -5.0]]), np.array([1.0]))
    assert travel == math.inf


def _sampled(tri: np.ndarray, c: np.ndarray, r: np.ndarray, n: int = 500) -> float:
    """The same travel from points sampled densely on the triangles: a point q meets the rising sphere when
    |c + t z - q| = r, t = q_z - c_z - sqrt(r^2 - dxy^2)."""
    u, v = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    keep = u + v <= 1
    u, v = u[keep], v[keep]
    q = (tri[:, None, 0] + u[None, :, None] * (tri[:, None, 1] - tri[:, None, 0])
         + v[None, :, None] * (tri[:, None, 2] - tri[:, None, 0])).reshape(-1, 3)
    tree = cKDTree(q[:, :2])
    best = math.inf
    for ci, ri in zip(c, r):
        hit = np.asarray(tree.query_ball_point(ci[:2], ri), int)
        if len(hit):
            dxy2 = ((q[hit, :2] - ci[:2]) ** 2).sum(axis=1)
            best = min(best, float((q[hit, 2] - ci[2] - np.sqrt(np.maximum(ri * ri - dxy2, 0))).min()))
    return best


def test_random_spheres_agree_with_a_sampled_mesh():
    """Spheres scattered under a 6 mm wide wedge and past its ends, where the edge, the faces and the edge's ends
    compete (sampled every 0.012 mm: the sampled travel is at most about 1e-4 mm longer)."""
    rng = np.random.default_rng(7)
    tri = wedge_triangles(6.0, shank_mm=0.0)
    for _ in range(3):
        c = np.column_stack([rng.uniform(-3, 3, 40), rng.uniform(-4, 4, 40), rng.uniform(-6, -2, 40)])
        r = rng.uniform(0.3, 1.0, 40)
        exact = geometry.first_contact_travel(tri, c, r)
        assert exact == pytest.approx(_sampled(tri, c, r), abs=5e-4)
        assert exact <= _sampled(tri, c, r) + 1e-12  # the sampled surface is inside the exact one
