"""The whole straw's stable timestep on snapshots of a cut, against calib's particle rule.

    python bench/linearised_cut.py --spec campaigns/tiny.toml [--set KEY=VALUE ...] [--seed 1] [--diameter MM]
                                   [--snapshots 5] [--out DIR] [--keep DIR]

The spec's cut (a run spec or a campaign's model, after --set, at --seed and --diameter) is run once on calib's
engine with two extra lines before `calib_run`: `dump custom` (id type x y z radius mass) and `calib_bond dump`
(every intact bond), every N steps. Of the dumps after the blade's first contact (earlier ones are skipped),
--snapshots evenly spread ones are linearised: 6 dof (v, w) per free particle (the deck's clamped particles are
fixed), M = diag(m, m, m, S 2/5 m r^2 x 3), and every ball-ball contact (|x_i - x_j| < r_i + r_j, offsets
a_i = r_i, a_j = -r_j), facet contact (every blade or support triangle whose closest point is within r of the centre,
and a box wall within r: one spring to a fixed wall along the centre-to-closest-point normal, offset r) and intact
bond (the engine's kn A, ks A, cn, cs and offsets a_i = (d + dr)/2, a_j = -(d - dr)/2; bending kn I and twist ks J
on w_j - w_i, undamped) adds J^T k J to K and J^T c J to C, J the map from (v_i, w_i, v_j, w_j) to the relative
contact-point velocity v_j + w_j x (a_j n) - v_i - w_i x (a_i n). Contacts stick (shear spring on, no sliding);
contact dashpots are the deck's gamman / gammat times the pair's effective mass (m_i for a wall); the springs'
geometric (pre-stress) stiffness is left out.

Per snapshot three bounds of velocity Verlet with dashpots at the half-step velocity (SCHEMES): explicit,
M - dt C/2 - dt^2 K/4 >= 0; implicit bond shear dashpots (pb_dashpot = "implicit"), M + dt D - dt C/2 - dt^2 K/4 >= 0
with D per atom the own part sum cs P^T (I - n n^T) P, P = [I, -a [n]x], of its bonds' shear dashpots; and implicit
contact shear dashpots as well (`implicit_contacts`: contact_dashpot = "implicit"), D then also summed over the
atom's ball-ball contacts (the facet contacts' dashpots stay explicit). The largest dt of each
(bracketed bisection with Newton and chord steps on the largest eigenvalue of the M^-1/2-normalised
dt (C/2 - D) + dt^2 K/4, which is convex in dt) is printed beside the undamped limit 2/w_max, calib's rule for that
scheme (`physics.stiffest_mode(simulate.stiffest_bond_params(p))`, p with the scheme's values), the rule
with the snapshot's own spring counts (the smallest rule over the (facet springs, contacts, bonds) of its free
particles) and the particles carrying the limiting mode (their share of it, and their springs). --out DIR writes
linearised_cut.csv (one row per snapshot and scheme) and linearised_cut.json. The spec's own dashpots are the
deck's: both bounds are evaluated on the spec's run (its dt and trajectory); pb_dashpot = "exact" is refused.
--keep DIR runs the engine in DIR and keeps the folder; a finished run of the same deck there is reused.
"""
from __future__ import annotations

import argparse
import logging
import math
import re
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import pandas as pd
import scipy.sparse as sp
from scipy.sparse.linalg import eigsh
from scipy.spatial import cKDTree

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from calib.io import write_csv_atomic, write_json  # noqa: E402
from calib.model import geometry, physics, simulate  # noqa: E402
from calib.stages.run import load_with_overrides  # noqa: E402

log = logging.getLogger("linearised_cut")
SCHEMES = {"explicit": {"pb_dashpot": "explicit", "contact_dashpot": "explicit"},
           "implicit": {"pb_dashpot": "implicit", "contact_dashpot": "explicit"},
           "implicit_contacts": {"pb_dashpot": "implicit", "contact_dashpot": "implicit"}}
"""Each bound's dashpot scheme, as spec values: its rule is calib's with these (and D its implicit own part)."""
DENSE_DOF = 600  # below this many dof the eigenvalues are dense (numpy); above, Lanczos (scipy eigsh)


# ----------------------------------------------------------------------------------------------- the linear system


@dataclass(frozen=True)
class Springs:
    """Springs between contact points: atom i, atom j (-1: a fixed wall), unit normal n (i to j, or centre to
    wall), offsets ai, aj along n, normal/shear stiffness (N/m) and dashpots (N s/m); `bond` marks the bonds."""

    i: np.ndarray
    j: np.ndarray
    n: np.ndarray
    ai: np.ndarray
    aj: np.ndarray
    kn: np.ndarray
    ks: np.ndarray
    cn: np.ndarray
    cs: np.ndarray
    bond: np.ndarray

    @staticmethod
    def concat(parts: list["Springs"]) -> "Springs":
        return Springs(*(np.concatenate([getattr(p, f) for p in parts]) for f in Springs.__dataclass_fields__))


