"""Measurement-grade reference features: least-squares plane (SVD) and cylinder (geometric, Levenberg–
Marquardt from the nominal), each with the parameter uncertainty the uncertainty model needs, and the
noise-filtered surface (``filtering.py``) over the face that zone evaluations use.

Pipeline per face: LS fit on all points → filter the residuals → drop isolated outliers → LS refit on the
inliers → filter again. Sign conventions come from the nominal parameters (plane normal outward,
cylinder axis as in the CAD), so results are invariant to any rigid motion applied to points and nominal.
The fits themselves are the project's kernels (``freecad_voxinspect/primitives``: the plane, the cylinder's
Levenberg–Marquardt and the Kåsa start the segmentation uses too); this module adds what measurement needs on top:
the nominal's sign conventions, the parameter covariance, the coverage, the outlier loop and the filtered surface.

A face is usually measured by several characteristics (and serves as a datum for others), so the last
surfaces are kept in a small cache keyed by a hash of the points and nominal parameters (bounded to
2·10⁶ points in total); results are immutable, so sharing them is safe.
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from freecad_voxinspect.common.arrays import orthonormal_frame
from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.measure.filtering import SurfaceFilter, filter_residuals
from freecad_voxinspect.measure.result import Degenerate
from freecad_voxinspect.primitives.circle import kasa
from freecad_voxinspect.primitives.cylinder import fit_cylinder
from freecad_voxinspect.primitives.plane import fit_plane, spreads


_CACHE: OrderedDict = OrderedDict()
CACHE_POINTS = 2_000_000


def _cache_key(kind: str, pts: np.ndarray, *params) -> bytes:
    """Fingerprint of a face's point set: its size, coordinate sums and ~2000 strided rows (hashing every
    byte of 10^5–10^6 points costs more than some fits it saves)."""
    h = hashlib.blake2b(kind.encode(), digest_size=20)
    pts = np.asarray(pts, dtype=np.float64)
    h.update(np.int64(len(pts)).tobytes())
    h.update((np.ones(len(pts)) @ pts.reshape(len(pts), -1)).tobytes())
    h.update(np.ascontiguousarray(pts[:: max(1, len(pts) // 2000)]).tobytes())
    h.update(np.ascontiguousarray(pts[-1:]).tobytes())
    for p in params:
        h.update(np.ascontiguousarray(np.asarray(p if p is not None else np.nan, dtype=np.float64)).tobytes())
    return h.digest()


def _cached(key: bytes, size: int, build):
    hit = _CACHE.get(key)
    if hit is not None:
        _CACHE.move_to_end(key)
        return hit
    value = build()
    if size <= CACHE_POINTS:
        _CACHE[key] = value
        while sum(len(v.points) for v in _CACHE.values()) > CACHE_POINTS:
            _CACHE.popitem(last=False)
    return value


def unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64).reshape(3)
    n = np.linalg.norm(v)
    if not np.isfinite(n) or n < 1e-12:
        raise Degenerate(f"direction {v.tolist()} is not a valid vector")
    return v / n


def frame(w: np.ndarray) -> tuple:
    """Two unit vectors completing ``w`` to a right-handed orthonormal frame (u, v, w): the project's one frame
    (``common.arrays.orthonormal_frame``); an invalid ``w`` raises :class:`Degenerate`."""
    return orthonormal_frame(unit(w))


# ----------------------------------------------------------------------------------------------- plane
@dataclass(frozen=True)
class PlaneLS:
    """LS plane: unit normal (oriented like the nominal), centroid, in-plane principal axes e1 (longest)
    and e2, residual std σ (dof-corrected), spread √Σu², √Σv² and the number of points."""

    normal: np.ndarray
    centroid: np.ndarray
    e1: np.ndarray
    e2: np.ndarray
    sigma: float
    spread: np.ndarray
    n: int

    @property
    def point(self) -> np.ndarray:
        """The point of the plane (``centroid``): the name every plane result answers to."""
        return self.centroid

    @property
    def tilt_u(self) -> np.ndarray:
        """Standard uncertainty (rad) of the normal's tilt about e2 and e1 (towards e1, towards e2)."""
        return self.sigma / np.maximum(self.spread, 1e-12)

    def heights(self, pts: np.ndarray) -> np.ndarray:
        return (pts - self.centroid) @ self.normal

    def uv(self, pts: np.ndarray) -> np.ndarray:
        q = pts - self.centroid
        return np.column_stack([q @ self.e1, q @ self.e2])

    @property
    def extent(self) -> float:
        """Approximate length of the face along e1 (√12 × rms coordinate)."""
        return float(math.sqrt(12.0) * self.spread[0] / math.sqrt(max(self.n, 1)))


