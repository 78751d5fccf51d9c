"""A virtual laser scanner: the ground truth behind every segmentation and measurement test.

Design: points are drawn on the exact nominal faces (:mod:`freecad_voxinspect.nominal.sampling`), then kept only if
some laser direction sees them: incidence angle ≤ ``max_incidence`` and an unobstructed ray towards the
scanner, tested with Open3D's ``RaycastingScene`` on the part's tessellation. Rays start from the facet the
point was drawn on (offset 1 µm along its normal), so the chordal gap between mesh and exact surface can
never make a face occlude itself. Each point tries its best-facing direction first and only still-hidden
points try the next one, so ~1.1 rays per point are cast. Then Gaussian noise along the normal, outliers
(label -1) and a random rigid misalignment ``scan = T · cad``. All randomness comes from ``seed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.nominal.faces import Nominal
from freecad_voxinspect.nominal.sampling import iter_samples

RAY_OFFSET = 1e-3
MAX_TRANSLATION = 100.0
OUTLIER_RANGE = (0.05, 1.0)
BLOCK = 1 << 20
MAX_POINTS = 10 ** 8  # ~56 bytes per sampled point are held at once


@dataclass(frozen=True)
class VirtualScan:
    """A simulated scan: ``points``/``normals`` (N,3) in scanner coordinates, true ``face`` (N,) int32 (0-based,
    -1 = outlier), the applied rigid ``transform`` (4,4) with ``scan = T·cad``, and the laser ``directions``."""

    points: np.ndarray
    normals: np.ndarray
    face: np.ndarray
    transform: np.ndarray
    directions: np.ndarray

    def __len__(self) -> int:
        return len(self.points)


def default_directions() -> np.ndarray:
    """The 14 default laser directions (surface → scanner): ±x, ±y, ±z and the 8 cube diagonals."""
    axes = np.vstack([np.eye(3), -np.eye(3)])
    diag = np.array([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], dtype=float)
    return np.vstack([axes, diag / math.sqrt(3.0)])


def random_rigid_transform(rng: np.random.Generator, max_translation: float = MAX_TRANSLATION) -> np.ndarray:
    """A uniform random rotation (normalised Gaussian quaternion) and a translation of length ≤ ``max_translation``."""
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                    [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                    [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    d = rng.normal(size=3)
    t = d / np.linalg.norm(d) * rng.uniform(0.0, max_translation)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rot, t
    return T


def scan_to_cad(scan: VirtualScan) -> np.ndarray:
    """The scan's points mapped back to CAD coordinates (inverse of ``scan.transform``)."""
    R, t = scan.transform[:3, :3], scan.transform[:3, 3]
    return (scan.points - t) @ R


def _raycasting_scene(nominal: Nominal):
    import open3d as o3d

    verts, tris, _, _ = nominal.mesh()
    if len(tris) == 0:
        raise InputError(f"part '{nominal.name}' has no tessellation to scan")
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(verts, dtype=np.float32)),
                        o3d.core.Tensor(np.ascontiguousarray(tris, dtype=np.uint32)))
    return scene


def _visible(scene, chunk, directions: np.ndarray, cos_max: float) -> np.ndarray:
    """Mask of the chunk's samples seen from at least one direction (incidence ≤ limit, nothing on the ray)."""
    import open3d as o3d

    n = len(chunk.points)
    visible = np.zeros(n, dtype=bool)
    origin = (chunk.facet_points + RAY_OFFSET * chunk.facet_normals).astype(np.float32)
    rays = np.empty((n, 6), dtype=np.float32)
    rays[:, :3] = origin
    if chunk.constant_normal is not None:  # a plane: one ordering of the directions serves every sample
        cos = directions @ chunk.constant_normal
        pending = np.arange(n)
        for j in np.argsort(-cos, kind="stable"):
            if cos[j] < cos_max or len(pending) == 0:
                break
            r = rays[pending]
            r[:, 3:] = directions[j]
            hit = scene.test_occlusions(o3d.core.Tensor(r)).numpy().astype(bool)
            visible[pending[~hit]] = True
            pending = pending[hit]
        return visible
    cos = chunk.normals.astype(np.float32) @ directions.T.astype(np.float32)
    cos[cos < cos_max] = -np.inf
    pending = np.flatnonzero(np.isfinite(cos.max(axis=1))) if n else np.zeros(0, np.int64)
    for _ in range(directions.shape[0]):
        if len(pending) == 0:
            break
        best = np.argmax(cos[pending], axis=1)
        r = rays[pending]
        r[:, 3:] = directions[best]
        hit = scene.test_occlusions(o3d.core.Tensor(r)).numpy().astype(bool)
        visible[pending[~hit]] = True
        cos[pending, best] = -np.inf
        still = pending[hit]
        pending = still[np.isfinite(cos[still].max(axis=1))] if len(still) else still
    return visible


