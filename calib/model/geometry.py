"""Blade and fixture geometry: build, write, load and check closed STL triangle meshes.

Everything here is in millimetres (the STL convention for CAD parts); decks load
the files with ``scale 0.001`` because LIGGGHTS runs in SI units.  A mesh that is
not a closed, consistently outward-oriented surface makes LIGGGHTS contact
detection silently wrong, so every file is checked before it is used.

Regenerate the shipped blade files with ``python -m calib.model.geometry blades/``.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import warnings
from pathlib import Path

import meshio
import numpy as np

from calib.errors import InputError, SpecError

__all__ = [
    "wedge_blade",
    "support_blocks",
    "write_stl",
    "load_stl",
    "check_closed_mesh",
    "mesh_info",
    "bevel_height_mm",
    "signed_volume",
    "write_default_geometry",
    "DEFAULT_BLADES",
]

#: The paper's blade: 3 mm thick, 30 degree included edge angle, 40 mm wide, 10 mm shank.
DEFAULT_BLADES = {
    "wedge_3mm_30deg.stl": dict(thickness_mm=3.0, edge_angle_deg=30.0, width_mm=40.0, shank_mm=10.0),
}

UNITS_TO_MM = {"mm": 1.0, "m": 1000.0}
# A blade or fixture part smaller than this or larger than that (in mm) means the units are wrong.
MIN_EXTENT_MM = 0.1
MAX_EXTENT_MM = 1000.0


# --------------------------------------------------------------------------- building


def _positive(name: str, value: float, allow_zero: bool = False) -> float:
    """Return value as float, or raise SpecError if it is not a finite positive number."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise SpecError(f"{name}={value!r} is not a number; give a length in mm") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        need = ">= 0" if allow_zero else "> 0"
        raise SpecError(f"{name}={value!r} is invalid; it must be finite and {need}")
    return v


def bevel_height_mm(thickness_mm: float, edge_angle_deg: float) -> float:
    """Height of the bevel faces above the edge: h = (t/2)/tan(angle/2); 3 mm, 30 deg -> 5.598 mm."""
    t = _positive("thickness_mm", thickness_mm)
    a = _positive("edge_angle_deg", edge_angle_deg)
    if not a < 180.0:
        raise SpecError(f"edge_angle_deg={edge_angle_deg!r} is invalid; it must be between 0 and 180")
    return (t / 2.0) / math.tan(math.radians(a) / 2.0)


def _prism(profile_xz: list[tuple[float, float]], y0: float, y1: float) -> tuple[np.ndarray, np.ndarray]:
    """Extrude a convex polygon in the xz plane from y=y0 to y=y1 into a closed triangle mesh.

    Either winding of the profile works: the result is flipped if its signed volume is negative.
    Returns (points, triangles); caps are fan-triangulated from the first vertex.
    """
    n = len(profile_xz)
    pts = [(x, y0, z) for x, z in profile_xz] + [(x, y1, z) for x, z in profile_xz]
    tris = []
    for i in range(n):
        j = (i + 1) % n
        a0, b0, a1, b1 = i, j, n + i, n + j
        tris += [(a0, a1, b1), (a0, b1, b0)]
    for k in range(1, n - 1):
        tris.append((0, k, k + 1))  # cap at y0, wound opposite to the side faces' edges
        tris.append((n, n + k + 1, n + k))  # cap at y1
    points = np.asarray(pts, dtype=float)
    cells = np.asarray(tris, dtype=np.int64)
    if signed_volume(points, cells) < 0:  # profile given clockwise: flip every triangle
        cells = cells[:, ::-1].copy()
    return points, cells


