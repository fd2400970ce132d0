"""Pure physics of the model: masses, bond geometry, damping conversion and the timestep rule.

Parallel bond (Potyondy & Cundall 2004; PFC 5): bond radius Rb = pb_rmul * min(R1, R2), area A = pi Rb^2,
I = pi Rb^4 / 4, J = 2 I; the bond's normal spring is pb_kn * A (N/m), its shear spring pb_ks * A.
Breaking loads of an isolated bond: tension F = pb_ten * A; shear F = pb_coh * A; pure bending M = pb_ten * I / Rb.
Damping: a critical ratio beta gives the dashpot c = 2 beta sqrt(m_eff k); LIGGGHTS' gamman/gammat are per
effective mass, gamma = c / m_eff = 2 beta sqrt(k / m_eff).
Timestep: LIGGGHTS does not check it for linear springs. calib takes dt = safety * min sqrt(m_eff / k) over every
spring (contacts and bonds, translational and rotational) and refuses a dt above STABLE_FRACTION of that time:
a bonded packing went unstable at about 0.43 sqrt(m/k) (engine-facts), so 0.4 is the stated limit and 0.15 the
default safety factor (also below the damped single-spring limit (2/w)(sqrt(1+b^2) - b) = 0.83/w for beta = 1).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping

from .errors import SpecError

STABLE_FRACTION = 0.4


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


def springs(p: Mapping[str, float]) -> list[tuple[str, float, float]]:
    """(name, stiffness, effective mass or inertia) of every spring, for the smallest particle."""
    d_min = p["particle_diameter_mm"] * 1e-3 * (1.0 - p["size_spread"])
    r = d_min / 2.0
    m = particle_mass(d_min, p["density"])
    g = BondGeometry.of(r, r, p["pb_rmul"])
    i_rot = 0.4 * m * r * r  # moment of inertia of a sphere
    return [
        ("ball_ball_kn", p["ball_ball_kn"], m / 2), ("ball_ball_ks", p["ball_ball_ks"], m / 2),
        ("ball_facet_kn", p["ball_facet_kn"], m), ("ball_facet_ks", p["ball_facet_ks"], m),
        ("bond_kn", p["pb_kn"] * g.area, m / 2), ("bond_ks", p["pb_ks"] * g.area, m / 2),
        ("bond_bending", p["pb_kn"] * g.inertia, i_rot / 2), ("bond_twist", p["pb_ks"] * g.polar, i_rot / 2),
    ]


def critical_time(p: Mapping[str, float]) -> tuple[float, str]:
    """min over springs of sqrt(m_eff / k), and the name of the stiffest spring."""
    return min((math.sqrt(m / k), name) for name, k, m in springs(p))


def timestep(p: Mapping[str, float]) -> dict[str, float | str]:
    """Choose (or check) the timestep; raises SpecError naming the spring when a user dt is unstable."""
    t_c, name = critical_time(p)
    limit = STABLE_FRACTION * t_c
    if p["dt_s"] > 0:
        if p["dt_s"] > limit:
            raise SpecError(f"[run].dt_s = {p['dt_s']:.3g} s is above the stable limit {limit:.3g} s "
                            f"({STABLE_FRACTION} sqrt(m/k) of the stiffest spring, {name}): lower dt_s or set 0 "
                            f"for automatic")
        dt = p["dt_s"]
    else:
        dt = p["dt_safety"] * t_c
        if dt > limit:
            raise SpecError(f"[run].dt_safety = {p['dt_safety']} gives dt above the stable limit: use <= "
                            f"{STABLE_FRACTION}")
    return {"dt_s": dt, "critical_time_s": t_c, "stiffest_spring": name, "dt_limit_s": limit}
