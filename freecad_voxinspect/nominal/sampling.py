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
``Surfaces`` holds the faces' exact surfaces for the signed distance of any point to the surface of a given face
(the alignment's point-to-CAD distances: exact, however sparse the samples).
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


_KIND_CODE = {"plane": 0, "cylinder": 1, "sphere": 2, "cone": 3, "torus": 4}


@dataclass(frozen=True)
class Surfaces:
    """The exact (untrimmed) analytic surface of every face of a nominal, as arrays for vectorised point queries.

    Per face (0-based): ``kind`` code (0 plane, 1 cylinder, 2 sphere, 3 cone, 4 torus, -1 other: no analytic
    surface), ``axis`` (plane normal / cylinder, cone, torus axis), ``origin`` (plane point / axis point / centre /
    apex), ``radius`` (cylinder, sphere; torus major), ``minor`` (torus), ``angle`` (cone half angle) and ``sign``
    (+1 when the natural normal — away from the axis or centre — is outward, as ``NominalFace.params['convex']``)."""

    kind: np.ndarray
    axis: np.ndarray
    origin: np.ndarray
    radius: np.ndarray
    minor: np.ndarray
    angle: np.ndarray
    sign: np.ndarray

    @classmethod
    def of(cls, nominal: Nominal) -> "Surfaces":
        n = len(nominal.faces)
        kind = np.full(n, -1, dtype=np.int8)
        axis, origin = np.zeros((n, 3)), np.zeros((n, 3))
        radius, minor, angle, sign = np.zeros(n), np.zeros(n), np.zeros(n), np.ones(n)
        for i, f in enumerate(nominal.faces):
            p = f.params
            try:
                if f.kind == "plane":
                    axis[i], origin[i] = p["normal"], p["point"]
                elif f.kind in ("cylinder", "sphere", "torus"):
                    origin[i] = p["center"]
                    axis[i] = p.get("axis", (0.0, 0.0, 1.0))
                    radius[i] = p["major_radius"] if f.kind == "torus" else p["radius"]
                    minor[i] = p.get("minor_radius", 0.0)
                elif f.kind == "cone":
                    axis[i], origin[i], angle[i] = p["axis"], p["apex"], p["half_angle"]
                else:
                    continue
            except KeyError:  # incomplete parameters: treated as a surface without an analytic form
                continue
            norm = float(np.linalg.norm(axis[i]))
            if not (norm > 0 and np.all(np.isfinite(axis[i])) and np.all(np.isfinite(origin[i]))):
                continue
            axis[i] /= norm
            sign[i] = 1.0 if p.get("convex", True) else -1.0
            kind[i] = _KIND_CODE[f.kind]
        return cls(kind, axis, origin, radius, minor, angle, sign)

    def signed_distance(self, x: np.ndarray, face: np.ndarray) -> tuple:
        """(signed distance (M,), outward unit normal (M,3)) of points ``x`` (M,3) to the exact surface of
        ``face`` (M,) — positive on the air side; NaN (and a zero normal) where the face has no analytic surface."""
        x = np.asarray(x, dtype=np.float64)
        face = np.asarray(face, dtype=np.int64)
        res = np.full(len(x), np.nan)
        nrm = np.zeros((len(x), 3))
        code = self.kind[face]
        for k in range(5):
            sel = np.flatnonzero(code == k)
            if not len(sel):
                continue
            f = face[sel]
            a, o, s = self.axis[f], self.origin[f], self.sign[f]
            w = x[sel] - o
            if k == 0:
                res[sel] = np.einsum("ij,ij->i", w, a)
                nrm[sel] = a
                continue
            if k == 2:
                rho = np.linalg.norm(w, axis=1)
                res[sel] = (rho - self.radius[f]) * s
                nrm[sel] = _unit_rows(w) * s[:, None]
                continue
            h = np.einsum("ij,ij->i", w, a)
            rv = w - h[:, None] * a
            rho = np.linalg.norm(rv, axis=1)
            rhat = _unit_rows(rv)
            if k == 1:
                res[sel] = (rho - self.radius[f]) * s
                nrm[sel] = rhat * s[:, None]
            elif k == 3:
                ca, sa = np.cos(self.angle[f]), np.sin(self.angle[f])
                d = rho * ca - h * sa
                n = ca[:, None] * rhat - sa[:, None] * a
                behind = rho * sa + h * ca < 0  # the closest point of the (one-sided) cone is its apex
                if np.any(behind):
                    d = np.where(behind, np.linalg.norm(w, axis=1) * np.where(d < 0, -1.0, 1.0), d)
                    n = np.where(behind[:, None], _unit_rows(w) * np.where(d < 0, -1.0, 1.0)[:, None], n)
                res[sel] = d * s
                nrm[sel] = n * s[:, None]
            else:
                tube = w - self.radius[f][:, None] * rhat
                dn = np.linalg.norm(tube, axis=1)
                res[sel] = (dn - self.minor[f]) * s
                nrm[sel] = _unit_rows(tube) * s[:, None]
        return res, nrm


@dataclass(frozen=True)
class SurfaceSamples:
    """Points on the nominal surfaces: ``points`` (N,3), outward unit ``normals`` (N,3), ``face`` (N,) int32 0-based;
    ``sample_surface`` also sets ``surfaces`` (the faces' exact surfaces, for exact point-to-CAD distances) and
    ``spacing`` (the mean spacing √(area/N) in mm)."""

    points: np.ndarray
    normals: np.ndarray
    face: np.ndarray
    surfaces: Optional[Surfaces] = None
    spacing: float = 0.0

    def __len__(self) -> int:
        return len(self.points)

    def every(self, step: int) -> "SurfaceSamples":
        """Every ``step``-th sample (a coarser, still area-uniform set; spacing × √step)."""
        step = max(1, int(step))
        if step == 1:
            return self
        return SurfaceSamples(np.ascontiguousarray(self.points[::step]), np.ascontiguousarray(self.normals[::step]),
                              self.face[::step], self.surfaces, self.spacing * float(np.sqrt(step)))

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
    surfaces = Surfaces.of(nominal)
    if not chunks:
        return SurfaceSamples(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, dtype=np.int32), surfaces, 0.0)
    face = np.concatenate([c.face for c in chunks])
    area = float(sum(nominal.faces[i].area for i in np.unique(face)))
    return SurfaceSamples(np.concatenate([c.points for c in chunks]), np.concatenate([c.normals for c in chunks]),
                          face, surfaces, float(np.sqrt(area / len(face))) if area > 0 else 0.0)
