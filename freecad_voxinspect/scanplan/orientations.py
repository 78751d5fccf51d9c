"""Stable resting poses of a part on the table and how much of its surface the laser can see in each.

Candidates come from the convex hull of the tessellation (a part can only rest on a hull facet); coplanar hull
triangles are merged into one support polygon. A pose is *stable* when the centre of mass projects inside the
support polygon with a margin: ``stability`` = distance of that projection to the polygon's edge divided by
the height of the centre of mass (tan of the tipping angle). *Visibility* is the fraction of the surface area
seen, within the scanner's maximum incidence angle and without self-occlusion, from at least one allowed head
direction (ray casting on the tessellation with open3d). *Handling* rewards a large support and a low part.
The surface is represented by area-weighted samples (``PlanningSurface``) shared by every stage of the plan,
so coverage of different poses and passes can be combined sample by sample.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from freecad_voxinspect.common.errors import InputError, VoxInspectError
from freecad_voxinspect.nominal.faces import Nominal
from freecad_voxinspect.common.progress import ProgressFn, null_progress
from freecad_voxinspect.scanplan.machine import CMM, LineScanner

MAX_CANDIDATES = 7
MIN_STABILITY = 0.1
WEIGHTS = {"stability": 0.4, "visibility": 0.4, "handling": 0.2}


@dataclass(frozen=True, eq=False)
class PlanningSurface:
    """Area-weighted samples of the nominal surface (nominal frame) plus the tessellation used for ray casting."""

    points: np.ndarray
    normals: np.ndarray
    face: np.ndarray
    weight: np.ndarray
    vertices: np.ndarray
    triangles: np.ndarray

    @property
    def total_area(self) -> float:
        return float(self.weight.sum())

    def area(self, mask: np.ndarray) -> float:
        """Surface area (mm²) of the samples selected by ``mask``."""
        return float(self.weight[mask].sum())

    def fraction(self, mask: np.ndarray) -> float:
        """Fraction of the total surface area selected by ``mask``."""
        total = self.total_area
        return self.area(mask) / total if total > 0 else 0.0

    def diagonal(self) -> float:
        return float(np.linalg.norm(np.ptp(self.vertices, axis=0)))


@dataclass(frozen=True, eq=False)
class Orientation:
    """A resting pose: ``rotation`` applied to the nominal (z up = table normal) then ``offset`` puts the
    footprint's centre on the origin and the support on z = 0. ``visible`` masks the planning samples."""

    rank: int
    rotation: np.ndarray
    offset: np.ndarray
    stability: float
    visibility: float
    handling: float
    score: float
    support_area: float
    height: float
    footprint: tuple
    visible: np.ndarray = field(repr=False)
    selected: bool = False

    def to_table(self, points: np.ndarray) -> np.ndarray:
        """Nominal-frame points in this pose, footprint centred on the origin."""
        return np.asarray(points) @ self.rotation.T + self.offset

    def to_nominal(self, vectors: np.ndarray) -> np.ndarray:
        """Table-frame directions expressed in the nominal frame."""
        return np.asarray(vectors) @ self.rotation


def planning_surface(nominal: Nominal, count: int = 8000, seed: int = 0) -> PlanningSurface:
    """About ``count`` samples spread over the tessellation in proportion to area (deterministic for a seed)."""
    verts, tris, normals, owner = nominal.mesh()
    if len(tris) == 0:
        raise InputError(f"the nominal '{nominal.name}' has no tessellation (no faces to scan)")
    verts = np.asarray(verts, float)
    tri = verts[tris]
    cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    areas = 0.5 * np.linalg.norm(cross, axis=1)
    total = float(areas.sum())
    if not total > 0:
        raise InputError(f"the nominal '{nominal.name}' has a tessellation of zero area")
    rng = np.random.default_rng(seed)
    expected = areas / total * count
    n = np.floor(expected).astype(np.int64)
    n += rng.random(len(n)) < (expected - n)
    idx = np.repeat(np.arange(len(tris)), n)
    r1, r2 = rng.random(len(idx)), rng.random(len(idx))
    s = np.sqrt(r1)
    a, b, c = (1 - s), s * (1 - r2), s * r2
    t = tri[idx]
    points = a[:, None] * t[:, 0] + b[:, None] * t[:, 1] + c[:, None] * t[:, 2]
    nrm = np.asarray(normals, float)[idx]
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-300)
    weight = np.full(len(idx), total / max(len(idx), 1))
    return PlanningSurface(points=points, normals=nrm, face=np.asarray(owner)[idx], weight=weight,
                           vertices=verts, triangles=np.asarray(tris, np.int64))