def fit_plane_ls(pts: np.ndarray, normal0=None, name: str = "face") -> PlaneLS:
    """LS plane through ``pts`` (N ≥ 3, not collinear); normal oriented like ``normal0`` if given."""
    n = len(pts)
    if n < 3:
        raise Degenerate(f"{name}: only {n} points (at least 3 needed for a plane)")
    collinear = f"{name}: the {n} points are collinear (or coincident): a plane is undefined"
    try:
        f = fit_plane(pts, None if normal0 is None else unit(normal0))
    except VoxInspectError:
        raise Degenerate(collinear) from None
    s = spreads(pts, f)  # the singular values of the centred points
    if s[0] <= 1e-12 or s[1] <= 1e-9 * s[0]:
        raise Degenerate(collinear)
    sigma = float(s[2] / math.sqrt(max(n - 3, 1)))
    return PlaneLS(f.normal, f.point, f.e1, np.cross(f.normal, f.e1), sigma, s[:2], n)


@dataclass(frozen=True)
class PlaneSurface:
    """A planar face after the outlier loop: LS plane of the inliers, inlier points, the filter and the
    filtered points (inlier points moved along the normal onto the filtered surface)."""

    fit: PlaneLS
    points: np.ndarray
    filter: SurfaceFilter
    filtered_points: np.ndarray
    outliers: int


def plane_surface(pts: np.ndarray, normal0=None, name: str = "face") -> PlaneSurface:
    """Robust LS plane and filtered surface of a planar face's points (cached)."""
    return _cached(_cache_key("plane", pts, normal0), len(pts), lambda: _plane_surface(pts, normal0, name))


def _plane_surface(pts: np.ndarray, normal0, name: str) -> PlaneSurface:
    fit = fit_plane_ls(pts, normal0, name)
    outliers = 0
    for it in range(4):
        filt = filter_residuals(fit.uv(pts), fit.heights(pts), (None, None), degree=4)
        if not filt.outliers or it == 3:
            break
        outliers += filt.outliers
        pts = pts[filt.inliers]
        fit = fit_plane_ls(pts, normal0, name)
    fp = pts + np.outer(filt.filtered - fit.heights(pts), fit.normal)
    keep = filt.inliers
    return PlaneSurface(fit, pts[keep], filt, fp[keep], outliers + int((~keep).sum()))


