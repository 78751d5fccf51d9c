"""Fillets between two plane clusters (segmentation, after the remainder): the rounded edge of a moulded part.

A fillet of radius R between two planes is the cylinder tangent to both: its axis is parallel to their line of
intersection L, its centre line at distance R from both, on the side where the planes' bodies meet. Only R is
free, so it is found on a few hundred points although the arc is narrower than a voxel (R0.5: a 0.8 mm strip,
of which the two planes' 3σ bands take half, the rest falls into free-form scraps or tiny remainder clusters).

For each pair of large plane clusters at ≥ 20° (flat ones: rms ≤ ``RMS_MAX``·σ) whose points both come within 2·``RADIUS_MAX`` of L (along a
common stretch of it), screened on a strided sample: the radius is searched on a coarse grid (the most points
between both planes, > 3σ from each, within 3σ of the arc, in the wedge between its two tangency lines), then
on a fine one by the truncated quadratic loss of the whole corner model (the arc in the wedge, each plane
beyond its tangency line: a fit on the wedge's points alone drifts, a larger arc also fitting the planes' points
near the tangency). A fillet is kept when ≥ ``min_points`` points lie on it, a quarter of them
(≥ ``min_points``/2) farther than 3σ from both planes (a sharp edge has none), and its rms is at noise level.
Its points are those of the two planes, of free-form regions, of unassigned points and of scraps (clusters
mostly on it) that lie in the wedge within 3·max(rms, σ) of it: in the wedge, the nearest-surface rule is
replaced by the tangency line (a noisy point near the tangency is closer to
the plane or to the arc by chance; which side of the tangency line it lies on is not).
"""

from __future__ import annotations

import numpy as np

ANGLE_MIN = 20.0          # degrees between the planes' normals at least (nearly coplanar faces: no fillet)
SAMPLE = 50_000           # a strided sample of this many points screens each pair first
RADIUS_MAX = 3.0          # mm: the largest fillet radius looked for
PLANE_MIN_SHARE = 0.002   # planes of at least this share of the points (and 5·min_points) bound fillets
OFF_SHARE = 0.25          # ≥ this share of a fillet's points lie beyond 3σ of both planes (a sharp edge: none)
RMS_MAX = 2.0             # a fillet's rms is within this many σ
SOFT_SHARE = 0.5          # a cluster with ≥ this share of its points on a fillet is a scrap of it
RADII = 48                # radius grid of the first search …
FIT_POINTS = 20_000       # the radius searches use every k-th point, fewer than 2× this many
SCREEN_MIN = 3            # sample points on an arc, at least, for a pair to be looked at on every point
FINE_SPAN = 1.15          # … then ×/÷ this factor around its best …
FINE_STEPS = 57           # … in this many steps (0.5 %)


def _frame(na, nb, pa, pb):
    """(L0, u, na', nb', da, db): the intersection line (point, direction), the normals oriented so that the
    other plane's points lie on their negative side, and each plane's in-plane direction away from L."""
    u = np.cross(na, nb)
    u /= np.linalg.norm(u)
    a = np.vstack([na, nb, u])
    # offsets from the points themselves (not the cluster offsets: their signs follow the normals)
    l0 = np.linalg.solve(a, np.array([float(np.median(pa @ na)), float(np.median(pb @ nb)), 0.0]))
    na = na * (-1.0 if np.median((pb - l0) @ na) > 0 else 1.0)
    nb = nb * (-1.0 if np.median((pa - l0) @ nb) > 0 else 1.0)
    da, db = np.cross(u, na), np.cross(u, nb)
    da *= 1.0 if np.median((pa - l0) @ da) > 0 else -1.0
    db *= 1.0 if np.median((pb - l0) @ db) > 0 else -1.0
    return l0, u, na, nb, da, db


def _centre(l0, na, nb, radius):
    return l0 - radius * (na + nb) / (1.0 + float(na @ nb))


def _arc2(q, frame, radius):
    """(in the wedge, signed radial residual) of cross-section points ``q`` (M, 2) for the fillet of ``radius``;
    ``frame`` = (na, nb, da, db) in the cross-section and na·nb."""
    na, nb, da, db, cos = frame
    d = q + radius * (na + nb) / (1.0 + cos)
    return (d @ da <= 0.0) & (d @ db <= 0.0), np.hypot(d[:, 0], d[:, 1]) - radius


def _coarse_radius(q, frame, radii, tol):
    """(radius, count): the radius of ``radii`` whose arc (in its wedge) holds the most of ``q`` within ``tol``."""
    counts = [int(np.count_nonzero(np.logical_and(*_arc_hits(q, frame, r_, tol)))) for r_ in radii]
    k = int(np.argmax(counts))
    return float(radii[k]), counts[k]


