"""A structured-light scanner simulation: moulded parts the way a fringe-projection scanner on a turntable sees
them (issue #12), the hard test data behind the segmentation, alignment and matching tests.

Model (all numbers are the defaults; every random draw comes from ``seed``):

- **Stations.** ``stations`` (2–4) viewing directions from above: elevation ``elevation_deg`` = 55° above the
  table, azimuths ``azimuth0_deg + k·360°/stations`` (0°, 90°, 180°, 270° for four). The part lies on a table at
  its lowest z: a face whose outward normal points down (the table face) is never seen. Each station samples the
  exact nominal surfaces independently at ``spacing`` (:mod:`freecad_voxinspect.nominal.sampling`), so overlapping views
  give overlapping point sets, as real merged scans do.
- **Visibility.** A sample is seen by a station if its incidence angle θ (facet normal vs view direction) is
  ≤ ``max_incidence_deg`` = 75° and the ray towards the scanner is unobstructed (Open3D ``RaycastingScene`` on
  the part's tessellation, rays from the facet offset 1 µm along its normal, like :mod:`virtualscan`).
- **Noise.** Each point is displaced along its view ray; its distance to the surface is Gaussian with
  σ(θ) = min(σ₀ / cos θ, ``sigma_cap`` · σ₀), σ₀ = ``sigma`` = 12 µm, cap 2.5 (30 µm): grazing views are
  worse (14.6 µm on a top face at θ = 35°, 21 µm on a wall at 55°).
- **Edge artefacts (mixed pixels).** For each seen point the neighbouring pixel is probed: a ray from the
  scanner side, shifted ``footprint`` (default = ``spacing``) sideways in a random direction ⊥ the view, hits the
  part or the table. If its depth departs from the one the point's tangent plane predicts by more than ``jump``
  (default max(0.1 mm, 10 σ₀)),
  the point sits on a depth discontinuity (silhouette, step, bore rim); with probability ``edge_fraction`` = 0.5
  it becomes a mixed pixel: moved along its own view ray to the depth (1−w)·own + w·neighbour, w ~ U(0.1, 0.9),
  label −1 (on no face). On the generated parts that is 0.1–3 % of all points (a few % of the points near
  silhouettes).
- **Stray points.** ``outlier_fraction`` = 0.1 % of the points (multipath, ambient light) are moved 0.05–1 mm
  along their view ray, towards or away from the scanner; label −1 — some of them land near unseen faces.
- **Registration error.** Each station's points get their own rigid motion: a rotation of ``registration_deg``
  = 0.005° about a random axis through the part's bounding-box centre and a translation of
  ``registration_mm`` = 5 µm in a random direction (the residual of the scanner's multi-view registration).
- **Warpage (optional).** ``bow`` mm: z += k·(x − x_c)² along the part's ``bow_axis`` (0 = x), k = 4·bow/L²
  (L, x_c: the bounding box's length and centre along that axis), so the ends stand ``bow`` above the middle.
  The bow moves the points only; visibility is computed on the unbent part (≤ 0.5 mm over 60 mm: immaterial).
- **Pose.** The merged scan is moved by a random rigid transform (uniform rotation, translation ≤ 100 mm):
  ``scan = T · (bent, noisy, registered CAD-frame points)``.

Returns an :class:`SLScan` with the points, the true face per point (0-based, −1 = mixed pixel), the station
of each point, the pose and the per-station registration errors.
Labels −1 (mixed pixels and stray points) are :attr:`SLScan.artefacts`. Nothing here imports FreeCAD.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.nominal.faces import Nominal
from freecad_voxinspect.nominal.sampling import iter_samples
from freecad_voxinspect.cloud.virtualscan import RAY_OFFSET, _raycasting_scene, random_rigid_transform

SIGMA = 0.012
SIGMA_CAP = 2.5
ELEVATION_DEG = 55.0
MAX_INCIDENCE_DEG = 75.0
REGISTRATION_DEG = 0.005
REGISTRATION_MM = 0.005
EDGE_FRACTION = 0.5
OUTLIER_FRACTION = 0.001
STRAY_RANGE = (0.05, 1.0)
MAX_POINTS = 5 * 10 ** 6


@dataclass(frozen=True)
class SLScan:
    """A simulated structured-light scan. ``points``/``normals`` (N,3) in scanner coordinates (``normals``: the
    true surface normals, the view ray's for mixed pixels), ``face`` (N,) int32 0-based true face (−1 = mixed
    pixel or stray point), ``station`` (N,) int8, ``transform`` (4,4) the pose with ``scan = T · cad``,
    ``directions`` (S,3) the stations' view directions (surface → scanner, CAD frame), ``registration``
    (S,4,4) each station's registration error (CAD frame), ``warp_k`` the bow coefficient (1/mm), ``sigma``
    (N,) each point's σ(θ)."""

    points: np.ndarray
    normals: np.ndarray
    face: np.ndarray
    station: np.ndarray
    transform: np.ndarray
    directions: np.ndarray
    registration: np.ndarray
    warp_k: float
    sigma: np.ndarray

    def __len__(self) -> int:
        return len(self.points)

    @property
    def artefacts(self) -> np.ndarray:
        """Mask of the mixed-pixel and stray points (label −1)."""
        return self.face < 0


