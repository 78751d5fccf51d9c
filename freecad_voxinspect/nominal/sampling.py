"""Uniform random points on the exact nominal surfaces (no chordal error), with outward normals and true faces.

Design: each face's tessellation only says *where* the face is; the points are put on the analytic surface.
Planes: uniform on the triangles, then orthogonal projection. Cylinders: the triangles are unrolled into
(arc length, height) coordinates and sampled there, so points are exactly on the cylinder and exactly
uniform per unit of true area. Spheres, cones and tori: closest-point projection of the triangle point
(a density ripple of the order deflection/radius, no distance error). Other surfaces keep the triangle point.
Counts per face are deterministic (largest-remainder split of the total by true face area); triangles are
picked by a multinomial draw on their (unrolled) areas and positions come from the caller's
``numpy.random.Generator``. Work is done in single-face chunks, so per-face constants broadcast (no gathers)
and 10^7 points stay within memory. Boundary trimming is the tessellation's: along a curved edge a point can
lie up to the deflection (0.02 mm by default) beyond the true edge, always on the face's own surface.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Iterator, Optional, Sequence

import numpy as np

from freecad_voxinspect.common.arrays import orthonormal_frame
from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.nominal.faces import Nominal

CHUNK = 1 << 20
DEFAULT_SPACING = 0.1


@dataclass(frozen=True)
class SurfaceSamples:
    """Points on the nominal surfaces: ``points`` (N,3), outward unit ``normals`` (N,3), ``face`` (N,) int32 0-based."""

    points: np.ndarray
    normals: np.ndarray
    face: np.ndarray

    def __len__(self) -> int:
        return len(self.points)

    @cached_property
    def tree(self):
        """k-d tree of the points, built once and shared by the alignment and the matching."""
        from scipy.spatial import cKDTree

        return cKDTree(self.points)


@dataclass(frozen=True)
class _Chunk:
    """Samples plus the facet point/normal they came from (the ray caster shoots from the mesh, not the surface)."""

    points: np.ndarray
    normals: np.ndarray
    face: np.ndarray
    facet_points: np.ndarray
    facet_normals: np.ndarray
    constant_normal: Optional[np.ndarray] = None  # set when every sample of the chunk has this normal (planes)


def _unit_rows(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


class _FaceTable:
    """Per-face constants and triangle tables (corner + two edge vectors, in 3D and unrolled) for drawing."""

    def __init__(self, nominal: Nominal, faces: Sequence[int]):
        self.faces = list(faces)
        self.nominal = nominal
        self.area = np.zeros(len(nominal.faces))
        self.tables: dict = {}
        for i in self.faces:
            f = nominal.faces[i]
            v = np.asarray(f.vertices, dtype=float)
            t = np.asarray(f.triangles, dtype=np.int64).reshape(-1, 3)
            if len(t) == 0:
                continue
            v0, e1, e2 = v[t[:, 0]], v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]
            tab = {"v0": v0, "e1": e1, "e2": e2, "n": np.asarray(f.triangle_normals, dtype=float).reshape(-1, 3)}
            p = f.params
            if f.kind == "cylinder":
                axis = p["axis"] / np.linalg.norm(p["axis"])
                u1, u2 = orthonormal_frame(axis)
                w = v[t] - p["center"]
                theta = np.arctan2(w @ u2, w @ u1)
                d = theta[:, 1:] - theta[:, :1]
                theta[:, 1:] = theta[:, :1] + (d + np.pi) % (2 * np.pi) - np.pi
                uv = np.stack([theta * p["radius"], w @ axis], axis=-1)
                tab.update(uv0=uv[:, 0], ue1=uv[:, 1] - uv[:, 0], ue2=uv[:, 2] - uv[:, 0], axis=axis, u1=u1, u2=u2)
                wt = 0.5 * np.abs(tab["ue1"][:, 0] * tab["ue2"][:, 1] - tab["ue1"][:, 1] * tab["ue2"][:, 0])
            else:
                wt = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
            if wt.sum() <= 0:
                continue
            tab["p"] = wt / wt.sum()
            self.tables[i] = tab
            self.area[i] = f.area if f.area > 0 else float(wt.sum())

    def counts(self, total: int) -> np.ndarray:
        """Split ``total`` points over the selected faces by true area (largest remainder, deterministic)."""
        out = np.zeros(len(self.area), dtype=np.int64)
        sel = np.array(self.faces, dtype=np.int64)
        areas = self.area[sel] if len(sel) else np.zeros(0)
        if total <= 0 or areas.sum() <= 0:
            return out
        exact = areas / areas.sum() * total
        base = np.floor(exact).astype(np.int64)
        rest = total - int(base.sum())
        if rest > 0:
            order = np.lexsort((np.arange(len(exact)), -(exact - base)))
            base[order[:rest]] += 1
        out[sel] = base
        return out

    def draw(self, i: int, n: int, rng: np.random.Generator) -> "_Chunk":
        """``n`` samples on face ``i``: triangles by multinomial on their (unrolled) areas, uniform inside."""
        f, tab = self.nominal.faces[i], self.tables[i]
        tri = np.repeat(np.arange(len(tab["p"])), rng.multinomial(n, tab["p"]))
        r1, r2 = rng.random(n), rng.random(n)
        s = np.sqrt(r1)
        b1, b2 = (s * (1.0 - r2))[:, None], (s * r2)[:, None]
        facet = tab["v0"][tri] + b1 * tab["e1"][tri] + b2 * tab["e2"][tri]
        facet_n = tab["n"][tri]
        p = f.params
        sign = 1.0 if p.get("convex", True) else -1.0
        if f.kind == "plane":
            nv = np.asarray(p["normal"], dtype=float)
            pts = facet - ((facet - p["point"]) @ nv)[:, None] * nv
            nrm = np.empty_like(pts)
            nrm[:] = nv
        elif f.kind == "cylinder":
            uv = tab["uv0"][tri] + b1 * tab["ue1"][tri] + b2 * tab["ue2"][tri]
            theta = uv[:, 0] / p["radius"]
            radial = np.cos(theta)[:, None] * tab["u1"] + np.sin(theta)[:, None] * tab["u2"]
            pts = p["center"] + uv[:, 1:2] * tab["axis"] + p["radius"] * radial
            nrm = radial * sign if sign < 0 else radial
        elif f.kind == "sphere":
            radial = _unit_rows(facet - p["center"])
            pts = p["center"] + p["radius"] * radial
            nrm = radial * sign
        elif f.kind == "cone":
            a = p["axis"] / np.linalg.norm(p["axis"])
            ca, sa = np.cos(p["half_angle"]), np.sin(p["half_angle"])
            w = facet - p["apex"]
            h = w @ a
            rvec = w - h[:, None] * a
            rho = np.linalg.norm(rvec, axis=1)
            rhat = _unit_rows(rvec)
            t = rho * sa + h * ca
            pts = p["apex"] + (t * ca)[:, None] * a + (t * sa)[:, None] * rhat
            nrm = (ca * rhat - sa * a) * sign
        elif f.kind == "torus":
            a = p["axis"] / np.linalg.norm(p["axis"])
            w = facet - p["center"]
            h = w @ a
            tube = p["center"] + p["major_radius"] * _unit_rows(w - h[:, None] * a)
            d = _unit_rows(facet - tube)
            pts = tube + p["minor_radius"] * d
            nrm = d * sign
        else:
            pts, nrm = facet.copy(), facet_n.copy()
        return _Chunk(pts, nrm, np.full(n, i, dtype=np.int32), facet, facet_n,
                      nrm[0].copy() if f.kind == "plane" else None)


def _check_faces(nominal: Nominal, faces) -> list:
    if faces is None:
        return list(range(len(nominal.faces)))
    out = []
    for f in faces:
        if isinstance(f, str):
            try:
                f = nominal.face_names.index(f)
            except ValueError:
                raise InputError(f"no face '{f}' (valid: Face1 … Face{len(nominal.faces)})", field="faces") from None
        f = int(f)
        if not 0 <= f < len(nominal.faces):
            raise InputError(f"face index {f} out of range 0…{len(nominal.faces) - 1}", field="faces")
        out.append(f)
    return sorted(set(out))


def iter_samples(nominal: Nominal, spacing: Optional[float] = None, count: Optional[int] = None,
                 rng: Optional[np.random.Generator] = None, faces=None, chunk: int = CHUNK) -> Iterator[_Chunk]:
    """Single-face chunks of samples (with facet points/normals) in face order; the engine of :func:`sample_surface`."""
    if spacing is not None and count is not None:
        raise InputError("give either spacing or count, not both", field="spacing")
    if spacing is None and count is None:
        spacing = DEFAULT_SPACING
    if spacing is not None and not (np.isfinite(spacing) and spacing > 0):
        raise InputError(f"spacing must be a positive number of mm (got {spacing})", field="spacing")
    if count is not None and (int(count) != count or count < 0):
        raise InputError(f"count must be a non-negative integer (got {count})", field="count")
    rng = np.random.default_rng(rng) if not isinstance(rng, np.random.Generator) else rng
    table = _FaceTable(nominal, _check_faces(nominal, faces))
    total = int(count) if count is not None else int(round(table.area[table.faces].sum() / spacing ** 2))
    for i, n in enumerate(table.counts(total)):
        for start in range(0, int(n), chunk):
            yield table.draw(i, min(chunk, int(n) - start), rng)


def sample_surface(nominal: Nominal, spacing: Optional[float] = None, count: Optional[int] = None,
                   rng: Optional[np.random.Generator] = None, faces=None) -> SurfaceSamples:
    """Area-uniform random points on the exact faces: mean spacing ``spacing`` mm (density 1/spacing²) or ``count``
    points in total (default spacing 0.1 mm); ``faces`` restricts to 0-based indices or ``FaceN`` names."""
    chunks = list(iter_samples(nominal, spacing=spacing, count=count, rng=rng, faces=faces))
    if not chunks:
        return SurfaceSamples(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.int32))
    return SurfaceSamples(np.concatenate([c.points for c in chunks]), np.concatenate([c.normals for c in chunks]),
                          np.concatenate([c.face for c in chunks]))
