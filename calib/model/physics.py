"""Pure physics of the model: masses, bond geometry, damping conversion and the timestep rule.

Parallel bond (Potyondy & Cundall 2004; PFC 5): bond radius Rb = pb_rmul * min(R1, R2), area A = pi Rb^2,
I = pi Rb^4 / 4, J = 2 I; the bond's normal spring is pb_kn * A (N/m), its shear spring pb_ks * A.
Breaking loads of an isolated bond: tension F = pb_ten * A; shear F = pb_coh * A; pure bending M = pb_ten * I / Rb.
Damping: a critical ratio beta gives the dashpot c = 2 beta sqrt(m_eff k); LIGGGHTS' gamman/gammat are per
effective mass, gamma = c / m_eff = 2 beta sqrt(k / m_eff).
Timestep (LIGGGHTS does not check it; docs/physics.md): nve/sphere is velocity Verlet and every dashpot sees the
half-step velocity, so M x'' = -K x - C x' is stepped as v+ = v- - dt M^-1 (K x + C v-), x+ = x + dt v+, which stays
bounded while M - dt C / 2 - dt^2 K / 4 >= 0 (`stable_dt`; one mode: dt <= (2/w)(sqrt(1 + z^2) - z)). A shear
spring at a sphere's surface also spins it: 1/m_mode = 1/m1 + R1^2/I1 + 1/m2 + R2^2/I2 (`shear_mode_mass`). The
limit is the smallest `stable_dt` of the smallest particle carrying the springs of PARTICLES (`particle_modes`);
the automatic dt is dt_safety times it. Exact bond dashpots (pb_dashpot = "exact") are the explicit dashpot
c_eff = (m_b/dt)(1 - a), a = exp(-c dt/m_b) (`exact_dashpot`), m_b the bond's share of its pair's relative mass (the
atoms' masses split over their n bonds): it relaxes an isolated pair's relative velocity by a per step, so one mode
is bounded while w^2 dt^2 <= 2 (1 + a) (`exact_limit`, >= sqrt(2)/w), and summed over the bonds dt C_eff <= M for any
damping ratio, so the bond dashpots alone never push the limit below sqrt(2)/w_max. Implicit bond shear dashpots
(pb_dashpot = "implicit"): each atom's update takes its own part D of them at the new velocity,
u+ = u - dt (M + dt D)^-1 (K x+ + C u), bounded while M + dt D - dt C/2 - dt^2 K/4 >= 0; their worst case in C
(neighbours moving opposite) is 2 D, so they drop out of the rule. Jacobi sweeps over the neighbours' part
(implicit_sweeps = J) take the update towards (M + dt C)^-1, which adds no inertia to a rigid motion; on the
opposite motion a sweep's operator has the eigenvalue -r, r = dt D/(M + dt D), and the update's inertia
M (1 + r)/((1 - r)(1 - (-r)^(J+1))) stays >= M + dt D, so the rule of J = 0 bounds it from below. Rotational
inertia scaling (spin_inertia_mul = S; the engine divides every torque by S): every sphere turns as if
I = S 2/5 m r^2, which slows the shear + spin modes; the rule uses S I wherever I enters.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Mapping

import numpy as np

from ..errors import SpecError

# The particles with the most springs in snapshots of the shipped models' cuts (docs/physics.md): (facet springs,
# ball-ball contacts, bonds). On the blade's edge LIGGGHTS counts the contact once per face: two facet springs.
PARTICLES = {"edge particle": (2, 4, 7), "bulk particle": (0, 9, 12)}
ISOTROPIC = 2.0 / 3.0  # mean of sin^2 between a random contact normal and a fixed axis


def particle_mass(diameter_m: float, density: float) -> float:
    return density * math.pi / 6.0 * diameter_m ** 3


@dataclass(frozen=True)
class BondGeometry:
    rb: float
    area: float
    inertia: float
    polar: float

    @classmethod
    def of(cls, r1: float, r2: float, rmul: float) -> "BondGeometry":
        rb = rmul * min(r1, r2)
        inertia = math.pi * rb ** 4 / 4.0
        return cls(rb, math.pi * rb ** 2, inertia, 2.0 * inertia)


def breaking_loads(r1: float, r2: float, p: Mapping[str, float]) -> dict[str, float]:
    """Analytic breaking loads of one bond: tension force, shear force, bending moment, twisting moment."""
    g = BondGeometry.of(r1, r2, p["pb_rmul"])
    return {"tension_N": p["pb_ten"] * g.area, "shear_N": p["pb_coh"] * g.area,
            "bending_Nm": p["pb_ten"] * g.inertia / g.rb, "twist_Nm": p["pb_coh"] * g.polar / g.rb}


def gamma_per_mass(beta: float, k: float, m_eff: float) -> float:
    return 2.0 * beta * math.sqrt(k / m_eff)


def contact_gammas(p: Mapping[str, Any], m: float) -> dict[str, float]:
    """The contact dashpots per unit mass the deck gives LIGGGHTS (gamman/gammat), for particles of mass m: the
    critical-damping ratios beta_n, beta_s on the pair's reduced mass (m/2 ball-ball, m ball-facet), the shear
    dashpots scaled by facet_shear_damping (ball-facet) and contact_shear_damping (ball-ball)."""
    return {
        "gn_bb": gamma_per_mass(p["beta_n"], p["ball_ball_kn"], m / 2),
        "gs_bb": p.get("contact_shear_damping", 1.0) * gamma_per_mass(p["beta_s"], p["ball_ball_ks"], m / 2),
        "gn_bf": gamma_per_mass(p["beta_n"], p["ball_facet_kn"], m),
        "gs_bf": p["facet_shear_damping"] * gamma_per_mass(p["beta_s"], p["ball_facet_ks"], m),
    }


def bond_beta_s(p: Mapping[str, Any]) -> float:
    """The bonds' shear damping ratio: beta_s scaled by bond_shear_damping."""
    return float(p["beta_s"]) * float(p.get("bond_shear_damping", 1.0))