@dataclass(frozen=True)
class Turns:
    """Bond rotational springs on w_j - w_i: bending kb across n, twist kt along n (N m/rad)."""

    i: np.ndarray
    j: np.ndarray
    n: np.ndarray
    kb: np.ndarray
    kt: np.ndarray


@dataclass(frozen=True)
class System:
    """The linearised straw on its free dof: mass diagonal, K, C, D (the bonds' own shear part), Dc (the bonds' and
    the ball-ball contacts'; sparse), and each dof's atom index."""

    m: np.ndarray
    K: sp.csr_matrix
    C: sp.csr_matrix
    D: sp.csr_matrix
    Dc: sp.csr_matrix
    atom: np.ndarray

    def own(self, scheme: str) -> sp.csr_matrix | None:
        """The implicit own part of a scheme of SCHEMES (None: explicit)."""
        return {"explicit": None, "implicit": self.D, "implicit_contacts": self.Dc}[scheme]


def skew(n: np.ndarray) -> np.ndarray:
    """[n]x for each row of n (N, 3) -> (N, 3, 3): [n]x w = n x w."""
    z = np.zeros(len(n))
    return np.stack([np.stack([z, -n[:, 2], n[:, 1]], -1), np.stack([n[:, 2], z, -n[:, 0]], -1),
                     np.stack([-n[:, 1], n[:, 0], z], -1)], 1)


def point_map(a: np.ndarray, n: np.ndarray) -> np.ndarray:
    """P = [I, -a [n]x] (N, 3, 6): the velocity v + w x (a n) of the contact point at offset a along n."""
    eye = np.broadcast_to(np.eye(3), (len(n), 3, 3))
    return np.concatenate([eye, -a[:, None, None] * skew(n)], axis=2)


def contact_map(s: Springs) -> np.ndarray:
    """J (N, 3, 12) from (v_i, w_i, v_j, w_j) to v_j + w_j x (a_j n) - v_i - w_i x (a_i n)."""
    return np.concatenate([-point_map(s.ai, s.n), point_map(s.aj, s.n)], axis=2)


def spring_tensor(n: np.ndarray, kn: np.ndarray, ks: np.ndarray) -> np.ndarray:
    """k = kn n n^T + ks (I - n n^T) for each row (N, 3, 3)."""
    nn = n[:, :, None] * n[:, None, :]
    return kn[:, None, None] * nn + ks[:, None, None] * (np.eye(3) - nn)


def pair_dofs(i: np.ndarray, j: np.ndarray, ground: int) -> np.ndarray:
    """The 12 dof indices (v_i, w_i, v_j, w_j) of each pair; a wall (j = -1) maps to the ground atom."""
    jj = np.where(j < 0, ground, j)
    return np.concatenate([6 * i[:, None] + np.arange(6), 6 * jj[:, None] + np.arange(6)], axis=1)


def scatter(blocks: np.ndarray, dofs: np.ndarray, size: int) -> sp.csr_matrix:
    """Sum of the (N, q, q) blocks at their dof indices (N, q) into a size x size sparse matrix."""
    q = dofs.shape[1]
    rows = np.repeat(dofs, q, axis=1).ravel()
    cols = np.tile(dofs, (1, q)).ravel()
    return sp.csr_matrix((blocks.ravel(), (rows, cols)), shape=(size, size))


def spring_forms(s: Springs, size: int, ground: int) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """K = sum J^T k J, C = sum J^T c J over the springs (k, c: normal and shear parts)."""
    if not len(s.i):
        return sp.csr_matrix((size, size)), sp.csr_matrix((size, size))
    J = contact_map(s)
    jt = np.transpose(J, (0, 2, 1))
    dofs = pair_dofs(s.i, s.j, ground)
    k = jt @ spring_tensor(s.n, s.kn, s.ks) @ J
    c = jt @ spring_tensor(s.n, s.cn, s.cs) @ J
    return scatter(k, dofs, size), scatter(c, dofs, size)


def turn_form(t: Turns, size: int, ground: int) -> sp.csr_matrix:
    """K of the rotational springs: G^T (kb (I - n n^T) + kt n n^T) G, G (w_i, w_j) -> w_j - w_i."""
    if not len(t.i):
        return sp.csr_matrix((size, size))
    g = np.zeros((len(t.i), 3, 12))
    g[:, :, 3:6], g[:, :, 9:12] = -np.eye(3), np.eye(3)
    k = np.transpose(g, (0, 2, 1)) @ spring_tensor(t.n, t.kt, t.kb) @ g
    return scatter(k, pair_dofs(t.i, t.j, ground), size)


