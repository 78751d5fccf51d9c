"""The segmentation pipeline: raw cloud → planes, cylinders, cones, spheres, tori, free form (``Segmentation``).

voxelize (voxel.py) → local plane fits (localfit.py) → iterative variance threshold (threshold.py) → plane
clustering + IRS (cluster.py) → curved voxels to cylinders (cylinders.py) → point-level refinement and least-
squares refit (refine.py) → a second, finer pass on what is left (faces narrower than a voxel, e.g. the rim of
a 0.8 mm wall) → final assignment and refit → (when > 2 % is left) smooth-face growth: faces with form
deviation beyond 3σ (a bowed plate, a real shell) take the points that continue them smoothly (refine.grow_smooth)
→ cylinder strips a cone or sphere explains far better are released → (when > 0.5 % is left) the remainder:
regions by normal continuity, each fitted with the primitives kernels (cone, sphere, torus; planes and cylinders
the voxel passes missed) or kept as "freeform" (remainder.py) → cylinders found in pieces take the pieces
lying on them (a boss joined to a rib: a strip and a ring of flat facets) → fillets between plane clusters
(fillets.py: the cylinder tangent to both planes, its points split from theirs at the tangency lines). Each stage is timed; the noise σ used by every
tolerance is estimated from the planar voxels themselves (and, up to 50 000 points, from 10-point neighbourhoods,
whichever is lower: the voxels of a sparse cloud are too large to be planar), so nothing depends on knowing the
scanner.

Dense scans: the voxel structure and local fits use every point, but the intermediate point-level passes
(plane points, cylinders, refinement, second pass, merging) run on a *work set* — every k-th point of each
voxel, in voxel order, about 300 000 points and ≥ 12 per voxel — which keeps every voxel and its index. Only
the final assignment, merge and least-squares refit see all N points, so parameters keep full-cloud accuracy
while the passes cost O(N/k) (10^6 points: k = 3).

Volume-filling noise (outliers spread through the part's box, many times the scan's points): when most points
lie in isotropic voxels of a fine grid (``localfit.noise_voxels``), those voxels are left out of the threshold
and σ, the cylinders and every point pass (their points stay unassigned), and smooth-face growth and the
remainder are skipped: their residual fields are noise, a growth walked through the whole box. Clean clouds,
sparse ones included, are never judged so and take the path above unchanged.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from freecad_voxinspect.common.arrays import bounds
from freecad_voxinspect.cloud.io import check_cloud
from freecad_voxinspect.segment.cluster import cluster_planes, intrinsic_reference_system
from freecad_voxinspect.segment.cylinders import detect_cylinders
from freecad_voxinspect.common.errors import SegmentationError, VoxInspectError
from freecad_voxinspect.common.arrays import orthonormal_frame as orthonormal_basis
from freecad_voxinspect.primitives.cylinder import axis_distances
from freecad_voxinspect.segment.localfit import local_fits, noise_voxels
from freecad_voxinspect.common.progress import ProgressFn, null_progress
from freecad_voxinspect.segment.remainder import absorb_into_cones, detect_remainder
from freecad_voxinspect.segment.refine import Surface, assign_points, grow_smooth, merge_surfaces, refit, voxel_label_counts
from freecad_voxinspect.segment.threshold import Threshold, iterative_threshold
from freecad_voxinspect.segment.voxel import VoxelGrid, parse_voxels, stable_order, voxelize


@dataclass(frozen=True)
class Cluster:
    """One segmented surface: ``type`` "plane" (normal, offset), "cylinder" (axis_point, axis, radius), "cone"
    (apex, axis, half_angle in degrees), "sphere" (centre, radius), "torus" (centre, axis, major_radius,
    minor_radius) — the last three in ``params`` (a ``primitives.PrimitiveFit``'s) — or "freeform" (a smooth
    region no primitive explains, no parameters)."""

    id: int
    type: str
    points: np.ndarray   # point indices (input order)
    voxels: np.ndarray   # occupied-voxel indices that seeded it
    rms: float
    normal: np.ndarray | None = None
    offset: float | None = None
    axis_point: np.ndarray | None = None
    axis: np.ndarray | None = None
    radius: float | None = None
    params: dict | None = None   # cone, sphere, torus: the segments.json parameters

    def to_json(self) -> dict:
        d = {"id": self.id, "type": self.type, "points": int(len(self.points)),
             "rms": float(self.rms) if np.isfinite(self.rms) else None}
        if self.type == "plane":
            d.update(normal=[float(x) for x in self.normal], offset=float(self.offset))
        elif self.type == "cylinder":
            d.update(axis_point=[float(x) for x in self.axis_point], axis=[float(x) for x in self.axis],
                     radius=float(self.radius))
        elif self.params:
            d.update(self.params)
        return d


@dataclass(frozen=True)
class Segmentation:
    """Clusters, per-point labels (-1 = unassigned), IRS, thresholds, histograms and timings."""

    n_points: int
    grid: VoxelGrid
    clusters: tuple
    labels: np.ndarray
    irs: np.ndarray
    threshold: Threshold
    sigma: float
    voxel_histogram: tuple
    timings: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        """The ``segments.json`` document of the CLI contract."""
        return {
            "points": int(self.n_points),
            "voxels": [int(k) for k in self.grid.shape],
            "voxel_size": [float(s) for s in self.grid.size],
            "irs": [[float(x) for x in row] for row in self.irs],
            "threshold": {"variance": float(self.threshold.value), "bins": int(self.threshold.bins)},
            "noise_sigma": float(self.sigma),
            "clusters": [c.to_json() for c in self.clusters],
            "unassigned": int(np.count_nonzero(self.labels < 0)),
            "timings": {k: round(float(v), 4) for k, v in self.timings.items()},
        }


def _noise_sigma(variance: np.ndarray, counts: np.ndarray) -> float:
    """Scan noise from planar voxels: median residual variance, corrected for the 3 fitted parameters."""
    if len(variance) == 0:
        return 0.0
    corr = counts / np.maximum(counts - 3, 1)
    return float(np.sqrt(np.median(variance * corr)))


KNN_SIGMA_POINTS = 50_000   # up to this many points the noise is also estimated from point neighbourhoods
KNN_SIGMA_QUERIES = 5000
KNN_SIGMA_NEIGHBOURS = 10
KNN_SIGMA_QUANTILE = 0.25


def _knn_sigma(points: np.ndarray) -> float:
    """Scan noise from the planes through the 10 nearest neighbours of (up to 5 000, evenly strided) points:
    the lower quartile of their residual variances, scaled to σ² by the χ² quantile. Small neighbourhoods see little of a
    face's curvature or edges where the voxels of a sparse cloud (1 500–50 000 points) are large."""
    from scipy.spatial import cKDTree

    k = KNN_SIGMA_NEIGHBOURS
    query = points[:: max(1, len(points) // KNN_SIGMA_QUERIES)]
    _, idx = cKDTree(points).query(query, k=k)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    lam = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", nb, nb) / k)[:, 0]
    from scipy.stats import chi2

    # the lower quartile (neighbourhoods clear of edges and curvature), unbiased for pure noise: k·λ/σ² ~ χ²(k−3)
    q = float(np.quantile(np.maximum(lam, 0.0), KNN_SIGMA_QUANTILE))
    return float(np.sqrt(q * k / chi2.ppf(KNN_SIGMA_QUANTILE, k - 3)))


def _plane_surfaces(pc, keep) -> list:
    return [Surface("plane", pc.normal[i], pc.centroid[i], 0.0, float(pc.rms[i])) for i in keep]


def segment(points: np.ndarray, voxels: str | tuple = "auto", l2: float = 0.01, bins: int = 20, seed: int = 0,
            gamma: np.ndarray | None = None, plane_positions: list | None = None, min_points: int = 30, solid_voxels: int = 40,
            second_pass: bool = True, stride: int | None = None, remainder: bool = True,
            progress: ProgressFn = null_progress) -> Segmentation:
    """Segment a cloud (N, 3) in mm into plane and cylinder clusters, then (``remainder``) the points they
    leave into cones, spheres, tori (and planes, cylinders the voxel passes missed) and free-form regions.

    ``stride``: the intermediate point-level passes work on every stride-th point of each voxel (default
    ``auto``: about ``WORK_POINTS``, at least ``WORK_PER_VOXEL`` per voxel); the final assignment and refit always
    use every point."""
    t_start = time.perf_counter()
    timings = {}

    def lap(name, t0):
        timings[name] = time.perf_counter() - t0
        return time.perf_counter()

    points = np.ascontiguousarray(points, dtype=np.float64)
    check_cloud(points, "cloud")
    if not (0 < l2 < 1):
        raise SegmentationError(f"l2 must be in (0, 1), got {l2}")
    if bins < 2:
        raise SegmentationError(f"bins must be ≥ 2, got {bins}")
    parse_voxels(voxels)
    rng = np.random.default_rng(seed)
    t = time.perf_counter()
    progress(0.0, "voxel structure")
    grid = voxelize(points, voxels, gamma=gamma, plane_positions=plane_positions)
    t = lap("voxelize", t)
    progress(0.15, "local plane fits")
    sorted_points = np.take(points, grid.order, axis=0)  # voxel-contiguous copy for every later pass
    fits = local_fits(points, grid, sorted_points=sorted_points)
    t = lap("local_fits", t)
    progress(0.3, "threshold")
    dense = ~fits.sparse
    noise = noise_voxels(fits)   # None unless the cloud is drowned in volume-filling noise
    if noise is not None:   # its voxels are no surface's: neither planar nor curved, and tell nothing of σ
        dense &= ~noise
    if not dense.any():
        raise SegmentationError(f"every voxel holds fewer than 6 points (grid {grid.shape}); use coarser voxels")
    thr = iterative_threshold(fits.variance[dense], first_bins=bins)
    planar = dense & (fits.variance <= thr.value)
    sigma = _noise_sigma(fits.variance[planar], fits.count[planar])
    if len(points) <= KNN_SIGMA_POINTS:  # sparse clouds: voxels that hold enough points are curved or edged
        sigma = min(sigma, _knn_sigma(points))
    sigma = max(sigma, 1e-6)
    t = lap("threshold", t)
    progress(0.4, "plane clustering")
    delta = 5.0 * sigma
    pc = cluster_planes(grid, fits, planar, eps=l2, delta=delta)
    nvox = np.bincount(pc.voxel_label[pc.voxel_label >= 0], minlength=len(pc.count))
    big = np.flatnonzero((pc.count >= min_points) & (nvox >= 3))  # a plane spans a few voxels at least
    irs = intrinsic_reference_system(pc.directions, pc.direction_population, fallback=points)
    t = lap("plane_clustering", t)
    progress(0.55, "cylinders")
    # Small plane clusters may be flat-looking strips of a cylinder: they compete with the cylinders below.
    solid = big[nvox[big] >= solid_voxels]
    owner = np.full(len(grid.keys), -1, dtype=np.int64)
    for new, old in enumerate(solid):
        owner[pc.voxel_label == old] = new
    sgrid = _work_set(sorted_points, grid, 1)[1]  # every point, in voxel order (the final passes)
    stride = _auto_stride(grid) if stride is None else int(stride)
    work, wgrid = (sorted_points, sgrid) if stride <= 1 else _work_set(sorted_points, grid, stride)
    density = len(work) / len(points)
    min_work = max(10, int(round(min_points * density)))  # point-count thresholds on the work set
    labels = _unless_noise(assign_points(work, wgrid, owner, _plane_surfaces(pc, solid), sigma, sorted_points=work),
                           wgrid, noise)
    t = lap("plane_points", t)
    progress(0.55, "cylinders")
    curved = dense & (owner < 0)
    cylinders = detect_cylinders(work, wgrid, fits, curved, irs, sigma, rng, available=labels < 0,
                                 min_points=min_work,
                                 max_radius=20 * float(np.linalg.norm(grid.size * np.array(grid.shape))))
    t = lap("cylinders", t)
    progress(0.75, "refinement")
    on_cylinder = np.zeros(len(grid.keys), dtype=bool)
    for c in cylinders:
        on_cylinder[c.voxels] = True
    keep = [old for old in big if old in set(solid.tolist())
            or on_cylinder[pc.voxel_label == old].mean() < 0.5]
    owner[:] = -1
    for new, old in enumerate(keep):
        owner[pc.voxel_label == old] = new
    surfaces = _plane_surfaces(pc, keep)
    seeds = [np.flatnonzero(pc.voxel_label == old) for old in keep]
    for c in cylinders:
        owner[c.voxels] = len(surfaces)
        surfaces.append(Surface("cylinder", c.axis, c.center, c.radius, c.rms))
        seeds.append(c.voxels)
    labels = _unless_noise(assign_points(work, wgrid, owner, surfaces, sigma, sorted_points=work), wgrid, noise)
    surfaces = refit(work, labels, surfaces)
    t = lap("refine", t)
    if second_pass:
        progress(0.85, "second pass")
        labels, surfaces, seeds = _second_pass(work, labels, surfaces, seeds, wgrid, l2, bins, sigma, min_work,
                                               rng, density=density, noise=noise)
        t = lap("second_pass", t)
    labels, surfaces = merge_surfaces(work, labels, wgrid, surfaces, sigma, l2)
    # final pass on every point (in voxel order: contiguous gathers and writes): each voxel is owned by the
    # surface most of its work points joined, all surfaces compete again
    labels = assign_points(sorted_points, sgrid, _majority_owner(wgrid, labels, len(surfaces)), surfaces, sigma,
                           sorted_points=sorted_points)
    labels = _unless_noise(labels, sgrid, noise)
    surfaces = refit(sorted_points, labels, surfaces)
    if len(work) < len(points):  # pieces of a face that touch only through points the work set skipped
        labels, surfaces = merge_surfaces(sorted_points, labels, sgrid, surfaces, sigma, l2)
    t = lap("final_pass", t)
    if noise is None and (np.mean(labels < 0) > GROW_TRIGGER or _has_form(labels, surfaces, sigma, min_points)):
        # faces with form deviation beyond 3σ (bowed, real shells); not in a cloud drowned in volume-filling
        # noise: its residual field is noise everywhere, a growth would walk through the whole box
        progress(0.9, "smooth faces")
        for _ in range(GROW_PASSES):  # a grown face, refit, may reach the facets it did not reach yet
            grown = grow_smooth(sorted_points, labels, surfaces, sigma, max(min_points, int(0.01 * len(points))))
            if not np.any(grown != labels):
                break
            labels = grown
            surfaces = refit(sorted_points, labels, surfaces)
            labels, surfaces = merge_surfaces(sorted_points, labels, sgrid, surfaces, sigma, l2)
        t = lap("smooth_faces", t)
    labels_in = np.empty_like(labels)
    labels_in[grid.order] = labels
    labels = labels_in
    clusters = _build_clusters(points, labels, surfaces, seeds, min_points)
    irs = _refine_irs(irs, [c.cluster for c in clusters])
    relabel = np.full(len(surfaces) + 1, -1, dtype=np.int32)
    for c in clusters:
        relabel[c.voxels_source] = c.cluster.id
    labels = relabel[labels]  # -1 maps through the last slot
    clusters = [c.cluster for c in clusters]
    t = lap("clusters", t)
    if remainder:
        clusters, labels = _release_curved(points, clusters, labels, sigma)
        t = lap("release_curved", t)
    if remainder and noise is None and np.mean(labels < 0) > REMAINDER_TRIGGER:
        # (not in a cloud drowned in volume-filling noise: what the planes and cylinders leave there is noise)
        progress(0.95, "cones, spheres, tori")
        first_new = len(clusters)
        for r in detect_remainder(points, np.flatnonzero(labels < 0), sigma,
                                  max(min_points, int(REMAINDER_MIN_SHARE * len(points)))):
            clusters.append(_remainder_cluster(len(clusters), r))
            labels[r.points] = clusters[-1].id
        clusters, labels = _merge_new_planes(points, clusters, labels, first_new, sigma, l2)
        t = lap("remainder", t)
        # what the remainder could not place whole: a cylinder found in pieces, fillets between planes
        clusters, labels = _absorb_into_cylinders(points, clusters, labels, sigma, min_points)
        clusters, labels = absorb_into_cones(points, clusters, labels, sigma, min_points)
        t = lap("absorb_curved", t)
        clusters, labels = _add_fillets(points, clusters, labels, sigma, min_points)
        t = lap("fillets", t)
    timings["total"] = time.perf_counter() - t_start
    progress(1.0, "done")
    return Segmentation(len(points), grid, tuple(clusters), labels, irs, thr, sigma, grid.histogram(), timings)


def _unless_noise(labels: np.ndarray, grid: VoxelGrid, noise: np.ndarray | None) -> np.ndarray:
    """``labels`` (per point of ``grid``) with the points of volume-filling ``noise`` voxels unassigned: within
    k·σ of a surface by chance, the box is full of them."""
    if noise is not None:
        labels[noise[grid.point_voxel]] = -1
    return labels


def _release_curved(points, clusters: list, labels: np.ndarray, sigma: float) -> tuple:
    """Give the points of cylinder clusters that a cone or a sphere explains far better (rms < half, the cylinder
    strip of a drafted boss or a band of a ball), and of rough planes that a small cylinder or sphere explains
    far better, back to the remainder stage."""
    from freecad_voxinspect.primitives import fit_primitive

    from freecad_voxinspect.segment.refine import FORM_RMS

    released = []
    for c in clusters:
        if c.type == "plane" and c.rms > FORM_RMS * sigma:
            # a "plane" far rougher than the noise: facets of a curved face in a coarse grid, if a cylinder or a
            # sphere no larger than twice the cluster explains it far better (a bowed plate's would be huge)
            sub = points[c.points[:: max(1, len(c.points) // 2000)]]
            size = float(np.linalg.norm(sub.max(axis=0) - sub.min(axis=0)))
            fits = (fit_primitive(k, sub) for k in ("cylinder", "sphere"))
            if any(f.ok and f.rms < 0.5 * c.rms and f.params["radius"] <= 2.0 * size for f in fits):
                released.append(c.id)
            continue
        if c.type != "cylinder":
            continue
        sub = points[c.points[:: max(1, len(c.points) // 2000)]]
        # cheap screen first: a cone's or a sphere's strip leaves cylinder residuals that are a smooth function
        # of the height along the axis (and the angle around it); a true cylinder's are noise
        h = (sub - c.axis_point) @ c.axis
        res = axis_distances(sub, c.axis_point, c.axis) - c.radius
        e1, e2 = orthonormal_basis(c.axis)   # a fit that tilted the axis leaves h·cos θ, h·sin θ terms
        th = np.arctan2((sub - c.axis_point) @ e2, (sub - c.axis_point) @ e1)
        cs, sn = np.cos(th), np.sin(th)
        basis = np.column_stack([np.ones_like(h), h, h * h, cs, sn, h * cs, h * sn])
        trend = basis @ np.linalg.lstsq(basis, res, rcond=None)[0]
        if not np.sqrt(np.mean((res - trend) ** 2)) < 0.7 * np.sqrt(np.mean(res ** 2)):
            continue
        if any(f.ok and f.rms < 0.5 * c.rms for f in (fit_primitive(k, sub) for k in ("cone", "sphere"))):
            released.append(c.id)
    if not released:
        return clusters, labels
    keep = [c for c in clusters if c.id not in set(released)]
    relabel = np.full(len(clusters) + 1, -1, dtype=np.int32)
    out = []
    for new_id, c in enumerate(keep):
        relabel[c.id] = new_id
        out.append(replace(c, id=new_id))
    return out, relabel[labels]


ABSORB_SHARE = 0.9     # a smaller cluster joins a cylinder when this share of its points lie on it …
ABSORB_PART = 0.5     # a cylinder piece (a strip fitted across the part) gives up its points on it from this share
ABSORB_GAP = 5.0       # … and its points come within this many point spacings of the cylinder's points
ABSORB_ROUNDS = 8
ABSORB_FREE = 0.01   # … or (a round) when the unassigned points on it and next to it add this share


def _spacing(p: np.ndarray) -> float:
    """Typical point spacing of ``p``: median nearest-neighbour distance of a ≤ 2000-point stride sample,
    scaled back by √stride (a strided sample of a surface is √stride times sparser)."""
    from scipy.spatial import cKDTree

    step = max(1, len(p) // 2000)
    sub = p[::step]
    return float(np.median(cKDTree(sub).query(sub, k=2)[0][:, 1])) / np.sqrt(step)


def _absorb_into_cylinders(points, clusters: list, labels: np.ndarray, sigma: float, min_points: int) -> tuple:
    """A cylinder found in pieces (a boss joined to a rib: one cylinder strip and a ring of flat facets, each
    within 2σ of its own plane): every smaller plane or cylinder cluster of which ≥ ``ABSORB_SHARE`` of the
    points lie within 3·max(rms, σ) of a cylinder cluster, and that comes within ``ABSORB_GAP`` point spacings
    of it, joins it; the cylinder is refit on the union (largest cylinder first, repeated while pieces join)
    and keeps the union's points within 3·max(rms, σ) of the refit (the rest are left unassigned). Unassigned
    points on the cylinder and next to its points join it too (they bridge to pieces that do not touch it)."""
    from scipy.spatial import cKDTree

    from freecad_voxinspect.primitives.cylinder import fit_cylinder

    cyl = sorted((c for c in clusters if c.type == "cylinder" and len(c.points) >= min_points),
                 key=lambda c: -len(c.points))
    if not cyl:
        return clusters, labels
    members = {c.id: c.points for c in clusters}
    current = {c.id: c for c in clusters}
    gone = set()
    changed = False
    for c0 in cyl:
        if c0.id in gone:
            continue
        c = current[c0.id]
        for _ in range(ABSORB_ROUNDS):
            own = points[members[c.id]]
            tol = 3.0 * max(c.rms, sigma)
            pieces = []
            for o in clusters:
                if o.id == c.id or o.id in gone or o.type not in ("plane", "cylinder") \
                        or len(members[o.id]) >= len(members[c.id]):
                    continue
                po = points[members[o.id][:: max(1, len(members[o.id]) // 2000)]]
                res = np.abs(axis_distances(po, c.axis_point, c.axis) - c.radius)
                rough = o.type == "plane" and o.rms > 3.0 * sigma  # a facet of a curved face, not a plane
                if np.mean(res <= tol) >= (ABSORB_PART if o.type == "cylinder" or rough else ABSORB_SHARE):
                    pieces.append((o.id, po))
            # and the unassigned points on it next to it (they bridge to pieces that do not touch it)
            free = np.flatnonzero(labels < 0)
            free = free[np.abs(axis_distances(points[free], c.axis_point, c.axis) - c.radius) <= tol]
            if not pieces and len(free) < max(1, ABSORB_FREE * len(own)):
                break   # (the proximity test below only removes candidates)
            tree = cKDTree(own[:: max(1, len(own) // 20000)])
            gap = ABSORB_GAP * _spacing(own) * np.sqrt(max(1, len(own) // 20000))
            joins = [j for j, po in pieces if tree.query(po, k=1, distance_upper_bound=gap)[0].min() <= gap]
            if len(free):
                free = free[tree.query(points[free], k=1, distance_upper_bound=gap)[0] <= gap]
            if not joins and len(free) < max(1, ABSORB_FREE * len(own)):
                break
            taken = []
            for j in joins:  # a whole piece, or a cylinder piece's points on this cylinder (the rest stays)
                pj = members[j]
                on = np.abs(axis_distances(points[pj], c.axis_point, c.axis) - c.radius) <= tol
                if on.mean() >= ABSORB_SHARE:
                    on[:] = True
                taken.append(pj[on])
                members[j] = pj[~on]
            idx = np.sort(np.concatenate([members[c.id], free] + taken))
            try:
                f = fit_cylinder(points[idx], c.axis, c.axis_point, c.radius, max_points=10_000)
            except VoxInspectError:
                break
            keep = np.abs(f.residuals) <= 3.0 * max(f.rms, sigma)
            labels[idx[~keep]] = -1
            idx = idx[keep]
            labels[idx] = c.id
            for j in joins:
                if len(members[j]) < min_points:
                    labels[members[j]] = -1
                    gone.add(j)
                    members[j] = np.zeros(0, dtype=np.int64)
            f = fit_cylinder(points[idx], f.axis, f.center, f.radius, max_points=10_000)
            members[c.id] = idx
            c = replace(c, points=idx, axis_point=f.center, axis=f.axis, radius=float(f.radius), rms=float(f.rms))
            current[c.id] = c
            changed = True
    if not changed:
        return clusters, labels
    out, relabel = [], np.full(len(clusters) + 1, -1, dtype=np.int32)
    for c in clusters:
        if c.id in gone:
            continue
        c = current[c.id]
        if len(members[c.id]) != len(c.points) and c.type == "plane":  # a rough facet's rest
            c = replace(c, points=members[c.id])
        elif len(members[c.id]) != len(c.points):  # a cylinder piece that gave up its points on a larger one
            idx = members[c.id]
            try:
                f = fit_cylinder(points[idx], c.axis, c.axis_point, c.radius, max_points=10_000)
                c = replace(c, points=idx, axis_point=f.center, axis=f.axis, radius=float(f.radius),
                            rms=float(f.rms))
            except VoxInspectError:
                c = replace(c, points=idx)
        relabel[c.id] = len(out)
        out.append(replace(c, id=len(out)))
    labels = relabel[labels]
    for c in out:   # the union's points (a joined piece's off-surface points were unlabelled above)
        labels[c.points] = c.id
    return out, labels


def _add_fillets(points, clusters: list, labels: np.ndarray, sigma: float, min_points: int) -> tuple:
    """Fillets between plane clusters (``segment.fillets``) as cylinder clusters; clusters left with fewer than
    ``min_points`` points (scraps of a fillet) are dropped, their last points unassigned."""
    from freecad_voxinspect.segment.fillets import detect_fillets

    found = detect_fillets(points, clusters, labels, sigma, min_points)
    if not found:
        return clusters, labels
    labels = labels.copy()
    empty = np.zeros(0, dtype=np.int64)
    new_ids = []
    for idx, centre, axis, radius, rms in found:
        cid = len(clusters) + len(new_ids)
        labels[idx] = cid
        new_ids.append(Cluster(cid, "cylinder", idx, empty, rms, axis_point=centre, axis=axis, radius=radius))
    clusters = list(clusters) + new_ids
    sizes = np.bincount(labels[labels >= 0], minlength=len(clusters))
    out, relabel = [], np.full(len(clusters) + 1, -1, dtype=np.int32)
    order = stable_order(labels.astype(np.int64) + 1)
    bounds_ = np.searchsorted(labels[order], np.arange(len(clusters) + 1))
    for c in clusters:
        if sizes[c.id] < min_points:
            continue
        idx = order[bounds_[c.id]:bounds_[c.id + 1]]
        if len(idx) != len(c.points):   # gave points to a fillet
            c = replace(c, points=idx)
        relabel[c.id] = len(out)
        out.append(replace(c, id=len(out)))
    return out, relabel[labels]


def _merge_new_planes(points, clusters: list, labels: np.ndarray, first_new: int, sigma: float, l2: float) -> tuple:
    """Join each plane the remainder found (ids ≥ ``first_new``) or small plane piece (< 5 % of the points) to a
    coplanar plane cluster it touches (a
    narrow side face found in pieces): normals within ``l2``, ≥ 90 % of its points within 3·max(rms, σ) of the
    other's plane, and its points within 5 point spacings of the other's."""
    from freecad_voxinspect.primitives.plane import fit_plane

    planes = [c for c in clusters if c.type == "plane"]
    piece = 0.05 * len(labels)  # and the pieces the voxel passes left (small planes)
    new = [c for c in planes if c.id >= first_new or len(c.points) < piece]
    if not new:
        return clusters, labels
    root = list(range(len(clusters)))
    members = {c.id: c.points for c in clusters}
    trees = {}  # per cluster: its tree, spacing and box, kept while its members are unchanged …
    on_own = {}  # … and its points on its own plane (all of them if fewer than half are)
    for c in sorted(new, key=lambda c: -len(c.points)):
        for o in sorted(planes, key=lambda o: -len(o.points)):
            a, b = root[o.id], root[c.id]
            if a == b:
                continue
            if len(members[a]) < len(members[b]):  # the smaller joins the larger (a face found in pieces: the
                a, b = b, a                       # piece grown first may be the smaller one)
            big, piece = clusters[a], clusters[b]
            if 1.0 - abs(float(piece.normal @ big.normal)) > l2:
                continue
            tol = 3.0 * max(big.rms, sigma)
            # judged on the piece's points that lie on its own plane: a piece holding a strip of the fillet next
            # to it (off both planes) is still coplanar
            got = on_own.get(b)
            if got is None or got[0] is not members[b]:
                pb = points[members[b]]
                own = np.abs(pb @ piece.normal - piece.offset) <= 3.0 * max(piece.rms, sigma)
                got = on_own[b] = (members[b], pb[own] if own.sum() >= 0.5 * len(pb) else pb)
            if np.mean(np.abs(got[1] @ big.normal - big.offset) <= tol) < 0.9:
                continue
            if not _touches(points, members, a, b, trees):
                continue
            members[a] = np.sort(np.concatenate([members[a], members[b]]))
            members[b] = np.zeros(0, dtype=np.int64)
            root = [a if r == b else r for r in root]
    if all(root[i] == i for i in range(len(clusters))):
        return clusters, labels
    out, relabel = [], np.full(len(clusters) + 1, -1, dtype=np.int32)
    for c in clusters:
        if root[c.id] != c.id:
            continue
        idx = members[c.id]
        if len(idx) != len(c.points):  # grown: refit the plane on all its points
            f = fit_plane(points[idx], orient=c.normal)
            c = replace(c, points=idx, normal=f.normal, offset=f.offset, rms=f.rms)
        relabel[c.id] = len(out)
        out.append(replace(c, id=len(out)))
    for i in range(len(clusters)):
        relabel[i] = relabel[root[i]]
    return out, relabel[labels]


def _touches(points, members: dict, a: int, b: int, trees: dict) -> bool:
    """True if some point of ``members[b]`` lies within 5 point spacings of the points of ``members[a]`` (the
    spacing: median nearest-neighbour distance of a ≤ 2000-point stride sample of a's points, scaled by √stride).
    a's tree, spacing and bounding box are cached in ``trees`` while ``members[a]`` is the same array; pieces whose
    bounding box is farther than that from a's are out without a query, and the query stops at the gap."""
    from scipy.spatial import cKDTree

    m = members[a]
    got = trees.get(a)
    if got is None or got[0] is not m:
        other = points[m]
        step = max(1, len(other) // 2000)
        sub = other[::step]
        spacing = float(np.median(cKDTree(sub).query(sub, k=2)[0][:, 1])) * step ** 0.5
        got = (m, cKDTree(other), 5.0 * spacing, other.min(axis=0), other.max(axis=0))
        trees[a] = got
    _, tree, gap, lo, hi = got
    pb = points[members[b]]
    apart = np.maximum(np.maximum(lo - pb.max(axis=0), pb.min(axis=0) - hi), 0.0)
    if float(np.sqrt(apart @ apart)) > gap * (1.0 + 1e-9):  # no point of b can come that close
        return False
    # the bound (exclusive, compared on squares) a little beyond the gap keeps "≤ gap" exact
    d = tree.query(pb, k=1, distance_upper_bound=gap * (1.0 + 1e-9))[0]
    return bool(d.min() <= gap)


def _remainder_cluster(cid: int, r) -> Cluster:
    """A ``remainder.RemainderCluster`` as a Cluster (planes and cylinders in their own fields)."""
    empty = np.zeros(0, dtype=np.int64)
    if r.kind == "plane":
        p = r.fit.params
        return Cluster(cid, "plane", r.points, empty, r.rms, normal=p["normal"], offset=float(p["offset"]))
    if r.kind == "cylinder":
        p = r.fit.params
        return Cluster(cid, "cylinder", r.points, empty, r.rms, axis_point=p["axis_point"], axis=p["axis"],
                       radius=float(p["radius"]))
    return Cluster(cid, r.kind, r.points, empty, r.rms, params=r.fit.to_json() if r.fit is not None else {})


REMAINDER_TRIGGER = 0.005  # cones, spheres, tori, free form: when more than this share is left unassigned …
REMAINDER_MIN_SHARE = 0.001  # … in regions of at least this share of the points (and min_points)
GROW_PASSES = 3
GROW_TRIGGER = 0.02     # smooth-face growth runs when more than this share of the points is left unassigned
WORK_POINTS = 300_000   # auto stride: the intermediate passes see about this many points …
WORK_PER_VOXEL = 12     # … but at least this many per voxel on average (cylinder and plane shares stay robust)


def _auto_stride(grid: VoxelGrid) -> int:
    """Stride of the intermediate passes: 1 up to ~WORK_POINTS points, then as large as the density allows."""
    n = len(grid.order)
    per_voxel = n / max(len(grid.keys), 1)
    return int(max(1, min(n // WORK_POINTS, per_voxel // WORK_PER_VOXEL)))


def _work_set(sorted_points: np.ndarray, grid: VoxelGrid, stride: int) -> tuple:
    """(points, grid) of every ``stride``-th point of each voxel: the same occupied voxels with the same
    indices (so owners, fits and cylinder voxels carry over), already voxel-sorted (``order`` is the identity)."""
    counts = grid.counts
    if stride <= 1:
        return sorted_points, VoxelGrid(grid.origin, grid.size, grid.shape, grid.gamma, grid.keys, grid.offsets,
                                        np.arange(len(sorted_points)),
                                        np.repeat(np.arange(len(counts), dtype=np.int32), counts))
    rank = np.arange(len(sorted_points)) - np.repeat(grid.offsets[:-1], counts)
    keep = np.flatnonzero(rank % stride == 0)
    sub_counts = (counts + stride - 1) // stride
    offsets = np.r_[0, np.cumsum(sub_counts)].astype(np.int64)
    point_voxel = np.repeat(np.arange(len(counts), dtype=np.int32), sub_counts)
    return sorted_points[keep], VoxelGrid(grid.origin, grid.size, grid.shape, grid.gamma, grid.keys, offsets,
                                          np.arange(len(keep)), point_voxel)


def _has_form(labels: np.ndarray, surfaces: list, sigma: float, min_points: int) -> bool:
    """True if a surface of ≥ max(min_points, 1 % of the points) has an rms above FORM_RMS·σ (form deviation) or
    two such planes are 0.5°–8° apart (the facets a bowed face falls into)."""
    from freecad_voxinspect.segment.refine import FORM_RMS

    sizes = np.bincount(labels[labels >= 0], minlength=len(surfaces))
    big = [s for i, s in enumerate(surfaces) if sizes[i] >= max(min_points, 0.01 * len(labels))]
    if any(s.rms > FORM_RMS * sigma for s in big):
        return True
    # facets of one bowed face: large planes 0.5°–8° apart (exactly parallel or square faces are not)
    normals = np.array([s.normal_or_axis for s in big if s.kind == "plane"]).reshape(-1, 3)
    cos = np.abs(normals @ normals.T)
    return bool(np.any((cos < np.cos(np.radians(0.5))) & (cos > np.cos(np.radians(8.0)))))


def _refine_irs(irs: np.ndarray, clusters: list) -> np.ndarray:
    """Snap each IRS axis to the normal of the largest plane cluster along it (cluster fits are far more
    accurate than the voxel-normal directions of S), then re-orthonormalise."""
    axes = []
    for axis in irs[:2]:
        best = max((c for c in clusters if c.type == "plane" and abs(float(c.normal @ axis)) > 0.99),
                   key=lambda c: len(c.points), default=None)
        a = axis if best is None else best.normal * np.sign(float(best.normal @ axis))
        axes.append(a / np.linalg.norm(a))
    x = axes[0]
    y = axes[1] - (axes[1] @ x) * x
    y /= np.linalg.norm(y)
    return np.vstack([x, y, np.cross(x, y)])


def _majority_owner(grid: VoxelGrid, labels: np.ndarray, n_surfaces: int) -> np.ndarray:
    """Per occupied voxel, the label most of its assigned points carry (-1 if none)."""
    uniq, counts = voxel_label_counts(grid, labels, n_surfaces)
    vox, lab = uniq // n_surfaces, uniq % n_surfaces
    order = np.lexsort((-counts, vox))
    vox, lab = vox[order], lab[order]
    first = np.r_[True, vox[1:] != vox[:-1]]
    owner = np.full(len(grid.keys), -1, dtype=np.int64)
    owner[vox[first]] = lab[first]
    return owner


def _second_pass(points, labels, surfaces, seeds, grid, l2, bins, sigma, min_points, rng, density=1.0,
                 noise=None):
    """Segment the leftover points at half the voxel size (of a cloud ``density`` times as dense: a thinned work
    set gets proportionally larger voxels); new clusters join the surfaces (see docstring). The points of
    ``noise`` voxels (``localfit.noise_voxels``, optional) are no leftovers."""
    rest = labels < 0
    if noise is not None:
        rest &= ~noise[grid.point_voxel]
    rest = np.flatnonzero(rest)
    if len(rest) < max(3 * min_points, 0.002 * len(points)):
        return labels, surfaces, seeds
    sub = points[rest]
    lo, hi = bounds(sub)
    extent = hi - lo
    if np.any(extent <= 0):
        return labels, surfaces, seeds
    edge = grid.size / 2 / np.sqrt(density)
    fine = tuple(int(min(2 ** 10, max(1, 2 ** round(np.log2(e / s))))) for e, s in zip(extent, edge))
    sgrid = voxelize(sub, fine)
    sfits = local_fits(sub, sgrid, min_points=6)
    dense = ~sfits.sparse
    if not dense.any():
        return labels, surfaces, seeds
    planar = dense & (sfits.variance <= (3.0 * sigma) ** 2)
    pc = cluster_planes(sgrid, sfits, planar, eps=l2, delta=5.0 * sigma)
    big = [i for i in np.flatnonzero(pc.count >= min_points) if pc.rms[i] <= 2.5 * sigma]
    if not big:
        return labels, surfaces, seeds
    owner = np.full(len(sgrid.keys), -1, dtype=np.int64)
    new_surfaces = []
    for j, old in enumerate(big):
        owner[pc.voxel_label == old] = j
        new_surfaces.append(Surface("plane", pc.normal[old], pc.centroid[old], 0.0, float(pc.rms[old])))
    sub_labels = assign_points(sub, sgrid, owner, new_surfaces, sigma)
    new_surfaces = refit(sub, sub_labels, new_surfaces)
    sub_labels = assign_points(sub, sgrid, owner, new_surfaces, sigma)
    base = len(surfaces)
    hit = sub_labels >= 0
    labels = labels.copy()
    labels[rest[hit]] = sub_labels[hit] + base
    surfaces = list(surfaces) + new_surfaces
    seeds = list(seeds) + [np.zeros(0, dtype=np.int64) for _ in new_surfaces]
    return labels, surfaces, seeds


@dataclass(frozen=True)
class _Built:
    cluster: Cluster
    voxels_source: int


def _build_clusters(points, labels, surfaces, seeds, min_points) -> list:
    order = stable_order(labels.astype(np.int64) + 1)
    bounds = np.searchsorted(labels[order], np.arange(len(surfaces) + 1))
    built = []
    for i, s in enumerate(surfaces):
        idx = order[bounds[i]:bounds[i + 1]]  # ascending: the order is a stable sort
        if len(idx) < min_points:
            continue
        cid = len(built)
        if s.kind == "plane":
            n = s.normal_or_axis
            c = Cluster(cid, "plane", idx, seeds[i], s.rms, normal=n, offset=float(n @ s.point))
        else:
            c = Cluster(cid, "cylinder", idx, seeds[i], s.rms, axis_point=s.point, axis=s.normal_or_axis,
                        radius=s.radius)
        built.append(_Built(c, i))
    return built