def _arc_hits(q, frame, radius, tol):
    wedge, res = _arc2(q, frame, radius)
    return wedge, np.abs(res) <= tol


def _soft_share(owner, a, b, free, sizes, stride) -> float:
    """Share of an arc's points (their labels ``owner``; a sample of every ``stride``-th) that a fillet may take:
    unassigned, free-form, of the two planes ``a``, ``b``, or of a cluster lying mostly on the arc (a scrap)."""
    if len(owner) == 0:
        return 0.0
    soft = free.copy()
    soft[a] = soft[b] = True
    hit = np.bincount(owner[owner >= 0], minlength=len(sizes)) * stride
    soft[:-1] |= hit >= SOFT_SHARE * np.maximum(sizes, 1)
    return float(np.mean(soft[owner]))


def _corner_loss(q, frame, radius, dist_a, dist_b, tol):
    """Σ min(d², tol²) of the points' distances d to the corner model of ``radius``: the arc in the wedge, each
    plane beyond its tangency line (a truncated quadratic: points of other faces count ``tol²`` whatever R)."""
    na, nb, da, db, cos = frame
    d = q + radius * (na + nb) / (1.0 + cos)
    sa, sb = d @ da > 0.0, d @ db > 0.0
    dist = np.where(sa, np.abs(dist_a), np.where(sb, np.abs(dist_b), np.abs(np.hypot(d[:, 0], d[:, 1]) - radius)))
    return float(np.sum(np.minimum(dist, tol) ** 2))


def _line_distance(q, l0, u):
    d = q - l0
    return np.linalg.norm(d - np.outer(d @ u, u), axis=1), d @ u