class _Scene:
    """An open3d ray-casting scene over one or more meshes (float32)."""

    def __init__(self, vertices: np.ndarray, triangles: np.ndarray):
        import open3d as o3d

        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(vertices, np.float32)),
                                  o3d.core.Tensor(np.ascontiguousarray(triangles, np.uint32)))
        self._o3d = o3d

    def occluded(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """True where the ray from ``origins`` along ``directions`` hits a triangle."""
        if len(origins) == 0:
            return np.zeros(0, bool)
        rays = np.hstack([origins, np.broadcast_to(directions, origins.shape)]).astype(np.float32)
        hit = self._scene.test_occlusions(self._o3d.core.Tensor(rays), tnear=0.0, tfar=float("inf"))
        return hit.numpy().astype(bool)


def scene_for(surface: PlanningSurface) -> _Scene:
    """A ray-casting scene of the part's tessellation (nominal frame)."""
    return _Scene(surface.vertices, surface.triangles)


def visible_along(surface: PlanningSurface, scene: _Scene, beams: np.ndarray, max_incidence_deg: float,
                  points: np.ndarray | None = None, normals: np.ndarray | None = None) -> np.ndarray:
    """(D, N) mask: sample seen by a laser beam along each of ``beams`` (nominal frame), i.e. incidence within
    the limit and the way back to the scanner not blocked by the part itself."""
    pts = surface.points if points is None else points
    nrm = surface.normals if normals is None else normals
    beams = np.atleast_2d(np.asarray(beams, float))
    cos_max = math.cos(math.radians(max_incidence_deg))
    eps = 1e-4 * max(surface.diagonal(), 1.0)
    out = np.zeros((len(beams), len(pts)), bool)
    for i, d in enumerate(beams):
        facing = (nrm @ -d) >= cos_max
        cand = np.flatnonzero(facing)
        if len(cand):
            blocked = scene.occluded(pts[cand] + eps * nrm[cand], -d)
            out[i, cand[~blocked]] = True
    return out


def _facet_groups(hull: ConvexHull, size: float, angle_tol: float = 1e-6) -> list:
    """Indices of hull simplices grouped into coplanar facets, largest first."""
    eq = hull.equations
    pts = hull.points
    tri = pts[hull.simplices]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    order = np.argsort(-area)
    free = np.ones(len(eq), bool)
    groups = []
    for i in order:
        if not free[i]:
            continue
        same = free & (eq[:, :3] @ eq[i, :3] > 1 - angle_tol) & (np.abs(eq[:, 3] - eq[i, 3]) < 1e-4 * size + 1e-9)
        members = np.flatnonzero(same)
        free[members] = False
        groups.append((members, float(area[members].sum())))
    return groups


def _frame_down(normal: np.ndarray) -> np.ndarray:
    """Rotation taking the outward facet ``normal`` to −z (the facet then lies on the table)."""
    n = normal / np.linalg.norm(normal)
    target = np.array([0.0, 0.0, -1.0])
    v = np.cross(n, target)
    c = float(n @ target)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * (1.0 / (1.0 + c))


def _rot_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _min_area_yaw(xy: np.ndarray) -> float:
    """Yaw (rad) that makes the footprint's minimum-area bounding rectangle axis-aligned, long side along x."""
    try:
        hull = ConvexHull(xy)
        ring = xy[hull.vertices]
    except (QhullError, ValueError):
        ring = xy
    best, best_yaw = None, 0.0
    edges = np.roll(ring, -1, axis=0) - ring
    for e in edges:
        if np.linalg.norm(e) < 1e-12:
            continue
        yaw = -math.atan2(e[1], e[0])
        r = _rot_z(yaw)[:2, :2]
        q = ring @ r.T
        ext = np.ptp(q, axis=0)
        key = (round(float(ext[0] * ext[1]), 9), -float(max(ext[0], ext[1])))
        if best is None or key < best:
            best, best_yaw = key, yaw + (0.0 if ext[0] >= ext[1] else math.pi / 2)
    # a rectangle is symmetric under a half turn: keep the smallest equivalent yaw, in (-90°, 90°]
    best_yaw = math.remainder(best_yaw, math.pi)
    return math.pi / 2 if abs(best_yaw + math.pi / 2) < 1e-12 else best_yaw


def _support_margin(poly2d: np.ndarray, c2: np.ndarray) -> tuple:
    """(signed distance of ``c2`` to the edge of the convex polygon, polygon area); negative outside."""
    hull = ConvexHull(poly2d)
    margin = float(np.min(-(hull.equations[:, :2] @ c2 + hull.equations[:, 2])))
    return margin, float(hull.volume)


def resting_poses(nominal: Nominal, min_stability: float = MIN_STABILITY) -> list:
    """Every stable pose as dicts (rotation, offset, stability, support_area, height, footprint), most stable
    first. Raises VoxInspectError if the part has no stable pose."""
    verts = np.asarray(nominal.mesh()[0], float)
    if len(verts) < 4:
        raise InputError(f"the nominal '{nominal.name}' has too few vertices to rest on a table")
    com = np.asarray(nominal.center_of_mass, float)
    if not np.all(np.isfinite(com)) or (nominal.volume <= 0 and not np.any(com)):
        com = verts.mean(axis=0)
    try:
        hull = ConvexHull(verts)
    except QhullError as exc:
        raise InputError(f"the nominal '{nominal.name}' is flat or degenerate: no convex hull") from exc
    size = float(np.linalg.norm(np.ptp(verts, axis=0)))
    hull_pts = verts[hull.vertices]
    poses = []
    for members, _area in _facet_groups(hull, size):
        n = hull.equations[members[0], :3]
        off = hull.equations[members[0], 3]
        h = -(n @ com + off)
        if h <= 1e-9 * size:
            continue
        rot = _frame_down(n)
        facet_pts = hull.points[np.unique(hull.simplices[members])] @ rot.T
        try:
            margin, support = _support_margin(facet_pts[:, :2], (rot @ com)[:2])
        except (QhullError, ValueError):
            continue
        stability = margin / h
        if stability < min_stability:
            continue
        posed = hull_pts @ rot.T
        yaw = _min_area_yaw(posed[:, :2])
        rot = _rot_z(yaw) @ rot
        posed = hull_pts @ rot.T
        lo, hi = posed.min(axis=0), posed.max(axis=0)
        offset = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
        poses.append({"rotation": rot, "offset": offset, "stability": float(stability),
                      "support_area": support, "height": float(hi[2] - lo[2]),
                      "footprint": (float(hi[0] - lo[0]), float(hi[1] - lo[1]))})
    if not poses:
        raise VoxInspectError(f"'{nominal.name}' has no stable resting pose on the table "
                              f"(stability margin ≥ {min_stability}); it needs a fixture")
    poses.sort(key=lambda p: -p["stability"])
    return poses


def candidate_orientations(nominal: Nominal, surface: PlanningSurface, scanner: LineScanner = LineScanner(),
                           cmm: CMM = CMM(), max_count: int = MAX_CANDIDATES, min_stability: float = MIN_STABILITY,
                           progress: ProgressFn = null_progress) -> list:
    """Up to ``max_count`` stable poses ranked by a weighted score of stability, visibility and handling."""
    poses = resting_poses(nominal, min_stability)
    max_support = max(p["support_area"] for p in poses)
    min_height = min(p["height"] for p in poses)
    for p in poses:
        p["handling"] = 0.5 * p["support_area"] / max_support + 0.5 * min_height / max(p["height"], 1e-12)
        p["s_norm"] = min(1.0, math.atan(p["stability"]) / (math.pi / 4))
    # visibility (ray casting) only for the most promising poses
    poses.sort(key=lambda p: -(p["s_norm"] * WEIGHTS["stability"] + p["handling"] * WEIGHTS["handling"]))
    poses = poses[:max(2 * max_count, max_count + 4)]
    scene = scene_for(surface)
    beams = np.array([d for _t, _a, d in cmm.head_directions()])
    for i, p in enumerate(poses):
        progress(i / len(poses), f"visibility of pose {i + 1}/{len(poses)}")
        vis = visible_along(surface, scene, beams @ p["rotation"], scanner.max_incidence_deg).any(axis=0)
        p["visible"] = vis
        p["visibility"] = surface.fraction(vis)
        p["score"] = (WEIGHTS["stability"] * p["s_norm"] + WEIGHTS["visibility"] * p["visibility"]
                      + WEIGHTS["handling"] * p["handling"])
    poses.sort(key=lambda p: -p["score"])
    progress(1.0, "orientations ranked")
    return [Orientation(rank=k + 1, rotation=p["rotation"], offset=p["offset"], stability=p["stability"],
                        visibility=p["visibility"], handling=p["handling"], score=p["score"],
                        support_area=p["support_area"], height=p["height"], footprint=p["footprint"],
                        visible=p["visible"]) for k, p in enumerate(poses[:max_count])]


def select_orientations(orientations: list, surface: PlanningSurface, count: int = 3,
                        ranks: tuple | None = None) -> tuple:
    """``(orientations with `selected` set, scanning order as ranks)``. ``ranks`` (1-based) is the user's
    choice; by default the best-ranked pose first, then greedily the pose balancing score and area it adds."""
    by_rank = {o.rank: o for o in orientations}
    if ranks is not None:
        bad = [r for r in ranks if r not in by_rank]
        if bad or len(set(ranks)) != len(ranks) or not ranks:
            raise InputError(f"orientation ranks {list(ranks)} invalid: choose distinct ranks among "
                             f"{sorted(by_rank)}", field="orientations")
        chosen = [by_rank[r] for r in ranks]
    else:
        chosen = [orientations[0]]
        seen = orientations[0].visible.copy()
        while len(chosen) < min(count, len(orientations)):
            rest = [o for o in orientations if o not in chosen]
            remaining = max(surface.fraction(~seen), 1e-9)

            def merit(o):
                return 0.5 * o.score + 0.5 * surface.fraction(o.visible & ~seen) / remaining

            best = max(rest, key=merit)
            chosen.append(best)
            seen |= best.visible
    chosen_ids = tuple(o.rank for o in chosen)
    return [replace(o, selected=o.rank in chosen_ids) for o in orientations], chosen_ids
