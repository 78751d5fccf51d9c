"""Laser passes for each selected orientation: candidate straight sweeps, greedy selection, collision checks and
the estimated acquisition time.

A *pass* is one head position (tilt, azimuth) and one straight horizontal sweep of the scanner's tool centre
point (TCP, the centre of the field of view) across a stripe ``fov_width`` wide and a depth slab
``depth_of_field`` deep of the posed part. A sample is acquired by a pass when the beam reaches it (incidence,
no self-occlusion) and it lies inside the swept field of view. Candidates tile every visible region with
stripes × slabs for every head direction; the greedy selection (thesis Ch. 2 §3) takes the candidate adding the
most points (area × cos incidence) on not-yet-acquired area and stops when no pass adds ≥ 0.1 % of the surface.
The second orientation starts from what the first acquired; the third also targets the area acquired by *both*
earlier ones and, until it overlaps each of them by ``MIN_OVERLAP`` of the surface, what either acquired, so its
cloud can be merged with both ("assembly match").

Passes are planned once per part (relative to its footprint centre) and realised on the table for every cavity
of the layout: cavities on one line along the sweep share one sweep. A relative pass is kept only if every
realised sweep — the descent from the safe height, the sweep and the retract — keeps the scanner body (a
capsule behind the window) clear of the table and of every part, and stays inside the CMM's strokes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from freecad_voxinspect.common.progress import ProgressFn, null_progress
from freecad_voxinspect.scanplan.machine import CMM, LineScanner, Table
from freecad_voxinspect.scanplan.orientations import Orientation, PlanningSurface, scene_for, visible_along

STOP_GAIN = 0.001
MIN_OVERLAP = 0.1
OVERLAP = 0.1
RUN_IN = 2.0
MAX_PASSES_PER_ORIENTATION = 400


@dataclass(frozen=True, eq=False)
class Pass:
    """One selected pass: head position, the sweep relative to the part's footprint centre (``start``/``end``
    of the TCP), the fraction of the surface it newly acquired (``gain``) and its realised sweeps on the
    table (``sweeps``: pairs of TCP start/end in table coordinates); ``acquired`` masks the samples it sees;
    ``step`` is its rank in the greedy selection (passes are then reordered to save head indexings)."""

    orientation: int
    tilt_deg: float
    azimuth_deg: float
    direction: np.ndarray
    sweep: np.ndarray
    start: np.ndarray
    end: np.ndarray
    gain: float
    sweeps: tuple
    acquired: np.ndarray = field(repr=False)
    step: int = 0


@dataclass(frozen=True, eq=False)
class _Candidate:
    tilt: float
    azimuth: float
    direction: np.ndarray
    sweep: np.ndarray
    start: np.ndarray
    end: np.ndarray
    members: np.ndarray
    quality: np.ndarray


def _centres(lo: float, hi: float, width: float) -> np.ndarray:
    """Centres of windows ``width`` wide covering [lo, hi] with ``OVERLAP`` overlap."""
    extent = hi - lo
    if extent <= width:
        return np.array([(lo + hi) / 2])
    step = width * (1 - OVERLAP)
    n = int(math.ceil((extent - width) / step)) + 1
    return np.linspace(lo + width / 2, hi - width / 2, n)


def _sweep_axes(tilt: float, azimuth: float) -> list:
    if tilt == 0.0:
        return [np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0])]
    a = math.radians(azimuth)
    return [np.array([-math.sin(a), math.cos(a), 0.0])]


def candidate_passes(surface: PlanningSurface, orientation: Orientation, scanner: LineScanner = LineScanner(),
                     cmm: CMM = CMM(), scene=None) -> list:
    """Every stripe × slab sweep of every head direction that acquires at least one sample of the posed part."""
    scene = scene_for(surface) if scene is None else scene
    pts = orientation.to_table(surface.points)
    heads = cmm.head_directions()
    beams = np.array([d for _t, _a, d in heads])
    vis = visible_along(surface, scene, orientation.to_nominal(beams), scanner.max_incidence_deg)
    nrm = surface.normals @ orientation.rotation.T
    out = []
    half_w, half_d = scanner.fov_width / 2, scanner.depth_of_field / 2
    for (tilt, az, d), seen in zip(heads, vis):
        idx = np.flatnonzero(seen)
        if len(idx) == 0:
            continue
        cos_inc = (nrm[idx] @ -d).astype(np.float32)
        for s in _sweep_axes(tilt, az):
            c = np.cross(d, s)
            c /= np.linalg.norm(c)
            q = pts[idx]
            u, v, w = q @ s, q @ c, q @ d
            for vc in _centres(v.min(), v.max(), scanner.fov_width):
                in_stripe = np.abs(v - vc) <= half_w
                if not in_stripe.any():
                    continue
                for wc in _centres(w[in_stripe].min(), w[in_stripe].max(), scanner.depth_of_field):
                    sel = in_stripe & (np.abs(w - wc) <= half_d)
                    if not sel.any():
                        continue
                    members = np.zeros(len(pts), bool)
                    members[idx[sel]] = True
                    quality = np.zeros(len(pts), np.float32)
                    quality[idx[sel]] = cos_inc[sel]
                    u0, u1 = u[sel].min() - RUN_IN, u[sel].max() + RUN_IN
                    base = c * vc + d * wc
                    out.append(_Candidate(tilt, az, d, s, base + s * u0, base + s * u1, members, quality))
    return out


def _seg_dist(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    den = float(ab @ ab)
    t = np.zeros(len(p)) if den < 1e-18 else np.clip((p - a) @ ab / den, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def _dist_to_parallelogram(p: np.ndarray, a: np.ndarray, e1: np.ndarray, e2: np.ndarray) -> np.ndarray:
    """Distance of points to the parallelogram a + α e1 + β e2 (α, β ∈ [0, 1])."""
    d = np.minimum.reduce([_seg_dist(p, a, a + e1), _seg_dist(p, a, a + e2),
                           _seg_dist(p, a + e1, a + e1 + e2), _seg_dist(p, a + e2, a + e1 + e2)])
    g = np.array([[e1 @ e1, e1 @ e2], [e1 @ e2, e2 @ e2]])
    if abs(np.linalg.det(g)) < 1e-9 * max(np.trace(g), 1e-12) ** 2:
        return d
    rel = p - a
    ab = np.linalg.solve(g, np.vstack([rel @ e1, rel @ e2]))
    inside = (ab >= 0).all(axis=0) & (ab <= 1).all(axis=0)
    if inside.any():
        n = np.cross(e1, e2)
        n /= np.linalg.norm(n)
        d[inside] = np.abs(rel[inside] @ n)
    return d


class _Obstacles:
    """Everything the scanner body must avoid: the table top and sample points of every placed part."""

    def __init__(self, points: np.ndarray, scanner: LineScanner, cmm: CMM, table: Table):
        order = np.argsort(points[:, 0], kind="stable")
        self.points = points[order]
        self._x = self.points[:, 0]
        self.scanner, self.cmm, self.table = scanner, cmm, table
        self.lo = -np.asarray(table.origin, float)
        self.hi = np.asarray(cmm.strokes, float) - np.asarray(table.origin, float)

    def body_axis(self, tcp: np.ndarray, d: np.ndarray) -> tuple:
        """Start point and vector of the capsule axis behind the window for a TCP position."""
        sc = self.scanner
        window = tcp - d * sc.stand_off
        a = window - d * sc.body_radius
        return a, -d * max(sc.body_length - sc.body_radius, 0.0)

    def collides(self, p0: np.ndarray, p1: np.ndarray, d: np.ndarray) -> bool:
        """True if the body collides while its TCP moves straight from ``p0`` to ``p1`` with beam ``d``."""
        r = self.scanner.body_radius + self.cmm.clearance
        a, e1 = self.body_axis(p0, d)
        e2 = p1 - p0
        corners = np.array([a, a + e1, a + e2, a + e1 + e2])
        if corners[:, 2].min() - self.scanner.body_radius < self.cmm.clearance:
            return True
        lo, hi = corners.min(axis=0) - r, corners.max(axis=0) + r
        i0, i1 = np.searchsorted(self._x, [lo[0], hi[0]])
        slab = self.points[i0:i1]
        near = slab[np.all((slab[:, 1:] >= lo[1:]) & (slab[:, 1:] <= hi[1:]), axis=1)]
        if len(near) == 0:
            return False
        return bool((_dist_to_parallelogram(near, a, e1, e2) < r).any())

    def in_strokes(self, *tcps: np.ndarray) -> bool:
        p = np.array(tcps)
        return bool(np.all(p >= self.lo - 1e-9) and np.all(p <= self.hi + 1e-9))


def safe_height(parts_height: float, scanner: LineScanner, cmm: CMM) -> float:
    """TCP height from which any head position clears every part: travel moves happen there."""
    return parts_height + scanner.body_radius + cmm.clearance + cmm.safe_margin


def realise(cand_start: np.ndarray, cand_end: np.ndarray, sweep: np.ndarray, positions: np.ndarray) -> tuple:
    """Table-frame sweeps of a relative pass for parts at ``positions`` (K, 2): parts on one line along the
    sweep share a sweep."""
    h = np.array([-sweep[1], sweep[0], 0.0])
    groups = {}
    for pos in positions:
        p3 = np.array([pos[0], pos[1], 0.0])
        groups.setdefault(round(float(p3 @ h), 3), []).append(p3)
    out = []
    for key in sorted(groups):
        ps = sorted(groups[key], key=lambda p: float(p @ sweep))
        out.append((cand_start + ps[0], cand_end + ps[-1]))
    return tuple(out)


def _feasible(c: _Candidate, positions: np.ndarray, obstacles: _Obstacles, z_safe: float) -> tuple | None:
    sweeps = realise(c.start, c.end, c.sweep, positions)
    for s0, s1 in sweeps:
        top0, top1 = np.array([s0[0], s0[1], z_safe]), np.array([s1[0], s1[1], z_safe])
        if not obstacles.in_strokes(s0, s1, top0, top1):
            return None
        if (obstacles.collides(top0, s0, c.direction) or obstacles.collides(s0, s1, c.direction)
                or obstacles.collides(s1, top1, c.direction)):
            return None
    return sweeps


def plan_passes(surface: PlanningSurface, orientations: list, placements: dict, obstacle_points: dict,
                scanner: LineScanner = LineScanner(), cmm: CMM = CMM(), table: Table = Table(),
                progress: ProgressFn = null_progress) -> list:
    """Greedy passes for the selected ``orientations`` (scanning order). ``placements[rank]`` are the (K, 2)
    footprint centres on the table, ``obstacle_points[rank]`` (M, 3) points of every placed part."""
    scene = scene_for(surface)
    total = surface.total_area
    acquired_by = []
    passes = []
    for k, o in enumerate(orientations):
        sub = lambda f, s: progress((k + f) / len(orientations), f"orientation {o.rank}: {s}")  # noqa: E731
        sub(0.0, "candidate passes")
        cands = candidate_passes(surface, o, scanner, cmm, scene)
        positions = np.asarray(placements[o.rank], float)
        obstacles = _Obstacles(np.asarray(obstacle_points[o.rank], float), scanner, cmm, table)
        z_safe = safe_height(float(obstacle_points[o.rank][:, 2].max()), scanner, cmm)
        pool_bad = set()
        before = np.zeros(len(surface.points), bool)
        for m in acquired_by:
            before |= m
        here = np.zeros(len(surface.points), bool)
        feasible = {}
        pool = list(range(len(cands)))
        quality = np.array([c.quality for c in cands]) if cands else np.zeros((0, len(surface.points)), np.float32)
        w = surface.weight.astype(np.float32)
        count = 0
        while pool and count < MAX_PASSES_PER_ORIENTATION:
            want = _target(k, before, acquired_by, here, surface) & ~here
            wq = w * want
            score = quality[pool] @ wq
            area_gain = (quality[pool] > 0) @ wq / total
            chosen = None
            for j in np.argsort(-score, kind="stable"):
                if area_gain[j] < STOP_GAIN:
                    continue
                ci = pool[j]
                if ci not in feasible:
                    feasible[ci] = _feasible(cands[ci], positions, obstacles, z_safe)
                if feasible[ci] is not None:
                    chosen = (ci, float(area_gain[j]))
                    break
                pool_bad.add(ci)
            pool = [ci for ci in pool if ci not in pool_bad]
            if chosen is None:
                break
            ci, gain = chosen
            c = cands[ci]
            here |= c.members
            pool.remove(ci)
            count += 1
            passes.append(Pass(orientation=o.rank, tilt_deg=c.tilt, azimuth_deg=c.azimuth, direction=c.direction,
                               sweep=c.sweep, start=c.start, end=c.end, gain=gain, sweeps=feasible[ci],
                               acquired=c.members, step=len(passes) + 1))
            sub(min(0.95, surface.fraction(here | before)), f"{len(passes)} passes")
        acquired_by.append(here)
    progress(1.0, "passes planned")
    return _ordered(passes, orientations)


def _target(k: int, before: np.ndarray, acquired_by: list, here: np.ndarray, surface: PlanningSurface) -> np.ndarray:
    """What orientation ``k`` (0-based scanning order) tries to acquire: what no earlier orientation acquired;
    the third also the area both earlier ones acquired and, until it overlaps each of them by
    ``MIN_OVERLAP`` of the surface, everything that one acquired (so its cloud can be merged with both)."""
    target = ~before
    if k == 2 and len(acquired_by) == 2:
        a, b = acquired_by
        target = target | (a & b)
        for m in (a, b):
            if surface.fraction(m & here) < MIN_OVERLAP:
                target = target | m
    return target


def _ordered(passes: list, orientations: list) -> list:
    """Passes grouped by orientation (scanning order) then head position (fewest indexings), then position."""
    out = []
    for o in orientations:
        mine = [p for p in passes if p.orientation == o.rank]
        heads = []
        for p in mine:
            if (p.tilt_deg, p.azimuth_deg) not in heads:
                heads.append((p.tilt_deg, p.azimuth_deg))
        mine.sort(key=lambda p: (heads.index((p.tilt_deg, p.azimuth_deg)), round(float(p.start[2]), 3),
                                 float(np.cross(p.sweep, [0, 0, 1]) @ p.start)))
        out.extend(mine)
    return out


def acquisition_time(passes: list, scanner: LineScanner = LineScanner(), cmm: CMM = CMM(),
                     z_safe: dict | None = None) -> float:
    """Estimated machine time (s): head indexing, travel at the safe height, descents, sweeps, retracts."""
    t = 0.0
    here = None
    head = None
    for p in passes:
        zs = (z_safe or {}).get(p.orientation, float(max(s[0][2] for s in p.sweeps)) + 100.0)
        if head != (p.orientation, p.tilt_deg, p.azimuth_deg):
            t += cmm.index_time_s
            head = (p.orientation, p.tilt_deg, p.azimuth_deg)
        for s0, s1 in p.sweeps:
            top0 = np.array([s0[0], s0[1], zs])
            if here is not None:
                t += cmm.move_time(np.linalg.norm(top0 - here))
            t += cmm.move_time(zs - s0[2]) + float(np.linalg.norm(s1 - s0)) / scanner.sweep_speed
            t += cmm.move_time(zs - s1[2])
            here = np.array([s1[0], s1[1], zs])
    return t
