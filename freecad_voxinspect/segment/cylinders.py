"""Curved voxels → cylinders [thesis Ch. 3 §2.3–2.5, Ch. 4 §4, Ch. 6 §1.3].

Curved voxels (not planar, not sparse, plus strips handed back by the plane clustering) are grouped into
26-connected components. In each component cylinders are extracted one after the other:
1. first guess on the IRS projections: the points are projected on the three IRS planes and fitted with
   LM(Kasa); the projection with the minimum residual variance gives the axis (Fig 32 workflow);
2. MLESAC (seeded) when that guess does not explain the points (axis not along the IRS): pairs of voxels give
   an axis n₁×n₂ and a circle through their centroids along their normals (no first-guess axis, Fig 33);
   hypotheses are scored with the MLESAC likelihood (Gaussian inliers + uniform outliers, mixing by EM);
3. the geometric LM cylinder fit refines the winner on its inliers (twice, re-selecting inliers).
A candidate is kept when its rms is within a few noise σ, it has enough inliers and covers a real arc.
Finally cylinders of adjacent voxel sets with coincident axes and equal radius (eq 3.9) are merged.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from freecad_voxinspect.common.arrays import mad_scale, orthonormal_frame
from freecad_voxinspect.primitives.circle import CircleFit, kasa, lm_circle, lm_kasa
from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.primitives.cylinder import CylinderFit, axis_distances, fit_cylinder
from freecad_voxinspect.segment.localfit import LocalFits
from freecad_voxinspect.segment.refine import merged_roots
from freecad_voxinspect.segment.voxel import VoxelGrid


@dataclass(frozen=True)
class CylinderCluster:
    axis: np.ndarray
    center: np.ndarray
    radius: float
    rms: float
    voxels: np.ndarray   # voxel indices whose points mostly lie on the cylinder
    method: str          # "irs" or "mlesac"

    @property
    def axis_point(self) -> np.ndarray:
        """The point on the axis (``center``): the name every cylinder result answers to."""
        return self.center


def mlesac_cost(residuals: np.ndarray, sigma: float, spread: float) -> np.ndarray:
    """Negative log-likelihood of residuals (H, N) under γ·N(0, σ) + (1 − γ)·U(spread), γ by a few EM steps
    per hypothesis (rows)."""
    residuals = np.atleast_2d(residuals)
    g = np.full((len(residuals), 1), 0.5)
    pdf_in = np.exp(-0.5 * (residuals / sigma) ** 2) / (np.sqrt(2 * np.pi) * sigma)
    pdf_out = 1.0 / spread
    for _ in range(4):
        p_in = g * pdf_in / (g * pdf_in + (1 - g) * pdf_out)
        g = np.clip(p_in.mean(axis=1, keepdims=True), 1e-6, 1 - 1e-6)
    return -np.sum(np.log(g * pdf_in + (1 - g) * pdf_out), axis=1)


def mlesac_cylinder(points: np.ndarray, centroids: np.ndarray, normals: np.ndarray, sigma: float,
                    rng: np.random.Generator, iterations: int = 300, batch: int = 32,
                    first_axis: np.ndarray | None = None) -> CylinderFit | None:
    """Best cylinder hypothesis from voxel (centroid, normal) pairs, scored on ``points``; None if none.

    Hypotheses are drawn and scored in vectorised batches; sampling stops early, as in RANSAC, once a pair of
    inliers has been drawn with 99 % probability given the best hypothesis' inlier share."""
    m = len(centroids)
    if m < 2:
        return None
    spread = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) + 1e-9
    best, best_cost, needed, drawn = None, np.inf, iterations, 0
    while drawn < min(iterations, needed):
        i = rng.integers(0, m, batch)
        j = (i + rng.integers(1, m, batch)) % m
        drawn += batch
        if first_axis is not None:
            axis = np.tile(np.asarray(first_axis, dtype=np.float64), (batch, 1))
        else:
            axis = np.cross(normals[i], normals[j])
        nrm = np.linalg.norm(axis, axis=1)
        ok = nrm >= 0.05  # near-parallel normals define no axis
        if not ok.any():
            continue
        i, j, axis = i[ok], j[ok], axis[ok] / nrm[ok, None]
        # project both voxels on the plane ⊥ axis and intersect their normal lines there
        c1 = centroids[i] - np.einsum("ij,ij->i", centroids[i], axis)[:, None] * axis
        c2 = centroids[j] - np.einsum("ij,ij->i", centroids[j], axis)[:, None] * axis
        d1 = normals[i] - np.einsum("ij,ij->i", normals[i], axis)[:, None] * axis
        d2 = normals[j] - np.einsum("ij,ij->i", normals[j], axis)[:, None] * axis
        # c1 + t·d1 = c2 + u·d2 (least squares in 3-D, exact in the plane)
        a11 = np.einsum("ij,ij->i", d1, d1)
        a12 = -np.einsum("ij,ij->i", d1, d2)
        a22 = np.einsum("ij,ij->i", d2, d2)
        r = c2 - c1
        b1, b2 = np.einsum("ij,ij->i", d1, r), -np.einsum("ij,ij->i", d2, r)
        det = a11 * a22 - a12 * a12
        good = np.abs(det) > 1e-9
        if not good.any():
            continue
        t = np.where(good, (b1 * a22 - a12 * b2) / np.where(good, det, 1), 0)
        center = c1 + t[:, None] * d1
        radius = np.linalg.norm(center - c1, axis=1)
        good &= np.isfinite(radius) & (radius > 0) & (radius <= spread * 20)
        if not good.any():
            continue
        axis, center, radius = axis[good], center[good], radius[good]
        d = points[None, :, :] - center[:, None, :]
        along = np.einsum("hnk,hk->hn", d, axis)
        dist = np.sqrt(np.maximum(np.einsum("hnk,hnk->hn", d, d) - along ** 2, 0.0))
        res = dist - radius[:, None]
        cost = mlesac_cost(res, sigma, spread)
        k = int(np.argmin(cost))
        if cost[k] < best_cost:
            best_cost, best = cost[k], (axis[k], center[k], float(radius[k]))
            w = float(np.mean(np.abs(res[k]) <= 3 * sigma))
            if w > 0:
                needed = int(np.ceil(np.log(0.01) / np.log(max(1e-12, 1 - w * w)))) if w < 1 else batch
    if best is None:
        return None
    axis, center, radius = best
    res = axis_distances(points, center, axis) - radius
    return CylinderFit(axis, center, float(radius), float(np.sqrt(np.mean(res ** 2))), res)