# -------------------------------------------------------------------------------------------- cylinder
@dataclass(frozen=True)
class CylinderLS:
    """LS cylinder: unit axis (sign of the nominal), center (axis point nearest the centroid), radius, residual
    std σ, 5×5 parameter covariance (tilt a, b; offset x, y; radius), axial extent [z0, z1] of the points,
    angular coverage (degrees) and the largest angular gap (degrees)."""

    axis: np.ndarray
    center: np.ndarray
    radius: float
    sigma: float
    cov: np.ndarray
    z_range: tuple
    coverage: float
    max_gap: float
    n: int
    circle_only: bool = False
    basis: np.ndarray = None

    @property
    def axis_point(self) -> np.ndarray:
        """The point on the axis (``center``): the name every cylinder result answers to."""
        return self.center

    def tilt_u_along(self, g: np.ndarray) -> float:
        """Standard uncertainty (rad) of the axis direction's tilt along unit vector ``g`` (⟂ axis)."""
        gu, gv = float(np.dot(g, self.basis[0])), float(np.dot(g, self.basis[1]))
        return float(math.sqrt(max(gu * gu * self.cov[0, 0] + gv * gv * self.cov[1, 1]
                                   + 2 * gu * gv * self.cov[0, 1], 0.0)))

    @property
    def tilt_u(self) -> float:
        """RMS standard uncertainty (rad) of the axis tilt over the two directions."""
        return float(math.sqrt(max(self.cov[0, 0] + self.cov[1, 1], 0.0) / 2))

    @property
    def lateral_u(self) -> float:
        """RMS lateral standard uncertainty (mm) of the axis at its centre."""
        return float(math.sqrt(max(self.cov[2, 2] + self.cov[3, 3], 0.0) / 2))

    @property
    def radius_u(self) -> float:
        return float(math.sqrt(max(self.cov[4, 4], 0.0)))

    @property
    def length(self) -> float:
        return float(self.z_range[1] - self.z_range[0])

    def ends(self) -> np.ndarray:
        """The axis end points within the feature length (2,3)."""
        return np.array([self.center + self.axis * z for z in self.z_range])

    def radial(self, pts: np.ndarray) -> np.ndarray:
        q = pts - self.center
        return np.linalg.norm(q - np.outer(q @ self.axis, self.axis), axis=1)


def _angles(q2: np.ndarray) -> tuple:
    """Angular coverage and largest gap (degrees) of 2-D points around the origin."""
    th = np.sort(np.arctan2(q2[:, 1], q2[:, 0]))
    if len(th) < 2:
        return 0.0, 360.0
    gaps = np.diff(np.concatenate([th, th[:1] + 2 * np.pi]))
    gap = float(np.degrees(gaps.max()))
    return 360.0 - gap, gap


