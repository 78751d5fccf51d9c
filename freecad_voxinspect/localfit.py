"""Local plane fit per voxel [thesis Ch. 3 §2.2, eqs 3.5–3.6], vectorised.

The SVD of each voxel's centred points equals the eigen-decomposition of its 3×3 moment matrix, so we
accumulate first and second moments with one pass of segment sums (CSR order) and run one batched ``eigh``:
no Python loop over voxels. Moments are taken about each voxel's corner for numerical safety. The smallest
eigenvalue is the mean squared orthogonal residual (the "variance" thresholded next); voxels with fewer than
``min_points`` points are flagged sparse.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from freecad_voxinspect.voxel import VoxelGrid


@dataclass(frozen=True)
class LocalFits:
    """Per occupied voxel: point count, centroid, covariance, unit normal, residual variance, sparse flag."""

    count: np.ndarray        # (V,)
    centroid: np.ndarray     # (V, 3)
    covariance: np.ndarray   # (V, 3, 3)
    normal: np.ndarray       # (V, 3) eigenvector of the smallest eigenvalue
    variance: np.ndarray     # (V,) smallest eigenvalue: mean squared distance to the local plane
    eigenvalues: np.ndarray  # (V, 3) ascending
    sparse: np.ndarray       # (V,) bool

    @property
    def offset(self) -> np.ndarray:
        """Plane offsets normal·centroid."""
        return np.einsum("ij,ij->i", self.normal, self.centroid)


def local_fits(points: np.ndarray, grid: VoxelGrid, min_points: int = 6) -> LocalFits:
    """Fit a least-squares plane in every occupied voxel."""
    order, offsets = grid.order, grid.offsets
    count = np.diff(offsets).astype(np.float64)
    starts = offsets[:-1]
    corner = grid.origin + grid.coords() * grid.size  # (V, 3)
    vox = np.repeat(np.arange(len(count)), np.diff(offsets))
    q = points[order] - corner[vox]
    del vox
    s1 = np.add.reduceat(q, starts, axis=0)
    mean_local = s1 / count[:, None]
    cov = np.empty((len(count), 3, 3))
    for a in range(3):
        for b in range(a, 3):
            s = np.add.reduceat(q[:, a] * q[:, b], starts)
            cov[:, a, b] = cov[:, b, a] = s / count - mean_local[:, a] * mean_local[:, b]
    del q
    w, v = np.linalg.eigh(cov)
    w = np.maximum(w, 0.0)
    normal = v[:, :, 0]
    centroid = mean_local + corner
    return LocalFits(count.astype(np.int64), centroid, cov, normal, w[:, 0], w, count < min_points)


def aggregate(fits: LocalFits, labels: np.ndarray, n_labels: int) -> tuple:
    """Merge voxel moments per label (≥ 0): (count (L,), centroid (L,3), covariance (L,3,3))."""
    ok = labels >= 0
    lab = labels[ok]
    n = fits.count[ok].astype(np.float64)
    m = fits.centroid[ok]
    total = np.bincount(lab, weights=n, minlength=n_labels)
    safe = np.maximum(total, 1e-300)
    centre = np.column_stack([np.bincount(lab, weights=n * m[:, i], minlength=n_labels) for i in range(3)]) / safe[:, None]
    d = m - centre[lab]
    cov = np.zeros((n_labels, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            s = np.bincount(lab, weights=n * (fits.covariance[ok, a, b] + d[:, a] * d[:, b]), minlength=n_labels)
            cov[:, a, b] = cov[:, b, a] = s / safe
    return total, centre, cov
