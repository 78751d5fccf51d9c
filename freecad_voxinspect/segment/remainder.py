"""What planes and cylinders leave: cones, spheres, tori and the free-form remainder (segmentation, last stage).

The points no plane or cylinder took are split into smooth regions: a k-nearest-neighbour graph whose edges
join points with nearly parallel normals (within ``NORMAL_ANGLE``) — region growing by normal continuity, so a
sphere and the cone it meets at an edge fall apart while a curved face stays whole. Each region with at least
``min_points`` points is offered to every kernel of ``freecad_voxinspect.primitives`` (plane, cylinder, sphere,
cone, torus: the same estimators the measurement uses), each fitted twice with the points within 3 robust σ of
the previous fit. The model kept is the one with the lowest robust residual (1.4826·MAD) that passes the noise
threshold (robust residual ≤ ``NOISE_FACTOR``·σ of the scan, ≥ ``MIN_SHARE`` of the region within 3σ); a
simpler model wins a near tie. Its inliers become a cluster; what is left of the region is tried again, and a
region that no model explains is one "freeform" cluster.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from freecad_voxinspect.common.arrays import mad_scale
from freecad_voxinspect.primitives import PrimitiveFit, fit_primitive
from freecad_voxinspect.primitives.cone import residuals as cone_residuals

NORMAL_ANGLE = 15.0     # degrees between neighbouring normals of one smooth region
NEIGHBOURS = 10
NOISE_FACTOR = 2.5      # a model explains a region when its robust residual is within this many σ …
MIN_SHARE = 0.5         # … and at least this share of the region (the dominant surface) lies within 3σ of it
CONE_MIN_DEG = 0.2      # a remainder cylinder becomes a cone of at least this half-angle …
CONE_GAIN = 30.0        # … when N·(rms_cyl² − rms_cone²)/σ² reaches this (the draft box's 0.5° core: ~56)
TIE = 1.25              # a simpler model wins when its robust residual is within this factor of the best
ORDER = ("plane", "cylinder", "sphere", "cone", "torus")   # by number of parameters
MAX_FIT_POINTS = 400    # model selection fits a subsample; the kept model is refit on all its inliers
AT_NOISE = 1.5          # a model this close to the noise (robust residual ≤ 1.5σ) ends the search
TRIM_ROUNDS = 4         # fits per model, each on the points within 3 robust σ of the previous one
NOISE_FLOOR = 1e-5      # σ is at least this share of the cloud's size (CAD-sampled clouds have σ = 0)
MAX_ROUNDS = 4          # models extracted per region before the rest is free-form


@dataclass(frozen=True)
class RemainderCluster:
    """One region of the remainder: ``kind`` (a primitive or "freeform"), its point indices, the fit."""

    kind: str
    points: np.ndarray
    fit: PrimitiveFit | None
    rms: float


def smooth_regions(points: np.ndarray, min_points: int) -> tuple:
    """(regions as index arrays into ``points``, unit normals) by normal continuity on the kNN graph."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    k = int(min(NEIGHBOURS, len(points) - 1))
    dist, nb = cKDTree(points).query(points, k=k + 1)
    nbp = points[nb] - points[nb].mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(np.einsum("nki,nkj->nij", nbp, nbp))
    normals = vec[:, :, 0]
    far = 4.0 * float(np.median(dist[:, 1]))
    src = np.repeat(np.arange(len(points)), k)
    dst, step = nb[:, 1:].ravel(), dist[:, 1:].ravel()
    cos = np.abs(np.einsum("ij,ij->i", normals[src], normals[dst]))
    keep = (step <= far) & (cos >= np.cos(np.radians(NORMAL_ANGLE)))
    graph = coo_matrix((np.ones(int(keep.sum())), (src[keep], dst[keep])), shape=(len(points),) * 2)
    _, comp = connected_components(graph, directed=False)
    order = np.argsort(comp, kind="stable")
    cuts = np.flatnonzero(np.diff(comp[order])) + 1
    regions = [r for r in np.split(order, cuts) if len(r) >= min_points]
    return sorted(regions, key=len, reverse=True), normals