def shear_mode_mass(m1: float, r1: float, m2: float = math.inf, r2: float = 0.0, spin: float = 1.0) -> float:
    """Mass of a shear spring's mode between two free solid spheres (m2 = inf: a fixed facet):
    1/m_mode = 1/m1 + r1^2/I1 + 1/m2 + r2^2/I2 with I = spin 2/5 m r^2 (spin 1: m/3.5 on a facet, m/7 for equal
    spheres)."""
    inv = 1.0 / m1 + r1 * r1 / (0.4 * spin * m1 * r1 * r1)
    if math.isfinite(m2):
        inv += 1.0 / m2 + r2 * r2 / (0.4 * spin * m2 * r2 * r2)
    return 1.0 / inv


def damped_limit(omega: float, zeta: float) -> float:
    """Stability limit of one damped mode under velocity Verlet with half-step damping:
    dt = (2/w)(sqrt(1 + z^2) - z), the root of w^2 dt^2 / 4 + z w dt = 1."""
    return 2.0 / omega * (math.sqrt(1.0 + zeta * zeta) - zeta)


def exact_limit(omega: float, zeta: float) -> float:
    """Stability limit of one mode whose dashpot is integrated exactly (velocity x a = exp(-2 z w dt) per step):
    the root of w^2 dt^2 = 2 (1 + a); between sqrt(2)/w (z -> inf) and 2/w (z = 0)."""
    lo, hi = 0.0, 2.0 / omega
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        ok = (omega * mid) ** 2 <= 2.0 * (1.0 + math.exp(-2.0 * zeta * omega * mid))
        lo, hi = (mid, hi) if ok else (lo, mid)
    return lo


def exact_dashpot(c: float, m_rel: float, dt: float) -> float:
    """The explicit dashpot with the same one-step effect as an exactly integrated one c on the relative mass m_rel:
    c_eff = (m_rel/dt)(1 - exp(-c dt / m_rel)) (-> c as dt -> 0, <= m_rel/dt for any c)."""
    x = c * dt / m_rel
    return c if x < 1e-12 else -m_rel / dt * math.expm1(-x)


DampingMatrix = np.ndarray | Callable[[float], np.ndarray]


def stable_dt(k: np.ndarray, c: DampingMatrix) -> float:
    """Largest dt with dt c/2 + dt^2 k/4 <= 1 as quadratic forms (k, c: mass-normalised stiffness and damping; c may
    depend on dt: exact dashpots), i.e. M - dt C/2 - dt^2 K/4 >= 0; found by bisection below the undamped limit
    2 / w_max (dt c(dt) grows with dt, so the condition holds below one dt and fails above it)."""
    k = np.atleast_2d(k)
    c_of = c if callable(c) else (lambda dt, c=np.atleast_2d(c): c)
    lo, hi = 0.0, 2.0 / math.sqrt(np.linalg.eigvalsh(k).max())
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        cm = np.atleast_2d(c_of(mid))
        lo, hi = (mid, hi) if np.linalg.eigvalsh(mid * cm / 2 + mid * mid * k / 4).max() <= 1.0 else (lo, mid)
    return lo


