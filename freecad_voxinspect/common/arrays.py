"""Fast reductions over (N, 3) point arrays.

numpy reduces a C-ordered (N, 3) array along axis 0 (or rows along axis 1) with a strided inner loop that is
5–8× slower than a BLAS product or three contiguous passes (measured on this machine: ``mean(axis=0)`` of 10^6
points 18.7 ms, ``ones @ p`` 2.5 ms). The point-scale passes of reading, segmentation and fitting use these.
"""

from __future__ import annotations

import numpy as np


def centroid(points: np.ndarray) -> np.ndarray:
    """Mean of the rows, by one matrix–vector product."""
    return np.ones(len(points)) @ points / len(points)


def bounds(points: np.ndarray) -> tuple:
    """(lo, hi) per column, one contiguous pass per column."""
    lo = np.array([points[:, i].min() for i in range(points.shape[1])])
    hi = np.array([points[:, i].max() for i in range(points.shape[1])])
    return lo, hi


def finite_rows(points: np.ndarray) -> np.ndarray:
    """Rows whose every entry is finite (a NaN or ±inf entry makes the row sum non-finite; so do coordinates
    near 1e308, which no scan has)."""
    with np.errstate(invalid="ignore", over="ignore"):
        return np.isfinite(points @ np.ones(points.shape[1]))



def orthonormal_frame(axis: np.ndarray) -> tuple:
    """Two unit vectors (e1, e2) completing ``axis`` to a right-handed orthonormal frame (e1, e2, axis).

    The one frame helper of the project (segmentation, kernels, measurement, nominal sampling): e1 is
    ``axis × ê`` normalised, ê the coordinate axis least aligned with ``axis`` (the first of equals);
    e2 = axis × e1. (Measurement seams — the azimuth origin of non-periodic cone and torus coordinates, the
    symmetry cells — follow e1, so this choice is part of the measured numbers.)

    Parameters
    ----------
    axis : (3,) array_like
        A direction (normalised here; must be non-zero and finite).

    Returns
    -------
    (e1, e2) : tuple of (3,) ndarray

    >>> e1, e2 = orthonormal_frame([0, 0, 2.0])
    >>> e1.tolist(), e2.tolist()
    ([0.0, 1.0, 0.0], [-1.0, 0.0, 0.0])
    >>> bool(np.isclose(np.linalg.det(np.array([e1, e2, [0, 0, 1.0]])), 1.0))
    True
    """
    u = np.asarray(axis, dtype=np.float64)
    u = u / np.linalg.norm(u)
    e1 = np.cross(u, np.eye(3)[int(np.argmin(np.abs(u)))])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(u, e1)


MAD_SCALE = 1.4826
"""σ of a normal distribution per median absolute deviation (1 / Φ⁻¹(3/4))."""


def mad_scale(values: np.ndarray) -> float:
    """Robust standard deviation 1.4826·median(|v − median(v)|) (no floor: callers apply theirs).

    Parameters
    ----------
    values : array_like
        Residuals (any shape; flattened). Must not be empty.

    Returns
    -------
    float

    >>> mad_scale([1.0, 2.0, 3.0, 4.0, 100.0])
    1.4826
    """
    v = np.asarray(values, dtype=np.float64)
    return float(MAD_SCALE * np.median(np.abs(v - np.median(v))))