def _voxel_positions(grid: VoxelGrid, voxels: np.ndarray) -> np.ndarray:
    """Positions in ``grid.order`` of all points of ``voxels`` (vectorised CSR expansion)."""
    counts = grid.counts[voxels]
    first = np.cumsum(counts) - counts
    return np.arange(int(counts.sum())) - np.repeat(first - grid.offsets[voxels], counts)


def _robust_circle(xy: np.ndarray, sigma: float, fit_circle) -> CircleFit:
    """A circle fit repeated twice on the points within 3 robust σ of the previous one (``fit_circle(xy, prev)``
    with prev None the first time), so points of neighbouring faces in the same component do not bias it."""
    circle = fit_circle(xy, None)
    for _ in range(2):
        res = np.linalg.norm(xy - circle.center, axis=1) - circle.radius
        keep = np.abs(res - np.median(res)) <= max(3 * mad_scale(res), 3 * sigma)
        if keep.sum() < 12:
            break
        circle = fit_circle(xy[keep], circle)
    return circle


def irs_first_guess(points: np.ndarray, irs: np.ndarray, sigma: float) -> tuple:
    """(axis, centre, radius, robust σ) of the LM(Kasa) circle on the IRS projection with minimum variance.

    The projections are ranked by a robust Kasa fit (algebraic, one small linear solve); the geometric LM(Kasa)
    fit, ten times dearer, runs only on those within a factor 2 of the best, which is the right one: a wrong
    projection of a cylinder is an ellipse or a band, whose circle residuals are far larger than the noise."""
    ranked = []
    for k in range(3):
        others = np.vstack([irs[(k + 1) % 3], irs[(k + 2) % 3]])
        xy = points @ others.T
        try:
            circle = _robust_circle(xy, sigma, lambda q, prev: kasa(q))
        except VoxInspectError:
            continue
        res = np.linalg.norm(xy - circle.center, axis=1) - circle.radius
        ranked.append((mad_scale(res), k, xy, others))
    if not ranked:
        return None
    floor = min(r[0] for r in ranked)
    best = None
    for scale_kasa, k, xy, others in sorted(ranked, key=lambda r: r[0]):
        if scale_kasa > 2 * max(floor, sigma):
            break
        try:
            circle = _robust_circle(xy, sigma, lambda q, prev: lm_kasa(q) if prev is None
                                    else lm_circle(q, prev.center, prev.radius))
        except VoxInspectError:
            continue
        res = np.linalg.norm(xy - circle.center, axis=1) - circle.radius
        scale = mad_scale(res)
        if best is None or scale < best[3]:
            axis = irs[k]
            center = circle.center @ others + (points.mean(axis=0) @ axis) * axis
            best = (axis, center, circle.radius, scale)
    return best


def _arc_coverage(points: np.ndarray, fit: CylinderFit) -> float:
    """Angular span (degrees) of the points around the axis, from a 72-sector occupancy."""
    e1, e2 = orthonormal_frame(fit.axis)
    d = points - fit.center
    ang = np.arctan2(d @ e2, d @ e1)
    sectors = np.unique(np.floor((ang + np.pi) / (2 * np.pi) * 72).astype(int) % 72)
    return 5.0 * len(sectors)


