"""Locate a target response on a fitted response surface.

For two factors the target contour ``{x : ŷ(x) = target}`` is traced on an ``n_grid × n_grid`` grid with
contourpy (matplotlib's contour engine).  The chosen point (rule ``nearest_center``) solves

    minimise ||x||²  subject to  ŷ(x) = target,  x inside the coded bounds,

with ``scipy.optimize.minimize`` (SLSQP, exact gradients), started from the contour point nearest the centre:
the setting that meets the target while staying closest to the design centre, where the model is best supported.

The region (coded) is a named choice: the factorial cube ``|x_j| <= 1``, the rotatable sphere ``||x|| <= α`` or
the axial box ``|x_j| <= α`` (α the design's axial distance); by default the design's own region (the sphere for
a circumscribed CCD, the cube for a face-centred one).  A chosen point beyond the factorial range (any
``|x_j| > 1``) is warned about: there the surface rests on the axial runs alone.  The optimum carries its t-based
95 % confidence and prediction intervals (:func:`calib.stats.rsm.prediction_intervals`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence, cast

import numpy as np
import pandas as pd

from calib.design.ccd import REGIONS, design_alpha, design_region
from calib.design.factors import Factor, coded_to_actual
from calib.errors import SpecError, StatsError

RULES = ("nearest_center",)


def _bounds(model, bounds_coded) -> np.ndarray:
    k = model.k
    if np.isscalar(bounds_coded):
        a = float(cast(float, bounds_coded))  # a number: np.isscalar also admits str/bytes
        if not a > 0:
            raise SpecError(
                f"coded bounds must be > 0, got {bounds_coded}")  # type: ignore[str-bytes-safe]  # a number here
        return np.array([[-a, a]] * k)
    b = np.asarray(bounds_coded, dtype=float)
    if b.shape != (k, 2) or not np.all(b[:, 0] < b[:, 1]):
        raise SpecError(f"coded bounds must be a number or {k} (low, high) pairs with low < high, got {bounds_coded}")
    return b


@dataclass(frozen=True, eq=False)
class Region:
    """Coded region searched for the target: a box ``bounds`` (k, 2) and, for the sphere, ``||x|| <= radius``."""

    name: str                         # cube | sphere | axial | box (explicit bounds)
    bounds: np.ndarray
    radius: float | None = None

    @property
    def label(self) -> str:
        if self.name == "sphere":
            return f"rotatable sphere (radius {self.radius:.4g})"
        if self.name == "box":
            return "box " + " x ".join(f"[{lo:.4g}, {hi:.4g}]" for lo, hi in self.bounds)
        return REGIONS[self.name].split(" (")[0] + f" (|coded| <= {self.bounds[0, 1]:.4g})"

    def contains(self, X, tol: float = 1e-9) -> np.ndarray:
        """Whether each coded point (n, k) lies in the region (to ``tol``)."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        ok = np.all((X >= self.bounds[:, 0] - tol) & (X <= self.bounds[:, 1] + tol), axis=1)
        if self.radius is not None:
            ok &= np.sqrt((X ** 2).sum(axis=1)) <= self.radius * (1 + tol) + tol
        return ok

    def to_dict(self) -> dict:
        return {"name": self.name, "label": self.label, "bounds": self.bounds.tolist(),
                "radius": None if self.radius is None else float(self.radius)}


def resolve_region(model, name: str | Region | None = None, bounds_coded=None) -> Region:
    """The named region of ``model``'s design (``"cube"``, ``"sphere"``, ``"axial"``; None: the design's own,
    :func:`calib.design.ccd.design_region`), or the box ``bounds_coded`` (a number a for ±a, or (low, high) pairs);
    a Region is returned as it is."""
    if isinstance(name, Region):
        return name
    if name is not None and bounds_coded is not None:
        raise SpecError("give either a named region or coded bounds, not both")
    if bounds_coded is not None:
        return Region("box", _bounds(model, bounds_coded))
    name = design_region(model.X) if name is None else str(name).strip().lower()
    if name not in REGIONS:
        raise SpecError(f"optimisation region {name!r} is unknown; use --region "
                        + ", ".join(f"{k} ({v})" for k, v in REGIONS.items()))
    a = 1.0 if name == "cube" else design_alpha(model.X)
    return Region(name, np.array([[-a, a]] * model.k), a if name == "sphere" else None)


def _out_of_range(target: float, zmin: float, zmax: float, response: str, reg: Region | None = None) -> StatsError:
    where = f"the {reg.label}" if reg is not None else "the region"
    hint = "try --region axial or revisit the design" if reg is not None and reg.name != "axial" else \
        "revisit the design"
    return StatsError(f"target {target:g} for {response} is outside what the model predicts over {where} "
                      f"(min {zmin:.4g}, max {zmax:.4g}); {hint}")