def wedge_blade(
    thickness_mm: float = 3.0,
    edge_angle_deg: float = 30.0,
    width_mm: float = 40.0,
    shank_mm: float = 10.0,
) -> meshio.Mesh:
    """Closed, outward-oriented mesh (mm) of a symmetric wedge blade with its edge on the y axis.

    The cutting edge runs along y (from -width/2 to +width/2) at x=0, z=0; the two bevel
    faces rise to x=+-thickness/2 at z=h (see bevel_height_mm), vertical faces continue up to
    z=h+shank, then a flat top.  Volume = width * (thickness*h/2 + thickness*shank).
    """
    t = _positive("thickness_mm", thickness_mm)
    w = _positive("width_mm", width_mm)
    s = _positive("shank_mm", shank_mm, allow_zero=True)
    h = bevel_height_mm(t, edge_angle_deg)
    if s > 0:
        profile = [(0.0, 0.0), (-t / 2, h), (-t / 2, h + s), (t / 2, h + s), (t / 2, h)]
    else:  # pure wedge: a triangular profile
        profile = [(0.0, 0.0), (-t / 2, h), (t / 2, h)]
    points, cells = _prism(profile, -w / 2, w / 2)
    return meshio.Mesh(points, [("triangle", cells)])


def box(x0: float, x1: float, y0: float, y1: float, z0: float, z1: float) -> meshio.Mesh:
    """Closed, outward-oriented mesh of an axis-aligned box (any length unit)."""
    pts, cells = _prism([(x0, z0), (x1, z0), (x1, z1), (x0, z1)], y0, y1)
    return meshio.Mesh(pts, [("triangle", cells)])


def support_blocks(
    gap_mm: float,
    length_mm: float,
    width_mm: float,
    height_mm: float,
    top_z_mm: float = 0.0,
) -> meshio.Mesh:
    """Closed mesh (mm) of the two rectangular supports either side of the cut.

    Boxes occupy x in [-gap/2-length, -gap/2] and [gap/2, gap/2+length],
    y in [-width/2, width/2], z in [top_z-height, top_z]; normals point outward.
    """
    g = _positive("gap_mm", gap_mm, allow_zero=True)
    L = _positive("length_mm", length_mm)
    w = _positive("width_mm", width_mm)
    H = _positive("height_mm", height_mm)
    try:
        top = float(top_z_mm)
    except (TypeError, ValueError):
        raise SpecError(f"top_z_mm={top_z_mm!r} is not a number; give a height in mm") from None
    if not math.isfinite(top):
        raise SpecError(f"top_z_mm={top_z_mm!r} is invalid; it must be finite")
    if g == 0:
        raise SpecError("gap_mm=0 makes the two supports touch; give the gap between them in mm (> 0)")
    all_pts: list[np.ndarray]
    all_cells: list[np.ndarray]
    all_pts, all_cells = [], []
    for x0, x1 in ((-g / 2 - L, -g / 2), (g / 2, g / 2 + L)):
        profile = [(x0, top - H), (x1, top - H), (x1, top), (x0, top)]
        pts, cells = _prism(profile, -w / 2, w / 2)
        all_cells.append(cells + sum(len(p) for p in all_pts))
        all_pts.append(pts)
    return meshio.Mesh(np.vstack(all_pts), [("triangle", np.vstack(all_cells))])


# --------------------------------------------------------------------------- checking


def _triangles(mesh: meshio.Mesh) -> np.ndarray:
    """All triangle cells of a mesh as one (n, 3) int array (possibly empty)."""
    blocks = [np.asarray(b.data, dtype=np.int64).reshape(-1, 3) for b in mesh.cells if b.type == "triangle"]
    return np.vstack(blocks) if blocks else np.empty((0, 3), dtype=np.int64)