@dataclass(frozen=True)
class Spring:
    """One contact or bond of the smallest particle: normal/shear stiffness (N/m) and dashpots (N s/m)."""

    kn: float
    ks: float
    cn: float
    cs: float

    def part(self, stiff: bool) -> tuple[float, float]:
        """(normal, shear) stiffness, or dashpot when not stiff."""
        return (self.kn, self.ks) if stiff else (self.cn, self.cs)


def spin_of(p: Mapping[str, Any]) -> float:
    """The rotational inertia multiplier S of the run (1 = solid spheres)."""
    return float(p.get("spin_inertia_mul", 1.0))


def smallest_particle(p: Mapping[str, float]) -> tuple[float, float]:
    """Mass and radius of the smallest particle."""
    d_min = p["particle_diameter_mm"] * 1e-3 * (1.0 - p["size_spread"])
    return particle_mass(d_min, p["density"]), d_min / 2.0


def particle_springs(p: Mapping[str, Any], dt: float = 0.0,
                     n_bonds: int = 1) -> tuple[Spring, Spring, Spring, tuple[float, float]]:
    """Facet contact, ball-ball contact and bond of the smallest particle (mass m, partner of the same size), with
    the dashpots the deck gives them: gamma * m_eff, gamma per the mean particle's m_eff (simulate.deck_variables),
    and the bond's 2 beta sqrt(m_eff k) (exact bond dashpots: their `exact_dashpot` at dt on the bond's share of
    the relative masses, m/(2 n) normal and m/(7 n) shear, n_bonds = n on both atoms); plus the bond's bending and
    twisting springs (N m / rad)."""
    m, r = smallest_particle(p)
    gam = contact_gammas(p, particle_mass(p["particle_diameter_mm"] * 1e-3, p["density"]))
    bn, bs = p["beta_n"], bond_beta_s(p)
    kn_f, ks_f, kn_c, ks_c = p["ball_facet_kn"], p["ball_facet_ks"], p["ball_ball_kn"], p["ball_ball_ks"]
    facet = Spring(kn_f, ks_f, gam["gn_bf"] * m, gam["gs_bf"] * m)
    cs_c = 0.0 if p.get("contact_dashpot", "explicit") == "implicit" else gam["gs_bb"] * m / 2  # as the bonds'
    contact = Spring(kn_c, ks_c, gam["gn_bb"] * m / 2, cs_c)
    geo = BondGeometry.of(r, r, p["pb_rmul"])
    kn_b, ks_b = p["pb_kn"] * geo.area, p["pb_ks"] * geo.area
    cn_b, cs_b = 2 * bn * math.sqrt(m / 2 * kn_b), 2 * bs * math.sqrt(m / 2 * ks_b)
    if p.get("pb_dashpot", "explicit") == "implicit":
        cs_b = 0.0  # the atom's own part dt D offsets the worst case dt C/2 of the relative motion (module docstring)
    elif p.get("pb_dashpot", "explicit") == "exact":
        share = 1.0 / max(n_bonds, 1)
        m_shear = shear_mode_mass(m, r, m, r, spin_of(p))
        cn_b, cs_b = exact_dashpot(cn_b, share * m / 2, dt), exact_dashpot(cs_b, share * m_shear, dt)
    bond = Spring(kn_b, ks_b, cn_b, cs_b)
    return facet, contact, bond, (p["pb_kn"] * geo.inertia, p["pb_ks"] * geo.polar)


def _neighbours(springs: list[tuple[Spring, int]], stiff: bool) -> tuple[float, float]:
    """Translation and spin (x r^2) coefficients of n springs to neighbours that move opposite and spin alike
    (the contact point moves twice as far), normals random: sum 2 n ((kn + 2 ks)/3, 2/3 ks)."""
    parts = [(n, *s.part(stiff)) for s, n in springs]
    return sum(2 * n * (kn + 2 * ks) / 3 for n, kn, ks in parts), sum(2 * n * ISOTROPIC * ks for n, _, ks in parts)


def _blocks(p: Mapping[str, Any], counts: tuple[int, int, int], stiff: bool,
            dt: float = 0.0) -> dict[str, np.ndarray]:
    """Stiffness (or damping, at dt for exact bond dashpots) of the three blocks on (translation, spin), before mass
    normalisation."""
    nf, nc, nb = counts
    facet, contact, bond, (kbend, ktwist) = particle_springs(p, dt, nb)
    r = smallest_particle(p)[1]
    fn, fs = facet.part(stiff)
    tr, sp = _neighbours([(contact, nc), (bond, nb)], stiff)
    turn = 2 * nb * (2 * kbend + ktwist) / 3 if stiff else 0.0  # bond rotation springs are undamped
    return {"shear + spin": np.array([[nf * fs + tr, nf * fs * r], [nf * fs * r, r * r * (nf * fs + sp)]]),
            "normal": np.array([[nf * fn + tr, 0.0], [0.0, 0.0]]),
            "counter-spin": np.array([[0.0, 0.0], [0.0, nf * fs * r * r + turn]])}


