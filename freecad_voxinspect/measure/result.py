"""Plain data crossing the measurement boundary: the points of one nominal face in, a Measurement out.

A measurement that cannot be made (too few points, degenerate geometry, unsupported characteristic) is
not an exception for the caller: it is a ``Measurement`` with ``value=None`` and a ``reason`` a user can
read, so the inspection carries on and the verdict becomes "not measured" — never a wrong verdict.
Inside the package, :class:`Degenerate` signals such a case and :func:`guarded` turns it into that result.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from freecad_voxinspect.common.arrays import finite_rows
from freecad_voxinspect.common.errors import InspectionError


@dataclass(frozen=True)
class Measurement:
    """One characteristic's result: value (mm or degrees), expanded uncertainty U (k = 2), the points used,
    every method's result (JSON-ready) and, when ``value`` is None, why."""

    value: float | None
    uncertainty: float | None
    points_used: int
    methods: dict = field(default_factory=dict)
    reason: str = ""

    @property
    def measured(self) -> bool:
        return self.value is not None


@dataclass(frozen=True)
class FacePoints:
    """The points (N,3, CAD coordinates) selected for one nominal face plus that face's nominal parameters
    (``NominalFace.params``: plane normal/point/offset, cylinder axis/center/radius/convex)."""

    name: str
    kind: str
    params: dict
    points: np.ndarray


class Degenerate(InspectionError):
    """The points cannot support the requested measurement (the message says why)."""


def not_measured(reason: str, points_used: int = 0, methods: dict | None = None) -> Measurement:
    """A result without a value."""
    return Measurement(None, None, int(points_used), dict(methods or {}), reason)


def guarded(fn: Callable[..., Measurement]) -> Callable[..., Measurement]:
    """Turn a :class:`Degenerate` raised by ``fn`` into a not-measured result carrying its message."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs) -> Measurement:
        try:
            return fn(*args, **kwargs)
        except Degenerate as exc:
            return not_measured(str(exc))

    return wrapper


MAX_POINTS = 200_000
"""Faces with more points are thinned by a regular stride (the instrument term dominates U long before)."""


def as_points(face: FacePoints, minimum: int, what: str) -> np.ndarray:
    """The face's points as a finite float64 (N,3) array with at least ``minimum`` rows (thinned by a stride
    to at most MAX_POINTS), else Degenerate."""
    pts = np.asarray(face.points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise Degenerate(f"{face.name}: points must be an (N,3) array, got shape {pts.shape}")
    finite = finite_rows(pts)
    if not finite.all():
        pts = pts[finite]
    if len(pts) > MAX_POINTS:
        pts = pts[:: -(-len(pts) // MAX_POINTS)]
    if len(pts) < minimum:
        raise Degenerate(f"{face.name}: only {len(pts)} points (at least {minimum} needed for {what})")
    return pts


def fnum(x) -> float | None:
    """A JSON-ready float (None for None/NaN/inf)."""
    if x is None:
        return None
    x = float(x)
    return x if np.isfinite(x) else None
