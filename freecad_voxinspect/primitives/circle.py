"""Circle fits on 2-D projections [thesis Ch. 3 §2.3, Figs 23–26]: Kasa, Taubin and LM(Kasa).

Kasa (1976) is the fastest algebraic fit but is biased towards small radii on short noisy arcs; Taubin (1991)
is nearly unbiased; LM(Kasa) uses Kasa as the first guess of a Levenberg–Marquardt geometric fit, so it is
both robust to the start and unbiased. All three take (N, 2) points and return centre, radius and the rms of
the geometric residuals |p − c| − R.

The one circle kernel of the project: the segmentation's IRS first guess (``segment/cylinders.py``), the torus
kernel's meridian circle and the measurement's cylinder start (``measure/fitting.py``) use it. These 2-D fits raise
:class:`VoxInspectError` on degenerate input (fewer than 3, equal or collinear points); they are not
``PrimitiveFit`` kernels (those take 3-D points).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from freecad_voxinspect.common.errors import VoxInspectError


@dataclass(frozen=True)
class CircleFit:
    """Circle of ``radius`` around ``center`` (2,); ``rms`` of the geometric residuals."""

    center: np.ndarray
    radius: float
    rms: float


def _check(xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) < 3:
        raise VoxInspectError(f"a circle fit needs at least 3 points in 2-D, got shape {xy.shape}")
    sv = np.linalg.svd(xy - xy.mean(axis=0), compute_uv=False)
    if sv[1] <= 1e-12 * max(sv[0], 1e-300):
        raise VoxInspectError("the points are collinear (or equal): no circle")
    return xy


def _result(xy: np.ndarray, center: np.ndarray, radius: float) -> CircleFit:
    res = np.linalg.norm(xy - center, axis=1) - radius
    return CircleFit(np.asarray(center, dtype=np.float64), float(radius), float(np.sqrt(np.mean(res ** 2))))


def kasa(xy: np.ndarray) -> CircleFit:
    """Kasa's algebraic fit: linear least squares on x² + y² + D·x + E·y + F = 0 (in centred coordinates).

    Parameters
    ----------
    xy : (N, 2) array_like
        N ≥ 3 points, not collinear.

    Returns
    -------
    CircleFit

    Raises
    ------
    VoxInspectError
        Fewer than 3, equal or collinear points.

    >>> t = np.linspace(0, np.pi, 7)
    >>> c = kasa(np.column_stack([1 + 2 * np.cos(t), -1 + 2 * np.sin(t)]))
    >>> np.round(c.center, 12).tolist(), round(c.radius, 12)
    ([1.0, -1.0], 2.0)
    """
    xy = _check(xy)
    m = xy.mean(axis=0)
    d = xy - m
    A = np.column_stack([d, np.ones(len(d))])
    b = -(d ** 2).sum(axis=1)
    sol, *_ = np.linalg.lstsq(A, b, rcond=None)
    c = -0.5 * sol[:2]
    r2 = c @ c - sol[2]
    if not np.isfinite(r2) or r2 <= 0:
        raise VoxInspectError("the points do not define a circle (collinear?)")
    return _result(xy, c + m, float(np.sqrt(r2)))


def taubin(xy: np.ndarray) -> CircleFit:
    """Taubin's algebraic fit (SVD form of Chernov's implementation); parameters as :func:`kasa`.

    >>> t = np.linspace(0, 1, 9)
    >>> round(taubin(np.column_stack([3 * np.cos(t), 3 * np.sin(t)])).radius, 12)
    3.0
    """
    xy = _check(xy)
    m = xy.mean(axis=0)
    d = xy - m
    z = (d ** 2).sum(axis=1)
    zmean = z.mean()
    if zmean <= 0:
        raise VoxInspectError("all points are equal: no circle")
    z0 = (z - zmean) / (2.0 * np.sqrt(zmean))
    _, _, vt = np.linalg.svd(np.column_stack([z0, d]), full_matrices=False)
    a = vt[2].copy()
    a0 = a[0] / (2.0 * np.sqrt(zmean))
    a3 = -zmean * a0
    if abs(a0) < 1e-300:
        raise VoxInspectError("the points do not define a circle (collinear?)")
    c = -a[1:3] / a0 / 2.0
    r = np.sqrt(a[1] ** 2 + a[2] ** 2 - 4 * a0 * a3) / abs(a0) / 2.0
    return _result(xy, c + m, float(r))


def lm_circle(xy: np.ndarray, center0: np.ndarray, radius0: float) -> CircleFit:
    """Geometric (orthogonal distance) circle fit by Levenberg–Marquardt from a first guess.

    Parameters
    ----------
    xy : (N, 2) array_like
    center0 : (2,) array_like
    radius0 : float
        First guess (e.g. :func:`kasa`'s).

    Returns
    -------
    CircleFit

    >>> t = np.linspace(0, 2, 12)
    >>> round(lm_circle(np.column_stack([np.cos(t), np.sin(t)]), [0.1, 0.0], 1.2).radius, 9)
    1.0
    """
    xy = _check(xy)
    scale = max(float(radius0), 1e-9)
    origin = np.asarray(center0, dtype=np.float64)
    local = (xy - origin) / scale

    def residuals(x):
        return np.hypot(local[:, 0] - x[0], local[:, 1] - x[1]) - x[2]

    def jac(x):
        dx, dy = local[:, 0] - x[0], local[:, 1] - x[1]
        r = np.maximum(np.hypot(dx, dy), 1e-300)
        return np.column_stack([-dx / r, -dy / r, -np.ones(len(r))])

    sol = least_squares(residuals, np.array([0.0, 0.0, 1.0]), jac=jac, method="lm", xtol=1e-14, ftol=1e-14)
    return _result(xy, origin + sol.x[:2] * scale, abs(float(sol.x[2])) * scale)


def lm_kasa(xy: np.ndarray) -> CircleFit:
    """LM(Kasa): Kasa's fit as the first guess of the geometric LM fit (the thesis' choice).

    >>> t = np.linspace(0, 2, 12)
    >>> round(lm_kasa(np.column_stack([5 + np.cos(t), np.sin(t)])).radius, 9)
    1.0
    """
    first = kasa(xy)
    return lm_circle(xy, first.center, first.radius)