def best_model(points: np.ndarray, normals: np.ndarray, sigma: float) -> tuple:
    """(fit, robust residual, inlier mask) of the model that explains ``points`` best, or (None, inf, None)."""
    step = max(1, len(points) // MAX_FIT_POINTS)
    candidates = []
    for kind in ORDER:
        sel = np.arange(0, len(points), step)
        fit = None
        for _ in range(TRIM_ROUNDS):  # fit, keep the points within 3 robust σ, refit
            fit = fit_primitive(kind, points[sel], normals=normals[sel])
            if not fit.ok:
                break
            res = fit.residuals(points)
            scale = max(mad_scale(res), sigma)
            trimmed = np.flatnonzero(np.abs(res) <= 3.0 * scale)[::step]
            if len(trimmed) < 12:
                fit = None
                break
            if np.array_equal(trimmed, sel):
                break   # a fixed point: every further round would fit these points again, to this fit
            sel = trimmed
        if fit is None or not fit.ok:
            continue
        res = fit.residuals(points)
        scale = mad_scale(res)
        inliers = np.abs(res) <= 3.0 * max(scale, sigma)
        if scale <= NOISE_FACTOR * sigma and inliers.mean() >= MIN_SHARE:
            candidates.append((fit, scale, inliers))
            if scale <= AT_NOISE * sigma:  # at the noise: no other model can explain it markedly better
                break
    if not candidates:
        return None, float("inf"), None
    lowest = min(c[1] for c in candidates)
    fit, scale, inliers = next(c for c in candidates if c[1] <= TIE * lowest + 1e-12)  # the simplest near-best
    if step > 1:  # refit on all inliers from the selection fit
        final = fit_primitive(fit.kind, points[inliers], normals=normals[inliers], guess=fit.params)
        if final.ok:
            res = final.residuals(points)
            fit, scale, inliers = final, mad_scale(res), np.abs(res) <= 3.0 * max(mad_scale(res), sigma)
    if fit.kind == "cylinder" and inliers.sum() >= 12:
        # a drafted bore or pin: a cylinder explains a 0.5° cone within the noise, but the cone explains it
        # significantly better (χ² gain N·(rms_cyl² − rms_cone²)/σ² ≥ CONE_GAIN, half-angle CONE_MIN_DEG–10°)
        q = points[inliers]
        cone = fit_primitive("cone", q, normals=normals[inliers])
        if cone.ok and np.radians(CONE_MIN_DEG) <= cone.params["half_angle"] <= np.radians(10.0):
            rms_cyl = float(np.sqrt(np.mean(fit.residuals(q) ** 2)))
            rms_cone = float(np.sqrt(np.mean(cone.residuals(q) ** 2)))
            if len(q) * (rms_cyl ** 2 - rms_cone ** 2) / max(rms_cone, sigma) ** 2 >= CONE_GAIN:
                res = cone.residuals(points)
                fit, scale = cone, mad_scale(res)
                inliers = np.abs(res) <= 3.0 * max(scale, sigma)
    return fit, scale, inliers


def detect_remainder(points: np.ndarray, rest: np.ndarray, sigma: float, min_points: int) -> list:
    """Clusters (``RemainderCluster``, indices into ``points``) of the unassigned points ``rest``."""
    if len(rest) < max(min_points, NEIGHBOURS + 2):
        return []
    sigma = max(sigma, NOISE_FLOOR * float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))))
    regions, normals = smooth_regions(points[rest], min_points)
    out = []
    for region in regions:
        left = region
        for _ in range(MAX_ROUNDS):
            if len(left) < min_points:
                break
            fit, scale, inliers = best_model(points[rest[left]], normals[left], sigma)
            if fit is None or inliers.sum() < min_points:
                break
            rms = float(np.sqrt(np.mean(fit.residuals(points[rest[left[inliers]]]) ** 2)))
            out.append(RemainderCluster(fit.kind, rest[left[inliers]], fit, rms))
            left = left[~inliers]
        if len(left) >= min_points:
            # several faces joined smoothly (a fillet tangent to its planes) that no one model explains:
            # surfaces grown from local patches, then what is left is free form
            keep = np.ones(len(left), dtype=bool)
            for kind, sub, fit in seeded_surfaces(points[rest[left]], normals[left], sigma, min_points):
                rms = float(np.sqrt(np.mean(fit.residuals(points[rest[left[sub]]]) ** 2)))
                out.append(RemainderCluster(kind, rest[left[sub]], fit, rms))
                keep[sub] = False
            left = left[keep]
        if len(left) >= min_points:
            out.append(RemainderCluster("freeform", rest[left], None, float("nan")))
    return out


SEEDS = 24            # seeded surfaces: local patches tried per extraction …
PATCH = 24            # … of this many nearest points each …
SEED_ROUNDS = 8       # … extractions per free-form region
SEED_KINDS = ("plane", "cylinder", "sphere")   # (a cone on a 24-point patch is ill-posed and slow)
SEED_GAIN = 1.1       # a model with more parameters must hold this many times the inliers of a simpler one
SEED_EVAL = 4000      # consensus counted on at most this many points of the region