def particle_modes(p: Mapping[str, Any], counts: tuple[int, int, int],
                   dt: float = 0.0) -> dict[str, tuple[np.ndarray, ...]]:
    """Mass-normalised (K, C) of the smallest particle with `counts` = (facet springs, ball-ball contacts, bonds),
    in three blocks: shear + spin (translation along the facet and the spin that moves its contact point the same
    way; a facet spring adds k [[1, r], [r, r^2]]), normal (translation across the facet) and counter-spin
    (neighbours spinning the other way: their shear springs cancel, bond bending and twist act, 2 n (2 kb + kt)/3).
    Exact bond dashpots enter C as their `exact_dashpot` at dt; the spin inertia is spin_inertia_mul 2/5 m r^2."""
    m, r = smallest_particle(p)
    scale = np.array([1 / math.sqrt(m), 1 / math.sqrt(0.4 * spin_of(p) * m * r * r)])
    norm = np.outer(scale, scale)
    k, c = _blocks(p, counts, True), _blocks(p, counts, False, dt)
    keep = {"shear + spin": slice(0, 2), "normal": slice(0, 1), "counter-spin": slice(1, 2)}
    return {name: ((k[name] * norm)[sl, sl], (c[name] * norm)[sl, sl]) for name, sl in keep.items()}


def stiffest_mode(p: Mapping[str, Any]) -> dict[str, Any]:
    """The mode of PARTICLES with the smallest stable_dt: its limit, undamped frequency and damping ratio along
    the direction that goes unstable (w^2 = u.K.u, z = u.C.u / 2w; with exact bond dashpots C at the limit)."""
    best: dict[str, Any] = {}
    exact = p.get("pb_dashpot", "explicit") == "exact"
    for particle, counts in PARTICLES.items():
        for mode, (k, c0) in particle_modes(p, counts).items():
            damping: DampingMatrix = c0
            if exact:
                def damping(h: float, mode: str = mode, counts: tuple[int, int, int] = counts) -> np.ndarray:
                    return particle_modes(p, counts, h)[mode][1]
            dt = stable_dt(k, damping)
            if best and dt >= best["dt_limit_s"]:
                continue
            c = particle_modes(p, counts, dt)[mode][1]
            u = np.linalg.eigh(dt * c / 2 + dt * dt * k / 4)[1][:, -1]
            w = math.sqrt(u @ k @ u)
            z = float(u @ c @ u) / (2 * w)
            best = {"dt_limit_s": dt, "mode_omega_rad_s": w, "mode_damping_ratio": z,
                    "name": f"{_spring_name(mode, counts[0])}: {particle} {mode}, {counts[0]} facet springs, "
                            f"{counts[1]} contacts, {counts[2]} bonds; damping ratio {z:.2f}"}
    return best


def _spring_name(mode: str, n_facet: int) -> str:
    """The spec key of the spring that dominates a mode block."""
    if mode == "counter-spin":
        return "ball_facet_ks" if n_facet else "bond bending"
    return ("ball_facet_" if n_facet else "ball_ball_") + ("ks" if mode == "shear + spin" else "kn")


def timestep(p: Mapping[str, float]) -> dict[str, float | str]:
    """Choose (dt = dt_safety x the stable limit) or check the timestep; raises SpecError naming the mode when a
    user dt is above the limit."""
    mode = stiffest_mode(p)
    limit, name = mode["dt_limit_s"], mode["name"]
    if p["dt_s"] > 0:
        if p["dt_s"] > limit:
            raise SpecError(f"[run].dt_s = {p['dt_s']:.3g} s is above the stable limit {limit:.3g} s of the "
                            f"stiffest mode ({name}): lower dt_s to at most {limit:.3g} or set 0 for automatic")
        dt = p["dt_s"]
    elif p["dt_safety"] > 1:
        raise SpecError(f"[run].dt_safety = {p['dt_safety']} gives dt above the stable limit {limit:.3g} s "
                        f"({name}): use dt_safety <= 1")
    else:
        dt = p["dt_safety"] * limit
    return {"dt_s": dt, "critical_time_s": 1.0 / mode["mode_omega_rad_s"], "stiffest_spring": name,
            "dt_limit_s": limit, "mode_omega_rad_s": mode["mode_omega_rad_s"],
            "mode_damping_ratio": mode["mode_damping_ratio"]}
