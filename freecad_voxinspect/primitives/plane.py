"""Plane kernel: the total least-squares plane of ``fit.fit_plane`` (the one plane estimator of the project),
behind the common kernel interface. Residual: ``normal·(p − point)``.
"""

from __future__ import annotations

import numpy as np

from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.segment.fit import fit_plane
from freecad_voxinspect.primitives import PrimitiveFit, invalid_input


def residuals(params: dict, points: np.ndarray) -> np.ndarray:
    """Signed distances of ``points`` to the plane (normal, point).

    >>> residuals({"normal": np.array([0, 0, 1.0]), "point": np.zeros(3)}, np.array([[1, 2, 3.0]]))
    array([3.])
    """
    return (points - params["point"]) @ params["normal"]


def fit(points: np.ndarray, normals: np.ndarray | None = None, guess: dict | None = None) -> PrimitiveFit:
    """Total least-squares plane; ``guess`` may hold a ``normal`` that orients the result.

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