def station_directions(stations: int = 4, elevation_deg: float = ELEVATION_DEG,
                       azimuth0_deg: float = 0.0) -> np.ndarray:
    """Unit view directions (surface → scanner) of ``stations`` views from above, evenly spaced in azimuth."""
    el = math.radians(elevation_deg)
    az = np.radians(azimuth0_deg + 360.0 * np.arange(stations) / stations)
    return np.column_stack([math.cos(el) * np.cos(az), math.cos(el) * np.sin(az), np.full(stations, math.sin(el))])


def _small_rotation(rng: np.random.Generator, angle_deg: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    a = math.radians(angle_deg)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(a) * K + (1 - math.cos(a)) * K @ K


def _perpendicular(d: np.ndarray, rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` random unit vectors ⊥ ``d``."""
    u = np.cross(d, [1.0, 0.0, 0.0] if abs(d[0]) < 0.9 else [0.0, 1.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    phi = rng.uniform(0, 2 * np.pi, n)
    return np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * v


def _check(nominal, spacing, stations, sigma, sigma_cap, max_incidence_deg, edge_fraction, bow, bow_axis):
    if not isinstance(nominal, Nominal):
        raise InputError("sl_scan needs a Nominal (freecad_voxinspect.nominal.faces)", field="nominal")
    for name, v, lo in (("spacing", spacing, 0.0), ("sigma", sigma, None), ("sigma_cap", sigma_cap, None)):
        if not np.isfinite(v) or (v <= 0 if lo is not None else v < 0):
            raise InputError(f"{name} must be {'> 0' if lo is not None else '≥ 0'} (got {v})", field=name)
    if sigma_cap < 1:
        raise InputError(f"sigma_cap must be ≥ 1 (got {sigma_cap})", field="sigma_cap")
    if int(stations) != stations or not 1 <= stations <= 8:
        raise InputError(f"stations must be an integer in 1…8 (got {stations})", field="stations")
    if not 0 < max_incidence_deg < 90:
        raise InputError(f"max incidence must be in (0, 90) degrees (got {max_incidence_deg})",
                         field="max_incidence")
    if not 0 <= edge_fraction <= 1:
        raise InputError(f"edge_fraction must be in [0, 1] (got {edge_fraction})", field="edge_fraction")
    if not np.isfinite(bow) or abs(bow) > 5.0:
        raise InputError(f"bow must be a finite length ≤ 5 mm (got {bow})", field="bow")
    if bow_axis not in (0, 1):
        raise InputError(f"bow_axis must be 0 (x) or 1 (y) (got {bow_axis})", field="bow_axis")


def sl_scan(nominal: Nominal, *, spacing: float = 0.08, stations: int = 4, sigma: float = SIGMA,
            sigma_cap: float = SIGMA_CAP, elevation_deg: float = ELEVATION_DEG, azimuth0_deg: float = 0.0,
            max_incidence_deg: float = MAX_INCIDENCE_DEG, registration_deg: float = REGISTRATION_DEG,
            registration_mm: float = REGISTRATION_MM, edge_fraction: float = EDGE_FRACTION,
            footprint: float | None = None, jump: float | None = None, outlier_fraction: float = OUTLIER_FRACTION,
            bow: float = 0.0, bow_axis: int = 0,
            pose: bool = True, seed: int = 0) -> SLScan:
    """Scan ``nominal`` like a structured-light scanner (see the module doc for the model and its numbers)."""
    _check(nominal, spacing, stations, sigma, sigma_cap, max_incidence_deg, edge_fraction, bow, bow_axis)
    if not 0 <= outlier_fraction < 0.5:
        raise InputError(f"outlier_fraction must be in [0, 0.5) (got {outlier_fraction})", field="outliers")
    import open3d as o3d

    rng = np.random.default_rng(seed)
    scene = _raycasting_scene(nominal)
    dirs = station_directions(stations, elevation_deg, azimuth0_deg)
    cos_max = math.cos(math.radians(max_incidence_deg))
    footprint = spacing if footprint is None else float(footprint)
    jump = max(0.1, 10 * sigma) if jump is None else float(jump)
    verts = np.vstack([f.vertices for f in nominal.faces if len(f.vertices)])
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    center, z_table = 0.5 * (lo + hi), float(lo[2])
    reach = float(np.linalg.norm(hi - lo)) + 10.0
    area = sum(max(f.area, 0.0) for f in nominal.faces)
    if area / spacing ** 2 * stations > MAX_POINTS:
        raise InputError(f"spacing {spacing} mm would sample {area / spacing ** 2 * stations:.3g} points on "
                         f"'{nominal.name}' (limit {MAX_POINTS:.0e}); use a larger spacing", field="spacing")
    length = float(hi[bow_axis] - lo[bow_axis])
    k = 4.0 * bow / length ** 2 if length > 0 else 0.0
    out_p, out_n, out_f, out_s, out_sig, regs = [], [], [], [], [], []
    for s, d in enumerate(dirs):
        R_err = _small_rotation(rng, registration_deg)
        t_dir = rng.normal(size=3)
        t_err = t_dir / np.linalg.norm(t_dir) * registration_mm
        E = np.eye(4)
        E[:3, :3], E[:3, 3] = R_err, center - R_err @ center + t_err
        regs.append(E)
        for c in iter_samples(nominal, spacing=spacing, rng=rng):
            cos = c.facet_normals @ d
            cand = np.flatnonzero(cos >= cos_max)
            if len(cand) == 0:
                continue
            rays = np.empty((len(cand), 6), dtype=np.float32)
            rays[:, :3] = c.facet_points[cand] + RAY_OFFSET * c.facet_normals[cand]
            rays[:, 3:] = d
            hit = scene.test_occlusions(o3d.core.Tensor(rays)).numpy().astype(bool)
            keep = cand[~hit]
            if len(keep) == 0:
                continue
            p = c.points[keep].copy()
            ct = np.clip(cos[keep], 1e-6, 1.0)
            sig = np.minimum(sigma / ct, sigma_cap * sigma)
            face = c.face[keep].copy()
            nrm = c.normals[keep].copy()
            # mixed pixels: probe the neighbouring pixel from the scanner side
            jitter = footprint * _perpendicular(d, rng, len(p))
            origin = p + reach * d + jitter
            probe = np.empty((len(p), 6), dtype=np.float32)
            probe[:, :3], probe[:, 3:] = origin, -d
            t_hit = scene.cast_rays(o3d.core.Tensor(probe))["t_hit"].numpy().astype(float)
            t_table = (origin[:, 2] - z_table) / d[2]
            t_n = np.minimum(np.where(np.isfinite(t_hit), t_hit, np.inf), t_table)
            toward = reach - t_n  # > 0: the neighbour pixel's surface is nearer the scanner than the point
            # the point's own tangent plane predicts the neighbour's depth: a jump is a departure from it
            fn = c.facet_normals[keep]
            smooth = -np.einsum("ij,ij->i", fn, jitter) / ct
            edge = (np.abs(toward - smooth) > jump) & (rng.random(len(p)) < edge_fraction)
            w = rng.uniform(0.1, 0.9, len(p))
            # noise along the view ray, so that the distance to the surface has σ(θ)
            along = rng.normal(0.0, 1.0, len(p)) * sig / ct
            p += (along + np.where(edge, w * toward, 0.0))[:, None] * d
            face[edge] = -1
            nrm[edge] = d
            # stray points (multipath, ambient light): moved 0.05–1 mm along the view ray, either way
            stray = rng.random(len(p)) < outlier_fraction
            ns = int(stray.sum())
            if ns:
                p[stray] += (rng.uniform(*STRAY_RANGE, ns) * rng.choice([-1.0, 1.0], ns))[:, None] * d
                face[stray] = -1
                nrm[stray] = d
            out_p.append(p), out_n.append(nrm), out_f.append(face), out_sig.append(sig)
            out_s.append(np.full(len(p), s, dtype=np.int8))
    if not out_p:
        raise InputError(f"no station sees any face of '{nominal.name}'", field="stations")
    points, normals = np.vstack(out_p), np.vstack(out_n)
    face, station, sig = np.concatenate(out_f), np.concatenate(out_s), np.concatenate(out_sig)
    if k:
        x = points[:, bow_axis] - center[bow_axis]
        points[:, 2] += k * x ** 2
        slope = 2 * k * x  # tilt of the bent surface's normals (d z / d x)
        nb = normals.copy()
        nb[:, bow_axis] -= slope * normals[:, 2]
        nb[:, 2] += slope * normals[:, bow_axis]
        normals = nb / np.linalg.norm(nb, axis=1, keepdims=True)
    for s, E in enumerate(regs):
        m = station == s
        points[m] = points[m] @ E[:3, :3].T + E[:3, 3]
        normals[m] = normals[m] @ E[:3, :3].T
    order = rng.permutation(len(points))
    points, normals, face, station, sig = points[order], normals[order], face[order], station[order], sig[order]
    T = random_rigid_transform(rng) if pose else np.eye(4)
    points = points @ T[:3, :3].T + T[:3, 3]
    normals = normals @ T[:3, :3].T
    return SLScan(points=points, normals=normals, face=face.astype(np.int32), station=station, transform=T,
                  directions=dirs, registration=np.array(regs), warp_k=float(k), sigma=sig)


def scan_to_cad(scan: SLScan) -> np.ndarray:
    """The scan's points mapped back to CAD coordinates (inverse of the pose; bow and registration error stay)."""
    R, t = scan.transform[:3, :3], scan.transform[:3, 3]
    return (scan.points - t) @ R


# ------------------------------------------------------------------------------------- the scan as a mesh


def _project(face, v: np.ndarray) -> np.ndarray:
    """Vertices moved onto the face's exact surface (planes, cylinders, cones, spheres; others unchanged)."""
    p = face.params
    if face.kind == "plane":
        n = np.asarray(p["normal"], float)
        return v - ((v - p["point"]) @ n)[:, None] * n
    if face.kind in ("cylinder", "sphere"):
        c = np.asarray(p["center"], float)
        w = v - c
        if face.kind == "cylinder":
            a = np.asarray(p["axis"], float) / np.linalg.norm(p["axis"])
            h = w @ a
            r = w - h[:, None] * a
            return c + h[:, None] * a + p["radius"] * r / np.linalg.norm(r, axis=1, keepdims=True)
        return c + p["radius"] * w / np.linalg.norm(w, axis=1, keepdims=True)
    if face.kind == "cone":
        a = np.asarray(p["axis"], float) / np.linalg.norm(p["axis"])
        ca, sa = math.cos(p["half_angle"]), math.sin(p["half_angle"])
        w = v - p["apex"]
        h = w @ a
        rvec = w - h[:, None] * a
        rhat = rvec / np.linalg.norm(rvec, axis=1, keepdims=True)
        t = np.linalg.norm(rvec, axis=1) * sa + h * ca
        return p["apex"] + (t * ca)[:, None] * a + (t * sa)[:, None] * rhat
    return v


def _subdivide(v: np.ndarray, t: np.ndarray, max_edge: float, limit: int = 12) -> tuple:
    """Split every triangle with an edge longer than ``max_edge`` into four (midpoints) until none is left."""
    for _ in range(limit):
        e = np.stack([np.linalg.norm(v[t[:, i]] - v[t[:, (i + 1) % 3]], axis=1) for i in range(3)], axis=1)
        long_ = e.max(axis=1) > max_edge
        if not long_.any():
            break
        keep, split = t[~long_], t[long_]
        a, b, c = split[:, 0], split[:, 1], split[:, 2]
        n0 = len(v)
        m = len(split)
        mid = np.vstack([(v[a] + v[b]) / 2, (v[b] + v[c]) / 2, (v[c] + v[a]) / 2])
        v = np.vstack([v, mid])
        ab, bc, ca = n0 + np.arange(m), n0 + m + np.arange(m), n0 + 2 * m + np.arange(m)
        t = np.vstack([keep, np.column_stack([a, ab, ca]), np.column_stack([ab, b, bc]),
                       np.column_stack([ca, bc, c]), np.column_stack([ab, bc, ca])])
    return v, t


def scan_mesh(nominal: Nominal, *, faces=None, max_edge: float = 0.15, sigma: float = SIGMA, warp_k: float = 0.0,
              bow_axis: int = 0, transform: np.ndarray | None = None, seed: int = 0) -> tuple:
    """A scanner-style mesh of ``nominal``: its tessellation of ``faces`` (0-based; default all) refined until no
    edge exceeds ``max_edge``, vertices on the exact surfaces, then Gaussian noise σ along each vertex's face
    normal, the bow ``z += warp_k·(x − x_c)²`` and the pose ``transform``. Returns (vertices, triangles,
    triangle face index)."""
    rng = np.random.default_rng(seed)
    faces = range(len(nominal.faces)) if faces is None else faces
    verts, tris, owner, base = [], [], [], 0
    for i in faces:
        f = nominal.faces[i]
        if len(f.triangles) == 0:
            continue
        v, t = _subdivide(np.asarray(f.vertices, float), np.asarray(f.triangles), max_edge)
        key = np.round(v / 1e-7).astype(np.int64)  # shared corners (midpoints made twice) become one vertex
        _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
        v, t = _project(f, v[first]), inv.reshape(-1)[t]
        # the face's outward normal at each vertex: mean of its triangles'
        tn = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        vn = np.zeros_like(v)
        for k in range(3):
            np.add.at(vn, t[:, k], tn)
        vn /= np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)
        v = v + rng.normal(0.0, sigma, len(v))[:, None] * vn
        verts.append(v), tris.append(t + base), owner.append(np.full(len(t), i, dtype=np.int32))
        base += len(v)
    if not verts:
        raise InputError(f"no face of '{nominal.name}' to mesh", field="faces")
    v, t, owner = np.vstack(verts), np.vstack(tris), np.concatenate(owner)
    if warp_k:
        lo, hi = v.min(axis=0), v.max(axis=0)
        v[:, 2] += warp_k * (v[:, bow_axis] - 0.5 * (lo[bow_axis] + hi[bow_axis])) ** 2
    if transform is not None:
        v = v @ transform[:3, :3].T + transform[:3, 3]
    return v, t, owner


def write_stl(path, vertices: np.ndarray, triangles: np.ndarray):
    """Write a binary STL with open3d; returns the path."""
    from pathlib import Path

    import open3d as o3d

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(np.asarray(vertices, float)),
                                     o3d.utility.Vector3iVector(np.asarray(triangles, np.int32)))
    mesh.compute_triangle_normals()
    if not o3d.io.write_triangle_mesh(str(path), mesh, write_ascii=False):
        raise InputError("could not write the STL", path=path)
    return path


def truth_labels(nominal: Nominal, points: np.ndarray, transform: np.ndarray, *, faces=None,
                 tolerance: float = 0.1, spacing: float = 0.02, seed: int = 0) -> np.ndarray:
    """The true face (0-based) of scan ``points`` taken in pose ``transform``: the face of the nearest point of a
    dense nominal sample of ``faces`` (default all), −1 where that is farther than ``tolerance`` mm."""
    from scipy.spatial import cKDTree

    from freecad_voxinspect.nominal.sampling import sample_surface

    s = sample_surface(nominal, spacing=spacing, rng=np.random.default_rng(seed), faces=faces)
    R, t = transform[:3, :3], transform[:3, 3]
    cad = (np.asarray(points, float) - t) @ R
    d, j = cKDTree(s.points).query(cad, workers=-1)
    return np.where(d <= tolerance, s.face[j], -1).astype(np.int32)
