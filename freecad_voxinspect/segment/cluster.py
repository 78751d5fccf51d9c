"""Region growing + hierarchical clustering of planar voxels [thesis Ch. 3 §2.5, eqs 3.7–3.8] and the
Intrinsic Reference System [§3].

1. The set S of plane directions is built on the fly: voxels are visited from the most planar; a normal n whose
   L2 orientation norm 1 − |n·a| exceeds ε for every a in S becomes a new direction (eq 3.8). Each direction is
   then re-estimated as the mean of its members and members are re-assigned (two rounds), so S describes the
   part's real plane directions rather than the first voxels seen. |n·a| is used because a voxel fit has no sign.
2. Region growing on the 26-neighbour adjacency: two planar voxels are joined when they share the direction in
   S, agree pairwise (1 − |nᵢ·nⱼ| ≤ ε) and each centroid lies within δ of the other's plane. The offset test is
   what separates parallel planes: the two walls of a 0.8 mm shell are never joined (Fig 20).
3. Each connected component is a plane cluster; its moments are merged from its voxels. A component whose
   median voxel normal deviates more than ``max_spread_deg`` from its mean is not a plane (a strip of a
   cylinder whose voxels look flat): it is handed back as curved. Single members tilted more than
   ``max_outlier_deg`` (edge voxels that passed the threshold) leave the cluster; the refinement places their
   points.
4. IRS: the first axis is the most populated direction, the second the most populated direction orthogonal to it
   (within ``orthogonal_tol``), the third completes a right-handed frame.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from freecad_voxinspect.segment.localfit import LocalFits, aggregate
from freecad_voxinspect.segment.voxel import VoxelGrid


@dataclass(frozen=True)
class PlaneClusters:
    """Voxel labels (-1 = not in a plane cluster) and per-cluster plane fits from merged moments."""

    voxel_label: np.ndarray   # (V,)
    normal: np.ndarray        # (C, 3)
    centroid: np.ndarray      # (C, 3)
    rms: np.ndarray           # (C,)
    count: np.ndarray         # (C,) points
    direction: np.ndarray     # (C,) index into ``directions``
    directions: np.ndarray    # (D, 3) the set S
    direction_population: np.ndarray  # (D,) planar voxels per direction
    rejected_voxels: np.ndarray  # voxels of components rejected as curved


def _row_sums(labels: np.ndarray, rows: np.ndarray, n: int) -> np.ndarray:
    """Per-label sums of (M, 3) rows (three bincounts: several times faster than ``np.add.at``)."""
    return np.column_stack([np.bincount(labels, weights=rows[:, k], minlength=n) for k in range(3)])


def direction_set(normals: np.ndarray, priority: np.ndarray, eps: float, rounds: int = 2) -> tuple:
    """The set S of directions (eq 3.8) and each normal's direction index."""
    n = len(normals)
    label = np.full(n, -1, dtype=np.int64)
    dirs = []
    visit = np.argsort(priority, kind="stable")
    cursor = 0
    while True:
        while cursor < n and label[visit[cursor]] >= 0:
            cursor += 1
        if cursor >= n:
            break
        a = normals[visit[cursor]]
        free = label < 0
        close = free & (1.0 - np.abs(normals @ a) <= eps)
        close[visit[cursor]] = True
        label[close] = len(dirs)
        dirs.append(a)
    dirs = np.array(dirs) if dirs else np.zeros((0, 3))
    for _ in range(rounds):
        if len(dirs) == 0:
            break
        sign = np.sign(np.einsum("ij,ij->i", normals, dirs[label]))
        sign[sign == 0] = 1
        acc = _row_sums(label, normals * sign[:, None], len(dirs))
        norm = np.linalg.norm(acc, axis=1)
        keep = norm > 0
        dirs = np.where(keep[:, None], acc / np.maximum(norm, 1e-300)[:, None], dirs)
        dots = np.abs(normals @ dirs.T)
        best = np.argmax(dots, axis=1)
        # a normal keeps its direction unless another one is strictly closer and within ε
        ok = 1.0 - dots[np.arange(n), best] <= eps
        label = np.where(ok, best, label)
    return dirs, label


NOISE_MIN_POINTS = 30    # voxels with at least this many points widen the spread limits by their normal noise …
NOISE_SPREAD_CAP = 4.0   # … up to this many degrees


