"""Cylinder kernel: the geometric Levenberg–Marquardt fit of ``fit.fit_cylinder`` (the one cylinder estimator
of the project) behind the common kernel interface, with a first guess from the normals when none is given
(the axis all normals are perpendicular to, the meeting point of the projected normal lines). Residual:
distance from the axis minus the radius.
"""

from __future__ import annotations

import numpy as np

from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.segment.fit import axis_distances, fit_cylinder
from freecad_voxinspect.primitives import PrimitiveFit, invalid_input
from freecad_voxinspect.primitives.revolution import axis_point_from_normals, estimate_normals, perpendicular_axis

MIN_POINTS = 6


def residuals(params: dict, points: np.ndarray) -> np.ndarray:
    """Signed distances of ``points`` to the cylinder (axis_point, axis, radius).

    >>> residuals({"axis_point": np.zeros(3), "axis": np.array([0, 0, 1.0]), "radius": 1.0}, np.array([[3.0, 0, 5]]))
    array([2.])
    """
    return axis_distances(points, params["axis_point"], params["axis"]) - params["radius"]


def fit(points: np.ndarray, normals: np.ndarray | None = None, guess: dict | None = None) -> PrimitiveFit:
    """Least-squares cylinder; ``guess`` (axis, axis_point, radius) or a first guess from the normals.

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