@dataclass(frozen=True, eq=False)
class TargetContour:
    """The ``ŷ = target`` contour (coded) over a 2-factor grid, plus the grid for plotting."""

    target: float
    factor_cols: tuple[str, ...]
    lines: tuple[np.ndarray, ...]     # each (m, 2) coded points, inside the region
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray                     # z[i, j] = prediction at (x[j], y[i]), over the whole box
    bounds: np.ndarray
    zmin: float                       # predicted range over the region
    zmax: float
    region: Region | None = None

    @property
    def points(self) -> np.ndarray:
        return np.vstack(self.lines) if self.lines else np.empty((0, 2))

    def to_frame(self) -> pd.DataFrame:
        rows = [(i, *p) for i, line in enumerate(self.lines) for p in line]
        return pd.DataFrame(rows, columns=["segment", *self.factor_cols])


def _ring(reg: Region, n: int = 1441) -> np.ndarray:
    th = np.linspace(0.0, 2 * np.pi, n)
    return reg.radius * np.column_stack([np.cos(th), np.sin(th)])


def target_contour(model, target: float, bounds_coded=None, n_grid: int = 201,
                   region: str | Region | None = None) -> TargetContour:
    """Coded points where the prediction equals ``target`` over a region (see :func:`region`; default the design's
    own: the sphere of radius α for a circumscribed CCD).

    ``bounds_coded``: a box instead, a number ``a`` (±a) or ``[(lo, hi), (lo, hi)]``.  StatsError if the target lies
    outside the predicted range over the region.
    """
    import contourpy

    if model.k != 2:
        raise StatsError(f"target contour needs exactly 2 factors, the model has {model.k}; "
                         "use choose_point, which works for any number")
    if int(n_grid) != n_grid or n_grid < 3:
        raise SpecError(f"n_grid must be a whole number >= 3, got {n_grid}")
    target = float(target)
    reg = resolve_region(model, region, bounds_coded)
    b = reg.bounds
    x = np.linspace(b[0, 0], b[0, 1], int(n_grid))
    y = np.linspace(b[1, 0], b[1, 1], int(n_grid))
    XX, YY = np.meshgrid(x, y)
    G = np.column_stack([XX.ravel(), YY.ravel()])
    Z = model.predict(G).reshape(XX.shape)
    inside = reg.contains(G).reshape(XX.shape)
    zin = Z[inside]
    if reg.radius is not None:
        zin = np.r_[zin, model.predict(_ring(reg))]
    zmin, zmax = float(zin.min()), float(zin.max())
    if not zmin <= target <= zmax or zmin == zmax:
        raise _out_of_range(target, zmin, zmax, model.response, reg)
    zc = Z if inside.all() else np.ma.masked_array(Z, mask=~inside)
    gen = contourpy.contour_generator(x, y, zc, line_type=contourpy.LineType.Separate)
    lines = tuple(np.asarray(seg, dtype=float) for seg in gen.lines(target) if len(seg))
    return TargetContour(target, tuple(model.factor_cols), lines, x, y, Z, b, zmin, zmax, reg)


