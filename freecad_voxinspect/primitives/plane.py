"""Plane kernel: the total least-squares plane (the one plane estimator of the project: segmentation, matching and
measurement use it). Residual: ``normal·(p − point)``.

The normal is the eigenvector of the smallest eigenvalue of the 3×3 scatter matrix of the centred points (as exact
as an SVD of the points for the direction, far cheaper); the principal in-plane axis ``e1`` is the eigenvector of
the largest. Spreads (√Σ of squared coordinates along e1, e2, normal) are computed from the projections by
:func:`spreads`, not from the eigenvalues, so a noise-free or very flat face keeps its full relative precision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from freecad_voxinspect.common.arrays import centroid as column_mean
from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.primitives import PrimitiveFit, invalid_input


@dataclass(frozen=True)
class PlaneFit:
    """Plane ``normal·x = offset`` through ``point`` (the centroid); ``rms`` of the orthogonal residuals;
    ``e1`` the principal in-plane direction (largest spread; its sign is arbitrary)."""

    normal: np.ndarray
    point: np.ndarray
    offset: float
    rms: float
    residuals: np.ndarray
    e1: np.ndarray = None


def fit_plane(points: np.ndarray, orient: np.ndarray | None = None) -> PlaneFit:
    """Total least-squares plane through ``points``.

    Parameters
    ----------
    points : (N, 3) array_like
        N ≥ 3 points, not collinear.
    orient : (3,) array_like, optional
        Picks the normal's sign (``normal·orient ≥ 0``).

    Returns
    -------
    PlaneFit

    Raises
    ------
    VoxInspectError
        Fewer than 3 points or collinear points (the numeric core; :func:`fit` returns a failed value instead).

    >>> f = fit_plane([[0, 0, 1.0], [2, 0, 1], [0, 1, 1], [2, 1, 1]], orient=[0, 0, 1])
    >>> f.normal.round(12).tolist(), round(f.offset, 12), abs(f.e1.round(12)).tolist()
    ([0.0, 0.0, 1.0], 1.0, [1.0, 0.0, 0.0])
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 3:
        raise VoxInspectError(f"a plane needs at least 3 points, got {len(points)}")
    centroid = column_mean(points)
    centred = points - centroid
    w, v = np.linalg.eigh(centred.T @ centred)  # the 3×3 scatter matrix: as exact as an SVD, far cheaper
    if w[1] <= 1e-24 * max(w[2], 1e-300):
        raise VoxInspectError("the points are collinear: no plane can be fitted")
    normal = v[:, 0]
    if orient is not None and float(normal @ orient) < 0:
        normal = -normal
    residuals = centred @ normal
    return PlaneFit(normal, centroid, float(normal @ centroid), float(np.sqrt(np.mean(residuals ** 2))), residuals,
                    v[:, 2])


def spreads(points: np.ndarray, fit: PlaneFit) -> np.ndarray:
    """√Σ(q·e1)², √Σ(q·e2)², √Σ(q·normal)² of the centred points q (the singular values of q), e2 = normal × e1.

    >>> p = np.array([[-2, -1, 0.0], [2, -1, 0], [-2, 1, 0], [2, 1, 0]])
    >>> spreads(p, fit_plane(p)).round(12).tolist()
    [4.0, 2.0, 0.0]
    """
    q = np.asarray(points, dtype=np.float64) - fit.point
    e2 = np.cross(fit.normal, fit.e1)
    return np.sqrt([float(np.sum((q @ e) ** 2)) for e in (fit.e1, e2)] + [float(fit.residuals @ fit.residuals)])


def residuals(params: dict, points: np.ndarray) -> np.ndarray:
    """Signed distances of ``points`` to the plane (normal, point).

    >>> residuals({"normal": np.array([0, 0, 1.0]), "point": np.zeros(3)}, np.array([[1, 2, 3.0]]))
    array([3.])
    """
    return (points - params["point"]) @ params["normal"]


def fit(points: np.ndarray, normals: np.ndarray | None = None, guess: dict | None = None) -> PrimitiveFit:
    """Total least-squares plane; ``guess`` may hold a ``normal`` that orients the result.

    Parameters
    ----------
    points : (N, 3) array_like
    normals : ignored (a plane needs none)
    guess : dict, optional
        ``{"normal": ...}`` orients the fitted normal.

    Returns
    -------
    PrimitiveFit
        ``params`` normal, point, offset; ``ok=False`` with a reason for fewer than 3 or collinear points.

    >>> fit(np.array([[0, 0, 1.0], [1, 0, 1], [0, 1, 1], [1, 1, 1]])).params["offset"] in (1.0, -1.0)
    True
    >>> fit(np.array([[0, 0, 0.0], [1, 1, 1], [2, 2, 2]])).ok
    False
    """
    points = np.asarray(points, dtype=np.float64)
    bad = invalid_input("plane", points, 3)
    if bad is not None:
        return bad
    try:
        f = fit_plane(points, orient=None if guess is None else guess.get("normal"))
    except VoxInspectError as exc:
        return PrimitiveFit.failed("plane", str(exc), len(points))
    return PrimitiveFit("plane", True, {"normal": f.normal, "point": f.point, "offset": f.offset}, f.rms,
                        len(points))
