"""Fitting kernels, one per surface type (see README.md in this folder): plane, cylinder, cone, sphere, torus.

``fit_primitive(kind, points)`` dispatches to the kernel; every kernel returns a :class:`PrimitiveFit` and never
raises on data (a failed fit has ``ok=False`` and a ``reason``). The numeric cores the segmentation, the matching
and the measurement share live beside them: ``plane.fit_plane``, ``cylinder.fit_cylinder`` (raising
``VoxInspectError`` on degenerate input, for the stages' own error handling), ``circle`` (2-D Kåsa, Taubin,
LM circle), ``sphere.algebraic_sphere``, ``lm`` (the one Levenberg–Marquardt driver) and ``revolution`` (normals,
axes of surfaces of revolution, normalised coordinates).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

KINDS = ("plane", "cylinder", "cone", "sphere", "torus")


@dataclass(frozen=True)
class PrimitiveFit:
    """The result of a kernel: ``kind``, ``ok``, ``params`` (see README), ``rms`` of the orthogonal residuals,
    the number ``n`` of points fitted, and ``reason`` when ``ok`` is False.

    >>> PrimitiveFit.failed("sphere", "only 2 points", 2).ok
    False
    """

    kind: str
    ok: bool
    params: dict = field(default_factory=dict)
    rms: float = float("inf")
    n: int = 0
    reason: str = ""

    @staticmethod
    def failed(kind: str, reason: str, n: int = 0) -> "PrimitiveFit":
        return PrimitiveFit(kind, False, {}, float("inf"), int(n), reason)

    def residuals(self, points: np.ndarray) -> np.ndarray:
        """Signed orthogonal distances of ``points`` to this surface (NaN for a failed fit)."""
        if not self.ok:
            return np.full(len(points), np.nan)
        return kernel(self.kind).residuals(self.params, np.asarray(points, dtype=np.float64))

    def to_json(self) -> dict:
        """The ``segments.json`` parameters of this surface (angles in degrees as ``half_angle``)."""
        out = {}
        for k, v in self.params.items():
            if k == "half_angle":
                out[k] = float(np.degrees(v))
            elif isinstance(v, np.ndarray):
                out[k] = [float(x) for x in v]
            else:
                out[k] = float(v)
        return out


def invalid_input(kind: str, points: np.ndarray, min_points: int) -> PrimitiveFit | None:
    """The failed fit for input no surface can be fitted to (too few, non-finite, equal or collinear points),
    else None.

    >>> invalid_input("cone", np.zeros((20, 3)), 8).reason
    'all points are equal'
    """
    n = len(points)
    if points.ndim != 2 or points.shape[1] != 3:
        return PrimitiveFit.failed(kind, f"points must be (N, 3), got {points.shape}", n)
    if n < min_points:
        return PrimitiveFit.failed(kind, f"a {kind} needs at least {min_points} points, got {n}", n)
    if not np.all(np.isfinite(points)):
        return PrimitiveFit.failed(kind, "non-finite coordinates", n)
    sample = points[:: max(1, n // 20_000)]
    sv = np.linalg.svd(sample - sample.mean(axis=0), compute_uv=False)
    if sv[0] <= 0:
        return PrimitiveFit.failed(kind, "all points are equal", n)
    if sv[1] <= 1e-9 * sv[0]:
        return PrimitiveFit.failed(kind, "the points are collinear", n)
    return None


def kernel(kind: str):
    """The kernel module of ``kind`` (plane, cylinder, cone, sphere, torus)."""
    from freecad_voxinspect.primitives import cone, cylinder, plane, sphere, torus

    modules = {"plane": plane, "cylinder": cylinder, "cone": cone, "sphere": sphere, "torus": torus}
    if kind not in modules:
        raise ValueError(f"unknown primitive type {kind!r} (one of {', '.join(KINDS)})")
    return modules[kind]


def fit_primitive(kind: str, points: np.ndarray, normals: np.ndarray | None = None, guess=None) -> PrimitiveFit:
    """Fit the primitive ``kind`` to ``points`` (N, 3); ``normals`` (N, 3) optional (estimated when needed).

    >>> t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    >>> p = np.column_stack([np.cos(t), np.sin(t), np.zeros_like(t)]) * 3.0
    >>> p = np.vstack([p, [[0, 0, 3.0], [0, 0, -3.0]]])
    >>> round(fit_primitive("sphere", p).params["radius"], 6)
    3.0
    """
    return kernel(kind).fit(np.asarray(points, dtype=np.float64), normals=normals, guess=guess)
