"""Point-level refinement (beyond the thesis): edges keep their points, clusters are refit on their final points.

Voxel clusters are coarse at boundaries: a voxel straddling an edge belongs to no cluster, or to one while
holding points of the neighbouring face. Every point is therefore re-assigned to the nearest surface among the
clusters owning its voxel or one of its 26 neighbours, if it lies within ``k·σ`` of that surface (σ = the
cluster's rms, floored by the scan noise). Points near no candidate surface stay unassigned (-1): outliers and
the points of faces that are neither planes nor cylinders. Interior voxels (a single candidate) take the fast
path; only boundary voxels go through the nearest-surface choice.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.primitives.cylinder import axis_distances, fit_cylinder
from freecad_voxinspect.primitives.plane import fit_plane
from freecad_voxinspect.segment.voxel import VoxelGrid, stable_order

LIKELY_CAP = 2.0   # boundary points go to the likeliest surface; its scale counts up to this many σ

_OFFSETS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)], dtype=np.int64)


@dataclass(frozen=True)
class Surface:
    """A fitted cluster surface: plane (normal, point) or cylinder (axis, point on axis, radius)."""

    kind: str
    normal_or_axis: np.ndarray
    point: np.ndarray
    radius: float
    rms: float

    def distance(self, p: np.ndarray) -> np.ndarray:
        return np.abs(self.signed_distance(p))

    def signed_distance(self, p: np.ndarray) -> np.ndarray:
        if self.kind == "plane":
            return (p - self.point) @ self.normal_or_axis
        return axis_distances(p, self.point, self.normal_or_axis) - self.radius


def surface_distances(points: np.ndarray, pidx: np.ndarray, surf: np.ndarray, surfaces: list) -> np.ndarray:
    """Distance of point ``pidx[k]`` to surface ``surf[k]``, vectorised per kind (``np.take`` gathers: about
    twice as fast as fancy indexing on big arrays)."""
    dist = np.empty(len(pidx))
    is_plane = np.array([s.kind == "plane" for s in surfaces])
    direction = np.array([s.normal_or_axis for s in surfaces], dtype=np.float64)
    anchor = np.array([s.point for s in surfaces], dtype=np.float64)
    plane = np.take(is_plane, surf)
    if plane.any():
        sp = surf[plane]
        p = np.take(points, pidx[plane], axis=0)
        offset = np.einsum("ij,ij->i", direction, anchor)
        dist[plane] = np.abs(np.einsum("ij,ij->i", p, np.take(direction, sp, axis=0)) - np.take(offset, sp))
    cyl = ~plane
    if cyl.any():
        radius = np.array([s.radius for s in surfaces])
        sc = surf[cyl]
        d = np.take(points, pidx[cyl], axis=0) - np.take(anchor, sc, axis=0)
        along = np.einsum("ij,ij->i", d, np.take(direction, sc, axis=0))
        radial = np.sqrt(np.maximum(np.einsum("ij,ij->i", d, d) - along ** 2, 0.0))
        dist[cyl] = np.abs(radial - np.take(radius, sc))
    return dist


def _expand(grid: VoxelGrid, voxels: np.ndarray) -> tuple:
    """Positions in ``grid.order`` of the points of the given voxels (concatenated, so runs are contiguous
    in memory) and the position of their voxel in ``voxels``."""
    counts = grid.counts[voxels]
    total = int(counts.sum())
    which = np.repeat(np.arange(len(voxels)), counts)
    first = np.cumsum(counts) - counts
    pos = np.arange(total) - np.repeat(first - grid.offsets[voxels], counts)
    return pos, which


def assign_points(points: np.ndarray, grid: VoxelGrid, voxel_owner: np.ndarray, surfaces: list,
                  sigma: float, k: float = 3.0, sorted_points: np.ndarray | None = None) -> np.ndarray:
    """Label every point with the nearest candidate surface within k·max(rms, σ), else -1.

    ``sorted_points`` = ``points[grid.order]`` (pass it when calling repeatedly): distances are computed on
    voxel-contiguous memory instead of gathering points at random."""
    n = len(points)
    labels = np.full(n, -1, dtype=np.int32)
    if not surfaces:
        return labels
    tol = np.array([k * max(s.rms, sigma) for s in surfaces])
    owned = np.flatnonzero(voxel_owner >= 0)
    # candidate (voxel, surface) pairs: owners of the voxel and of its 26 neighbours
    ijk = grid.coords(owned)
    pv, pc = [], []
    for off in _OFFSETS:
        nb = grid.lookup(ijk + off)
        ok = nb >= 0
        pv.append(nb[ok])
        pc.append(voxel_owner[owned[ok]])
    pv, pc = np.concatenate(pv), np.concatenate(pc)
    width = len(surfaces) + 1
    pair, _ = unique_keys(pv.astype(np.int64) * width + pc, len(grid.keys) * width)
    pv, pc = pair // width, pair % width
    ncand = np.bincount(pv, minlength=len(grid.keys))
    if sorted_points is None:
        sorted_points = points[grid.order]

    def label_chunk(cv: np.ndarray, cc: np.ndarray) -> None:
        pos, which = _expand(grid, cv)
        surf = cc[which]
        dist = surface_distances(sorted_points, pos, surf, surfaces)
        pidx = grid.order[pos]
        ok = dist <= tol[surf]
        single = ncand[cv[which]] == 1
        fast = ok & single
        labels[pidx[fast]] = surf[fast]
        multi = ok & ~single
        if multi.any():
            # the most likely surface (Gaussian residuals of scale s = tol/k): (d/s)² + 2·ln s, so that of two
            # surfaces a point lies equally many of their σ from, the less noisy one (a rim seen square-on
            # beside a wall seen at grazing incidence) takes it; s in the log term at most LIKELY_CAP·σ (an rms
            # beyond that is form deviation, a bowed face's, not noise)
            scale = tol[surf[multi]] / k
            md = (dist[multi] / scale) ** 2 + 2.0 * np.log(np.minimum(scale, LIKELY_CAP * sigma))
            mp, ms = pidx[multi], surf[multi]
            order = np.lexsort((md, mp))
            mp, ms = mp[order], ms[order]
            first = np.r_[True, mp[1:] != mp[:-1]]
            labels[mp[first]] = ms[first]

    # numpy releases the GIL in these array passes: two threads on two halves (split at a voxel boundary,
    # so every point is written by one thread only) use both cores.
    if n < 200_000 or len(pv) < 2:
        label_chunk(pv, pc)
    else:
        half = int(np.searchsorted(pv, pv[len(pv) // 2]))
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(2) as pool:
            list(pool.map(label_chunk, (pv[:half], pv[half:]), (pc[:half], pc[half:])))
    return labels


def refit(points: np.ndarray, labels: np.ndarray, surfaces: list) -> list:
    """Least-squares refit of every surface on its final points (a surface left with too few keeps its fit)."""
    order = stable_order(labels.astype(np.int64) + 1)
    bounds = np.searchsorted(labels[order], np.arange(len(surfaces) + 1))
    out = []
    for i, s in enumerate(surfaces):
        idx = order[bounds[i]:bounds[i + 1]]
        try:
            if s.kind == "plane" and len(idx) >= 3:
                f = fit_plane(points[idx], orient=s.normal_or_axis)
                out.append(Surface("plane", f.normal, f.point, 0.0, f.rms))
                continue
            if s.kind == "cylinder" and len(idx) >= 12:
                f = fit_cylinder(points[idx], s.normal_or_axis, s.point, s.radius, max_points=10_000)
                out.append(Surface("cylinder", f.axis, f.center, f.radius, f.rms))
                continue
        except VoxInspectError:
            pass
        out.append(s)
    return out


def unique_keys(key: np.ndarray, space: int) -> tuple:
    """(sorted unique keys, their counts) of non-negative integer keys below ``space``: a bincount when the key
    space is small (O(N + space)), else a sort."""
    if space <= 64_000_000:
        counts = np.bincount(key, minlength=space)
        uniq = np.flatnonzero(counts)
        return uniq, counts[uniq]
    return np.unique(key, return_counts=True)


def voxel_label_counts(grid: VoxelGrid, labels: np.ndarray, n_surfaces: int) -> tuple:
    """(keys voxel·n_surfaces + label, counts) of the labelled points, sorted by key."""
    ok = labels >= 0
    key = grid.point_voxel[ok].astype(np.int64) * n_surfaces + labels[ok]
    return unique_keys(key, len(grid.keys) * max(n_surfaces, 1))


def _touching_pairs(labels: np.ndarray, grid: VoxelGrid, n_surfaces: int) -> set:
    """Pairs of surface labels whose points share a voxel or lie in 26-adjacent voxels."""
    key, _ = voxel_label_counts(grid, labels, n_surfaces)
    vox, lab = key // n_surfaces, key % n_surfaces
    pairs = set()
    # same voxel
    starts = np.flatnonzero(np.r_[True, vox[1:] != vox[:-1]])
    counts = np.diff(np.r_[starts, len(vox)])
    for s, c in zip(starts[counts > 1], counts[counts > 1]):
        ls = lab[s:s + c]
        for i in range(c):
            for j in range(i + 1, c):
                pairs.add((int(ls[i]), int(ls[j])))
    # adjacent voxels: compare every label of one voxel with every label of the other (via a voxel→labels map)
    adj = grid.adjacency(np.unique(vox))
    if len(adj):
        first = np.full(len(grid.keys), -1, dtype=np.int64)
        first[vox[::-1]] = np.arange(len(vox))[::-1]
        nlab = np.bincount(vox, minlength=len(grid.keys))
        a, b = adj[:, 0], adj[:, 1]
        for da in range(int(nlab.max())):
            for db in range(int(nlab.max())):
                m = (nlab[a] > da) & (nlab[b] > db)
                la, lb = lab[first[a[m]] + da], lab[first[b[m]] + db]
                diff = la != lb
                lo, hi = np.minimum(la[diff], lb[diff]), np.maximum(la[diff], lb[diff])
                pairs.update(zip(lo.tolist(), hi.tolist()))
    return pairs


def merged_roots(n: int, merges) -> list:
    """Union–find over ``n`` items: for every (keep, absorb) pair the absorbed item's group joins the kept one's;
    returns each item's group root."""
    parent = list(range(n))

    def find(x):
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for keep, absorb in merges:
        parent[find(absorb)] = find(keep)
    return [find(i) for i in range(n)]


