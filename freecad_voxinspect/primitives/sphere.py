"""Sphere kernel: centre and radius by geometric least squares from the algebraic (linear) first guess.

Residual: ``|p − centre| − radius`` (outside positive).
"""

from __future__ import annotations

import numpy as np

from freecad_voxinspect.primitives.lm import levenberg_marquardt
from freecad_voxinspect.primitives import PrimitiveFit, invalid_input
from freecad_voxinspect.primitives.revolution import normalise

MIN_POINTS = 4


def residuals(params: dict, points: np.ndarray) -> np.ndarray:
    """Signed distances of ``points`` to the sphere ``params`` (centre, radius).

    >>> residuals({"centre": np.zeros(3), "radius": 1.0}, np.array([[2.0, 0, 0], [0, 0.5, 0]]))
    array([ 1. , -0.5])
    """
    return np.linalg.norm(points - params["centre"], axis=1) - params["radius"]


def _algebraic(q: np.ndarray) -> tuple | None:
    """(centre, radius) of the linear least-squares sphere |q|² = 2c·q + (r² − |c|²) of well-scaled ``q``."""
    a = np.column_stack([2 * q, np.ones(len(q))])
    b = np.einsum("ij,ij->i", q, q)
    sol, *_ = np.linalg.lstsq(a, b, rcond=None)
    c0 = sol[:3]
    r2 = sol[3] + c0 @ c0
    if not np.isfinite(r2) or r2 <= 0:
        return None
    return c0, np.sqrt(r2)


def algebraic_sphere(points: np.ndarray) -> tuple | None:
    """(centre, radius) of the algebraic (linear least-squares, Kåsa-type) sphere — the kernel's first guess —
    or None when it finds no real sphere (computed in centred, scaled coordinates).

    Parameters
    ----------
    points : (N, 3) array_like
        N ≥ 4 points.

    Returns
    -------
    (centre (3,) ndarray, radius float) or None

    >>> c, r = algebraic_sphere(np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]]) * 2 + 5)
    >>> np.round(c, 12).tolist(), round(float(r), 12)
    ([5.0, 5.0, 5.0], 2.0)
    """
    points = np.asarray(points, dtype=np.float64)
    origin = points.mean(axis=0)
    q = points - origin
    scale = float(np.sqrt(np.mean(np.einsum("ij,ij->i", q, q))))
    if not scale > 0:
        return None
    first = _algebraic(q / scale)
    if first is None:
        return None
    return origin + first[0] * scale, float(first[1] * scale)


def fit(points: np.ndarray, normals: np.ndarray | None = None, guess: dict | None = None,
        max_points: int = 20_000) -> PrimitiveFit:
    """Least-squares sphere through ``points`` (N, 3); ``normals`` are not needed; ``guess`` (centre, radius)
    replaces the algebraic first guess.

    Returns a failed :class:`PrimitiveFit` (never raises) for fewer than 4 points or coplanar points.

    Parameters
    ----------
    points : (N, 3) array_like
    normals : (N, 3) array_like, optional
        Not needed (ignored).
    guess : dict, optional
        A previous result's ``params`` (centre, radius): replaces the first guess.
    max_points : int
        The solve uses every k-th point (fewer than 2·max_points); ``rms`` covers all points.

    Returns
    -------
    PrimitiveFit
        ``params`` centre, radius; ``ok=False`` with a ``reason`` on degenerate input (never raises on data).

    >>> rng = np.random.default_rng(1)
    >>> d = rng.normal(size=(500, 3)); d /= np.linalg.norm(d, axis=1)[:, None]
    >>> f = fit(np.array([1.0, 2.0, 3.0]) + 4.0 * d)
    >>> f.ok, np.round(f.params["centre"], 9).tolist(), round(f.params["radius"], 9)
    (True, [1.0, 2.0, 3.0], 4.0)
    >>> fit(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 3, 0.]])).reason
    'the points are coplanar: no sphere'
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    bad = invalid_input("sphere", points, MIN_POINTS)
    if bad is not None:
        return bad
    q, _, origin, scale = normalise(points, None, max_points)
    if scale <= 0:
        return PrimitiveFit.failed("sphere", "all points are equal", n)
    sv = np.linalg.svd(q - q.mean(axis=0), compute_uv=False)
    if sv[-1] <= 1e-9 * sv[0]:
        return PrimitiveFit.failed("sphere", "the points are coplanar: no sphere", n)
    if guess is not None:
        c0, r0 = (np.asarray(guess["centre"], dtype=np.float64) - origin) / scale, guess["radius"] / scale
    else:
        first = _algebraic(q)
        if first is None:
            return PrimitiveFit.failed("sphere", "the algebraic fit found no real sphere", n)
        c0, r0 = first

    def residual_and_jac(x):
        d = q - x[:3]
        dist = np.maximum(np.linalg.norm(d, axis=1), 1e-300)
        jac = np.column_stack([-d / dist[:, None], -np.ones(len(q))])
        return dist - x[3], jac

    x = levenberg_marquardt(residual_and_jac, np.r_[c0, r0])
    centre, radius = origin + x[:3] * scale, abs(float(x[3])) * scale
    if not (np.all(np.isfinite(centre)) and np.isfinite(radius) and radius > 0):
        return PrimitiveFit.failed("sphere", "the fit diverged", n)
    params = {"centre": centre, "radius": radius}
    res = residuals(params, points)
    return PrimitiveFit("sphere", True, params, float(np.sqrt(np.mean(res ** 2))), n)