def _refine(points: np.ndarray, fit: CylinderFit, sigma: float) -> tuple:
    """LM fits on shrinking inlier bands (robust start → 3σ). Returns (fit, inlier mask at 3σ)."""
    res = axis_distances(points, fit.center, fit.axis) - fit.radius
    start = max(3 * sigma, 3 * mad_scale(res))
    for band in (start, max(3 * sigma, start / 3), 3 * sigma):
        inl = np.abs(res) <= band
        if inl.sum() < 12:
            return fit, inl
        try:
            fit = fit_cylinder(points[inl], fit.axis, fit.center, fit.radius, max_points=4_000)
        except VoxInspectError:
            return fit, inl
        res = axis_distances(points, fit.center, fit.axis) - fit.radius
    return fit, np.abs(res) <= 3 * sigma


def detect_cylinders(points: np.ndarray, grid: VoxelGrid, fits: LocalFits, curved: np.ndarray,
                     irs: np.ndarray, sigma: float, rng: np.random.Generator, available: np.ndarray | None = None,
                     min_points: int = 60,
                     max_per_component: int = 6, min_arc_deg: float = 30.0, eps_radius: float = 0.02,
                     max_radius: float | None = None) -> list:
    """Cylinder clusters among the ``curved`` voxels (boolean mask over occupied voxels), using only the
    ``available`` points (boolean per point, default all): points already on a plane are not offered again."""
    V = len(fits.count)
    if available is None:
        available = np.ones(len(points), dtype=bool)
    free = np.bincount(grid.point_voxel, weights=available.astype(float), minlength=V)
    idx = np.flatnonzero(curved & (free >= 3))
    if len(idx) == 0:
        return []
    pairs = grid.adjacency(idx)
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(V, V))
    _, comp = connected_components(graph, directed=False)
    comp_ids = comp[idx]
    order = np.argsort(comp_ids, kind="stable")
    splits = np.flatnonzero(np.diff(comp_ids[order])) + 1
    found = []
    for group in np.split(idx[order], splits):
        if free[group].sum() < min_points:
            continue
        remaining = group
        for _ in range(max_per_component):
            if free[remaining].sum() < min_points or len(remaining) < 2:
                break
            pidx = grid.order[_voxel_positions(grid, remaining)]
            pidx = pidx[available[pidx]]
            pts = points[pidx]
            sub = pts[:: max(1, len(pts) // 1500)]
            candidate, method = None, "irs"
            guess = irs_first_guess(sub, irs, sigma)
            if guess is not None and guess[3] <= 2 * sigma:
                candidate = CylinderFit(guess[0], guess[1], guess[2], guess[3], np.zeros(0))
            if candidate is None:
                method = "mlesac"
                candidate = mlesac_cylinder(sub, fits.centroid[remaining], fits.normal[remaining], sigma, rng)
                if candidate is None:
                    break
            fit, inl = _refine(pts, candidate, sigma)
            ok = (inl.sum() >= min_points and fit.rms <= 2.5 * sigma and np.isfinite(fit.radius)
                  and (max_radius is None or fit.radius <= max_radius))
            if ok:
                ok = _arc_coverage(pts[inl], fit) >= min_arc_deg
            if not ok:
                break
            # voxels whose points are mostly on the cylinder belong to it
            vox_of = grid.point_voxel[pidx]
            on = np.bincount(vox_of, weights=inl.astype(float), minlength=V)[remaining]
            share = on / np.maximum(free[remaining], 1)
            members = remaining[share >= 0.5]
            if len(members) == 0:
                break
            found.append(CylinderCluster(fit.axis, fit.center, fit.radius, fit.rms, members, method))
            remaining = remaining[share < 0.5]
    return merge_coaxial(found, grid, eps_radius)


def merge_coaxial(cylinders: list, grid: VoxelGrid, eps_radius: float = 0.02, max_angle_deg: float = 1.0) -> list:
    """Merge cylinders on adjacent voxels with coincident axes and DR = |Ri − Rj| / Rj < ε (eq 3.9)."""
    if len(cylinders) < 2:
        return cylinders
    n = len(cylinders)
    owner = np.full(len(grid.keys), -1, dtype=np.int64)
    for i, c in enumerate(cylinders):
        owner[c.voxels] = i
    pairs = grid.adjacency(np.flatnonzero(owner >= 0))
    a, b = owner[pairs[:, 0]], owner[pairs[:, 1]]
    touching = {(min(x, y), max(x, y)) for x, y in zip(a.tolist(), b.tolist()) if x != y}
    merges = []
    for i, j in touching:
        ci, cj = cylinders[i], cylinders[j]
        same_r = abs(ci.radius - cj.radius) / cj.radius < eps_radius
        angle = np.degrees(np.arccos(min(1.0, abs(float(ci.axis @ cj.axis)))))
        off = axis_distances(cj.center[None, :], ci.center, ci.axis)[0]
        if same_r and angle <= max_angle_deg and off <= max(0.02 * ci.radius, 0.01):
            merges.append((j, i))
    groups = {}
    for i, root in enumerate(merged_roots(n, merges)):
        groups.setdefault(root, []).append(i)
    merged = []
    for members in groups.values():
        base = max(members, key=lambda k: len(cylinders[k].voxels))
        c = cylinders[base]
        voxels = np.concatenate([cylinders[k].voxels for k in members])
        merged.append(CylinderCluster(c.axis, c.center, c.radius, c.rms, np.unique(voxels), c.method))
    return merged
