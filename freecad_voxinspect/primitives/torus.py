"""Torus kernel: centre, axis, major and minor radius by geometric least squares.

First guess: the axis all normal lines meet (line complex), then a circle fit (Kåsa) of the meridian profile
(ρ, h) gives the tube centre (major radius, height) and the minor radius. Residual:
``sqrt((ρ − R)² + h²) − r`` (outside the tube positive). Only ring tori (r < R) are accepted.
"""

from __future__ import annotations

import numpy as np

from freecad_voxinspect.primitives.circle import kasa
from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.common.arrays import orthonormal_frame
from freecad_voxinspect.primitives import PrimitiveFit, invalid_input
from freecad_voxinspect.primitives.lm import solve
from freecad_voxinspect.primitives.revolution import estimate_normals, line_complex_axis, meridian, normalise, tilted

MIN_POINTS = 10


def residuals(params: dict, points: np.ndarray) -> np.ndarray:
    """Signed distances of ``points`` to the torus (centre, axis, major_radius, minor_radius).

    >>> t = {"centre": np.zeros(3), "axis": np.array([0, 0, 1.0]), "major_radius": 5.0, "minor_radius": 1.0}
    >>> residuals(t, np.array([[6.0, 0, 0], [5.0, 0, 2.0], [0, 0, 0]]))
    array([0., 1., 4.])
    """
    h, rho = meridian(points, params["centre"], params["axis"])
    return np.hypot(rho - params["major_radius"], h) - params["minor_radius"]


def fit(points: np.ndarray, normals: np.ndarray | None = None, guess: dict | None = None,
        max_points: int = 20_000) -> PrimitiveFit:
    """Least-squares torus through ``points`` (N, 3); ``normals`` for the first guess (estimated when None).

    Returns a failed :class:`PrimitiveFit` (never raises) for too few points, normals that meet no common axis
    (a plane, a cylinder), or no ring torus (r ≥ R).

    Parameters
    ----------
    points : (N, 3) array_like
    normals : (N, 3) array_like, optional
        For the first guess (estimated from the 10 nearest neighbours when None).
    guess : dict, optional
        A previous result's ``params`` (centre, axis, major_radius, minor_radius): replaces the first guess.
    max_points : int
        The solve uses every k-th point (fewer than 2·max_points); ``rms`` covers all points.

    Returns
    -------
    PrimitiveFit
        ``params`` centre, axis, major_radius, minor_radius; ``ok=False`` with a ``reason`` on degenerate input (never raises on data).

    >>> g = np.random.default_rng(3); u, v = g.uniform(0, 2 * np.pi, (2, 3000))
    >>> p = np.column_stack([(8 + 2 * np.cos(v)) * np.cos(u), (8 + 2 * np.cos(v)) * np.sin(u), 2 * np.sin(v)])
    >>> f = fit(p); f.ok, round(f.params["major_radius"], 9), round(f.params["minor_radius"], 9)
    (True, 8.0, 2.0)
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    bad = invalid_input("torus", points, MIN_POINTS)
    if bad is not None:
        return bad
    q, wn, origin, scale = normalise(points, normals, max_points)
    if scale <= 0:
        return PrimitiveFit.failed("torus", "all points are equal", n)
    if guess is not None:
        c0, u0 = (np.asarray(guess["centre"], float) - origin) / scale, np.asarray(guess["axis"], float)
        big, small = guess["major_radius"] / scale, guess["minor_radius"] / scale
    else:
        wn = estimate_normals(q) if wn is None else np.asarray(wn, dtype=np.float64)
        c0, u0, _ = line_complex_axis(q, wn)
        if c0 is None:
            return PrimitiveFit.failed("torus", "the normals meet no common axis", n)
        h, rho = meridian(q, c0, u0)
        try:
            circle = kasa(np.column_stack([rho, h]))
        except VoxInspectError as exc:
            return PrimitiveFit.failed("torus", f"no meridian circle ({exc})", n)
        big, small = float(circle.center[0]), float(circle.radius)
        c0 = c0 + float(circle.center[1]) * u0
    e1, e2 = orthonormal_frame(u0)

    def residual(x):
        u = tilted(u0, x[0], x[1], (e1, e2))
        h, rho = meridian(q, c0 + x[2] * e1 + x[3] * e2 + x[4] * u0, u)
        return np.hypot(rho - x[5], h) - x[6]

    x = solve(residual, np.array([0.0, 0.0, 0.0, 0.0, 0.0, big, small]))
    u = tilted(u0, x[0], x[1])
    centre = origin + (c0 + x[2] * e1 + x[3] * e2 + x[4] * u0) * scale
    major, minor = float(x[5] * scale), float(x[6] * scale)
    if not (np.all(np.isfinite(centre)) and np.isfinite(major) and np.isfinite(minor)):
        return PrimitiveFit.failed("torus", "the fit diverged", n)
    if minor <= 0 or major <= minor:
        return PrimitiveFit.failed("torus", f"no ring torus (R = {major:.4g}, r = {minor:.4g})", n)
    params = {"centre": centre, "axis": u, "major_radius": major, "minor_radius": minor}
    res = residuals(params, points)
    return PrimitiveFit("torus", True, params, float(np.sqrt(np.mean(res ** 2))), n)
