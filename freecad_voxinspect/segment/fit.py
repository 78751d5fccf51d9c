"""Least-squares fits of the primitives every stage needs: planes (SVD) and cylinders (geometric LM).

Both are orthogonal-distance fits, invariant to rigid motions; residuals are signed distances (outside positive
for cylinders). The cylinder fit is local: it needs a first guess (from the segmentation, the nominal face or
a circle fit) and refines axis, centre and radius with Levenberg–Marquardt on the true geometric distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from freecad_voxinspect.common.arrays import centroid as column_mean
from freecad_voxinspect.common.errors import VoxInspectError


@dataclass(frozen=True)
class PlaneFit:
    """Plane ``normal·x = offset`` through ``point`` (the centroid); ``rms`` of the orthogonal residuals."""

    normal: np.ndarray
    point: np.ndarray
    offset: float
    rms: float
    residuals: np.ndarray


@dataclass(frozen=True)
class CylinderFit:
    """Cylinder of ``radius`` around the line ``center + t·axis`` (``center`` nearest the points' centroid)."""

    axis: np.ndarray
    center: np.ndarray
    radius: float
    rms: float
    residuals: np.ndarray


def orthonormal_basis(u: np.ndarray) -> tuple:
    """Two unit vectors completing ``u`` to a right-handed orthonormal basis."""
    u = np.asarray(u, dtype=np.float64)
    u = u / np.linalg.norm(u)
    helper = np.array([1.0, 0.0, 0.0]) if abs(u[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


def fit_plane(points: np.ndarray, orient: np.ndarray | None = None) -> PlaneFit:
    """Total least-squares plane; ``orient`` (optional) picks the normal's sign (normal·orient ≥ 0)."""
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
    return PlaneFit(normal, centroid, float(normal @ centroid), float(np.sqrt(np.mean(residuals ** 2))), residuals)


def axis_distances(points: np.ndarray, center: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Distance of every point from the line ``center + t·axis`` (axis unit)."""
    d = points - center
    along = d @ axis
    return np.sqrt(np.maximum(np.einsum("ij,ij->i", d, d) - along ** 2, 0.0))


def levenberg_marquardt(residuals_and_jacobian, x0: np.ndarray, max_iter: int = 100, xtol: float = 1e-10,
                        ftol: float = 1e-12) -> np.ndarray:
    """Minimise ½|r(x)|² by Levenberg–Marquardt (Marquardt's diagonal scaling) on the small normal equations JᵀJ.

    For the few-parameter, many-point fits here this is several times faster than scipy's MINPACK wrapper
    (whose per-call and QR costs dominate) and converges to the same minimum (same model, same tolerances)."""
    x = np.asarray(x0, dtype=np.float64).copy()
    r, jac = residuals_and_jacobian(x)
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(max_iter):
        jtj, g = jac.T @ jac, jac.T @ r
        damping = np.diag(np.maximum(np.diag(jtj), 1e-300))
        while True:
            try:
                step = np.linalg.solve(jtj + lam * damping, -g)
            except np.linalg.LinAlgError:
                return x
            if not np.all(np.isfinite(step)):
                return x
            if np.linalg.norm(step) <= xtol * (np.linalg.norm(x) + xtol):
                return x + step  # converged: the step no longer changes x (its cost is within rounding)
            r_new, jac_new = residuals_and_jacobian(x + step)
            cost_new = float(r_new @ r_new)
            if np.isfinite(cost_new) and cost_new <= cost:
                break
            lam *= 10.0
            if lam > 1e10:
                return x
        x, r, jac = x + step, r_new, jac_new
        if cost - cost_new <= ftol * cost:
            return x
        cost, lam = cost_new, max(lam / 10.0, 1e-12)
    return x


def fit_cylinder(points: np.ndarray, axis0: np.ndarray, center0: np.ndarray, radius0: float,
                 max_points: int = 200_000) -> CylinderFit:
    """Geometric least-squares cylinder refined by Levenberg–Marquardt from (axis0, center0, radius0)."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) < 6:
        raise VoxInspectError(f"a cylinder needs at least 6 points, got {len(points)}")
    work = points[:: max(1, len(points) // max_points)]
    u0 = np.asarray(axis0, dtype=np.float64)
    u0 = u0 / np.linalg.norm(u0)
    e1, e2 = orthonormal_basis(u0)
    origin = column_mean(work)
    c0 = np.asarray(center0, dtype=np.float64)
    c0 = c0 + ((origin - c0) @ u0) * u0  # the axis point level with the centroid
    scale = max(float(radius0), 1e-6)
    local = (work - c0) / scale  # well-conditioned coordinates

    def unpack(x):
        u = u0 + x[0] * e1 + x[1] * e2
        u = u / np.linalg.norm(u)
        return u, x[2] * e1 + x[3] * e2, x[4]

    def residuals_and_jacobian(x):
        u, c, r = unpack(x)
        d = local - c
        along = d @ u
        radial = d - along[:, None] * u
        dist = np.maximum(np.sqrt(np.einsum("ij,ij->i", radial, radial)), 1e-12)
        norm_u = np.linalg.norm(u0 + x[0] * e1 + x[1] * e2)
        tilt = [(e - (e @ u) * u) / norm_u for e in (e1, e2)]  # d(axis)/d(x0), d(axis)/d(x1)
        jac = np.empty((len(local), 5))
        jac[:, :4] = radial @ np.column_stack(tilt + [e1, e2])
        jac[:, :4] /= -dist[:, None]                 # d(dist)/d(centre shift) = -n·e
        jac[:, :2] *= along[:, None]                 # d(dist)/d(axis tilt) = -(n·du)·along
        jac[:, 4] = -1.0
        return dist - r, jac

    x = levenberg_marquardt(residuals_and_jacobian, np.array([0.0, 0.0, 0.0, 0.0, 1.0]))
    u, c, r = unpack(x)
    center = c0 + c * scale
    radius = abs(r) * scale
    if not np.isfinite(radius) or radius <= 0:
        raise VoxInspectError("the cylinder fit diverged")
    res = axis_distances(points, center, u) - radius
    center = center + ((column_mean(points) - center) @ u) * u
    return CylinderFit(u, center, float(radius), float(np.sqrt(np.mean(res ** 2))), res)