@dataclass(frozen=True, eq=False)
class Optimum:
    """Chosen setting: coded (by factor column), actual (if factors were given), prediction and distance, the
    region searched and the 95 % confidence (mean response) and prediction (one new run) intervals."""

    target: float
    rule: str
    coded: dict[str, float]
    predicted: float
    distance: float
    actual: dict[str, float] | None
    success: bool
    message: str
    contour: TargetContour | None = None
    model: Any = field(default=None, repr=False)
    warnings: tuple[str, ...] = ()
    region: Region | None = None
    ci95: tuple[float, float] | None = None
    pi95: tuple[float, float] | None = None

    @property
    def outside_factorial(self) -> bool:
        """Whether any coded value is beyond ±1 (the factorial range)."""
        return bool(np.any(np.abs(list(self.coded.values())) > 1 + 1e-9))

    def to_frame(self) -> pd.DataFrame:
        row = {**self.coded, **(self.actual or {}), "predicted": self.predicted, "target": self.target,
               "distance_coded": self.distance}
        for name, iv in (("ci95", self.ci95), ("pi95", self.pi95)):
            if iv is not None:
                row[f"{name}_lo"], row[f"{name}_hi"] = iv
        return pd.DataFrame([row])

    def to_dict(self) -> dict:
        return {"target": self.target, "rule": self.rule, "coded": dict(self.coded),
                "actual": None if self.actual is None else dict(self.actual), "predicted": self.predicted,
                "ci95": None if self.ci95 is None else list(self.ci95),
                "pi95": None if self.pi95 is None else list(self.pi95),
                "distance_coded": self.distance, "success": bool(self.success), "message": self.message,
                "region": None if self.region is None else self.region.to_dict(),
                "outside_factorial_range": self.outside_factorial, "warnings": list(self.warnings)}

    def plot(self, ax):
        """Filled response contours, design points, the region, the target contour line and the chosen point."""
        if self.contour is None:
            raise StatsError("optimum plot needs the 2-factor target contour; only 2-factor models can be drawn")
        c = self.contour
        cs = ax.contourf(c.x, c.y, c.z, levels=20, cmap="viridis")
        ax.figure.colorbar(cs, ax=ax, label=self.model.response if self.model is not None else "response")
        for line in c.lines:
            ax.plot(line[:, 0], line[:, 1], color="white", lw=2)
        if c.region is not None and c.region.radius is not None:
            ring = _ring(c.region, 361)
            ax.plot(ring[:, 0], ring[:, 1], color="white", lw=1, ls="--", label=c.region.label)
        if self.model is not None:
            ax.scatter(self.model.X[:, 0], self.model.X[:, 1], c="k", marker="o", s=25, label="design runs")
        p = list(self.coded.values())
        ax.plot(p[0], p[1], marker="*", color="red", ms=14, ls="none", label=f"chosen (target {self.target:g})")
        ax.set_xlabel(c.factor_cols[0])
        ax.set_ylabel(c.factor_cols[1])
        ax.legend(loc="best")
        return ax


def _start_general(model, target: float, reg: Region, n_grid: int) -> tuple[np.ndarray, float, float]:
    k = model.k
    m = max(5, int(round(min(n_grid, 40000 ** (1.0 / k)))))
    axes = [np.linspace(lo, hi, m) for lo, hi in reg.bounds]
    G = np.column_stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")])
    G = G[reg.contains(G)]
    z = model.predict(G)
    zmin, zmax = float(z.min()), float(z.max())
    if not zmin <= target <= zmax or zmin == zmax:
        raise _out_of_range(target, zmin, zmax, model.response, reg)
    tol = 0.02 * (zmax - zmin)
    near = G[np.abs(z - target) <= tol]
    if len(near) == 0:
        near = G[[int(np.argmin(np.abs(z - target)))]]
    return near[int(np.argmin((near ** 2).sum(axis=1)))], zmin, zmax


def _polish(model, target: float, x: np.ndarray, reg: Region) -> np.ndarray:
    """Refine an interior optimum on the Lagrange conditions ``2x = λ∇ŷ(x)``, ``ŷ(x) = target`` (scipy root).

    Returns ``x`` unchanged when a bound (or the sphere) is active or the refinement does not converge nearby.
    """
    from scipy.optimize import root

    b = reg.bounds
    if np.any(np.isclose(x, b[:, 0], atol=1e-8)) or np.any(np.isclose(x, b[:, 1], atol=1e-8)):
        return x
    if reg.radius is not None and np.sqrt(x @ x) >= reg.radius * (1 - 1e-8):
        return x
    k = len(x)
    g = model.gradient(x)[0]
    gg = float(g @ g)
    if gg == 0:
        return x
    lam0 = 2 * float(x @ g) / gg

    def kkt(z):
        xx, lam = z[:k], z[k]
        return np.r_[2 * xx - lam * model.gradient(xx)[0], model.predict(xx)[0] - target]

    sol = root(kkt, np.r_[x, lam0], method="hybr")
    xn = np.asarray(sol.x[:k])
    if (sol.success and np.linalg.norm(xn - x) < 1e-3 * max(1.0, cast(float, np.linalg.norm(x)))
            and reg.contains(xn, tol=0.0)[0]
            and abs(model.predict(xn)[0] - target) <= abs(model.predict(x)[0] - target) + 1e-12):
        return xn
    return x


def _range_warning(x: np.ndarray, cols: Sequence[str], runs: np.ndarray) -> str | None:
    """A warning when the chosen coded point is beyond the factorial range (and farther out than every run)."""
    out = [f"{c} = {v:.4g}" for c, v in zip(cols, x) if abs(v) > 1 + 1e-9]
    if not out:
        return None
    r, r_runs = float(np.sqrt(x @ x)), float(np.sqrt((runs ** 2).sum(axis=1)).max())
    beyond = (f", and at radius {r:.4g} farther from the centre than any run ({r_runs:.4g})"
              if r > r_runs * (1 + 1e-4) else "")
    return (f"the chosen point is outside the factorial range ({', '.join(out)}; |coded| > 1){beyond}: the "
            "surface there rests on the axial runs alone; confirm it with verification runs, or use --region cube")