def seeded_surfaces(p: np.ndarray, normals: np.ndarray, sigma: float, min_points: int) -> list:
    """(kind, indices into ``p``, fit) of the surfaces inside a region no single model explains: each round
    fits every kind of ``SEED_KINDS`` to ``SEEDS`` local patches (``PATCH`` nearest points of evenly spread
    seeds), counts each fit's points within 3σ, keeps the one with the most (a simpler kind wins unless the
    other holds ``SEED_GAIN`` times as many), refits it on the connected part of its inliers that holds the
    seed and extracts that part if it has ≥ ``min_points`` points. Deterministic (evenly strided seeds)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    out = []
    idx = np.arange(len(p))
    patch_fits = {}   # (seed, patch) in indices of ``p`` → its acceptable fits: a patch the last extraction
    #                   left untouched is met again in a later round (the kernels are deterministic)
    for _ in range(SEED_ROUNDS):
        if len(idx) < max(min_points, PATCH):
            break
        q, nq = p[idx], normals[idx]
        tree = cKDTree(q)
        ev = np.arange(0, len(q), max(1, len(q) // SEED_EVAL))
        qev = q[ev]
        best = None
        for s in np.linspace(0, len(q) - 1, min(SEEDS, len(q))).astype(int):
            _, nb = tree.query(q[s], k=PATCH)
            key = (int(idx[s]), idx[nb].tobytes())
            fits = patch_fits.get(key)
            if fits is None:
                fits = [f for f in (fit_primitive(kind, q[nb], normals=nq[nb]) for kind in SEED_KINDS)
                        if f.ok and f.rms <= 2.0 * sigma]
                patch_fits[key] = fits
            got = [(int(np.count_nonzero(np.abs(f.residuals(qev)) <= 3.0 * sigma)), f.kind, f) for f in fits]
            if not got:
                continue
            pick = got[0]
            for g in got[1:]:
                if g[0] > SEED_GAIN * pick[0]:
                    pick = g
            if best is None or pick[0] > best[0]:
                best = (pick[0], pick[1], pick[2], s)
        if best is None:
            break
        _, kind, f, s = best
        part = None
        for _ in range(2):   # the connected inliers holding the seed, refit on them
            inl = np.flatnonzero(np.abs(f.residuals(q)) <= 3.0 * sigma)
            if len(inl) < min_points or s not in set(inl.tolist()):
                part = None
                break
            dist, nb = cKDTree(q[inl]).query(q[inl], k=min(NEIGHBOURS, len(inl) - 1) + 1)
            far = 4.0 * float(np.median(dist[:, 1]))
            src = np.repeat(np.arange(len(inl)), nb.shape[1] - 1)
            ok = dist[:, 1:].ravel() <= far
            graph = coo_matrix((np.ones(int(ok.sum())), (src[ok], nb[:, 1:].ravel()[ok])), shape=(len(inl),) * 2)
            _, comp = connected_components(graph, directed=False)
            part = inl[comp == comp[int(np.searchsorted(inl, s))]]
            if len(part) < min_points:
                part = None
                break
            g = fit_primitive(kind, q[part], normals=nq[part], guess=f.params)
            if not g.ok:
                break
            f = g
        if part is None or len(part) < min_points:
            break
        out.append((kind, idx[part], f))
        keep = np.ones(len(idx), dtype=bool)
        keep[part] = False
        idx = idx[keep]
    return out


ABSORB_SHARE = 0.9   # a piece joins a cone whole when this share of its points lie on the cone (else only its
#                      points on the cone nearer to it than to the piece's own surface) …
ABSORB_GAP = 5.0     # … and its points come within this many point spacings of the cone's points
ABSORB_ROUNDS = 6


def _fit_params(params: dict) -> dict:
    """A cluster's segments.json cone parameters (lists, degrees) as a kernel guess (arrays, radians)."""
    return {"apex": np.asarray(params["apex"], float), "axis": np.asarray(params["axis"], float),
            "half_angle": float(np.radians(params["half_angle"])), "point": np.asarray(params["point"], float),
            "radius_at_point": float(params["radius_at_point"])}


def _own_residuals(c, p: np.ndarray) -> np.ndarray:
    """Distances of ``p`` to a plane or cylinder cluster's own surface."""
    from freecad_voxinspect.primitives.cylinder import axis_distances

    if c.type == "plane":
        return p @ c.normal - c.offset
    return axis_distances(p, c.axis_point, c.axis) - c.radius


