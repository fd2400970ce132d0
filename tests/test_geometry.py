"""Tests for calib.model.geometry: analytic blade/support geometry, mesh checks, bad files, LIGGGHTS acceptance."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import meshio
import numpy as np
import pytest

from tests.decks import PREAMBLE
from calib.errors import CalibError, InputError
from calib.model.geometry import (
    bevel_height_mm,
    check_closed_mesh,
    load_stl,
    mesh_info,
    support_blocks,
    wedge_blade,
    write_default_geometry,
    write_stl,
)

REPO = Path(__file__).resolve().parents[1]
SHIPPED = REPO / "blades" / "wedge_3mm_30deg.stl"
LIGGGHTS = "/usr/bin/liggghts"


# ----------------------------------------------------------------- independent helpers


def tris_of(mesh: meshio.Mesh) -> np.ndarray:
    return np.vstack([b.data for b in mesh.cells if b.type == "triangle"])


def volume(mesh: meshio.Mesh) -> float:
    """Signed volume by the divergence theorem, written independently of calib.model.geometry."""
    p = mesh.points[tris_of(mesh)]
    return float(sum(np.dot(a, np.cross(b, c)) for a, b, c in p) / 6.0)


def unit_normals(mesh: meshio.Mesh) -> np.ndarray:
    p = mesh.points[tris_of(mesh)]
    n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
    return n / np.linalg.norm(n, axis=1)[:, None]


def write_raw_stl(path: Path, triangles) -> Path:
    """Write triangles (list of 3 xyz points) as ASCII STL, bypassing calib's writer and checks."""
    lines = ["solid test"]
    for tri in triangles:
        lines += ["facet normal 0 0 0", " outer loop"]
        lines += [f"  vertex {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in np.asarray(tri, dtype=float)]
        lines += [" endloop", "endfacet"]
    lines.append("endsolid test")
    path.write_text("\n".join(lines) + "\n")
    return path


def cube_triangles(size: float = 10.0) -> list:
    """12 outward triangles of an axis-aligned cube of side size (the left support box)."""
    m = support_blocks(gap_mm=2.0, length_mm=size, width_mm=size, height_mm=size)
    pts, tris = m.points, tris_of(m)
    first = [t for t in tris if pts[t][:, 0].max() <= -1.0]  # the left box only
    return [pts[t] for t in first]


# ----------------------------------------------------------------- wedge blade


def test_bevel_height_analytic():
    assert bevel_height_mm(3.0, 30.0) == pytest.approx(5.598, abs=5e-4)
    assert bevel_height_mm(3.0, 30.0) == pytest.approx(1.5 / math.tan(math.radians(15.0)), rel=1e-12)
    m = wedge_blade()
    z = np.unique(np.round(m.points[:, 2], 9))
    assert z == pytest.approx([0.0, 5.598076211, 15.598076211], abs=1e-8)


def test_wedge_volume_and_bbox_analytic():
    h = 1.5 / math.tan(math.radians(15.0))
    expected = 40.0 * (3.0 * h / 2 + 3.0 * 10.0)
    m = wedge_blade(3.0, 30.0, 40.0, 10.0)
    assert volume(m) == pytest.approx(expected, rel=1e-12)
    info = mesh_info(m)
    assert info["volume_mm3"] == pytest.approx(expected, rel=1e-12)
    assert np.allclose(info["bbox_mm"], [[-1.5, -20.0, 0.0], [1.5, 20.0, h + 10.0]], rtol=0, atol=1e-12)
    assert info["edge_z_mm"] == 0.0
    assert info["closed"] is True
    assert info["n_triangles"] == 16  # 5 side quads (10) + 2 pentagon caps (3 each)


@pytest.mark.parametrize("t, angle, w, s", [(3.0, 30.0, 40.0, 10.0), (2.0, 45.0, 25.0, 0.0), (5.0, 20.0, 60.0, 3.0)])
def test_wedge_volume_other_shapes(t, angle, w, s):
    h = (t / 2) / math.tan(math.radians(angle) / 2)
    assert volume(wedge_blade(t, angle, w, s)) == pytest.approx(w * (t * h / 2 + t * s), rel=1e-12)


def test_cutting_edge_on_y_axis():
    m = wedge_blade()
    edge = m.points[m.points[:, 2] == m.points[:, 2].min()]
    assert len(edge) == 2
    assert edge[:, 0] == pytest.approx([0.0, 0.0]) and edge[:, 2] == pytest.approx([0.0, 0.0])
    assert sorted(edge[:, 1]) == pytest.approx([-20.0, 20.0])


def test_every_edge_shared_by_two_triangles_once_each_way():
    for m in (wedge_blade(), support_blocks(10, 20, 40, 15)):
        directed = Counter()
        for a, b, c in tris_of(m):
            for e in ((a, b), (b, c), (c, a)):
                directed[e] += 1
        undirected = Counter()
        for (a, b), k in directed.items():
            undirected[frozenset((a, b))] += k
        assert set(undirected.values()) == {2}
        assert set(directed.values()) == {1}
        assert all((b, a) in directed for a, b in directed)


def test_signed_volume_positive_and_normals_outward():
    m = wedge_blade()
    assert volume(m) > 0
    centre = m.points.mean(axis=0)
    p = m.points[tris_of(m)]
    # convex solid: every face normal points away from the interior point
    assert np.all(np.einsum("ij,ij->i", unit_normals(m), p.mean(axis=1) - centre) > 0)


@pytest.mark.parametrize("angle", [30.0, 20.0, 60.0])
def test_bevel_planes_make_the_edge_angle(angle):
    m = wedge_blade(edge_angle_deg=angle)
    n = unit_normals(m)
    bevel = (np.abs(n[:, 1]) < 1e-12) & (n[:, 2] < -1e-12)  # faces sloping down to the edge
    right, left = n[bevel & (n[:, 0] > 0)], n[bevel & (n[:, 0] < 0)]
    assert len(right) == 2 and len(left) == 2
    assert np.allclose(right, right[0]) and np.allclose(left, left[0])
    between_normals = math.degrees(math.acos(np.clip(np.dot(right[0], left[0]), -1, 1)))
    assert 180.0 - between_normals == pytest.approx(angle, abs=1e-9)  # included solid angle
    assert right[0] == pytest.approx([math.cos(math.radians(angle / 2)), 0, -math.sin(math.radians(angle / 2))])


def test_bad_parameters_raise_calib_error():
    with pytest.raises(CalibError, match="thickness_mm"):
        wedge_blade(thickness_mm=-1)
    with pytest.raises(CalibError, match="edge_angle_deg"):
        wedge_blade(edge_angle_deg=180)
    with pytest.raises(CalibError, match="gap_mm"):
        support_blocks(0, 10, 10, 10)


# ----------------------------------------------------------------- supports


def test_support_volume_and_extent():
    m = support_blocks(gap_mm=10.0, length_mm=20.0, width_mm=40.0, height_mm=15.0, top_z_mm=-2.0)
    assert volume(m) == pytest.approx(2 * 20 * 40 * 15, rel=1e-12)
    info = mesh_info(m)
    assert info["n_triangles"] == 24
    assert np.allclose(info["bbox_mm"], [[-25.0, -20.0, -17.0], [25.0, 20.0, -2.0]], rtol=0, atol=1e-12)
    xs = np.unique(m.points[:, 0])
    assert xs == pytest.approx([-25.0, -5.0, 5.0, 25.0])  # nothing inside the gap
    left = m.points[m.points[:, 0] < 0]
    assert left[:, 0].min() == -25.0 and left[:, 0].max() == -5.0


def test_support_each_box_outward():
    m = support_blocks(10, 20, 40, 15)
    tris = tris_of(m)
    for side in (-1, 1):
        keep = [t for t in tris if np.sign(m.points[t][:, 0].mean()) == side]
        sub = meshio.Mesh(m.points, [("triangle", np.array(keep))])
        assert volume(sub) == pytest.approx(20 * 40 * 15)


# ----------------------------------------------------------------- writing / loading


def test_write_load_roundtrip(tmp_path):
    path = write_stl(wedge_blade(), tmp_path / "sub" / "w.stl")
    assert path.read_text().startswith("solid")
    assert [p.name for p in path.parent.iterdir()] == ["w.stl"]  # no temp file left behind
    m = load_stl(path)
    assert volume(m) == pytest.approx(volume(wedge_blade()), rel=1e-12)
    assert len(m.points) == 10 and len(tris_of(m)) == 16  # duplicated STL vertices merged


def test_write_refuses_open_mesh(tmp_path):
    m = wedge_blade()
    bad = meshio.Mesh(m.points, [("triangle", tris_of(m)[1:])])
    with pytest.raises(InputError, match="not closed"):
        write_stl(bad, tmp_path / "bad.stl")
    assert not (tmp_path / "bad.stl").exists()


def test_load_metres_file_with_units_m(tmp_path):
    m = wedge_blade()
    path = write_raw_stl(tmp_path / "metres.stl", [m.points[t] * 0.001 for t in tris_of(m)])
    loaded = load_stl(path, units="m")
    assert volume(loaded) == pytest.approx(volume(m), rel=1e-9)
    with pytest.raises(InputError, match=r"metres\.stl.*units='m'"):
        load_stl(path)  # 0.04 mm across read as mm: implausible


def test_mm_file_read_as_metres_is_suspicious(tmp_path):
    path = write_stl(wedge_blade(), tmp_path / "mm.stl")
    with pytest.raises(InputError, match=r"mm\.stl.*units='mm'"):
        load_stl(path, units="m")  # 40 m wide


def test_unknown_units(tmp_path):
    path = write_stl(wedge_blade(), tmp_path / "w.stl")
    with pytest.raises(InputError, match=r"w\.stl.*'mm' or 'm'"):
        load_stl(path, units="inch")


def test_binary_stl_loads(tmp_path):
    path = tmp_path / "bin.stl"
    meshio.write(path, wedge_blade(), file_format="stl", binary=True)
    assert volume(load_stl(path)) == pytest.approx(volume(wedge_blade()), rel=1e-6)


# ----------------------------------------------------------------- bad files


def _cube_file(tmp_path, name, edit):
    tris = [np.array(t) for t in cube_triangles()]
    return write_raw_stl(tmp_path / name, edit(tris))


BAD_FILES = {
    "open box": (lambda tp: _cube_file(tp, "open_box.stl", lambda t: t[:-2]), "not closed"),
    "one flipped": (lambda tp: _cube_file(tp, "flipped.stl", lambda t: [t[0][::-1]] + t[1:]), "inconsistent orientation"),
    "all flipped": (lambda tp: _cube_file(tp, "inward.stl", lambda t: [x[::-1] for x in t]), "inward"),
    "degenerate": (
        lambda tp: _cube_file(tp, "degenerate.stl", lambda t: t + [np.array([[0, 0, 0], [5, 0, 0], [10, 0, 0]])]),
        "degenerate",
    ),
    "non-manifold": (lambda tp: _cube_file(tp, "nonmanifold.stl", lambda t: t + [t[0]]), "not closed|inconsistent"),
    "garbage text": (lambda tp: _write(tp / "garbage.stl", "solid x\nthis is not an stl file at all\n"), "cannot be read"),
    "garbage bytes": (lambda tp: _write(tp / "bytes.stl", bytes(range(256)) * 3), "cannot be read|no triangles"),
    "no triangles": (lambda tp: _write(tp / "notris.stl", "solid x\nendsolid x\n"), "no triangles"),
    "empty file": (lambda tp: _write(tp / "empty.stl", ""), "empty"),
    "missing path": (lambda tp: tp / "does_not_exist.stl", "not found"),
    "directory": (lambda tp: (tp / "adir.stl").mkdir() or tp / "adir.stl", "not a file"),
}


def _write(path: Path, content) -> Path:
    (path.write_bytes if isinstance(content, bytes) else path.write_text)(content)
    return path


@pytest.mark.parametrize("case", list(BAD_FILES))
def test_bad_file_raises_input_error_naming_file(tmp_path, case):
    make, pattern = BAD_FILES[case]
    path = make(tmp_path)
    with pytest.raises(InputError) as err:
        load_stl(path)
    msg = str(err.value)
    assert msg.startswith(str(path))
    assert re.search(pattern, msg.replace(str(path), "")), msg  # the reason, not the file name
    assert "\n" not in msg


def test_cube_helper_is_valid(tmp_path):
    """The bad-file cases above start from this cube; it must itself load cleanly."""
    path = write_raw_stl(tmp_path / "cube.stl", cube_triangles())
    assert mesh_info(load_stl(path))["volume_mm3"] == pytest.approx(1000.0)


def test_check_half_inward_two_part_mesh():
    """One box outward and one inward: total volume is zero, so the per-part check must catch it."""
    m = support_blocks(10, 20, 40, 15)
    tris = tris_of(m).copy()
    tris[12:] = tris[12:, ::-1]
    with pytest.raises(InputError, match="inward"):
        check_closed_mesh(meshio.Mesh(m.points, [("triangle", tris)]), "two.stl")


# ----------------------------------------------------------------- shipped files


def test_shipped_blade_is_current(tmp_path):
    (fresh,) = write_default_geometry(tmp_path)
    assert fresh.name == SHIPPED.name
    assert SHIPPED.read_text() == fresh.read_text(), "regenerate with: python -m calib.model.geometry blades/"
    info = mesh_info(load_stl(SHIPPED), str(SHIPPED))
    assert info["volume_mm3"] == pytest.approx(40 * (3 * 5.598076211353316 / 2 + 30), rel=1e-12)


def test_module_main_regenerates(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "calib.model.geometry", str(tmp_path)], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert (tmp_path / "wedge_3mm_30deg.stl").read_text() == SHIPPED.read_text()


# ----------------------------------------------------------------- real engine

DECK = PREAMBLE + """\
region domain block -0.05 0.05 -0.05 0.05 -0.05 0.05 units box
create_box 1 domain
neighbor 0.001 bin
neigh_modify delay 0
fix m1 all property/global kn peratomtypepair 1 1e5
fix m2 all property/global kt peratomtypepair 1 1e5
fix m3 all property/global gamman peratomtypepair 1 0
fix m4 all property/global gammat peratomtypepair 1 0
fix m5 all property/global coefficientFriction peratomtypepair 1 0.3
pair_style gran model hooke/stiffness tangential history
pair_coeff * *
timestep 1e-7
fix m all mesh/surface/stress file wedge.stl type 1 scale 0.001
fix wall all wall/gran model hooke/stiffness tangential history mesh n_meshes 1 meshes m
create_atoms 1 single 0.0 0.0 -0.0005 units box
set atom 1 diameter 0.002 density 1000
thermo_style custom step atoms f_m[1] f_m[2] f_m[3]
thermo 1
run 1
"""


@pytest.mark.engine
@pytest.mark.skipif(not Path(LIGGGHTS).exists(), reason="LIGGGHTS not installed at /usr/bin/liggghts")
def test_liggghts_accepts_shipped_blade(tmp_path):
    """LIGGGHTS reads the shipped STL with scale 0.001 and the edge sits at z=0 m.

    A 1 mm-radius particle centred 0.5 mm below the edge overlaps it by 0.5 mm, so the blade
    must feel kn*overlap = 1e5 * 5e-4 = 50 N upward: this proves file format, scale and position.
    (stdout is redirected, not -screen none, which segfaults with a mesh fix.)
    """
    shutil.copy(SHIPPED, tmp_path / "wedge.stl")
    (tmp_path / "deck.in").write_text(DECK)
    out = subprocess.run(
        [LIGGGHTS, "-in", "deck.in"], cwd=tmp_path, capture_output=True, text=True, timeout=120
    )
    log = out.stdout + out.stderr
    assert out.returncode == 0, log[-2000:]
    assert "ERROR" not in log, log[-2000:]
    assert "mesh m containing 16 triangle(s) successful" in log
    rows = re.findall(r"^\s+1\s+1\s+(\S+)\s+(\S+)\s+(\S+)\s*$", log, flags=re.M)
    assert rows, log[-2000:]
    fx, fy, fz = map(float, rows[-1])
    assert fz == pytest.approx(50.0, rel=0.02)
    assert abs(fx) < 1e-6 and abs(fy) < 1e-6