def _smallest_root(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Smallest real root t >= 0 of a t^2 + 2 b t + c = 0 (a > 0), inf where there is none."""
    disc = b * b - a * c
    with np.errstate(invalid="ignore", divide="ignore"):
        sq = np.sqrt(np.where(disc >= 0, disc, np.nan))
        lo, hi = (-b - sq) / a, (-b + sq) / a
    t = np.where(lo >= 0, lo, np.where(hi >= 0, 0.0, np.inf))  # hi >= 0 > lo: touching already
    return np.where(np.isfinite(t), t, np.inf)


def first_contact_travel(triangles: np.ndarray, centres: np.ndarray, radii: np.ndarray) -> float:
    """How far a rigid mesh (triangles (T, 3, 3)) moving along -z travels before it first touches one of the spheres
    (centres (N, 3), radii (N,)); inf if it never does. The spheres rise along +z relative to the mesh, so each
    sphere meets the mesh where its centre's vertical ray enters the mesh's Minkowski sum with its ball: a face's
    plane offset by r (the foot inside the triangle), an edge's cylinder of radius r (the foot on the segment) or a
    vertex's sphere of radius r; the smallest entry over all of them is the contact (exact, vectorised)."""
    tri = np.asarray(triangles, float)
    c = np.asarray(centres, float)[:, None, :]
    r = np.asarray(radii, float)[:, None]
    z = np.array([0.0, 0.0, 1.0])
    best = np.full(len(c), np.inf)
    # faces: signed distance s(t) = s0 + t n_z reaches +-r with the foot inside the triangle
    a, b_, c_ = tri[:, 0], tri[:, 1], tri[:, 2]
    n = np.cross(b_ - a, c_ - a)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    s0 = np.einsum("ntk,tk->nt", c - a[None], n)
    nz = n[None, :, 2]
    for sign in (1.0, -1.0):
        t = np.where(nz != 0, (sign * r - s0) / np.where(nz != 0, nz, 1.0), np.inf)
        foot = c + np.where(np.isfinite(t), t, 0.0)[..., None] * z - (sign * r)[..., None] * n[None]
        inside = _inside(foot, a, b_, c_, n) & (t >= 0) & np.isfinite(t)
        best = np.minimum(best, np.where(inside, t, np.inf).min(axis=1))
    # edges: |w_perp(t)| = r with the foot's parameter on the segment
    for p, q in ((a, b_), (b_, c_), (c_, a)):
        length = np.linalg.norm(q - p, axis=1)
        u = (q - p) / length[:, None]
        zp = z[None] - u[:, 2:3] * u  # z's part across the edge
        w0 = c - p[None]
        w0p = w0 - np.einsum("ntk,tk->nt", w0, u)[..., None] * u[None]
        aa = np.broadcast_to(np.einsum("tk,tk->t", zp, zp)[None], s0.shape)
        ok = aa > 1e-12
        t = _smallest_root(np.where(ok, aa, 1.0), np.einsum("ntk,tk->nt", w0p, zp),
                           np.einsum("ntk,ntk->nt", w0p, w0p) - r * r)
        along = np.einsum("ntk,tk->nt", w0, u) + np.where(np.isfinite(t), t, 0.0) * u[None, :, 2]
        t = np.where(ok & (along >= 0) & (along <= length[None]), t, np.inf)
        best = np.minimum(best, t.min(axis=1))
    # vertices
    for v in (a, b_, c_):
        d = c - v[None]
        t = _smallest_root(np.ones(s0.shape), d[..., 2], np.einsum("ntk,ntk->nt", d, d) - r * r)
        best = np.minimum(best, t.min(axis=1))
    return float(best.min()) if len(best) else math.inf


def _inside(pts: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Points (N, T, 3) in the plane of triangle t (a, b, c, normal n): inside it (edges included)?"""
    ok = np.ones(pts.shape[:2], bool)
    for p, q in ((a, b), (b, c), (c, a)):
        ok &= np.einsum("ntk,tk->nt", np.cross(q - p, pts - p[None]), n) >= -1e-12
    return ok


def signed_volume(points: np.ndarray, cells: np.ndarray) -> float:
    """Signed volume enclosed by triangles (divergence theorem); positive when normals point outward."""
    p = np.asarray(points, dtype=float)[np.asarray(cells)]
    if len(p) == 0:
        return 0.0
    c = p.mean(axis=(0, 1))  # shift to the centroid for round-off
    a, b, d = p[:, 0] - c, p[:, 1] - c, p[:, 2] - c
    return float(np.einsum("ij,ij->i", a, np.cross(b, d)).sum() / 6.0)


def _components(n_points: int, cells: np.ndarray) -> np.ndarray:
    """Connected-component label of each triangle (triangles sharing a vertex are connected)."""
    parent = np.arange(n_points)

    def find(i: int) -> int:
        root = i
        while parent[root] != root:
            root = parent[root]
        while parent[i] != root:
            parent[i], i = root, parent[i]
        return root

    for a, b, c in cells:
        ra, rb, rc = find(a), find(b), find(c)
        parent[rb] = ra
        parent[find(rc)] = ra
    return np.array([find(a) for a in cells[:, 0]])


def _fmt(p) -> str:
    return "(" + ", ".join(f"{v:.6g}" for v in p) + ")"


def check_closed_mesh(mesh: meshio.Mesh, name: str) -> None:
    """Raise InputError unless mesh is a closed, consistently outward-oriented triangle surface.

    Checks, in order: triangles present, finite coordinates, no degenerate (zero-area)
    triangles, every edge shared by exactly two triangles, no directed edge used twice
    (consistent orientation), and positive enclosed volume for every connected part.
    name (usually the file path) goes at the start of every message.
    """
    points = np.asarray(mesh.points, dtype=float)
    cells = _triangles(mesh)
    if len(cells) == 0:
        raise InputError(f"{name}: contains no triangles; export the blade as a triangulated STL surface")
    if points.ndim != 2 or points.shape[1] != 3:
        raise InputError(f"{name}: points are not 3-D; export a 3-D STL")
    if cells.min() < 0 or cells.max() >= len(points):
        raise InputError(f"{name}: triangles refer to missing vertices; re-export the STL")
    if not np.isfinite(points).all():
        raise InputError(f"{name}: contains NaN or infinite coordinates; re-export the STL")

    # degenerate: repeated vertex or (near-)zero area relative to the part size
    p = points[cells]
    diag = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    area2 = np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    repeated = (cells[:, 0] == cells[:, 1]) | (cells[:, 1] == cells[:, 2]) | (cells[:, 0] == cells[:, 2])
    degenerate = repeated | (area2 <= 1e-12 * max(diag, 1e-300) ** 2)
    if degenerate.any():
        k = int(np.argmax(degenerate))
        raise InputError(
            f"{name}: {int(degenerate.sum())} degenerate (zero-area) triangle(s), e.g. at {_fmt(p[k].mean(axis=0))};"
            " remove them in a mesh tool (e.g. MeshLab 'remove zero-area faces') and re-export"
        )

    # closed: each undirected edge in exactly two triangles
    directed = np.concatenate([cells[:, [0, 1]], cells[:, [1, 2]], cells[:, [2, 0]]])
    undirected = np.sort(directed, axis=1)
    uniq, counts = np.unique(undirected, axis=0, return_counts=True)
    bad = counts != 2
    if bad.any():
        e = uniq[int(np.argmax(bad))]
        raise InputError(
            f"{name}: surface is not closed: {int(bad.sum())} edge(s) are not shared by exactly two triangles,"
            f" e.g. {_fmt(points[e[0]])}-{_fmt(points[e[1]])}; close the holes so the STL is one watertight solid"
        )

    # consistent orientation: each directed edge at most once (then the partner runs the other way)
    duniq, dcounts = np.unique(directed, axis=0, return_counts=True)
    if (dcounts > 1).any():
        n_bad = int((dcounts > 1).sum())
        e = duniq[int(np.argmax(dcounts > 1))]
        raise InputError(
            f"{name}: inconsistent orientation: {n_bad} edge(s) are traversed the same way by both their"
            f" triangles, e.g. {_fmt(points[e[0]])}-{_fmt(points[e[1]])}; flip the offending triangles"
            " (e.g. MeshLab 're-orient all faces coherently') so all normals point outward"
        )

    # outward: every connected part must enclose positive volume
    labels = _components(len(points), cells)
    for lab in np.unique(labels):
        part = cells[labels == lab]
        vol = signed_volume(points, part)
        if not vol > 0:
            raise InputError(
                f"{name}: normals point inward (signed volume {vol:.6g} < 0 for the part near"
                f" {_fmt(points[part].reshape(-1, 3).mean(axis=0))}); flip all its triangles so normals point outward"
            )


def mesh_info(mesh: meshio.Mesh, name: str = "mesh") -> dict:
    """Facts about a checked mesh (in its own units, mm for calib meshes): volume, bbox, size, edge z.

    Runs check_closed_mesh first, so ``closed`` is always True when this returns.
    """
    check_closed_mesh(mesh, name)
    points = np.asarray(mesh.points, dtype=float)
    cells = _triangles(mesh)
    used = points[np.unique(cells)]
    lo, hi = used.min(axis=0), used.max(axis=0)
    return dict(
        volume_mm3=signed_volume(points, cells),
        bbox_mm=[[float(v) for v in lo], [float(v) for v in hi]],
        n_triangles=int(len(cells)),
        edge_z_mm=float(lo[2]),
        closed=True,
    )


# --------------------------------------------------------------------------- file I/O


def write_stl(mesh: meshio.Mesh, path: str | os.PathLike) -> Path:
    """Write mesh as ASCII STL (the form LIGGGHTS reads), atomically: temp file then os.replace.

    The mesh is checked first so a broken surface never reaches a deck.
    """
    path = Path(path)
    check_closed_mesh(mesh, str(path))
    cells = _triangles(mesh)
    clean = meshio.Mesh(np.asarray(mesh.points, dtype=float), [("triangle", cells)])
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        meshio.write(tmp, clean, file_format="stl", binary=False)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def load_stl(path: str | os.PathLike, units: str = "mm") -> meshio.Mesh:
    """Read an STL (ASCII or binary), convert it to mm and check it is a closed outward solid.

    units is the unit the file is written in, "mm" or "m".  A part whose largest bounding-box
    side is outside [0.1 mm, 1 m] after conversion means the units are wrong: InputError.
    """
    name = str(path)
    if units not in UNITS_TO_MM:
        raise InputError(f"{name}: units={units!r} is not supported; state the STL's units as 'mm' or 'm'")
    p = Path(path)
    if not p.exists():
        raise InputError(f"{name}: file not found; check the path (blade STLs ship in blades/)")
    if not p.is_file():
        raise InputError(f"{name}: is not a file; give the path of an .stl file")
    if p.stat().st_size == 0:
        raise InputError(f"{name}: file is empty; export the blade again as an STL")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            with warnings.catch_warnings():  # meshio's binary-size probe overflows on ASCII files: harmless
                warnings.simplefilter("ignore", RuntimeWarning)
                raw = meshio.read(p, file_format="stl")
    except Exception as exc:  # meshio raises ReadError, ValueError, IndexError... on garbage
        raise InputError(
            f"{name}: cannot be read as STL ({type(exc).__name__}); export it again as ASCII or binary STL"
        ) from None
    cells = _triangles(raw)
    points = np.asarray(raw.points, dtype=float).reshape(-1, 3) * UNITS_TO_MM[units]
    mesh = meshio.Mesh(points, [("triangle", cells)])
    check_closed_mesh(mesh, name)
    extent = float((points.max(axis=0) - points.min(axis=0)).max())
    if not MIN_EXTENT_MM <= extent <= MAX_EXTENT_MM:
        other = "m" if units == "mm" else "mm"
        raise InputError(
            f"{name}: part is {extent:.6g} mm across when read with units={units!r}, which is implausible;"
            f" state the file's units (probably units={other!r})"
        )
    return mesh


def write_default_geometry(directory: str | os.PathLike) -> list[Path]:
    """Write the shipped blade STLs (DEFAULT_BLADES) into directory; returns the paths written."""
    d = Path(directory)
    return [write_stl(wedge_blade(**params), d / fname) for fname, params in DEFAULT_BLADES.items()]


def _main(argv: list[str]) -> int:
    """``python -m calib.model.geometry DIR``: regenerate the shipped blade files in DIR."""
    if len(argv) != 1 or argv[0] in ("-h", "--help"):
        print("usage: python -m calib.model.geometry DIR   (writes the default blade STLs into DIR)", file=sys.stderr)
        return 2
    for path in write_default_geometry(argv[0]):
        info = mesh_info(load_stl(path), str(path))
        print(f"{path}: {info['n_triangles']} triangles, volume {info['volume_mm3']:.4f} mm^3")
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