def merge_surfaces(points: np.ndarray, labels: np.ndarray, grid: VoxelGrid, surfaces: list, sigma: float,
                   l2: float) -> tuple:
    """Merge clusters that are one face: touching coplanar planes (a ring split at its corners) and cylinders
    with coincident axes and equal radius (eq 3.9), e.g. a bore seen from both ends with its middle hidden."""
    n = len(surfaces)
    if n < 2:
        return labels, surfaces
    touching = _touching_pairs(labels, grid, n)
    sizes = np.bincount(labels[labels >= 0], minlength=n)
    cylinders = [i for i, x in enumerate(surfaces) if x.kind == "cylinder"]
    candidates = {p for p in touching if surfaces[p[0]].kind == surfaces[p[1]].kind == "plane"}
    candidates |= {(i, j) for a, i in enumerate(cylinders) for j in cylinders[a + 1:]}
    order = stable_order(labels.astype(np.int64) + 1)
    bounds = np.searchsorted(labels[order], np.arange(n + 1))
    merges = []
    for i, j in sorted(candidates):
        si, sj = surfaces[i], surfaces[j]
        if si.kind == "plane":
            if 1.0 - abs(float(si.normal_or_axis @ sj.normal_or_axis)) > l2:
                continue
            # the smaller cluster must lie on the larger one's plane (its own normal may be poor: a sliver)
            big, small = (i, j) if sizes[i] >= sizes[j] else (j, i)
            sb = surfaces[big]
            d = sb.distance(points[order[bounds[small]:bounds[small + 1]]])
            same = len(d) > 0 and bool(np.mean(d <= 3.0 * max(sb.rms, sigma)) >= 0.9)
        else:
            same_r = abs(si.radius - sj.radius) <= max(3 * sigma, 0.005 * sj.radius)
            cosang = abs(float(si.normal_or_axis @ sj.normal_or_axis))
            off = float(axis_distances(sj.point[None, :], si.point, si.normal_or_axis)[0])
            coaxial = cosang >= np.cos(np.radians(0.5)) and off <= max(3 * sigma, 0.005 * si.radius)
            same = same_r and coaxial
        if same:
            merges.append((i, j))
    roots = merged_roots(n, merges)
    if len(set(roots)) == n:
        return labels, surfaces
    mapping = np.array(roots + [-1], dtype=np.int32)
    labels = mapping[labels]
    return labels, refit(points, labels, surfaces)


