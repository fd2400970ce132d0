"""Locate a target response on a fitted response surface.

For two factors the target contour ``{x : ŷ(x) = target}`` is traced on an ``n_grid × n_grid`` grid with
contourpy (matplotlib's contour engine).  The chosen point (rule ``nearest_center``) solves

    minimise ||x||²  subject to  ŷ(x) = target,  x inside the coded bounds,

with ``scipy.optimize.minimize`` (SLSQP, exact gradients), started from the contour point nearest the centre:
the setting that meets the target while staying closest to the design centre, where the model is best supported.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
import pandas as pd

from calib.design.factors import Factor, coded_to_actual
from calib.errors import SpecError, StatsError

RULES = ("nearest_center",)


def _bounds(model, bounds_coded) -> np.ndarray:
    k = model.k
    if bounds_coded is None:
        a = np.max(np.abs(model.X), axis=0)
        a = np.where(a > 0, a, 1.0)
        return np.column_stack([-a, a])
    if np.isscalar(bounds_coded):
        a = float(bounds_coded)
        if not a > 0:
            raise SpecError(f"coded bounds must be > 0, got {bounds_coded}")
        return np.array([[-a, a]] * k)
    b = np.asarray(bounds_coded, dtype=float)
    if b.shape != (k, 2) or not np.all(b[:, 0] < b[:, 1]):
        raise SpecError(f"coded bounds must be a number or {k} (low, high) pairs with low < high, got {bounds_coded}")
    return b


def _out_of_range(target: float, zmin: float, zmax: float, response: str) -> StatsError:
    return StatsError(f"target {target:g} for {response} is outside what the model predicts over the region "
                      f"(min {zmin:.4g}, max {zmax:.4g}); widen the region or revisit the design")


@dataclass(frozen=True, eq=False)
class TargetContour:
    """The ``ŷ = target`` contour (coded) over a 2-factor grid, plus the grid for plotting."""

    target: float
    factor_cols: tuple[str, ...]
    lines: tuple[np.ndarray, ...]     # each (m, 2) coded points
    x: np.ndarray
    y: np.ndarray
    z: np.ndarray                     # z[i, j] = prediction at (x[j], y[i])
    bounds: np.ndarray
    zmin: float
    zmax: float

    @property
    def points(self) -> np.ndarray:
        return np.vstack(self.lines) if self.lines else np.empty((0, 2))

    def to_frame(self) -> pd.DataFrame:
        rows = [(i, *p) for i, line in enumerate(self.lines) for p in line]
        return pd.DataFrame(rows, columns=["segment", *self.factor_cols])


def target_contour(model, target: float, bounds_coded=None, n_grid: int = 201) -> TargetContour:
    """Coded points where the prediction equals ``target`` over a box (default: ±max |coded| of the runs).

    ``bounds_coded``: a number ``a`` (box ±a) or ``[(lo, hi), (lo, hi)]``.  StatsError if the target lies outside
    the predicted range over the box.
    """
    import contourpy

    if model.k != 2:
        raise StatsError(f"target contour needs exactly 2 factors, the model has {model.k}; "
                         "use choose_point, which works for any number")
    if int(n_grid) != n_grid or n_grid < 3:
        raise SpecError(f"n_grid must be a whole number >= 3, got {n_grid}")
    target = float(target)
    b = _bounds(model, bounds_coded)
    x = np.linspace(b[0, 0], b[0, 1], int(n_grid))
    y = np.linspace(b[1, 0], b[1, 1], int(n_grid))
    XX, YY = np.meshgrid(x, y)
    Z = model.predict(np.column_stack([XX.ravel(), YY.ravel()])).reshape(XX.shape)
    zmin, zmax = float(Z.min()), float(Z.max())
    if not zmin <= target <= zmax or zmin == zmax:
        raise _out_of_range(target, zmin, zmax, model.response)
    gen = contourpy.contour_generator(x, y, Z, line_type=contourpy.LineType.Separate)
    lines = tuple(np.asarray(seg, dtype=float) for seg in gen.lines(target) if len(seg))
    return TargetContour(target, tuple(model.factor_cols), lines, x, y, Z, b, zmin, zmax)


@dataclass(frozen=True, eq=False)
class Optimum:
    """Chosen setting: coded (by factor column), actual (if factors were given), prediction and distance."""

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

    def to_frame(self) -> pd.DataFrame:
        row = {**self.coded, **(self.actual or {}), "predicted": self.predicted, "target": self.target,
               "distance_coded": self.distance}
        return pd.DataFrame([row])

    def to_dict(self) -> dict:
        return {"target": self.target, "rule": self.rule, "coded": dict(self.coded),
                "actual": None if self.actual is None else dict(self.actual), "predicted": self.predicted,
                "distance_coded": self.distance, "success": bool(self.success), "message": self.message,
                "warnings": list(self.warnings)}

    def plot(self, ax):
        """Filled response contours, design points, the target contour line and the chosen point on ``ax``."""
        if self.contour is None:
            raise StatsError("optimum plot needs the 2-factor target contour; only 2-factor models can be drawn")
        c = self.contour
        cs = ax.contourf(c.x, c.y, c.z, levels=20, cmap="viridis")
        ax.figure.colorbar(cs, ax=ax, label=self.model.response if self.model is not None else "response")
        for line in c.lines:
            ax.plot(line[:, 0], line[:, 1], color="white", lw=2)
        if self.model is not None:
            ax.scatter(self.model.X[:, 0], self.model.X[:, 1], c="k", marker="o", s=25, label="design runs")
        p = list(self.coded.values())
        ax.plot(p[0], p[1], marker="*", color="red", ms=14, ls="none", label=f"chosen (target {self.target:g})")
        ax.set_xlabel(c.factor_cols[0])
        ax.set_ylabel(c.factor_cols[1])
        ax.legend(loc="best")
        return ax


def _start_general(model, target: float, b: np.ndarray, n_grid: int) -> tuple[np.ndarray, float, float]:
    k = model.k
    m = max(5, int(round(min(n_grid, 40000 ** (1.0 / k)))))
    axes = [np.linspace(lo, hi, m) for lo, hi in b]
    G = np.column_stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")])
    z = model.predict(G)
    zmin, zmax = float(z.min()), float(z.max())
    if not zmin <= target <= zmax or zmin == zmax:
        raise _out_of_range(target, zmin, zmax, model.response)
    tol = 0.02 * (zmax - zmin)
    near = G[np.abs(z - target) <= tol]
    if len(near) == 0:
        near = G[[int(np.argmin(np.abs(z - target)))]]
    return near[int(np.argmin((near ** 2).sum(axis=1)))], zmin, zmax


def _polish(model, target: float, x: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Refine an interior optimum on the Lagrange conditions ``2x = λ∇ŷ(x)``, ``ŷ(x) = target`` (scipy root).

    Returns ``x`` unchanged when a bound is active or the refinement does not converge nearby.
    """
    from scipy.optimize import root

    if np.any(np.isclose(x, b[:, 0], atol=1e-8)) or np.any(np.isclose(x, b[:, 1], atol=1e-8)):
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
    if (sol.success and np.linalg.norm(xn - x) < 1e-3 * max(1.0, np.linalg.norm(x))
            and np.all(xn >= b[:, 0]) and np.all(xn <= b[:, 1])
            and abs(model.predict(xn)[0] - target) <= abs(model.predict(x)[0] - target) + 1e-12):
        return xn
    return x


