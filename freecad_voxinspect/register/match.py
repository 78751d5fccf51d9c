"""Matching the aligned scan to the nominal faces, and selecting each face's points for measurement.

Every aligned scan point takes the face of its nearest dense nominal sample. A face's points are those within
``band`` of its exact surface and at least ``edge_margin`` away from the face's boundary (distance to points
sampled along the boundary edges of its tessellation), so that fillets, edges and a bad cluster boundary
cannot bias a measurement. Then the face's own surface (plane or cylinder) is fitted and points beyond 4
robust σ of it are dropped twice: outliers and stray neighbours go, a real warp (which widens σ) stays.
Each segmentation cluster is labelled with the face most of its points fall on (same type), so a face split
into several clusters simply has several; a face with too few points is "not measured", with the reason.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from freecad_voxinspect.common.arrays import mad_scale
from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.primitives.cylinder import axis_distances, fit_cylinder
from freecad_voxinspect.primitives.plane import fit_plane
from freecad_voxinspect.nominal.faces import Nominal, NominalFace
from freecad_voxinspect.nominal.sampling import SurfaceSamples
from freecad_voxinspect.segment.voxel import stable_order


@dataclass(frozen=True)
class FaceMatch:
    """Points (indices into the scan) selected for one nominal face, its clusters, and why it may be empty."""

    name: str
    points: np.ndarray
    clusters: tuple
    reason: str = ""
    beyond: int = 0  # points nearest this face but farther than the band from it: the band cut the face off

    def clipped(self) -> bool:
        """The face deviates beyond the band: more than 2 % of its points (≥ 20) were left outside it, so what
        the band kept understates its form, orientation and location errors."""
        return self.beyond >= max(20, 0.02 * len(self.points))


def surface_distance(face: NominalFace, pts: np.ndarray) -> np.ndarray | None:
    """Signed distance to the face's exact surface (outward positive) for planes, cylinders, spheres and cones,
    else None."""
    if face.kind == "plane":
        n = np.asarray(face.params["normal"], float)
        return (pts - np.asarray(face.params["point"], float)) @ n
    if face.kind == "cylinder":
        d = axis_distances(pts, np.asarray(face.params["center"], float), np.asarray(face.params["axis"], float))
        r = d - float(face.params["radius"])
        return r if face.params.get("convex", True) else -r
    try:
        if face.kind == "sphere":  # (without these, a sphere or cone was banded by the distance to its nearest
            # nominal sample — 1.5 mm apart on a large part — and lost 90 % of its points: "not scanned")
            r = np.linalg.norm(pts - np.asarray(face.params["center"], float), axis=1) - float(face.params["radius"])
            return r if face.params.get("convex", True) else -r
        if face.kind == "cone":  # distance to the generator line in the (height, radius) half-plane
            a = np.asarray(face.params["axis"], float)
            a = a / np.linalg.norm(a)
            v = pts - np.asarray(face.params["apex"], float)
            h = v @ a
            rho = np.linalg.norm(v - np.outer(h, a), axis=1)
            t = float(face.params["half_angle"])
            r = rho * np.cos(t) - np.abs(h) * np.sin(t)
            return r if face.params.get("convex", True) else -r
    except (KeyError, TypeError, ValueError):
        return None
    return None


def boundary_points(face: NominalFace, spacing: float) -> np.ndarray:
    """Points every ``spacing`` along the boundary edges of the face's tessellation (edges used by 1 triangle)."""
    tris = np.asarray(face.triangles, dtype=np.int64)
    if len(tris) == 0:
        return np.zeros((0, 3))
    edges = np.sort(np.vstack([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    border = uniq[counts == 1]
    v = np.asarray(face.vertices, float)
    a, b = v[border[:, 0]], v[border[:, 1]]
    length = np.linalg.norm(b - a, axis=1)
    steps = np.maximum(1, np.ceil(length / spacing)).astype(int)
    t = np.concatenate([np.arange(s) / s for s in steps])
    idx = np.repeat(np.arange(len(border)), steps)
    return a[idx] + (b - a)[idx] * t[:, None]


def sample_edge_distances(nominal: Nominal, samples: SurfaceSamples, spacing: float) -> np.ndarray:
    """Distance of every nominal sample to the boundary of its own face (computed on the samples, which are
    far fewer than scan points; a scan point then inherits it from its nearest sample)."""
    out = np.full(len(samples), np.inf)
    order = np.argsort(samples.face, kind="stable")
    bounds = np.searchsorted(samples.face[order], np.arange(len(nominal.faces) + 1))
    for i, face in enumerate(nominal.faces):
        idx = order[bounds[i]:bounds[i + 1]]
        edge = boundary_points(face, max(spacing / 2, 0.01))
        if len(idx) and len(edge):
            out[idx], _ = cKDTree(edge).query(samples.points[idx], k=1, workers=-1)
    return out


def _trim(face: NominalFace, pts: np.ndarray, rounds: int = 2, k: float = 4.0) -> np.ndarray:
    """Mask of the points within k robust σ of the face's own fitted surface."""
    keep = np.ones(len(pts), dtype=bool)
    for _ in range(rounds):
        if keep.sum() < 12:
            break
        try:
            if face.kind == "plane":
                f = fit_plane(pts[keep])
                res = (pts - f.point) @ f.normal
            elif face.kind == "cylinder":
                f = fit_cylinder(pts[keep], face.params["axis"], face.params["center"], face.params["radius"],
                                 max_points=30_000)
                res = axis_distances(pts, f.center, f.axis) - f.radius
            else:
                return keep
        except VoxInspectError:
            return keep
        med = np.median(res[keep])
        scale = mad_scale(res[keep])
        keep = np.abs(res - med) <= max(k * scale, 1e-6)
    return keep


BAND = 0.3  # mm: the default match band; points beyond it are taken only by a widened band (FaceMatch.beyond)
DETACHED_SLOPE, DETACHED_STEP = 0.5, 0.05  # a widened band's point is detached beyond this slope + step (mm)


def detached_mask(face: NominalFace, pts: np.ndarray, d: np.ndarray, reach: float) -> np.ndarray:
    """Which of a face's points beyond :data:`BAND` (signed distances ``d``) sit next to (footprint on the
    nominal surface within ``reach``) one of its points within the band at a jump in distance steeper than
    :data:`DETACHED_SLOPE`: a surface not in the CAD beside the face (a rib, a boss, a flash), not the face itself
    deviating, whose points form one surface continuous with the rest (a tilted, shifted or bent face)."""
    outer = np.abs(d) > BAND
    mask = np.zeros(len(pts), dtype=bool)
    if outer.sum() < 10 or outer.all():
        return mask
    if face.kind == "plane":
        foot = pts - np.outer(d, np.asarray(face.params["normal"], float))
    elif face.kind == "cylinder":  # along the radius onto the nominal radius
        a = np.asarray(face.params["axis"], float) / np.linalg.norm(face.params["axis"])
        v = pts - np.asarray(face.params["center"], float)
        rad = v - np.outer(v @ a, a)
        r = np.maximum(np.linalg.norm(rad, axis=1), 1e-12)
        foot = pts - rad * ((r - float(face.params["radius"])) / r)[:, None]
    elif face.kind == "sphere":  # along the radius onto the sphere
        v = pts - np.asarray(face.params["center"], float)
        r = np.maximum(np.linalg.norm(v, axis=1), 1e-12)
        foot = pts - v * ((r - float(face.params["radius"])) / r)[:, None]
    else:  # a cone: the points themselves (their footprints' gaps are off by at most the distances' difference)
        foot = pts
    gap, j = cKDTree(foot[~outer]).query(foot[outer], k=1, distance_upper_bound=reach, workers=-1)
    near = np.isfinite(gap)
    jump = np.abs(d[outer][near] - d[~outer][j[near]])
    hit = np.flatnonzero(outer)[near]
    mask[hit[jump > DETACHED_STEP + DETACHED_SLOPE * gap[near]]] = True
    return mask


def nearest_samples(points: np.ndarray, samples: SurfaceSamples, reach: float,
                    order: np.ndarray | None = None) -> tuple:
    """(distance, index) of every point's nearest nominal sample within ``reach`` (inf, len(samples) beyond).

    ``order`` (e.g. the segmentation's voxel order) makes consecutive queries spatial neighbours, which
    keeps the k-d tree walk in cache (~25 % faster on 10^6 points); the bound prunes far branches."""
    if order is None:
        return samples.tree.query(points, k=1, workers=-1, distance_upper_bound=reach)
    d, i = samples.tree.query(np.take(points, order, axis=0), k=1, workers=-1, distance_upper_bound=reach)
    dist, nearest = np.empty_like(d), np.empty_like(i)
    dist[order], nearest[order] = d, i
    return dist, nearest


MIN_COVERAGE = 0.2       # share of a face's area that must hold scan points for it to count as scanned …
MIN_DENSITY_RATIO = 0.2  # … at this share of the scan's typical point density at least
COVERAGE_POINTS = 20_000  # the coverage test looks at up to this many of a face's points


DENSITY_K = 8  # the local density of a face's points is taken from the distance to their k-th neighbour


def face_coverage(face_samples: np.ndarray, pts: np.ndarray, radius: float, spacing: float) -> tuple:
    """(share of a face's nominal samples — its area — with a scan point within ``radius``, the median local
    density of its points over the density of a scan of point spacing ``spacing``). The local density of a
    point is ``k / (π d_k²)``, d_k the distance to its k-th neighbour (:data:`DENSITY_K`) among the face's
    points: a scanned surface has ~1 however narrow the face (a 2 mm high hole wall as much as a large plane,
    as long as it is a few spacings wide), a line of a neighbour's edge points ~0.15, scattered outliers a
    few %."""
    if len(face_samples) == 0 or len(pts) == 0:
        return 0.0, 0.0
    tree = cKDTree(pts)
    d, _ = tree.query(face_samples, k=1, distance_upper_bound=radius, workers=-1)
    coverage = float(np.isfinite(d).mean())
    if len(pts) <= DENSITY_K:
        return coverage, 0.0
    dk, _ = tree.query(pts, k=DENSITY_K + 1, workers=-1)
    local = DENSITY_K / (np.pi * np.maximum(dk[:, -1], 1e-9) ** 2)
    return coverage, float(np.median(local)) * max(spacing, 1e-9) ** 2


def inner_area(face: NominalFace, margin: float) -> float:
    """The face's area farther than ``margin`` from its boundary (area − boundary length × margin, at least a
    tenth of the area)."""
    tris = np.asarray(face.triangles, dtype=np.int64)
    if len(tris) == 0 or margin <= 0:
        return max(float(face.area), 1e-9)
    edges = np.sort(np.vstack([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    uniq, counts = np.unique(edges, axis=0, return_counts=True)
    border = uniq[counts == 1]
    v = np.asarray(face.vertices, float)
    length = float(np.linalg.norm(v[border[:, 1]] - v[border[:, 0]], axis=1).sum())
    return max(float(face.area) - length * margin, 0.1 * float(face.area), 1e-9)


def exact_edge_distances(face: NominalFace, pts: np.ndarray, step: float) -> np.ndarray:
    """Distance of ``pts`` to the boundary of ``face`` (its tessellation's boundary edges, sampled every
    ``step``): exact to ~step²/(8·d), unlike the nominal samples' own edge distance, which is only as fine as
    their spacing (1.7 mm on a large part: a 2 mm high hole wall would lose all its points to a 0.15 mm margin)."""
    edge = boundary_points(face, step)
    if len(edge) == 0 or len(pts) == 0:
        return np.full(len(pts), np.inf)
    d, _ = cKDTree(edge).query(pts, k=1, workers=-1)
    return d


def scan_spacing_estimate(points: np.ndarray, probe: int = 5000, k: int = 12) -> float:
    """Typical distance between neighbouring scan points (k-th neighbour distance of probe points, as on a
    surface: d_k ≈ spacing·√(k/π))."""
    if len(points) <= k:
        return 0.0
    step = max(1, len(points) // probe)
    d, _ = cKDTree(points).query(points[::step], k=k + 1, workers=-1)
    return float(np.median(d[:, -1])) / float(np.sqrt(k / np.pi))


def match_faces(points: np.ndarray, nominal: Nominal, samples: SurfaceSamples,
                clusters, band: float = BAND, edge_margin: float = 0.15, min_points: int = 20,
                order: np.ndarray | None = None, scan_spacing: float | None = None) -> tuple:
    """({face name: FaceMatch}, [face name or None per cluster]) for points already in CAD coordinates
    (``order``: a spatially coherent permutation of the points, for speed only; ``scan_spacing``: the
    scan's typical point spacing, estimated when not given).

    A face counts as scanned only if its points (within the band, beyond the edge margin) cover ≥
    ``MIN_COVERAGE`` of its interior (its nominal samples with a point within 2 spacings) at a local density ≥
    ``MIN_DENSITY_RATIO`` of the scan's typical one (``face_coverage``): a face lying on the table, whose band
    holds only scattered outliers and its neighbours' edge points, is "not scanned"."""
    spacing = float(np.sqrt(sum(f.area for f in nominal.faces) / max(len(samples), 1)))
    if scan_spacing is None or not np.isfinite(scan_spacing) or scan_spacing <= 0:
        scan_spacing = scan_spacing_estimate(points)
    sample_order = np.argsort(samples.face, kind="stable")
    sample_bounds = np.searchsorted(samples.face[sample_order], np.arange(len(nominal.faces) + 1))
    # a point within ``band`` of its face lies within sqrt(band² + spacing²) of a sample: farther ones match none
    dist, nearest = nearest_samples(points, samples, band + 3 * spacing, order)
    far = nearest >= len(samples)
    nearest[far] = 0
    face_of = samples.face[nearest].astype(np.int64)
    face_of[far] = len(nominal.faces)  # past the last face: in no face's range below
    edge_of_sample = sample_edge_distances(nominal, samples, spacing)
    # distance of a point to its face's boundary ≥ that of its nearest sample minus their gap (conservative)
    edge_dist = np.where(far, -np.inf, edge_of_sample[nearest] - np.where(far, 0.0, dist))
    matches = {}
    order = stable_order(face_of)
    bounds = np.searchsorted(face_of[order], np.arange(len(nominal.faces) + 1))
    for i, face in enumerate(nominal.faces):
        cand = order[bounds[i]:bounds[i + 1]]
        if len(cand) == 0:
            matches[face.name] = FaceMatch(face.name, cand, (), f"{face.name} not scanned: no scan points on "
                                                              "it (occluded or lying on the table)")
            continue
        d = surface_distance(face, points[cand])
        near = np.abs(d) <= band if d is not None else dist[cand] <= band
        beyond = int(np.count_nonzero(~near))
        cand, d = cand[near], None if d is None else d[near]
        if edge_margin > 0:
            # distance to the boundary measured along the surface: sqrt(3-D distance² − surface distance²), so a
            # neighbour's point just past the edge (as far from the boundary as from the surface: a plane's
            # points beside a hole's rim, within the band of the hole's wall) counts as on the edge. The
            # samples' edge distance ± the gap to the sample bounds the 3-D one (triangle inequality): only the
            # points it leaves undecided get their exact distance to the face's boundary
            off = np.abs(d) if d is not None else np.zeros(len(cand))
            lower = np.sqrt(np.maximum(edge_dist[cand] ** 2 - off ** 2, 0.0))
            lower[edge_dist[cand] < 0] = 0.0
            upper = edge_of_sample[nearest[cand]] + dist[cand]
            unsure = (lower < edge_margin) & (upper >= edge_margin)
            keep = lower >= edge_margin
            if unsure.any():
                exact = exact_edge_distances(face, points[cand[unsure]], min(edge_margin / 3, spacing / 2))
                keep[unsure] = np.sqrt(np.maximum(exact ** 2 - off[unsure] ** 2, 0.0)) >= edge_margin
            cand, d = cand[keep], None if d is None else d[keep]
        # coverage of the face's interior (beyond the edge margin, where the neighbours' edge points are gone)
        own = sample_order[sample_bounds[i]:sample_bounds[i + 1]]
        inner = own[edge_of_sample[own] >= edge_margin] if edge_margin > 0 else own
        if len(inner) == 0:
            inner = own
        if len(inner):
            stride = max(1, len(cand) // COVERAGE_POINTS)
            radius = 2.0 * max(spacing, scan_spacing * np.sqrt(stride))
            coverage, density = face_coverage(samples.points[inner], points[cand[::stride]], radius,
                                              scan_spacing * np.sqrt(stride))
            # a face only one or two spacings wide (a 1.9 mm bore wall scanned every 0.9 mm) is a line to the
            # k-NN density: there its count of points over its area beyond the margin says it is scanned
            density = max(density, len(cand) * scan_spacing ** 2 / inner_area(face, edge_margin))
            if coverage < MIN_COVERAGE or density < MIN_DENSITY_RATIO:
                matches[face.name] = FaceMatch(face.name, np.zeros(0, dtype=np.int64), (), (
                    f"{face.name} not scanned: its {len(cand)} scan points away from its edges cover "
                    f"{coverage:.0%} of its area at {min(density, 9.99):.0%} of the scan's point density "
                    "(occluded, lying on the table, or only outliers in its band)"))
                continue
        if len(cand) >= 12:
            keep = _trim(face, points[cand])
            cand, d = cand[keep], None if d is None else d[keep]
        # a widened band must not take a neighbouring surface that is not in the CAD (what the trim left of it)
        if band > BAND and d is not None:
            detached = detached_mask(face, points[cand], d, 3 * max(spacing, scan_spacing))
            n = int(detached.sum())
            rest = int(np.count_nonzero((np.abs(d) > BAND) & ~detached))
            if n >= max(10, 0.01 * len(cand)) and rest < max(10, 0.01 * len(cand)):
                # every point beyond the default band is on the other surface: the face itself does not deviate
                # beyond it, so it is measured from its points within the default band (what that band takes)
                own = np.abs(d) <= BAND
                cand, d, beyond = cand[own], d[own], 0
            elif n >= max(10, 0.01 * len(cand)):
                matches[face.name] = FaceMatch(face.name, np.zeros(0, dtype=np.int64), (), (
                    f"{face.name} not measured: {n} of its scan points within ±{band:.2g} mm lie on another surface "
                    "beside it, not in the CAD (a rib, boss or flash: detached from the face's own points)"), beyond)
                continue
        reason = ""
        if len(cand) < min_points:
            reason = (f"only {len(cand)} scan points on {face.name} away from its edges "
                      f"(occluded, not scanned, or the scan is not of this part)")
        matches[face.name] = FaceMatch(face.name, np.sort(cand), (), reason, beyond)
    cluster_face = []
    for c in clusters:
        faces, counts = np.unique(face_of[c.points], return_counts=True)
        best = int(faces[np.argmax(counts)])
        share = counts.max() / len(c.points)
        if best >= len(nominal.faces):  # most of the cluster is far from the CAD
            cluster_face.append(None)
            continue
        nf = nominal.faces[best]
        ok = share >= 0.5 and nf.kind == c.type
        cluster_face.append(nf.name if ok else None)
    per_face = {}
    for c, name in zip(clusters, cluster_face):
        if name:
            per_face.setdefault(name, []).append(c.id)
    matches = {k: FaceMatch(m.name, m.points, tuple(per_face.get(k, ())), m.reason, m.beyond)
               for k, m in matches.items()}
    return matches, cluster_face
