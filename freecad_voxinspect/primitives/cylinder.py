"""Cylinder kernel: the geometric least-squares cylinder (the one cylinder estimator of the project: segmentation,
matching and measurement use it), refined by Levenberg–Marquardt (``lm.py``) on the true geometric distance from a
first guess (the segmentation's, the nominal face's, a circle fit's, or — in :func:`fit` without a guess — the
axis all normals are perpendicular to and the meeting point of the projected normal lines). Residual: distance
from the axis minus the radius (outside positive).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from freecad_voxinspect.common.arrays import centroid as column_mean
from freecad_voxinspect.common.arrays import orthonormal_frame
from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.primitives import PrimitiveFit, invalid_input
from freecad_voxinspect.primitives.lm import levenberg_marquardt
from freecad_voxinspect.primitives.revolution import axis_point_from_normals, estimate_normals, perpendicular_axis

MIN_POINTS = 6


@dataclass(frozen=True)
class CylinderFit:
    """Cylinder of ``radius`` around the line ``center + t·axis`` (``center`` nearest the points' centroid)."""

    axis: np.ndarray
    center: np.ndarray
    radius: float
    rms: float
    residuals: np.ndarray

    @property
    def axis_point(self) -> np.ndarray:
        """The point on the axis (``center``): the name every cylinder result answers to."""
        return self.center


def axis_distances(points: np.ndarray, center: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Distance of every point from the line ``center + t·axis`` (axis unit).

    >>> axis_distances(np.array([[3.0, 4, 7]]), np.zeros(3), np.array([0, 0, 1.0]))
    array([5.])
    """
    d = points - center
    along = d @ axis
    return np.sqrt(np.maximum(np.einsum("ij,ij->i", d, d) - along ** 2, 0.0))


def fit_cylinder(points: np.ndarray, axis0: np.ndarray, center0: np.ndarray, radius0: float,
                 max_points: int = 200_000, fixed_axis: bool = False) -> CylinderFit:
    """Geometric least-squares cylinder refined by Levenberg–Marquardt from (axis0, center0, radius0).

    Parameters
    ----------
    points : (N, 3) array_like
        N ≥ 6 points.
    axis0, center0, radius0
        First guess: axis direction, a point on the axis, radius.
    max_points : int
        The solve uses every k-th point so at most this many remain (the residuals cover all points).
    fixed_axis : bool
        Keep the axis direction ``axis0`` and fit only the axis position and the radius (a circle in the plane
        ⊥ axis: a single ring of points does not determine the direction).

    Returns
    -------
    CylinderFit
        ``center`` is the axis point nearest the centroid of ``points``.

    Raises
    ------
    VoxInspectError
        Fewer than 6 points or a diverged solve (the numeric core; :func:`fit` returns a failed value instead).

    >>> t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    >>> p = np.column_stack([1 + 2 * np.cos(t), 2 * np.sin(t), np.tile([0.0, 3.0], 30)])
    >>> f = fit_cylinder(p, [0.02, 0, 1], [0.9, 0.1, 0], 2.2)
    >>> round(f.radius, 9), (f.center.round(9) + 0.0).tolist(), (abs(f.axis.round(9)) + 0.0).tolist()
    (2.0, [1.0, 0.0, 1.5], [0.0, 0.0, 1.0])
    """
    points = np.asarray(points, dtype=np.float64)
    if len(points) < MIN_POINTS:
        raise VoxInspectError(f"a cylinder needs at least 6 points, got {len(points)}")
    work = points[:: max(1, len(points) // max_points)]
    u0 = np.asarray(axis0, dtype=np.float64)
    u0 = u0 / np.linalg.norm(u0)
    e1, e2 = orthonormal_frame(u0)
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

    if fixed_axis:
        def shift_only(x3):
            r, jac = residuals_and_jacobian(np.r_[0.0, 0.0, x3])
            return r, jac[:, 2:]

        x = np.r_[0.0, 0.0, levenberg_marquardt(shift_only, np.array([0.0, 0.0, 1.0]))]
    else:
        x = levenberg_marquardt(residuals_and_jacobian, np.array([0.0, 0.0, 0.0, 0.0, 1.0]))
    u, c, r = unpack(x)
    center = c0 + c * scale
    radius = abs(r) * scale
    if not np.isfinite(radius) or radius <= 0:
        raise VoxInspectError("the cylinder fit diverged")
    res = axis_distances(points, center, u) - radius
    center = center + ((column_mean(points) - center) @ u) * u
    return CylinderFit(u, center, float(radius), float(np.sqrt(np.mean(res ** 2))), res)


def residuals(params: dict, points: np.ndarray) -> np.ndarray:
    """Signed distances of ``points`` to the cylinder (axis_point, axis, radius).

    >>> residuals({"axis_point": np.zeros(3), "axis": np.array([0, 0, 1.0]), "radius": 1.0}, np.array([[3.0, 0, 5]]))
    array([2.])
    """
    return axis_distances(points, params["axis_point"], params["axis"]) - params["radius"]


def fit(points: np.ndarray, normals: np.ndarray | None = None, guess: dict | None = None) -> PrimitiveFit:
    """Least-squares cylinder; ``guess`` (axis, axis_point, radius) or a first guess from the normals.

    Parameters
    ----------
    points : (N, 3) array_like
    normals : (N, 3) array_like, optional
        For the first guess (estimated from the 10 nearest neighbours when None and no ``guess``).
    guess : dict, optional
        ``axis``, ``axis_point``, ``radius`` of a previous fit.

    Returns
    -------
    PrimitiveFit
        ``params`` axis_point, axis, radius; ``ok=False`` with a reason for too few points, parallel normals
        (a plane) or a diverged solve.

    >>> t, z = np.random.default_rng(0).uniform(0, 4, (2, 400))
    >>> p = np.column_stack([2 * np.cos(t), 2 * np.sin(t), z])
    >>> f = fit(p); round(f.params["radius"], 9), round(abs(f.params["axis"][2]), 9)
    (2.0, 1.0)
    >>> fit(np.zeros((3, 3))).ok
    False
    """
    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    bad = invalid_input("cylinder", points, MIN_POINTS)
    if bad is not None:
        return bad
    if guess is None:
        normals = estimate_normals(points) if normals is None else np.asarray(normals, dtype=np.float64)
        axis = perpendicular_axis(normals)
        centre = axis_point_from_normals(points, normals, axis)
        if centre is None:
            return PrimitiveFit.failed("cylinder", "the normals are parallel: a plane, not a cylinder", n)
        radius = float(np.mean(axis_distances(points, centre, axis)))
    else:
        axis, centre, radius = guess["axis"], guess["axis_point"], guess["radius"]
    try:
        f = fit_cylinder(points, axis, centre, radius, max_points=20_000)
    except (VoxInspectError, np.linalg.LinAlgError) as exc:
        return PrimitiveFit.failed("cylinder", str(exc), n)
    return PrimitiveFit("cylinder", True, {"axis_point": f.center, "axis": f.axis, "radius": f.radius}, f.rms, n)