def fit_cylinder_ls(pts: np.ndarray, axis0, center0, radius0: float, name: str = "face") -> CylinderLS:
    """Geometric LS cylinder (Levenberg–Marquardt) started from the nominal axis/center and a Kåsa circle
    of the points projected along the nominal axis. Points spanning < 2 % of the radius axially (a single
    ring) fix the axis direction to the nominal and fit a circle."""
    n = len(pts)
    if n < 6:
        raise Degenerate(f"{name}: only {n} points (at least 6 needed for a cylinder)")
    w = unit(axis0)
    center0 = np.asarray(center0, dtype=np.float64).reshape(3)
    sv = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
    if sv[0] <= 1e-12 or sv[1] <= 1e-9 * sv[0]:
        raise Degenerate(f"{name}: the {n} points are collinear (or coincident): a cylinder is undefined")
    u, v = frame(w)
    c0 = center0 + w * np.dot(pts.mean(axis=0) - center0, w)
    q = pts - c0
    xy = np.column_stack([q @ u, q @ v])
    z = q @ w
    circle_only = bool(np.ptp(z) < 0.02 * max(radius0, 1e-9))
    try:
        k = kasa(xy)
    except VoxInspectError:
        k = None
    start_xy, r_start = np.zeros(2), float(radius0)
    if k is not None and 0.2 * radius0 < k.radius < 5 * radius0:
        start_xy, r_start = k.center, k.radius

    def unpack(p):
        if circle_only:
            return 0.0, 0.0, p[0], p[1], p[2]
        return p

    def geometry(p):
        a, b, x, y, r = unpack(p)
        raw = w + a * u + b * v
        norm = np.linalg.norm(raw)
        d = raw / norm
        qq = pts - (c0 + x * u + y * v)
        t = qq @ d
        radv = qq - np.outer(t, d)
        rho = np.sqrt(np.einsum("ij,ij->i", radv, radv))
        return d, norm, t, radv, np.maximum(rho, 1e-15), r

    def _res(p):
        _, _, _, _, rho, r = geometry(p)
        return rho - r

    def jac(p):
        d, norm, t, radv, rho, _ = geometry(p)
        cols = []
        if not circle_only:
            for e in (u, v):
                de = (e - d * np.dot(e, d)) / norm
                cols.append(-t * (radv @ de) / rho)
        cols += [-(radv @ u) / rho, -(radv @ v) / rho, -np.ones(len(rho))]
        return np.column_stack(cols)

    # the kernel's Levenberg–Marquardt (axis fixed for a single ring), then this parametrisation's Jacobian at its
    # minimum for the covariance: the tilt (a, b) of w + a·u + b·v and the axis point c0 + x·u + y·v
    try:
        kf = fit_cylinder(pts, w, c0 + start_xy[0] * u + start_xy[1] * v, r_start, max_points=max(n, 1),
                          fixed_axis=circle_only)
    except (VoxInspectError, np.linalg.LinAlgError):
        raise Degenerate(f"{name}: the cylinder fit did not converge") from None
    dw = float(kf.axis @ w)
    if not (np.all(np.isfinite(kf.axis)) and np.all(np.isfinite(kf.center))) or abs(dw) < 1e-12:
        raise Degenerate(f"{name}: the cylinder fit did not converge")
    foot = kf.center + kf.axis * (float((c0 - kf.center) @ w) / dw) - c0  # the axis meets the plane ⊥ w at c0
    solution = np.array([float(kf.axis @ u) / dw, float(kf.axis @ v) / dw, float(foot @ u), float(foot @ v),
                         kf.radius])
    p0 = solution[2:] if circle_only else solution
    fun = _res(p0)
    if not np.all(np.isfinite(fun)):
        raise Degenerate(f"{name}: the cylinder fit did not converge")
    a, b, x, y, r = unpack(p0)
    if r <= 0:
        raise Degenerate(f"{name}: the cylinder fit did not converge (radius {r:.4g})")
    d = unit(w + a * u + b * v)
    c = c0 + x * u + y * v
    npar = len(p0)
    sigma = float(math.sqrt(np.sum(fun ** 2) / max(n - npar, 1)))
    jac_p = jac(p0)
    jtj = jac_p.T @ jac_p
    try:
        small = np.linalg.inv(jtj) * sigma ** 2
    except np.linalg.LinAlgError:
        small = np.linalg.pinv(jtj) * sigma ** 2
    cov = np.zeros((5, 5))
    cov[5 - npar:, 5 - npar:] = small
    if not np.isfinite(cov[4, 4]) or math.sqrt(max(cov[4, 4], 0)) > r or r > 100 * max(radius0, 1e-6):
        raise Degenerate(f"{name}: the points do not determine a cylinder (radius {r:.4g} mm unstable)")
    # re-express: center nearest the centroid, axis sign of the nominal, extent along the axis
    if np.dot(d, w) < 0:
        d = -d
    c = c + d * np.dot(pts.mean(axis=0) - c, d)
    zz = (pts - c) @ d
    uu, vv = frame(d)
    qq = pts - c
    cover, gap = _angles(np.column_stack([qq @ uu, qq @ vv]))
    return CylinderLS(d, c, float(r), sigma, cov, (float(zz.min()), float(zz.max())), cover, gap, n, circle_only,
                      np.array([u, v]))


@dataclass(frozen=True)
class CylinderSurface:
    """A cylindrical face after the outlier loop: LS cylinder of the inliers, inlier points, the filter, the
    filtered points (moved radially onto the filtered surface) and whether θ was treated as periodic."""

    fit: CylinderLS
    points: np.ndarray
    filter: SurfaceFilter
    filtered_points: np.ndarray
    outliers: int
    periodic: bool


def azimuth_frame(fit: CylinderLS, pts: np.ndarray) -> tuple:
    """Unit vectors (e1, e2) ⟂ axis with e1 towards the points' mean radial direction (moves with the part)."""
    q = pts - fit.center
    ref = (q - np.outer(q @ fit.axis, fit.axis)).mean(axis=0)
    if np.linalg.norm(ref) < 1e-9 * fit.radius:
        ref = frame(fit.axis)[0]
    e1 = unit(ref - fit.axis * np.dot(ref, fit.axis))
    return e1, np.cross(fit.axis, e1)


