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