GROW_BAND = 1.0                      # mm: a smooth face may deviate this far from its fitted surface …
GROW_BAND_RELATIVE = 0.005           # … or this share of its extent, whichever is larger (a 500 mm shell: 2.5 mm)
GROW_SLOPE = np.tan(np.radians(5.0))  # steepest residual slope between neighbours of one smooth face
FORM_RMS = 3.0                       # a surface whose rms exceeds this many σ has form deviation
GROW_ABSORB = 0.8                    # a cluster joins when this share of its points continue the grown face
GROW_NORMAL_COS = np.cos(np.radians(30.0))  # a joining point's local normal within 30° of the surface's there


def grow_smooth(points: np.ndarray, labels: np.ndarray, surfaces: list, sigma: float, min_points: int,
                neighbours: int = 8) -> np.ndarray:
    """Grow the large faces over the points that continue them smoothly (a bowed plate, a real shell with
    0.3 mm of form deviation), instead of keeping only the points within 3σ of the best-fit surface.

    For each surface (largest first, ≥ ``min_points``), the candidates are the points within a band of it
    (``GROW_BAND`` or ``GROW_BAND_RELATIVE`` of its extent); from its own points a region grows over the
    candidates' k-nearest-neighbour graph, a neighbour joining when its residual differs from the one it is
    reached from by at most 3√2·σ + tan 5°·(their distance): the residual field of one smooth face is
    continuous, while a parallel face (the other wall of a 0.8 mm shell) or a face at an angle jumps. Unassigned
    points reached join the surface; a cluster joins (its reached points) only when ≥ ``GROW_ABSORB`` of its
    points are reached — a neighbouring face that merely touches keeps its points. A surface with form
    deviation (rms > ``FORM_RMS``·σ: its 3·rms band reaches into the faces beside it) regrows from its core
    (its points within 3σ) and lets go of the points of its band the growth does not reach, e.g. the strips
    of the side faces of a bowed plate. Returns the new labels (the caller refits)."""
    from scipy.spatial import cKDTree

    labels = labels.copy()
    n_surf = len(surfaces)
    tol = 3.0 * np.sqrt(2.0) * sigma
    for i in np.argsort(-np.bincount(labels[labels >= 0], minlength=n_surf), kind="stable"):
        own = np.flatnonzero(labels == i)
        if len(own) < min_points:
            continue  # too small, or absorbed by a larger face already
        s = surfaces[i]
        d = s.signed_distance(points)
        extent = float(np.linalg.norm(points[own].max(axis=0) - points[own].min(axis=0)))
        cand = np.flatnonzero(np.abs(d) <= max(GROW_BAND, GROW_BAND_RELATIVE * extent))
        cur = labels[cand]
        if np.all(cur == i):
            continue
        pc = points[cand]
        tree = cKDTree(pc)
        far = 5.0 * float(np.median(tree.query(pc, k=2, workers=-1)[0][:, 1]))  # no jumps across gaps
        # the k-NN lists (of the same tree: the same lists) only where the growth uses them: the points it
        # expands from or tests (below), not the candidates it never reaches
        dist = np.empty((len(cand), neighbours))
        nb = np.empty((len(cand), neighbours), dtype=np.int64)
        known = np.zeros(len(cand), dtype=bool)

        def knn(idx):
            q = idx[~known[idx]]
            if len(q):
                dq, jq = tree.query(pc[q], k=neighbours + 1, workers=-1)
                dist[q], nb[q] = dq[:, 1:], jq[:, 1:]
                known[q] = True

        r = d[cand]
        # the local normal (its point and neighbours) must follow the surface's: a chain of close points (several
        # stations, noise) otherwise walks around a sharp edge — across the 0.8 mm rim to the other wall of a shell
        facing = np.zeros(len(cand), dtype=np.int8)  # 0 unknown, 1 facing, -1 not: computed when reached
        accepted = cur == i
        form = s.rms > FORM_RMS * sigma  # its 3·rms band reaches into the faces next to it: regrow from its core
        if form:
            accepted &= np.abs(r) <= 3.0 * sigma
            if accepted.sum() < min_points:
                continue
        frontier = np.flatnonzero(accepted)
        rest = np.flatnonzero(~accepted)
        if len(rest) and len(frontier):  # only accepted points with a not-accepted candidate within the gap
            near = cKDTree(pc[rest]).query(pc[frontier], k=1, distance_upper_bound=far * (1.0 + 2e-9),
                                           workers=-1)[0]
            frontier = frontier[near <= far * (1.0 + 1e-9)]  # (a superset of those with a usable edge)
        else:
            frontier = frontier[:0]
        while len(frontier):
            knn(frontier)
            step, dst = dist[frontier], nb[frontier]
            src = np.repeat(frontier, neighbours).reshape(step.shape)
            ok = (step <= far) & ~accepted[dst]
            todo = np.unique(dst[ok][facing[dst[ok]] == 0])
            if len(todo):
                knn(todo)
                facing[todo] = np.where(_facing(pc, todo, nb[todo], s), 1, -1)
            ok[ok] = facing[dst[ok]] > 0
            ok[ok] = np.abs(r[dst[ok]] - r[src[ok]]) <= tol + GROW_SLOPE * step[ok]
            frontier = np.unique(dst[ok])
            accepted[frontier] = True
        if form:  # the points of its band that do not continue it smoothly belong to other faces
            labels[cand[(cur == i) & ~accepted]] = -1
            labels[np.setdiff1d(own, cand[cur == i], assume_unique=True)] = -1
        reached = accepted & (cur != i)
        if not reached.any():
            continue
        owners = cur[reached]
        total = np.bincount(labels[labels >= 0], minlength=n_surf)
        hit = np.bincount(owners[owners >= 0], minlength=n_surf)
        joins = np.r_[hit >= GROW_ABSORB * np.maximum(total, 1), True]  # last slot: unassigned (-1) always
        labels[cand[reached][joins[owners]]] = i
    return labels


def _facing(p: np.ndarray, idx: np.ndarray, nb: np.ndarray, s: Surface) -> np.ndarray:
    """True where the plane through point ``p[idx]`` and its neighbours ``nb`` (indices into ``p``) is within
    ``GROW_NORMAL_COS`` of the surface normal there (a plane's normal, a cylinder's radial direction)."""
    q = p[np.column_stack([idx, nb])]
    p = p[idx]
    q = q - q.mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", q, q))
    local = vec[:, :, 0]
    if s.kind == "plane":
        ref = np.broadcast_to(s.normal_or_axis, p.shape)
    else:
        d = p - s.point
        ref = d - np.outer(d @ s.normal_or_axis, s.normal_or_axis)
        ref = ref / np.maximum(np.linalg.norm(ref, axis=1, keepdims=True), 1e-12)
    return np.abs(np.einsum("ij,ij->i", local, ref)) >= GROW_NORMAL_COS