def _cyl_coords(fit: CylinderLS, pts: np.ndarray) -> tuple:
    """(arc, z) coordinates, radial residuals, radial unit vectors, periodic flag."""
    q = pts - fit.center
    z = q @ fit.axis
    radv = q - np.outer(z, fit.axis)
    rho = np.linalg.norm(radv, axis=1)
    dirs = radv / np.maximum(rho, 1e-15)[:, None]
    periodic = fit.max_gap < 90.0
    e1, e2 = azimuth_frame(fit, pts)
    th = np.arctan2(dirs @ e2, dirs @ e1)
    if periodic:
        th = np.mod(th, 2 * np.pi)
    arc = th * fit.radius
    return np.column_stack([arc, z]), rho - fit.radius, dirs, periodic


def cylinder_surface(pts: np.ndarray, params: dict, name: str = "face") -> CylinderSurface:
    """Robust LS cylinder and filtered surface of a cylindrical face's points (nominal ``params``; cached)."""
    key = _cache_key("cylinder", pts, params["axis"], params["center"], params["radius"])
    return _cached(key, len(pts), lambda: _cylinder_surface(pts, params, name))


AXIAL_GAP = 0.25     # a gap along the axis wider than this share of the points' axial span …
AXIAL_FEW = 0.02     # … with fewer than this share of the points (at least 3) beyond it: those points are isolated


def _axially_isolated(fit, pts: np.ndarray) -> np.ndarray:
    """Mask of the points isolated along the axis: the few beyond a wide axial gap (a point of the drill point or
    of a neighbour's edge in the band of a deep hole scanned only at its mouth). Kept, such a point alone sets the
    feature length and, with its lever, the axis tilt: FTC-10's Ø2.46 × 12 hole, 117 points within 1.3 mm of its
    mouth and one 11 mm away 0.3 mm inside the wall, gave a position of 0.85 mm on the perfect part (a wrong
    reject). Two real clusters (a hole seen from both ends) are each far more than the few."""
    t = (pts - fit.center) @ fit.axis
    order = np.argsort(t)
    ts = t[order]
    span = float(ts[-1] - ts[0])
    out = np.zeros(len(pts), dtype=bool)
    if len(pts) < 10 or span <= 0:
        return out
    gaps = np.diff(ts)
    k = int(np.argmax(gaps))
    few = max(3, int(AXIAL_FEW * len(pts)))
    if gaps[k] > AXIAL_GAP * span and min(k + 1, len(pts) - k - 1) <= few:
        side = order[: k + 1] if k + 1 <= len(pts) - k - 1 else order[k + 1:]
        out[side] = True
    return out


def _cylinder_surface(pts: np.ndarray, params: dict, name: str) -> CylinderSurface:
    axis0, center0, radius0 = params["axis"], params["center"], float(params["radius"])
    fit = fit_cylinder_ls(pts, axis0, center0, radius0, name)
    outliers = 0
    for _ in range(2):  # one isolated group at each end at most
        lone = _axially_isolated(fit, pts)
        if not lone.any() or len(pts) - int(lone.sum()) < 6:
            break
        outliers += int(lone.sum())
        pts = pts[~lone]
        fit = fit_cylinder_ls(pts, axis0, center0, radius0, name)
    for it in range(4):
        coords, r, dirs, periodic = _cyl_coords(fit, pts)
        filt = filter_residuals(coords, r, (2 * np.pi * fit.radius if periodic else None, None), degree=3)
        if not filt.outliers or it == 3:
            break
        outliers += filt.outliers
        pts = pts[filt.inliers]
        fit = fit_cylinder_ls(pts, fit.axis, fit.center, fit.radius, name)
    keep = filt.inliers
    fp = pts + dirs * (filt.filtered - r)[:, None]
    return CylinderSurface(fit, pts[keep], filt, fp[keep], outliers + int((~keep).sum()), periodic)