def cluster_planes(grid: VoxelGrid, fits: LocalFits, planar: np.ndarray, eps: float = 0.01,
                   delta: float = 0.02, max_spread_deg: float = 1.5, max_outlier_deg: float = 2.0,
                   min_voxels: int = 1) -> PlaneClusters:
    """Cluster planar voxels into planes (see module docstring); ``delta`` is the offset tolerance in mm."""
    V = len(fits.count)
    idx = np.flatnonzero(planar)
    voxel_label = np.full(V, -1, dtype=np.int64)
    if len(idx) == 0:
        empty = np.zeros((0, 3))
        return PlaneClusters(voxel_label, empty, empty, np.zeros(0), np.zeros(0, int), np.zeros(0, int),
                             empty, np.zeros(0, int), np.zeros(0, int))
    normals = fits.normal[idx]
    dirs, dlab = direction_set(normals, fits.variance[idx], eps)
    dir_of = np.full(V, -1, dtype=np.int64)
    dir_of[idx] = dlab
    pairs = grid.adjacency(idx)
    a, b = pairs[:, 0], pairs[:, 1]
    na, nb = fits.normal[a], fits.normal[b]
    ca, cb = fits.centroid[a], fits.centroid[b]
    same_dir = dir_of[a] == dir_of[b]
    agree = 1.0 - np.abs(np.einsum("ij,ij->i", na, nb)) <= eps
    diff = cb - ca
    near = (np.abs(np.einsum("ij,ij->i", diff, na)) <= delta) & (np.abs(np.einsum("ij,ij->i", diff, nb)) <= delta)
    keep = same_dir & agree & near
    graph = coo_matrix((np.ones(int(keep.sum())), (a[keep], b[keep])), shape=(V, V))
    _, comp = connected_components(graph, directed=False)
    comp_of_planar = comp[idx]
    uniq, inverse = np.unique(comp_of_planar, return_inverse=True)
    labels = inverse.astype(np.int64)
    C = len(uniq)
    nvox = np.bincount(labels, minlength=C)
    # angular spread of member normals around the component's mean direction
    ref = dirs[dlab]
    sign = np.sign(np.einsum("ij,ij->i", normals, ref))
    sign[sign == 0] = 1
    oriented = normals * sign[:, None]
    acc = _row_sums(labels, oriented, C)
    mean_dir = acc / np.maximum(np.linalg.norm(acc, axis=1), 1e-300)[:, None]
    cosang = np.clip(np.einsum("ij,ij->i", oriented, mean_dir[labels]), -1, 1)
    angle = np.degrees(np.arccos(cosang))
    # robust spread: the median member angle (a few tilted edge voxels must not condemn a real plane)
    order = np.lexsort((angle, labels))
    starts = np.r_[0, np.cumsum(nvox)[:-1]]
    spread = angle[order][starts + nvox // 2]
    # the angles a voxel's normal scatters by from noise alone: var(tilt) ≈ λ0/(n·λk) for each in-plane
    # eigenvalue λk — a noisy face seen at grazing incidence, cut by the voxels in thin slices, scatters by
    # several degrees although it is flat (the drafted side walls of a moulded box). Only where a voxel holds
    # enough points for that estimate (sparse clouds: small, curved voxels), at most NOISE_SPREAD_CAP degrees,
    # and computed only for the components and members the fixed limits would reject (most clouds: none)
    noise = np.zeros(len(idx))
    spread_limit = np.full(C, float(max_spread_deg))
    need = ((spread > max_spread_deg)[labels] | (angle > max_outlier_deg)) & (fits.count[idx] >= NOISE_MIN_POINTS)
    if need.any():
        lam = np.linalg.eigvalsh(fits.covariance[idx[need]])
        tilt = np.sqrt(lam[:, 0] / fits.count[idx[need]] * (1.0 / np.maximum(lam[:, 1], 1e-300)
                                                              + 1.0 / np.maximum(lam[:, 2], 1e-300)))
        noise[need] = np.minimum(np.degrees(tilt), NOISE_SPREAD_CAP / 2.0)
        nsorted = noise[np.lexsort((noise, labels))]
        spread_limit = np.maximum(spread_limit, 2.0 * nsorted[starts + nvox // 2])
    good = (spread <= spread_limit) & (nvox >= min_voxels)
    rejected = idx[~good[labels]]
    outlier = good[labels] & (angle > np.maximum(max_outlier_deg, 3.0 * noise))  # tilted members leave, the plane stays
    labels = np.where(outlier, -1, labels)
    rejected = np.concatenate([rejected, idx[outlier]])
    remap = np.full(C, -1, dtype=np.int64)
    remap[good] = np.arange(int(good.sum()))
    voxel_label[idx] = np.where(labels >= 0, remap[np.maximum(labels, 0)], -1)
    Cg = int(good.sum())
    count, centroid, cov = aggregate(fits, voxel_label, Cg)
    w, v = np.linalg.eigh(cov) if Cg else (np.zeros((0, 3)), np.zeros((0, 3, 3)))
    normal = v[:, :, 0] if Cg else np.zeros((0, 3))
    rms = np.sqrt(np.maximum(w[:, 0], 0)) if Cg else np.zeros(0)
    cdir = np.zeros(Cg, dtype=np.int64)
    if Cg:
        member = np.flatnonzero(voxel_label >= 0)
        first = np.full(Cg, -1, dtype=np.int64)
        first[voxel_label[member][::-1]] = member[::-1]
        cdir = dir_of[first]
    population = np.bincount(dlab, minlength=len(dirs))
    return PlaneClusters(voxel_label, normal, centroid, rms, count.astype(np.int64), cdir, dirs, population,
                         rejected)


def intrinsic_reference_system(directions: np.ndarray, population: np.ndarray,
                               orthogonal_tol: float = 0.1, fallback: np.ndarray | None = None) -> np.ndarray:
    """IRS rows = axes: the most populated direction, then the most populated one orthogonal to it, then
    their cross product. Falls back to the principal axes of ``fallback`` points when S is too poor."""
    order = np.argsort(-np.asarray(population), kind="stable")
    axes = []
    for i in order:
        d = directions[i] / np.linalg.norm(directions[i])
        if all(abs(float(d @ a)) <= orthogonal_tol for a in axes):
            axes.append(d)
        if len(axes) == 2:
            break
    if len(axes) < 2:
        if fallback is None or len(fallback) < 3:
            return np.eye(3)
        centred = fallback - fallback.mean(axis=0)
        _, _, vt = np.linalg.svd(centred[:: max(1, len(centred) // 50000)], full_matrices=False)
        if axes:
            second = vt[0] - (vt[0] @ axes[0]) * axes[0]
            if np.linalg.norm(second) < 0.5:
                second = vt[1] - (vt[1] @ axes[0]) * axes[0]
            axes.append(second / np.linalg.norm(second))
        else:
            axes = [vt[0], vt[1]]
    x = axes[0]
    y = axes[1] - (axes[1] @ x) * x
    y /= np.linalg.norm(y)
    return np.vstack([x, y, np.cross(x, y)])