def choose_point(model, target: float, rule: str = "nearest_center", bounds_coded=None, n_grid: int = 201,
                 factors: Sequence[Factor] | None = None, region: str | Region | None = None) -> Optimum:
    """Point on the ``ŷ = target`` surface nearest the design centre (SLSQP on ``||x||²`` with ``ŷ(x) = target``)
    inside ``region`` (``"cube"``, ``"sphere"``, ``"axial"``; default the design's own) or the box ``bounds_coded``.

    ``factors`` (aligned with ``model.factor_cols``) convert the chosen coded point to actual values.  The optimum
    carries the 95 % confidence and prediction intervals of the prediction, and a warning when it lies beyond the
    factorial range.
    """
    from scipy.optimize import minimize

    if rule not in RULES:
        raise SpecError(f"optimum rule {rule!r} is unknown; use one of {', '.join(RULES)}")
    target = float(target)
    if not math.isfinite(target):
        raise StatsError(f"target must be a finite number, got {target}")
    if not model.terms:
        raise StatsError(f"the model of {model.response} has no terms left (intercept only), so it cannot "
                         f"locate target {target:g}; fit without elimination or improve the design")
    reg = resolve_region(model, region, bounds_coded)
    b = reg.bounds
    contour = None
    if model.k == 2:
        contour = target_contour(model, target, n_grid=n_grid, region=reg)
        pts = contour.points
        if len(pts) == 0:  # the target is met only in the sliver between the grid and the sphere
            XX, YY = np.meshgrid(contour.x, contour.y)
            cand = np.column_stack([XX.ravel(), YY.ravel()])
            if reg.radius is not None:
                cand = np.r_[cand, _ring(reg)]
            cand = cand[reg.contains(cand)]
            pts = cand[[int(np.argmin(np.abs(model.predict(cand) - target)))]]
        x0 = pts[int(np.argmin((pts ** 2).sum(axis=1)))]
        zrange = contour.zmax - contour.zmin
    else:
        x0, zmin, zmax = _start_general(model, target, reg, n_grid)
        zrange = zmax - zmin
    # constraint in units of coded distance (divide by |grad| at the start): SLSQP converges cleanly that way
    scale = float(np.linalg.norm(model.gradient(x0)[0]))
    if not scale > 1e-12 * max(1.0, zrange):
        scale = max(zrange, 1e-12)

    def g(x):
        return (model.predict(x)[0] - target) / scale

    def gjac(x):
        return model.gradient(x)[0] / scale

    # the sphere needs no constraint of its own: the nearest point of the target surface is inside the sphere
    # whenever any point of it is (the start x0 is), so the box ±α and the check below suffice
    res = minimize(lambda x: float(x @ x), x0, jac=lambda x: 2 * x, method="SLSQP",
                   bounds=[tuple(r) for r in b], constraints=[{"type": "eq", "fun": g, "jac": gjac}],
                   options={"ftol": 1e-12, "maxiter": 500})
    warns = []
    x = _polish(model, target, np.asarray(res.x, dtype=float), reg)
    inside = bool(reg.contains(x)[0])
    meets = abs(model.predict(x)[0] - target) <= 1e-7 * max(1.0, abs(target))
    ok = bool(inside and meets)
    if not ok:
        warns.append(f"SLSQP did not converge ({res.message}); the nearest grid contour point is reported")
        x = np.asarray(x0, dtype=float)
    w = _range_warning(x, model.factor_cols, model.X)
    if w:
        warns.append(w)
    coded = dict(zip(model.factor_cols, map(float, x)))
    actual = None
    if factors is not None:
        factors = list(factors)
        if len(factors) != model.k:
            raise SpecError(f"choose_point: got {len(factors)} factors for a {model.k}-factor model; "
                            "give one factor per coded column, in order")
        actual = {f.name: float(coded_to_actual(v, f)) for f, v in zip(factors, x)}
    ci = pi = None
    if hasattr(model, "intervals"):
        iv = model.intervals(x.reshape(1, -1)).iloc[0]
        ci, pi = (float(iv["ci_lo"]), float(iv["ci_hi"])), (float(iv["pi_lo"]), float(iv["pi_hi"]))
    return Optimum(target, rule, coded, float(model.predict(x)[0]), float(np.sqrt(x @ x)), actual, ok,
                   str(res.message), contour, model, tuple(warns), reg, ci, pi)