def detect_fillets(points: np.ndarray, clusters: list, labels: np.ndarray, sigma: float, min_points: int) -> list:
    """Fillets as ``(point indices, axis point, axis, radius, rms)`` (indices into ``points``), each taking its
    points from the two planes, free-form regions and scraps (see the module docstring); ``clusters`` as built
    by the pipeline (``id``, ``type``, ``points``, ``normal``, ``offset``), ``labels`` their ids per point."""
    n = len(points)
    big = [c for c in clusters if c.type == "plane" and len(c.points) >= max(5 * min_points, PLANE_MIN_SHARE * n)
           and c.rms <= RMS_MAX * sigma]   # a bowed face's plane (rms ≫ σ) leaves its own points off it
    if len(big) < 2:
        return []
    free = np.zeros(len(clusters) + 1, dtype=bool)   # free-form regions: a fillet takes its points on it
    free[[c.id for c in clusters if c.type == "freeform"]] = True
    free[-1] = True   # unassigned (labels -1 index the last slot)
    sizes = np.bincount(labels[labels >= 0], minlength=len(clusters))
    tol3 = 3.0 * sigma
    samples = {c.id: points[c.points[:: max(1, len(c.points) // 3000)]] for c in big}
    out = []
    taken = np.zeros(n, dtype=bool)
    stride = max(1, n // SAMPLE)
    radii = np.geomspace(max(2.0 * sigma, 1e-3), RADIUS_MAX, RADII)
    screen = np.arange(0, n, stride)
    screen_points = points[screen]
    for i, a in enumerate(big):
        for b in big[i + 1:]:
            cos = abs(float(a.normal @ b.normal))
            if cos > np.cos(np.radians(ANGLE_MIN)):
                continue
            pa, pb = samples[a.id], samples[b.id]
            l0, u, na, nb, da, db = _frame(a.normal, b.normal, pa, pb)
            ra, ta = _line_distance(pa, l0, u)
            rb, tb = _line_distance(pb, l0, u)
            near_a, near_b = ra <= RADIUS_MAX * 2, rb <= RADIUS_MAX * 2
            if near_a.sum() < 3 or near_b.sum() < 3:
                continue
            t0 = max(ta[near_a].min(), tb[near_b].min())
            t1 = min(ta[near_a].max(), tb[near_b].max())
            if t1 <= t0:
                continue
            # screen on the strided sample: enough points near L, along the common stretch, off both planes
            e1 = na   # the cross-section ⊥ L (every direction of the model lies in it): 2-D coordinates
            e2 = np.cross(u, e1)
            basis = np.column_stack([e1, e2, u])
            frame = tuple(np.array([v @ e1, v @ e2]) for v in (na, nb, da, db)) + (float(na @ nb),)
            ps = screen_points @ basis - l0 @ basis
            near_s = (np.abs(ps[:, 0]) <= 2 * RADIUS_MAX) & (np.abs(ps[:, 1]) <= 2 * RADIUS_MAX) \
                & (ps[:, 2] >= t0) & (ps[:, 2] <= t1)
            near_s[near_s] = np.hypot(ps[near_s, 0], ps[near_s, 1]) <= 2 * RADIUS_MAX
            qs = ps[near_s, :2]
            off_s = (qs @ frame[0] < -tol3) & (qs @ frame[1] < -tol3)
            if off_s.sum() * stride < max(min_points // 2, 1):
                continue
            # … and on the sample's points off both planes, some arc of the radius grid holds enough of them
            qs2 = qs[off_s]
            radius, count = _coarse_radius(qs2, frame, radii, tol3)
            if count * stride < max(min_points // 2, SCREEN_MIN * stride):
                continue
            hits = np.logical_and(*_arc_hits(qs2, frame, radius, tol3))
            if _soft_share(labels[screen[near_s][off_s][hits]], a.id, b.id, free, sizes, stride) < SOFT_SHARE:
                continue
            # candidates: every point along the common stretch within the largest fillet's reach of L (its
            # tangency lines lie R·tan(φ/2) from L, φ the angle between the oriented normals)
            tan_half = float(np.tan(0.5 * np.arccos(np.clip(na @ nb, -1.0, 1.0))))
            reach = RADIUS_MAX * tan_half + 3.0 * tol3
            proj = points @ basis - l0 @ basis
            keep = (np.hypot(proj[:, 0], proj[:, 1]) <= min(reach, 2 * RADIUS_MAX)) & (proj[:, 2] >= t0) \
                & (proj[:, 2] <= t1) & ~taken
            cand = np.flatnonzero(keep)
            if len(cand) < min_points:
                continue
            q = proj[cand, :2]
            dist_a, dist_b = q @ frame[0], q @ frame[1]
            # off both planes by > 3σ, between them (an arc lies on the negative side of both oriented normals):
            # the points only a fillet explains
            off = (dist_a < -tol3) & (dist_b < -tol3)
            if off.sum() < max(min_points // 2, 1):
                continue
            qo = q[off]
            step = max(1, len(qo) // FIT_POINTS)
            radius, count = _coarse_radius(qo[::step], frame, radii, tol3)
            if count * step < max(min_points // 2, 1):
                continue
            hits = np.logical_and(*_arc_hits(qo[::step], frame, radius, tol3))
            if _soft_share(labels[cand[off][::step][hits]], a.id, b.id, free, sizes, step) < SOFT_SHARE:
                continue   # the arc runs through another face's points (the far side of a plate)
            # the corner's points within the reach of the fillets of the fine search
            near = np.hypot(q[:, 0], q[:, 1]) <= FINE_SPAN * radius * (tan_half + 1.0) + 3.0 * tol3
            cand, q, dist_a, dist_b, off = cand[near], q[near], dist_a[near], dist_b[near], off[near]
            if len(cand) < min_points:
                continue
            # fine search: the radius whose partition of the corner (arc in the wedge, each plane beyond its
            # tangency line) fits the corner's points best (truncated quadratic) — a larger arc also fits the
            # planes' points near the tangency, a smaller one the arc's: a fit on the wedge's points alone drifts
            fine = radius * np.geomspace(1.0 / FINE_SPAN, FINE_SPAN, FINE_STEPS)
            step = max(1, len(q) // FIT_POINTS)
            loss = [_corner_loss(q[::step], frame, r_, dist_a[::step], dist_b[::step], tol3) for r_ in fine]
            radius = float(fine[int(np.argmin(loss))])
            wedge, res = _arc2(q, frame, radius)
            on = wedge & (np.abs(res) <= tol3)
            if on.sum() < min_points:
                continue
            rms = float(np.sqrt(np.mean(res[on] ** 2)))
            off_on = on & off
            if off_on.sum() < max(min_points // 2, OFF_SHARE * on.sum()) or rms > RMS_MAX * sigma:
                continue
            on = wedge & (np.abs(res) <= 3.0 * max(rms, sigma))
            # which clusters give their points: the two planes, free form, unassigned, and scraps mostly on it
            owner = labels[cand[on]]
            hit = np.bincount(owner[owner >= 0], minlength=len(clusters))
            soft = free.copy()
            soft[a.id] = soft[b.id] = True
            soft[:-1] |= hit >= SOFT_SHARE * np.maximum(sizes, 1)
            give = on & soft[labels[cand]]
            if give.sum() < min_points:
                continue
            idx = cand[give]
            taken[idx] = True
            centre = _centre(l0, na, nb, radius)
            out.append((idx, centre, u, radius, rms))
    return out