def own_shear(s: Springs, size: int, b: np.ndarray) -> sp.csr_matrix:
    """D: per atom, sum over its springs of the mask b (its bonds; or its ball-ball contacts) of
    cs P^T (I - n n^T) P with its own offset (a_i for i, a_j for j)."""
    parts = []
    for atom, a in ((s.i[b], s.ai[b]), (s.j[b], s.aj[b])):
        keep = atom >= 0
        n, cs = s.n[b][keep], s.cs[b][keep]
        P = point_map(a[keep], n)
        blk = np.transpose(P, (0, 2, 1)) @ spring_tensor(n, np.zeros_like(cs), cs) @ P
        parts.append(scatter(blk, 6 * atom[keep][:, None] + np.arange(6), size))
    return parts[0] + parts[1]


def assemble(mass: np.ndarray, radius: np.ndarray, free: np.ndarray, springs: Springs, turns: Turns,
             spin: float = 1.0) -> System:
    """The System on the free atoms' dof: M = diag(m, m, m, S 0.4 m r^2 x 3), K, C, D; fixed atoms and walls
    (the ground atom after the last one) are dropped."""
    n_atoms = len(mass)
    size = 6 * (n_atoms + 1)
    K, C = spring_forms(springs, size, n_atoms)
    K = K + turn_form(turns, size, n_atoms)
    D = own_shear(springs, size, springs.bond)
    Dc = D + own_shear(springs, size, ~springs.bond & (springs.j >= 0))  # plus the ball-ball contacts' (not walls)
    inertia = spin * 0.4 * mass * radius ** 2
    m = np.column_stack([mass, mass, mass, inertia, inertia, inertia]).ravel()
    keep = (6 * np.flatnonzero(free)[:, None] + np.arange(6)).ravel()
    sub = lambda a: a[keep][:, keep].tocsr()  # noqa: E731
    return System(m[keep], sub(K), sub(C), sub(D), sub(Dc), keep // 6)


# ----------------------------------------------------------------------------------------------- stability bounds


def top_eig(a: sp.csr_matrix, v0: np.ndarray | None = None) -> tuple[float, np.ndarray]:
    """Largest eigenvalue and its unit eigenvector of a symmetric matrix (dense below DENSE_DOF dof)."""
    if a.shape[0] < DENSE_DOF:
        w, v = np.linalg.eigh(a.toarray())
        return float(w[-1]), v[:, -1]
    w, v = eigsh(a, k=1, which="LA", v0=v0, tol=1e-10, ncv=min(a.shape[0] - 1, 40))
    return float(w[0]), v[:, 0]


def normalised(sys_: System, scheme: str = "implicit") -> tuple[sp.csr_matrix, sp.csr_matrix, sp.csr_matrix]:
    """M^-1/2 K M^-1/2, M^-1/2 C M^-1/2 and M^-1/2 D M^-1/2 of the scheme's own part D (zero when explicit)."""
    s = sp.diags(1.0 / np.sqrt(sys_.m))
    d = sys_.own(scheme)
    zero = sp.csr_matrix(sys_.K.shape)
    return tuple((s @ x @ s).tocsr() for x in (sys_.K, sys_.C, zero if d is None else d))  # type: ignore[return-value]


def undamped_limit(sys_: System) -> float:
    """2 / w_max, w_max^2 = lambda_max(M^-1 K)."""
    return 2.0 / math.sqrt(top_eig(normalised(sys_)[0])[0])


def stable_limit(sys_: System, scheme: str, rtol: float = 1e-7) -> tuple[float, np.ndarray]:
    """Largest dt with lambda_max(f(dt)) <= 1, f(dt) = dt (c/2 - d) + dt^2 k/4 (mass-normalised; d the scheme's own
    part, 0 when explicit): M (+ dt D) - dt C/2 - dt^2 K/4 >= 0. lambda_max(f(dt)) is convex in dt and 0 at dt = 0,
    so the bracket [lo, hi] shrinks by Newton steps from hi (an upper bound), chords (a lower bound) and bisection.
    Returns dt and the limiting eigenvector (normalised coordinates)."""
    k, c, d = normalised(sys_, scheme)
    b = c / 2 - d
    v: np.ndarray | None = None

    def ev(dt: float) -> tuple[float, float, np.ndarray]:
        nonlocal v
        lam, v = top_eig((dt * b + dt * dt / 4 * k).tocsr(), v)
        return lam, float(v @ (b @ v) + dt / 2 * (v @ (k @ v))), v

    lo, flo, hi = 0.0, 0.0, 2.0 / math.sqrt(top_eig(k)[0])
    fhi, ghi, vhi = ev(hi)
    while fhi <= 1.0:  # only with implicit dashpots can the limit exceed 2 / w_max
        lo, flo, hi = hi, fhi, 2 * hi
        fhi, ghi, vhi = ev(hi)
    for _ in range(100):
        if hi - lo <= rtol * hi:
            break
        newton = hi - (fhi - 1.0) / ghi if ghi > 0 else -1.0
        chord = lo + (1.0 - flo) * (hi - lo) / (fhi - flo)
        for x in (newton, chord, 0.5 * (lo + hi)):
            if lo < x < hi and hi - lo > rtol * hi:
                fx, gx, vx = ev(x)
                if fx <= 1.0:
                    lo, flo = x, fx
                else:
                    hi, fhi, ghi, vhi = x, fx, gx, vx
    log.debug("limit %.6g s (bracket %.3g)", lo, (hi - lo) / hi)
    return lo, vhi


def mode_shares(sys_: System, vec: np.ndarray) -> tuple[pd.Series, float]:
    """Each atom's share of a unit mode (sum of its dof's squared components, normalised coordinates), largest
    first, and the mode's spin share (rotational dof)."""
    w = vec * vec
    share = pd.Series(w).groupby(sys_.atom).sum().sort_values(ascending=False)
    return share, float(w.reshape(-1, 6)[:, 3:].sum())


# ----------------------------------------------------------------------------------------------- geometry


def closest_on_triangle(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest point of triangle (a, b, c) to each point p (N, 3) (Ericson, Real-Time Collision Detection 5.1.5:
    vertex, edge or face region by the barycentric signs)."""
    ab, ac = b - a, c - a
    d1, d2 = (p - a) @ ab, (p - a) @ ac
    d3, d4 = (p - b) @ ab, (p - b) @ ac
    d5, d6 = (p - c) @ ab, (p - c) @ ac
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc
        q = a + (vb / den)[:, None] * ab + (vc / den)[:, None] * ac
        e = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        regions = [(va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), (vb <= 0) & (d2 >= 0) & (d6 <= 0),
                   (d6 >= 0) & (d5 <= d6), (vc <= 0) & (d1 >= 0) & (d3 <= 0), (d3 >= 0) & (d4 <= d3),
                   (d1 <= 0) & (d2 <= 0)]
        points = [b + e[:, None] * (c - b), a + (d2 / (d2 - d6))[:, None] * ac, np.broadcast_to(c, p.shape),
                  a + (d1 / (d1 - d3))[:, None] * ab, np.broadcast_to(b, p.shape), np.broadcast_to(a, p.shape)]
    for mask, pt in zip(regions, points):  # the later regions win (vertices over edges over the face)
        q = np.where(mask[:, None], pt, q)
    return q


def facet_contacts(x: np.ndarray, r: np.ndarray, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(atom, unit normal centre -> closest point) of every triangle (T, 3, 3) within r of a centre."""
    atoms, normals = [], []
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    rmax = float(r.max()) if len(r) else 0.0
    for t in range(len(tri)):
        near = np.flatnonzero(np.all((x > lo[t] - rmax) & (x < hi[t] + rmax), axis=1))
        if not len(near):
            continue
        d = closest_on_triangle(x[near], *tri[t]) - x[near]
        dist = np.linalg.norm(d, axis=1)
        hit = (dist < r[near]) & (dist > 0)
        atoms.append(near[hit])
        normals.append(d[hit] / dist[hit][:, None])
    if not atoms:
        return np.empty(0, int), np.empty((0, 3))
    return np.concatenate(atoms), np.concatenate(normals)


def plane_contacts(x: np.ndarray, r: np.ndarray, planes: list[tuple[int, float]]) -> tuple[np.ndarray, np.ndarray]:
    """(atom, unit normal towards the plane) of every box wall (axis, position) within r of a centre."""
    atoms, normals = [], []
    for axis, pos in planes:
        gap = pos - x[:, axis]
        hit = np.flatnonzero(np.abs(gap) < r)
        n = np.zeros((len(hit), 3))
        n[:, axis] = np.sign(gap[hit])
        atoms.append(hit)
        normals.append(n)
    return (np.concatenate(atoms), np.concatenate(normals)) if atoms else (np.empty(0, int), np.empty((0, 3)))


# ----------------------------------------------------------------------------------------------- the deck


def deck_settings(cut_in: str) -> dict[str, Any]:
    """What the linearisation needs from a rendered cut.in: dt, blade speed, nsteps, the clamp planes (x <= lo or
    x >= hi is clamped), the contact tables kn, kt, gamman, gammat as (ball-ball, ball-steel), the box walls
    (axis, position) and the calib_bond create options."""
    def one(pattern: str) -> re.Match:
        m = re.search(pattern, cut_in, re.M)
        if m is None:
            raise SystemExit(f"cut.in has no line matching {pattern!r}: the deck's layout changed")
        return m

    tables = {}
    for key in ("kn", "kt", "gamman", "gammat"):
        vals = one(rf"^fix \w+ all property/global {key} peratomtypepair 2 (.+)$").group(1).split()
        tables[key] = (float(vals[0]), float(vals[1]))
    words = one(r"^calib_bond create (\S+) (.*)$").group(2).split()
    bond = {words[k]: float(words[k + 1]) for k in range(0, len(words) - 1, 2)}
    planes = [("xyz".index(a), float(v)) for a, v in re.findall(r"primitive type 2 ([xyz])plane (\S+)", cut_in)]
    return {"dt": float(one(r"^timestep (\S+)").group(1)),
            "speed": -float(one(r"^fix \w+ all move/mesh mesh blade linear 0 0 (\S+)").group(1)),
            "nsteps": int(one(r"^calib_run (\d+)").group(1)),
            "clamp": (float(one(r"^region cl1 block INF (\S+)").group(1)),
                      float(one(r"^region cl2 block (\S+) INF").group(1))),
            **tables, "planes": planes, "bond": bond}


def snapshot_deck(cut_in: str, every: int) -> str:
    """cut.in with the atom dump (id type x y z radius mass) and the bond dump every `every` steps, before
    calib_run."""
    extra = (f"dump snap all custom {every} snap_*.dump id type x y z radius mass\n"
             f"dump_modify snap sort id\n"
             f"calib_bond dump bonds_snap.csv every {every}\n")
    head, sep, tail = cut_in.partition("\ncalib_run ")
    if not sep:
        raise SystemExit("cut.in has no calib_run line")
    return head + "\n" + extra + "calib_run " + tail


def dump_every(nsteps: int, first_contact: int, snapshots: int) -> int:
    """Dump interval: three dumps per wanted snapshot between the first contact and the full stroke (the run may
    stop earlier, once severed)."""
    return max(1, (nsteps - first_contact) // (3 * snapshots))


def pick(steps: list[int], first_contact: int, snapshots: int) -> list[int]:
    """`snapshots` evenly spread steps among those at or after the first contact."""
    after = sorted(s for s in steps if s >= first_contact and s > 0)
    if not after:
        return []
    idx = np.unique(np.round(np.linspace(0, len(after) - 1, min(snapshots, len(after)))).astype(int))
    return [after[k] for k in idx]


def read_data_atoms(text: str) -> pd.DataFrame:
    """straw.data's atoms (id type diameter density x y z) as a frame indexed by id."""
    body = text.split("Atoms", 1)[1].strip().splitlines()
    a = np.array([[float(v) for v in line.split()[:7]] for line in body if line.strip()])
    return pd.DataFrame(a[:, 2:], index=a[:, 0].astype(int), columns=["diameter", "density", "x", "y", "z"])


def read_dump(path: Path) -> tuple[int, pd.DataFrame]:
    """(step, atoms) of one LIGGGHTS dump custom file with columns id type x y z radius mass."""
    lines = path.read_text().splitlines()
    step = int(lines[lines.index("ITEM: TIMESTEP") + 1])
    k = next(i for i, line in enumerate(lines) if line.startswith("ITEM: ATOMS"))
    cols = lines[k].split()[2:]
    data = np.array([[float(v) for v in line.split()] for line in lines[k + 1:] if line.strip()]).reshape(-1, len(cols))
    df = pd.DataFrame(data, columns=cols)
    df["id"] = df["id"].astype(int)
    return step, df.sort_values("id").reset_index(drop=True)


def mesh_triangles(path: Path) -> np.ndarray:
    """An STL in metres as triangles (T, 3, 3) in metres."""
    mesh = geometry.load_stl(path, units="m")  # returns mm
    return mesh.points[geometry._triangles(mesh)] * 1e-3


# ----------------------------------------------------------------------------------------------- springs of a snapshot


def ball_contacts(x: np.ndarray, r: np.ndarray, mass: np.ndarray, deck: Mapping[str, Any]) -> Springs:
    """Overlapping pairs |x_i - x_j| < r_i + r_j, offsets r_i and -r_j, the deck's ball-ball kn, kt and
    gamma x m_i m_j / (m_i + m_j)."""
    pairs = cKDTree(x).query_pairs(2 * float(r.max()), output_type="ndarray") if len(x) > 1 else np.empty((0, 2))
    i, j = pairs[:, 0].astype(int), pairs[:, 1].astype(int)
    d = x[j] - x[i]
    dist = np.linalg.norm(d, axis=1)
    on = dist < r[i] + r[j]
    i, j, d, dist = i[on], j[on], d[on], dist[on]
    meff = mass[i] * mass[j] / (mass[i] + mass[j])
    one = np.ones(len(i))
    return Springs(i, j, d / dist[:, None], r[i], -r[j], deck["kn"][0] * one, deck["kt"][0] * one,
                   deck["gamman"][0] * meff, deck["gammat"][0] * meff, np.zeros(len(i), bool))


def wall_springs(atoms: np.ndarray, normals: np.ndarray, r: np.ndarray, mass: np.ndarray,
                 deck: Mapping[str, Any]) -> Springs:
    """One spring per facet (or box wall) contact to a fixed wall, offset r along n, the deck's ball-steel kn, kt
    and gamma x m_i."""
    one = np.ones(len(atoms))
    return Springs(atoms, -one.astype(int), normals, r[atoms], 0 * one, deck["kn"][1] * one, deck["kt"][1] * one,
                   deck["gamman"][1] * mass[atoms], deck["gammat"][1] * mass[atoms], np.zeros(len(atoms), bool))


def bond_kmul(x0: np.ndarray, i: np.ndarray, j: np.ndarray, opts: Mapping[str, float]) -> np.ndarray:
    """The engine's per-bond stiffness multiplier from the positions at formation: shell_kmul where the midpoint
    is further than shell_r from the x axis, times 1 + (axial_kmul - 1) cos^2(angle to x)."""
    mid = 0.5 * (x0[i] + x0[j])
    d = x0[j] - x0[i]
    c2 = d[:, 0] ** 2 / np.sum(d * d, axis=1)
    shell = np.hypot(mid[:, 1], mid[:, 2]) > opts.get("shell_r", math.inf)
    return np.where(shell, opts.get("shell_kmul", 1.0), 1.0) * (1.0 + (opts.get("axial_kmul", 1.0) - 1.0) * c2)


def bond_springs(x: np.ndarray, r: np.ndarray, mass: np.ndarray, i: np.ndarray, j: np.ndarray,
                 kmul: np.ndarray, opts: Mapping[str, float]) -> tuple[Springs, Turns]:
    """Intact bonds as the engine forms them (bond_create, pass1_block): Rb = rmul min(r_i, r_j), A = pi Rb^2,
    springs kmul kn A, kmul ks A, dashpots 2 beta sqrt(m_eff k), offsets a_i = (d + dr)/2, a_j = -(d - dr)/2
    (dr = r_i - r_j); bending kn A Rb^2/4 and twist ks A Rb^2/2."""
    d = x[j] - x[i]
    dist = np.linalg.norm(d, axis=1)
    n, dr = d / dist[:, None], r[i] - r[j]
    rb = opts["rmul"] * np.minimum(r[i], r[j])
    area = math.pi * rb ** 2
    kna, ksa = kmul * opts["kn"] * area, kmul * opts["ks"] * area
    meff = mass[i] * mass[j] / (mass[i] + mass[j])
    cn = 2 * opts.get("betan", 0.0) * np.sqrt(meff * kna)
    cs = 2 * opts.get("betas", 0.0) * np.sqrt(meff * ksa)
    springs = Springs(i, j, n, 0.5 * (dist + dr), -0.5 * (dist - dr), kna, ksa, cn, cs, np.ones(len(i), bool))
    return springs, Turns(i, j, n, kna * rb ** 2 / 4, ksa * rb ** 2 / 2)


@dataclass(frozen=True)
class Snapshot:
    """One linearised snapshot: its System, the springs per free atom (facet, contact, bond), atom ids."""

    system: System
    counts: np.ndarray
    ids: np.ndarray
    n_contacts: int
    n_facet: int
    n_bonds: int


def spring_counts(n_atoms: int, facet: Springs, contact: Springs, bond: Springs) -> np.ndarray:
    """(facet springs, ball-ball contacts, bonds) of every atom (n_atoms, 3)."""
    out = np.zeros((n_atoms, 3), int)
    for col, s in enumerate((facet, contact, bond)):
        for side in (s.i, s.j):
            np.add.at(out[:, col], side[side >= 0], 1)
    return out


def linearise(atoms: pd.DataFrame, bonds: pd.DataFrame, x0: pd.DataFrame, tri: np.ndarray,
              deck: Mapping[str, Any], spin: float) -> Snapshot:
    """The System of one snapshot: atoms (id x y z radius mass), its intact bonds (id1 id2), the initial positions
    (by id: clamps, bond multipliers), the meshes' triangles at the snapshot's position."""
    x, r, m = atoms[["x", "y", "z"]].to_numpy(), atoms["radius"].to_numpy(), atoms["mass"].to_numpy()
    ids = atoms["id"].to_numpy()
    where = pd.Series(np.arange(len(ids)), index=ids)
    start = x0.loc[ids, ["x", "y", "z"]].to_numpy()
    free = (start[:, 0] > deck["clamp"][0]) & (start[:, 0] < deck["clamp"][1])
    fa, fn = facet_contacts(x, r, tri)
    pa, pn = plane_contacts(x, r, deck["planes"])
    facet = wall_springs(np.concatenate([fa, pa]), np.concatenate([fn, pn]), r, m, deck)
    contact = ball_contacts(x, r, m, deck)
    bi, bj = where.loc[bonds["id1"]].to_numpy(), where.loc[bonds["id2"]].to_numpy()
    kmul = bond_kmul(x0[["x", "y", "z"]].to_numpy(), x0.index.get_indexer(bonds["id1"]),
                     x0.index.get_indexer(bonds["id2"]), deck["bond"])
    bond, turns = bond_springs(x, r, m, bi, bj, kmul, deck["bond"])
    system = assemble(m, r, free, Springs.concat([facet, contact, bond]), turns, spin)
    counts = spring_counts(len(ids), facet, contact, bond)
    return Snapshot(system, counts, ids, len(contact.i), len(facet.i), len(bond.i))


def rule_at_counts(p: Mapping[str, Any], counts: tuple[int, int, int]) -> float:
    """calib's rule for a particle with these (facet springs, contacts, bonds): the smallest stable_dt of its
    three blocks (physics.particle_modes; a block without springs has no limit)."""
    return min((physics.stable_dt(k, c) for k, c in physics.particle_modes(p, counts).values() if k.max() > 0),
               default=math.inf)


def snapshot_rows(snap: Snapshot, p: Mapping[str, Any], rules: Mapping[str, float], top: int = 3) -> list[dict]:
    """Per scheme: the whole-straw limit, the undamped 2/w_max, calib's rule and the rule at the snapshot's own
    spring counts, and the atoms carrying the limiting mode."""
    sysm = snap.system
    free_atoms = np.unique(sysm.atom)
    undamped = undamped_limit(sysm)
    rows = []
    for scheme, values in SCHEMES.items():
        q = simulate.stiffest_bond_params({**p, **values})
        tuples = {tuple(int(v) for v in c) for c in snap.counts[free_atoms]}
        own, worst = min((rule_at_counts(q, t), t) for t in tuples)  # type: ignore[arg-type]
        dt, vec = stable_limit(sysm, scheme)
        share, spin_share = mode_shares(sysm, vec)
        n90 = int(np.searchsorted(share.cumsum().to_numpy(), 0.9) + 1)
        lead = [f"{snap.ids[a]}:{100 * s:.0f}%({'/'.join(str(v) for v in snap.counts[a])})"
                for a, s in share.head(top).items()]
        rows.append({"scheme": scheme, "particles": len(free_atoms), "contacts": snap.n_contacts,
                     "facet_springs": snap.n_facet, "bonds": snap.n_bonds, "limit_ns": 1e9 * dt,
                     "undamped_ns": 1e9 * undamped, "rule_ns": 1e9 * rules[scheme],
                     "rule_over_limit": rules[scheme] / dt, "rule_own_counts_ns": 1e9 * own,
                     "rule_own_counts": "/".join(str(v) for v in worst),
                     "mode_spin_share": spin_share, "mode_particles_90pct": n90, "mode_top": " ".join(lead)})
    return rows


# ----------------------------------------------------------------------------------------------- I/O and the engine


def run_with_dumps(files: Mapping[str, str], every: int, folder: Path, timeout_s: float) -> float | None:
    """Write the job's files with the snapshot dumps into folder and run calib's engine there (as calib.run does:
    `calib-lmp -in cut.in`, cwd the folder); returns the wall time (None: a finished run of this deck reused)."""
    from calib.errors import EngineError
    from calib.model import engine
    from calib.run.local import run_engine

    deck = snapshot_deck(files["cut.in"], every)
    done = folder / "log.txt"
    if (folder / "cut.in").exists() and (folder / "cut.in").read_text() == deck and done.exists() \
            and re.search(r"^CALIB_RUN steps", done.read_text(errors="replace"), re.M):
        log.info("reusing the finished run in %s", folder)
        return None
    for old in [*folder.glob("snap_*.dump"), folder / "bonds_snap.csv"]:
        old.unlink(missing_ok=True)
    for name, text in files.items():
        (folder / name).write_text(deck if name == "cut.in" else text)
    res = run_engine((str(engine.calib_lmp()), "-in", "cut.in"), folder, folder / "log.txt", timeout_s)
    if res.returncode != 0 or res.timed_out:
        tail = (folder / "log.txt").read_text(errors="replace")[-2000:]
        raise EngineError(f"engine failed (code {res.returncode}, timed out {res.timed_out}):\n{tail}")
    return res.wall_s


def first_contact_step(files: Mapping[str, str], folder: Path, deck: Mapping[str, Any]) -> tuple[int, float]:
    """The step and blade travel (mm) at which the blade first touches a particle of the initial packing."""
    x0 = read_data_atoms(files["straw.data"])
    tri = mesh_triangles(folder / "blade.stl")
    travel = geometry.first_contact_travel(tri * 1e3, x0[["x", "y", "z"]].to_numpy() * 1e3,
                                           x0["diameter"].to_numpy() * 1e3 / 2)
    return int(math.ceil(travel * 1e-3 / (deck["speed"] * deck["dt"]))), float(travel)


def measure(s: Any, snapshots: int, folder: Path) -> dict[str, Any]:
    """Run the spec's cut with dumps and linearise `snapshots` of them: the table rows and the run's facts."""
    p = dict(s.params)
    job = simulate.build_job(s, stage="bench-linearised-cut")
    deck = deck_settings(job.files["cut.in"])
    for name in ("blade.stl", "supports.stl"):
        (folder / name).write_text(job.files[name])
    s0, travel0 = first_contact_step(job.files, folder, deck)
    every = dump_every(deck["nsteps"], s0, snapshots)
    wall = run_with_dumps(job.files, every, folder, float(p["timeout_s"]))
    dumps = {read_dump(f)[0]: f for f in folder.glob("snap_*.dump")}
    bonds = pd.read_csv(folder / "bonds_snap.csv")
    steps = pick([st for st in dumps if st in set(bonds["step"])], s0, snapshots)
    log.info("engine %s s; dumps every %d steps, first contact at step %d; snapshots %s", wall, every, s0, steps)
    x0 = read_data_atoms(job.files["straw.data"])
    blade, supports = mesh_triangles(folder / "blade.stl"), mesh_triangles(folder / "supports.stl")
    rules = {k: physics.stiffest_mode(simulate.stiffest_bond_params({**p, **v}))["dt_limit_s"]
             for k, v in SCHEMES.items()}
    rows = []
    for k, st in enumerate(steps):
        shift = np.array([0.0, 0.0, -deck["speed"] * st * deck["dt"]])
        atoms = read_dump(dumps[st])[1]
        snap = linearise(atoms, bonds[bonds["step"] == st], x0, np.concatenate([blade + shift, supports]), deck,
                         float(p["spin_inertia_mul"]))
        travel = 1e3 * deck["speed"] * st * deck["dt"]
        for row in snapshot_rows(snap, p, rules):
            rows.append({"snapshot": k + 1, "step": st, "travel_mm": travel, "past_contact_mm": travel - travel0,
                         **row})
            log.info("snapshot %d %s: limit %.4g ns", k + 1, row["scheme"], row["limit_ns"])
    return {"rows": rows, "dt_s": deck["dt"], "nsteps": deck["nsteps"], "dump_every": every,
            "first_contact_step": s0, "first_contact_travel_mm": travel0, "engine_wall_s": wall,
            "rule_s": rules, "snapshot_steps": steps}


def print_table(rows: list[dict], dt_s: float) -> None:
    print(f"deck dt {1e9 * dt_s:.4g} ns")
    print(f"{'#':>2} {'travel mm':>9} {'past mm':>7} {'scheme':<17} {'part.':>5} {'cont.':>5} {'facet':>5} "
          f"{'bonds':>5} {'limit ns':>9} {'2/w ns':>8} {'rule ns':>8} {'rule/lim':>8} {'own ns':>7} {'own at':>8} "
          f"{'spin':>5} {'n90':>4}  top particles id:share(facet/contacts/bonds)")
    for r in rows:
        print(f"{r['snapshot']:>2} {r['travel_mm']:>9.3f} {r['past_contact_mm']:>7.3f} {r['scheme']:<17} "
              f"{r['particles']:>5} {r['contacts']:>5} {r['facet_springs']:>5} {r['bonds']:>5} "
              f"{r['limit_ns']:>9.4g} {r['undamped_ns']:>8.4g} {r['rule_ns']:>8.4g} {r['rule_over_limit']:>8.3f} "
              f"{r['rule_own_counts_ns']:>7.4g} {r['rule_own_counts']:>8} {r['mode_spin_share']:>5.2f} "
              f"{r['mode_particles_90pct']:>4}  "
              f"{r['mode_top']}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spec", default="campaigns/tiny.toml")
    ap.add_argument("--set", dest="sets", action="append", default=None, metavar="KEY=VALUE")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--diameter", type=float, default=None, help="straw diameter (mm; default the spec's)")
    ap.add_argument("--snapshots", type=int, default=5)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--keep", type=Path, default=None, metavar="DIR",
                    help="run the engine in DIR and keep it there; a finished run of the same deck in DIR is reused")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    s = load_with_overrides(Path(args.spec), args.sets)
    s = s.with_values({"seed": args.seed, **({"diameter_mm": args.diameter} if args.diameter else {})})
    if s.params["pb_dashpot"] == "exact":
        ap.error("pb_dashpot = exact is not benched (its c_eff depends on dt): use explicit or implicit")
    if args.snapshots < 1:
        ap.error("--snapshots must be at least 1")
    if args.keep:
        args.keep.mkdir(parents=True, exist_ok=True)
        res = measure(s, args.snapshots, args.keep)
    else:
        with tempfile.TemporaryDirectory(prefix="linearised-cut-") as tmp:
            res = measure(s, args.snapshots, Path(tmp))
    print_table(res["rows"], res["dt_s"])
    if args.out:
        write_csv_atomic(pd.DataFrame(res["rows"]), args.out / "linearised_cut.csv")
        write_json(args.out / "linearised_cut.json", {"spec": args.spec, "sets": args.sets or [], "seed": args.seed,
                                                      "diameter_mm": float(s.params["diameter_mm"]),
                                                      "spin_inertia_mul": float(s.params["spin_inertia_mul"]),
                                                      **res})
    return 0


if __name__ == "__main__":
    from calib.cli import script_main

    sys.exit(script_main(main))
