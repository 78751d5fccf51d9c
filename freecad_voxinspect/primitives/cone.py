"""Cone kernel: apex, axis and half-angle by geometric least squares.

Parametrised by a point ``c`` on the axis level with the points' centroid, the radius ``r0`` there, the axis
``u`` and the half-angle α, so near-cylindrical cones (draft angles of 0.5°, apex hundreds of mm away) stay well
conditioned; the apex is ``c − r0/tan α · u`` and ``axis`` points from the apex into the opening (α > 0).
Residual: ``(ρ − r0 − h·tan α)·cos α`` with (h, ρ) the meridian coordinates of a point (outside positive).
"""

from __future__ import annotations

import numpy as np

from freecad_voxinspect.common.arrays import orthonormal_frame
from freecad_voxinspect.primitives import PrimitiveFit, invalid_input
from freecad_voxinspect.primitives.revolution import (
    axis_point_from_normals,
    estimate_normals,
    line_complex_axis,
    meridian,
    normalise,
    perpendicular_axis,
    tilted,
)
from freecad_voxinspect.primitives.lm import solve

MIN_POINTS = 8
MAX_HALF_ANGLE = np.radians(89.0)


def residuals(params: dict, points: np.ndarray) -> np.ndarray:
    """Signed distances of ``points`` to the cone (point, radius_at_point, axis, half_angle).

    >>> cone = {"point": np.zeros(3), "radius_at_point": 1.0, "axis": np.array([0, 0, 1.0]), "half_angle": np.pi / 4}
    >>> np.round(residuals(cone, np.array([[1.0, 0, 0], [3.0, 0, 1]])), 12)
    array([0.        , 0.70710678])
    """
    h, rho = meridian(points, params["point"], params["axis"])
    a = params["half_angle"]
    return (rho - params["radius_at_point"] - h * np.tan(a)) * np.cos(a)


def _guess(q: np.ndarray, centre: np.ndarray, axis: np.ndarray) -> np.ndarray | None:
    """(r0, α) of the meridian line ρ = r0 + h·tan α around the axis (centre level with the centroid)."""
    centre = centre + ((q.mean(axis=0) - centre) @ axis) * axis
    h, rho = meridian(q, centre, axis)
    if np.ptp(h) <= 0:
        return None
    slope, r0 = np.polyfit(h - h.mean(), rho, 1)
    return centre, axis, float(r0), float(np.arctan(slope))  # h is centred: r0 is the radius at c


def fit(points: np.ndarray, normals: np.ndarray | None = None, guess: dict | None = None,
        max_points: int = 20_000) -> PrimitiveFit:
    """Least-squares cone through ``points`` (N, 3); ``normals`` (N, 3) for the first guess (estimated from
    neighbours when None); ``guess`` = a previous result's params.

    Returns a failed :class:`PrimitiveFit` (never raises) for too few points, points whose normals meet no
    common axis, or a half-angle of 0 (a cylinder: the apex at infinity) or ≥ 89° (a plane).

    Parameters
    ----------
    points : (N, 3) array_like
    normals : (N, 3) array_like, optional
        For the first guess (estimated from the 10 nearest neighbours when None).
    guess : dict, optional
        A previous result's ``params`` (apex, axis, half_angle, point, radius_at_point): replaces the first guess.
    max_points : int
        The solve uses every k-th point (fewer than 2·max_points); ``rms`` covers all points.

    Returns
    -------
    PrimitiveFit
        ``params`` apex, axis, half_angle, point, radius_at_point; ``ok=False`` with a ``reason`` on degenerate input (never raises on data).

    >>> rng = np.random.default_rng(2)
    >>> h, t = rng.uniform(1, 5, 2000), rng.uniform(0, 2 * np.pi, 2000)
    >>> r = h * np.tan(np.radians(20))
    >>> f = fit(np.column_stack([r * np.cos(t), r * np.sin(t), h]) + [1, 2, 3])
    >>> f.ok, round(float(np.degrees(f.params["half_angle"])), 9), np.round(f.params["apex"], 9).tolist()
    (True, 20.0, [1.0, 2.0, 3.0])
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    bad = invalid_input("cone", points, MIN_POINTS)
    if bad is not None:
        return bad
    q, wn, origin, scale = normalise(points, normals, max_points)
    if scale <= 0:
        return PrimitiveFit.failed("cone", "all points are equal", n)
    starts = []
    if guess is not None:
        starts.append(((guess["point"] - origin) / scale, np.asarray(guess["axis"], float),
                       guess["radius_at_point"] / scale, guess["half_angle"]))
    else:
        wn = estimate_normals(q) if wn is None else np.asarray(wn, dtype=np.float64)
        u = perpendicular_axis(wn)
        c = axis_point_from_normals(q, wn, u)
        if c is not None:
            starts.append(_guess(q, c, u))
        c, u, _ = line_complex_axis(q, wn)
        if c is not None:
            starts.append(_guess(q, c, u))
    starts = [s for s in starts if s is not None]
    if len(starts) > 1:  # refine only the better first guess (its meridian-line residual)
        def start_cost(st):
            c0, u0, r0, a0 = st
            h, rho = meridian(q, c0, u0)
            r = rho - r0 - h * np.tan(a0)
            return float(r @ r) if np.all(np.isfinite(r)) else np.inf
        starts = [min(starts, key=start_cost)]
    best = None
    for c0, u0, r0, a0 in starts:
        e1, e2 = orthonormal_frame(u0)

        def residual(x, c0=c0, u0=u0, e1=e1, e2=e2):
            u = tilted(u0, x[0], x[1], (e1, e2))
            h, rho = meridian(q, c0 + x[2] * e1 + x[3] * e2, u)
            return (rho - x[4] - h * np.tan(x[5])) * np.cos(x[5])

        x = solve(residual, np.array([0.0, 0.0, 0.0, 0.0, r0, a0]))
        r = residual(x)
        cost = float(r @ r)
        if np.isfinite(cost) and (best is None or cost < best[0]):
            best = (cost, tilted(u0, x[0], x[1]), c0 + x[2] * e1 + x[3] * e2, x[4], x[5])
    if best is None:
        return PrimitiveFit.failed("cone", "the normals meet no common axis", n)
    _, u, c, r0, alpha = best
    if alpha < 0:  # the opening is towards −u
        u, alpha = -u, -alpha
    if not (np.isfinite(alpha) and np.isfinite(r0)):
        return PrimitiveFit.failed("cone", "the fit diverged", n)
    if alpha >= MAX_HALF_ANGLE:
        return PrimitiveFit.failed("cone", f"half-angle {np.degrees(alpha):.1f}° ≥ 89°: a plane, not a cone", n)
    if r0 <= 0 or alpha <= 0 or r0 / np.tan(alpha) > 1e6:
        return PrimitiveFit.failed("cone", "half-angle 0: a cylinder, not a cone (apex at infinity)", n)
    point = origin + c * scale
    radius = float(r0 * scale)
    params = {"apex": point - (radius / np.tan(alpha)) * u, "axis": u, "half_angle": float(alpha),
              "point": point, "radius_at_point": radius}
    res = residuals(params, points)
    return PrimitiveFit("cone", True, params, float(np.sqrt(np.mean(res ** 2))), n)