def _rotate_inplace(a: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``a @ R`` computed block by block into ``a`` itself (no second full-size array)."""
    if not np.array_equal(R, np.eye(3)):
        for lo in range(0, len(a), BLOCK):
            a[lo:lo + BLOCK] = a[lo:lo + BLOCK] @ R
    return a


def _check(spacing, sigma, outlier_fraction, max_incidence_deg, directions, poses):
    if not (np.isfinite(spacing) and spacing > 0):
        raise InputError(f"spacing must be > 0 mm (got {spacing})", field="spacing")
    if not (np.isfinite(sigma) and sigma >= 0):
        raise InputError(f"sigma must be ≥ 0 mm (got {sigma})", field="sigma")
    if not (0 <= outlier_fraction < 1):
        raise InputError(f"outlier fraction must be in [0, 1) (got {outlier_fraction})", field="outliers")
    if not (0 < max_incidence_deg <= 90):
        raise InputError(f"max incidence must be in (0, 90] degrees (got {max_incidence_deg})",
                         field="max_incidence")
    d = default_directions() if directions is None else np.asarray(directions, dtype=float).reshape(-1, 3)
    norms = np.linalg.norm(d, axis=1)
    if len(d) == 0 or not np.all(np.isfinite(d)) or np.any(norms == 0):
        raise InputError("laser directions must be non-zero 3-vectors", field="directions")
    P = [np.eye(4)] if poses is None else [np.asarray(p, dtype=float) for p in poses]
    for k, p in enumerate(P):
        if p.shape != (4, 4) or not np.allclose(p[:3, :3] @ p[:3, :3].T, np.eye(3), atol=1e-6):
            raise InputError(f"pose {k} is not a rigid 4x4 transform", field="poses")
    return d / norms[:, None], P


def virtual_scan(nominal: Nominal, *, spacing: float = 0.05, directions: Optional[np.ndarray] = None,
                 max_incidence_deg: float = 70.0, sigma: float = 0.004, outlier_fraction: float = 0.0015,
                 misalign: bool = True, seed: int = 0, poses: Optional[Sequence[np.ndarray]] = None) -> VirtualScan:
    """Scan ``nominal`` virtually (see module doc); with ``poses`` each part pose is scanned with the same
    scanner-frame ``directions`` and the visible points are merged in CAD coordinates."""
    dirs, pose_list = _check(spacing, sigma, outlier_fraction, max_incidence_deg, directions, poses)
    rng = np.random.default_rng(seed)
    scene = _raycasting_scene(nominal)
    cos_max = math.cos(math.radians(max_incidence_deg))
    total = sum(max(f.area, 0.0) for f in nominal.faces) / spacing ** 2
    if total * len(pose_list) > MAX_POINTS:
        raise InputError(f"spacing {spacing} mm would sample {total * len(pose_list):.3g} points on "
                         f"'{nominal.name}' (limit {MAX_POINTS:.0e}); use a larger spacing", field="spacing")
    # preallocated arrays for visible points and outliers: no growing lists of big arrays
    cap = int(total * 1.01 + len(nominal.faces) + 1) * len(pose_list)
    cap += int(cap * outlier_fraction / (1.0 - outlier_fraction)) + 1
    points, normals, face = np.empty((cap, 3)), np.empty((cap, 3)), np.empty(cap, dtype=np.int32)
    n = 0
    for pose in pose_list:
        dirs_cad = dirs @ pose[:3, :3]  # R^T d for every scanner-frame direction d
        for c in iter_samples(nominal, spacing=spacing, rng=rng):
            keep = np.flatnonzero(_visible(scene, c, dirs_cad, cos_max))
            k = len(keep)
            points[n:n + k] = c.points[keep]
            normals[n:n + k] = c.normals[keep]
            face[n:n + k] = c.face[keep]
            n += k
    for a in range(0, n, BLOCK):
        b = min(n, a + BLOCK)
        if sigma > 0:
            points[a:b] += rng.normal(0.0, sigma, b - a)[:, None] * normals[a:b]
    n_out = int(round(n * outlier_fraction / (1.0 - outlier_fraction))) if n else 0
    if n_out:
        base = rng.integers(0, n, n_out)
        offset = rng.uniform(*OUTLIER_RANGE, n_out) * rng.choice([-1.0, 1.0], n_out)
        points[n:n + n_out] = points[base] + offset[:, None] * normals[base]
        normals[n:n + n_out] = normals[base]
        face[n:n + n_out] = -1
        n += n_out
    order = rng.permutation(n)  # shuffled, so that any prefix is a fair sample of the whole part
    T = random_rigid_transform(rng) if misalign else np.eye(4)
    R = T[:3, :3].T.copy()
    face = face[order]
    shuffled = normals[order]
    del normals  # one big array alive at a time besides the result
    normals = _rotate_inplace(shuffled, R)
    shuffled = points[order]
    del points, order
    points = _rotate_inplace(shuffled, R)
    if misalign:
        points += T[:3, 3]
    return VirtualScan(points=points, normals=normals, face=face, transform=T, directions=dirs)


def bend(scan: VirtualScan, bow: float, length: float | None = None, x0: float | None = None,
         along: int = 0, up: int = 2) -> VirtualScan:
    """The scan of a part warped after moulding: in CAD coordinates ``cad[up] += k·(cad[along] − centre)²``
    with k set so that the bow over ``length`` (default: the scan's extent along ``along``, starting at
    ``x0``) is ``bow`` mm; the same rigid ``transform`` as ``scan``. Normals are kept (a 0.5 mm bow over
    40 mm tilts them < 3°)."""
    cad = scan_to_cad(scan)
    lo, hi = float(cad[:, along].min()), float(cad[:, along].max())
    x0 = lo if x0 is None else float(x0)
    length = (hi - lo) if length is None else float(length)
    if not (np.isfinite(bow) and np.isfinite(length) and length > 0):
        raise InputError(f"bend needs a finite bow and a length > 0 (got {bow}, {length})", field="bow")
    centre = x0 + length / 2
    cad[:, up] += bow / (length / 2) ** 2 * (cad[:, along] - centre) ** 2
    R, t = scan.transform[:3, :3], scan.transform[:3, 3]
    return VirtualScan(points=cad @ R.T + t, normals=scan.normals, face=scan.face, transform=scan.transform,
                       directions=scan.directions)
