"""Chebyshev (minimum-zone) fitting by linear programming (scipy HiGHS) with an active set.

The linear problem: find parameters x and a band [lo, hi] with lo ≤ hᵢ − Aᵢ·x ≤ hi for every point,
minimising hi − lo ("zone": flatness, straightness, orientation zones), hi ("outer": minimum
circumscribed) or −lo ("inner": maximum inscribed). Only the few extreme points are active at the optimum,
so the LP starts from the most extreme least-squares residuals and adds violated points until none is
left — exact, and fast for 10⁶ points. Nonlinear zones (circle, cylinder, free-azimuth orientation) are
solved by sequential linear programming with a trust region, re-linearising at each step.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.optimize import linprog

from freecad_voxinspect.measure.result import Degenerate

MODES = ("zone", "outer", "inner")


def objective(d: np.ndarray, mode: str) -> float:
    """The zone figure of residuals ``d``: width, maximum or −minimum."""
    if mode == "zone":
        return float(d.max() - d.min())
    if mode == "outer":
        return float(d.max())
    return float(-d.min())


def linear_zone(h: np.ndarray, a: np.ndarray, mode: str = "zone", bound: float | None = None,
                tol: float = 1e-11, penalty: float = 0.0) -> tuple:
    """Solve the linear Chebyshev problem; returns (x, lo, hi) (lo/hi NaN when not part of the mode).
    ``bound`` limits |xⱼ| (trust region); ``penalty`` adds penalty·Σ|xⱼ| so that directions the linear model
    sees as flat are not moved along (sequential use)."""
    h = np.asarray(h, dtype=np.float64)
    a = np.asarray(a, dtype=np.float64).reshape(len(h), -1)
    n, p = a.shape
    k = min(n, 8 * (p + 2) + 24)
    active = np.zeros(n, bool)
    if mode in ("zone", "inner"):  # h is already a deviation from a good reference: start at its extremes
        active[np.argpartition(h, k - 1)[:k] if k < n else slice(None)] = True
    if mode in ("zone", "outer"):
        active[np.argpartition(h, n - k)[n - k:] if k < n else slice(None)] = True
    use_lo, use_hi = mode in ("zone", "inner"), mode in ("zone", "outer")
    i_lo = p if use_lo else None
    i_hi = p + int(use_lo) if use_hi else None
    ns = p if penalty > 0 else 0
    nv = p + int(use_lo) + int(use_hi) + ns
    c = np.zeros(nv)
    if use_lo:
        c[i_lo] = -1.0
    if use_hi:
        c[i_hi] = 1.0
    c[nv - ns:] = penalty
    bounds = [(-bound, bound) if bound is not None else (None, None)] * p + [(None, None)] * (nv - p - ns) \
        + [(0, None)] * ns
    pen_rows = np.zeros((2 * ns, nv))
    for j in range(ns):  # ±x_j − s_j ≤ 0
        pen_rows[2 * j, j], pen_rows[2 * j, p + int(use_lo) + int(use_hi) + j] = 1.0, -1.0
        pen_rows[2 * j + 1, j], pen_rows[2 * j + 1, p + int(use_lo) + int(use_hi) + j] = -1.0, -1.0
    for _ in range(60):
        ia = np.flatnonzero(active)
        ha, aa = h[ia], a[ia]
        rows, rhs = [pen_rows], [np.zeros(2 * ns)]
        if use_hi:  # h − A x ≤ hi  →  −A x − hi ≤ −h
            m = np.zeros((len(ia), nv))
            m[:, :p] = -aa
            m[:, i_hi] = -1.0
            rows.append(m)
            rhs.append(-ha)
        if use_lo:  # lo ≤ h − A x  →  A x + lo ≤ h
            m = np.zeros((len(ia), nv))
            m[:, :p] = aa
            m[:, i_lo] = 1.0
            rows.append(m)
            rhs.append(ha)
        res = linprog(c, A_ub=np.vstack(rows), b_ub=np.concatenate(rhs), bounds=bounds, method="highs")
        if res.status == 3 and bound is None:  # unbounded on the active set: use every point
            if active.all():
                raise Degenerate("the points do not bound the zone (e.g. a partial arc for an inscribed size)")
            active[:] = True
            continue
        if res.status != 0:
            raise Degenerate(f"zone fit failed: {res.message}")
        x = res.x[:p]
        lo = res.x[i_lo] if use_lo else np.nan
        hi = res.x[i_hi] if use_hi else np.nan
        rr = h - a @ x
        scale = tol * max(1.0, float(np.abs(h).max()))
        viol = np.zeros(n, bool)
        if use_hi:
            viol |= rr > hi + scale
        if use_lo:
            viol |= rr < lo - scale
        viol &= ~active
        if not viol.any():
            return x, float(lo), float(hi)
        add = np.flatnonzero(viol)
        if len(add) > 4 * k:
            worst = np.zeros(len(add))
            if use_hi:
                worst = np.maximum(worst, rr[add] - hi)
            if use_lo:
                worst = np.maximum(worst, lo - rr[add])
            add = add[np.argsort(worst)[-4 * k:]]
        active[add] = True
    raise Degenerate("zone fit did not converge")


def sequential_zone(residual_jac: Callable, update: Callable, state, mode: str, step: float,
                    tol: float = 1e-10, iterations: int = 40) -> tuple:
    """Nonlinear Chebyshev fit: ``residual_jac(state) -> (d, J)`` with d(state + δ) ≈ d + J δ and
    ``update(state, δ) -> state``. Trust region starts at ``step``. Returns (state, d)."""
    d, jac = residual_jac(state)
    best = objective(d, mode)
    radius = step
    for _ in range(iterations):
        try:
            delta, _, _ = linear_zone(d, -jac, mode, bound=radius, penalty=1e-7)
        except Degenerate:
            radius /= 4
            if radius < tol:
                break
            continue
        new = update(state, delta)
        d2, jac2 = residual_jac(new)
        val = objective(d2, mode)
        if val <= best + 1e-15:
            state, d, jac = new, d2, jac2
            improved = best - val
            best = val
            if np.abs(delta).max() < tol or improved < 1e-13:
                break
            if np.abs(delta).max() >= 0.99 * radius:
                radius *= 2
        else:
            radius /= 4
            if radius < tol:
                break
    return state, d


# -------------------------------------------------------------------------------------- concrete zones
def plane_zone(pts: np.ndarray, normal: np.ndarray) -> tuple:
    """Minimum-zone plane of ``pts`` starting from ``normal``: (width, zone normal)."""
    from freecad_voxinspect.measure.fitting import frame, unit

    n = unit(normal)
    c = pts.mean(axis=0)
    width = np.inf
    for _ in range(3):
        e1, e2 = frame(n)
        q = pts - c
        h, uv = q @ n, np.column_stack([q @ e1, q @ e2])
        x, lo, hi = linear_zone(h, uv, "zone")
        n_new = unit(n - x[0] * e1 - x[1] * e2)
        width = (hi - lo) / np.sqrt(1.0 + x[0] ** 2 + x[1] ** 2)
        done = np.abs(x).max() < 1e-13
        n = n_new
        if done:
            break
    hh = (pts - c) @ n
    return float(min(width, np.ptp(hh)) if np.isfinite(width) else np.ptp(hh)), n


def line_zone(t: np.ndarray, h: np.ndarray) -> float:
    """Minimum-zone width of 2-D points (t, h) between two parallel lines (h roughly the normal direction)."""
    x, lo, hi = linear_zone(h, t[:, None], "zone")
    return float((hi - lo) / np.sqrt(1.0 + x[0] ** 2))


def circle_zone(xy: np.ndarray, center: np.ndarray, mode: str, radius: float) -> tuple:
    """Minimum-zone / circumscribed / inscribed circle of 2-D points: (center, radial distances)."""

    def rj(c):
        q = xy - c
        d = np.linalg.norm(q, axis=1)
        return d, -q / np.maximum(d, 1e-15)[:, None]

    return sequential_zone(rj, lambda c, dl: c + dl, np.asarray(center, float), mode, step=0.05 * radius)


def cylinder_zone(pts: np.ndarray, axis: np.ndarray, center: np.ndarray, mode: str, radius: float) -> tuple:
    """Minimum-zone / circumscribed / inscribed cylinder: ((axis, center), radial distances)."""
    from freecad_voxinspect.measure.fitting import frame, unit

    cen = pts.mean(axis=0)
    half = max(float(np.ptp((pts - center) @ axis)) / 2, 1e-6)  # tilt variables in mm at the ends

    def rj(state):
        w, c = state
        u, v = frame(w)
        q = pts - c
        qu, qv, qw = q @ u, q @ v, q @ w
        rho = np.maximum(np.hypot(qu, qv), 1e-15)
        jac = np.column_stack([-qw * qu / rho / half, -qw * qv / rho / half, -qu / rho, -qv / rho])
        return np.hypot(qu, qv), jac

    def upd(state, dl):
        w, c = state
        u, v = frame(w)
        w2 = unit(w + (dl[0] * u + dl[1] * v) / half)
        c2 = c + dl[2] * u + dl[3] * v
        return w2, c2 + w2 * np.dot(cen - c2, w2)

    return sequential_zone(rj, upd, (unit(axis), np.asarray(center, float)), mode, step=0.05 * radius)
