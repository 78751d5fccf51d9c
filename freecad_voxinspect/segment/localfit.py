"""Local plane fit per voxel [thesis Ch. 3 §2.2, eqs 3.5–3.6], vectorised.

The SVD of each voxel's centred points equals the eigen-decomposition of its 3×3 moment matrix, so we
accumulate first and second moments with one pass of segment sums (CSR order) and run one batched ``eigh``:
no Python loop over voxels. Moments are taken about each voxel's corner for numerical safety. The smallest
eigenvalue is the mean squared orthogonal residual (the "variance" thresholded next); voxels with fewer than
``min_points`` points, or whose points lie on a line (a line scanner's single scan line), are flagged sparse.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from freecad_voxinspect.segment.voxel import VoxelGrid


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


def symmetric_eigen3(cov: np.ndarray) -> tuple:
    """Eigenvalues (ascending) of many symmetric 3×3 matrices and the unit eigenvector of the smallest, in
    closed form (Smith's trigonometric solution; the eigenvector as the largest cross product of two rows of
    A − λ₁I). ``np.linalg.eigh`` costs ~2 µs per matrix in LAPACK call overhead: 70 ms for 30 000 voxels.
    Exact to rounding relative to the largest eigenvalue, which is all a residual variance needs."""
    a00, a11, a22 = cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2]
    a01, a02, a12 = cov[:, 0, 1], cov[:, 0, 2], cov[:, 1, 2]
    q = (a00 + a11 + a22) / 3.0
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = np.sqrt((b00 ** 2 + b11 ** 2 + b22 ** 2 + 2.0 * (a01 ** 2 + a02 ** 2 + a12 ** 2)) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    det = (b00 * (b11 * b22 - a12 * a12) - a01 * (a01 * b22 - a12 * a02) + a02 * (a01 * a12 - b11 * a02))
    phi = np.arccos(np.clip(det / (2.0 * safe ** 3), -1.0, 1.0)) / 3.0
    largest = q + 2.0 * p * np.cos(phi)
    smallest = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    w = np.column_stack([smallest, 3.0 * q - largest - smallest, largest])
    w.sort(axis=1)
    m = cov - smallest[:, None, None] * np.eye(3)
    crosses = np.stack([np.cross(m[:, 0], m[:, 1]), np.cross(m[:, 0], m[:, 2]), np.cross(m[:, 1], m[:, 2])], axis=1)
    norms = np.einsum("vkj,vkj->vk", crosses, crosses)
    best = np.argmax(norms, axis=1)
    normal = crosses[np.arange(len(cov)), best]
    length = np.sqrt(norms[np.arange(len(cov)), best])
    degenerate = length <= 1e-300
    normal = np.where(degenerate[:, None], np.array([0.0, 0.0, 1.0]),
                      normal / np.where(degenerate, 1.0, length)[:, None])
    return w, normal


def local_fits(points: np.ndarray, grid: VoxelGrid, min_points: int = 6,
               sorted_points: np.ndarray | None = None) -> LocalFits:
    """Fit a least-squares plane in every occupied voxel (``sorted_points`` = ``points[grid.order]`` if at hand)."""
    offsets = grid.offsets
    count = np.diff(offsets).astype(np.float64)
    starts = offsets[:-1]
    corner = grid.origin + grid.coords() * grid.size  # (V, 3)
    if sorted_points is None:
        sorted_points = np.take(points, grid.order, axis=0)
    counts = np.diff(offsets)
    q = np.empty((3, len(sorted_points)))  # (3, N): contiguous coordinate rows for the products
    for a in range(3):  # per coordinate: no (N, 3) temporaries
        np.subtract(sorted_points[:, a], np.repeat(corner[:, a], counts), out=q[a])
    mean_local = np.column_stack([np.add.reduceat(q[a], starts) for a in range(3)]) / count[:, None]
    cov = np.empty((len(count), 3, 3))
    for a in range(3):
        for b in range(a, 3):
            s = np.add.reduceat(q[a] * q[b], starts)
            cov[:, a, b] = cov[:, b, a] = s / count - mean_local[:, a] * mean_local[:, b]
    del q
    w, normal = symmetric_eigen3(cov)
    w = np.maximum(w, 0.0)
    centroid = mean_local + corner
    # a voxel whose points lie on a line (one scan line of a line scanner crossing it) has no plane: its
    # "variance" is ~0 whatever the noise, so it would fake a noise-free scan; it counts as sparse
    collinear = w[:, 1] <= COLLINEAR ** 2 * w[:, 2]
    return LocalFits(count.astype(np.int64), centroid, cov, normal, w[:, 0], w, (count < min_points) | collinear)


COLLINEAR = 0.02  # width / length ratio (√λ₂/√λ₃) below which a voxel's points count as a line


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


ISOTROPIC = 0.2           # a dense voxel whose smallest eigenvalue is this share of its largest fills a volume …
NOISE_SHARE = 0.5         # … and a cloud with this share of its points in such voxels …
NOISE_MIN_VOXELS = 1000   # … over at least this many dense voxels is volume-filling noise


def noise_voxels(fits: LocalFits) -> np.ndarray | None:
    """Voxels of a cloud drowned in volume-filling noise (outliers spread through the part's box), or None.

    A surface seen in a voxel is flat or at most curved or edged: its smallest eigenvalue is far below its
    largest (a plane ~σ²/h², a cylinder of radius r ≥ h ~(h/8r)², an edge voxel < 0.2). A voxel filled with
    uniform noise is isotropic (λ₁ ≈ λ₃). Only corner voxels of a surface come near that, a few per cent of a
    fine grid (the latching lever: 0.3–1.6 %); a cloud with ≥ ``NOISE_SHARE`` of its points in isotropic voxels
    over ≥ ``NOISE_MIN_VOXELS`` dense voxels is noise-dominated (the lever plus 9× uniform outliers: 85 %), and
    its isotropic voxels (True) take no part in the point-level region growing: a growth would otherwise walk
    from noise point to noise point through the whole box. Coarse grids (sparse clouds: a few hundred voxels,
    each holding corners and curves) are never judged so: None."""
    dense = ~fits.sparse
    if int(dense.sum()) < NOISE_MIN_VOXELS:
        return None
    w = fits.eigenvalues
    iso = dense & (w[:, 0] >= ISOTROPIC * w[:, 2])
    if fits.count[iso].sum() < NOISE_SHARE * fits.count.sum():
        return None
    return iso