def _spacing(p: np.ndarray) -> float:
    from scipy.spatial import cKDTree

    sub = p[:: max(1, len(p) // 2000)]
    return float(np.median(cKDTree(sub).query(sub, k=2)[0][:, 1])) / np.sqrt(max(1, len(p) // 2000))


def absorb_into_cones(points: np.ndarray, clusters: list, labels: np.ndarray, sigma: float,
                      min_points: int) -> tuple:
    """A cone the remainder found in part (a drafted core: its narrow strips look flat or cylindrical within the
    noise and went to plane and cylinder clusters before the remainder saw what was left): every smaller plane,
    cylinder or free-form cluster of which ≥ ``ABSORB_SHARE`` of the points lie within 3·max(rms, σ) of the cone
    joins it whole, and of the others the points within that band that lie nearer the cone than their own
    cluster's surface (a spurious cylinder across the core and a rib) — when they come within ``ABSORB_GAP`` point
    spacings of the cone's points; so do the unassigned points on it next to it. The cone is refit
    on the union with the kernel (its previous parameters the first guess) and keeps the points within
    3·max(rms, σ) of the refit, repeated while points join. Returns (clusters, labels); ids stay dense."""
    from dataclasses import replace

    from scipy.spatial import cKDTree

    cones = sorted((c for c in clusters if c.type == "cone" and c.params and len(c.points) >= min_points),
                   key=lambda c: -len(c.points))
    if not cones:
        return clusters, labels
    labels = labels.copy()
    members = {c.id: c.points for c in clusters}
    current = {c.id: c for c in clusters}
    changed = False
    for c0 in cones:
        c = current[c0.id]
        guess = _fit_params(c.params)
        for _ in range(ABSORB_ROUNDS):
            own = points[members[c.id]]
            tol = 3.0 * max(c.rms, sigma)
            tree = cKDTree(own)
            gap = ABSORB_GAP * _spacing(own)
            take = []
            for o in clusters:
                if o.id == c.id or o.type not in ("plane", "cylinder", "freeform") or not len(members[o.id]) \
                        or len(members[o.id]) >= len(members[c.id]):
                    continue
                po = members[o.id]
                rc = np.abs(cone_residuals(guess, points[po]))
                on = rc <= tol
                if not on.any():
                    continue
                if on.mean() >= ABSORB_SHARE:
                    on[:] = True   # the whole piece: a strip of the cone
                elif o.type != "freeform":   # its points nearer the cone than its own surface
                    on &= rc < np.abs(_own_residuals(o, points[po]))
                near = tree.query(points[po[on]], k=1, distance_upper_bound=gap)[0] <= gap
                if near.any():
                    take.append((o.id, po[on]))
            free = np.flatnonzero(labels < 0)
            free = free[np.abs(cone_residuals(guess, points[free])) <= tol]
            if len(free):
                free = free[tree.query(points[free], k=1, distance_upper_bound=gap)[0] <= gap]
            if not take and not len(free):
                break
            idx = np.unique(np.concatenate([members[c.id], free] + [t for _, t in take]))
            fit = fit_primitive("cone", points[idx], guess=guess)
            if not fit.ok:
                break
            res = fit.residuals(points[idx])
            keep = np.abs(res) <= 3.0 * max(fit.rms, sigma)
            idx = idx[keep]
            if not len(np.setdiff1d(idx, members[c.id], assume_unique=True)):
                break   # nothing joined
            fit = fit_primitive("cone", points[idx], guess=fit.params)
            if not fit.ok:
                break
            for j, t in take:
                members[j] = np.setdiff1d(members[j], idx, assume_unique=True)
            labels[labels == c.id] = -1
            labels[idx] = c.id
            members[c.id] = idx
            guess = fit.params
            rms = float(np.sqrt(np.mean(fit.residuals(points[idx]) ** 2)))
            c = replace(c, points=idx, params=fit.to_json(), rms=rms)
            current[c.id] = c
            changed = True
    if not changed:
        return clusters, labels
    out, relabel = [], np.full(len(clusters) + 1, -1, dtype=np.int32)
    for c in clusters:
        c = current[c.id]
        idx = members[c.id]
        if len(idx) < min_points:
            continue
        if len(idx) != len(c.points):
            c = replace(c, points=idx)   # gave points to a cone (plane and cylinder fits kept: most points stay)
        relabel[c.id] = len(out)
        out.append(replace(c, id=len(out)))
    labels = relabel[labels]
    return out, labels