def choose_point(model, target: float, rule: str = "nearest_center", bounds_coded=None, n_grid: int = 201,
                 factors: Sequence[Factor] | None = None) -> Optimum:
    """Point on the ``ŷ = target`` surface nearest the design centre (SLSQP on ``||x||²`` with ``ŷ(x) = target``).

    ``factors`` (aligned with ``model.factor_cols``) convert the chosen coded point to actual values.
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
    b = _bounds(model, bounds_coded)
    contour = None
    if model.k == 2:
        contour = target_contour(model, target, b, n_grid)
        pts = contour.points
        if len(pts) == 0:  # pragma: no cover - target within range always yields a contour
            raise _out_of_range(target, contour.zmin, contour.zmax, model.response)
        x0 = pts[int(np.argmin((pts ** 2).sum(axis=1)))]
        zrange = contour.zmax - contour.zmin
    else:
        x0, zmin, zmax = _start_general(model, target, b, n_grid)
        zrange = zmax - zmin
    # constraint in units of coded distance (divide by |grad| at the start): SLSQP converges cleanly that way
    scale = float(np.linalg.norm(model.gradient(x0)[0]))
    if not scale > 1e-12 * max(1.0, zrange):
        scale = max(zrange, 1e-12)

    def g(x):
        return (model.predict(x)[0] - target) / scale

    def gjac(x):
        return model.gradient(x)[0] / scale

    res = minimize(lambda x: float(x @ x), x0, jac=lambda x: 2 * x, method="SLSQP",
                   bounds=[tuple(r) for r in b], constraints=[{"type": "eq", "fun": g, "jac": gjac}],
                   options={"ftol": 1e-12, "maxiter": 500})
    warns = []
    x = _polish(model, target, np.asarray(res.x, dtype=float), b)
    inside = bool(np.all(x >= b[:, 0] - 1e-9) and np.all(x <= b[:, 1] + 1e-9))
    meets = abs(model.predict(x)[0] - target) <= 1e-7 * max(1.0, abs(target))
    ok = bool(inside and meets)
    if not ok:
        warns.append(f"SLSQP did not converge ({res.message}); the nearest grid contour point is reported")
        x = np.asarray(x0, dtype=float)
    coded = dict(zip(model.factor_cols, map(float, x)))
    actual = None
    if factors is not None:
        factors = list(factors)
        if len(factors) != model.k:
            raise SpecError(f"choose_point: got {len(factors)} factors for a {model.k}-factor model; "
                            "give one factor per coded column, in order")
        actual = {f.name: float(coded_to_actual(v, f)) for f, v in zip(factors, x)}
    return Optimum(target, rule, coded, float(model.predict(x)[0]), float(np.sqrt(x @ x)), actual, ok,
                   str(res.message), contour, model, tuple(warns))
