"""Measurement-grade least-squares sphere and cone (geometric distances, Levenberg–Marquardt from the nominal), with
the parameter covariance the uncertainty model needs, an isolated-outlier loop and the noise-filtered surface
(``filtering.py``) for envelope sizes and zones — the sphere/cone counterparts of ``fitting.py``'s plane/cylinder.

The solves are the project's kernels (``freecad_voxinspect/primitives``: ``sphere.fit`` and ``cone.fit`` with the
nominal as the guess, on all points); the covariance is taken from this module's parametrisation at the kernel's
minimum (its forward-difference Jacobian for the cone, as MINPACK reports it).

Sphere: parameters centre (3) and radius; residual |p − c| − R; started from the algebraic (Kåsa) sphere.
Cone: parameters axis tilt (2, about the nominal axis), axis point across the axis (2, at the points' mean axial
position z̄), radius r̄ at z̄ and half angle α; residual (ρ − r̄ − (z − z̄)·tan α)·cos α, the distance to the cone
surface (well conditioned for any α, unlike an apex parametrisation); the apex follows as c − a·r̄/tan α.

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> d = rng.normal(size=(2000, 3)); d /= np.linalg.norm(d, axis=1)[:, None]
>>> s = fit_sphere_ls(np.array([1.0, 2, 3]) + 4.0 * d, np.zeros(3), 3.0)
>>> round(s.radius, 9), np.round(s.center, 9).tolist()
(4.0, [1.0, 2.0, 3.0])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from freecad_voxinspect.measure.filtering import SurfaceFilter, filter_residuals
from freecad_voxinspect.measure.fitting import frame, unit
from freecad_voxinspect.measure.result import Degenerate
from freecad_voxinspect.primitives import cone as cone_kernel
from freecad_voxinspect.primitives import sphere as sphere_kernel


def _forward_jacobian(fun, x: np.ndarray) -> np.ndarray:
    """Forward-difference Jacobian with MINPACK's / scipy's default steps √eps·max(1, |xᵢ|)."""
    x = np.asarray(x, dtype=np.float64)
    f0 = fun(x)
    cols = []
    for i in range(len(x)):
        h = np.finfo(float).eps ** 0.5 * (1.0 if x[i] >= 0 else -1.0) * max(1.0, abs(x[i]))
        xh = x.copy()
        xh[i] = x[i] + h
        cols.append((fun(xh) - f0) / (xh[i] - x[i]))
    return np.column_stack(cols)


def _cov(fun: np.ndarray, jac: np.ndarray, n: int, npar: int) -> tuple:
    sigma = float(math.sqrt(np.sum(fun ** 2) / max(n - npar, 1)))
    jtj = jac.T @ jac
    try:
        cov = np.linalg.inv(jtj) * sigma ** 2
    except np.linalg.LinAlgError:
        cov = np.linalg.pinv(jtj) * sigma ** 2
    return sigma, cov


# ---------------------------------------------------------------------------------------------- sphere
@dataclass(frozen=True)
class SphereLS:
    """LS sphere: centre, radius, residual std σ, 4×4 covariance (centre x, y, z, radius), the cap half angle
    (degrees) the points cover around their mean direction, and the number of points."""

    center: np.ndarray
    radius: float
    sigma: float
    cov: np.ndarray
    cap_deg: float
    n: int

    @property
    def radius_u(self) -> float:
        return float(math.sqrt(max(self.cov[3, 3], 0.0)))

    @property
    def center_u(self) -> float:
        """RMS standard uncertainty (mm) of the centre over the three axes."""
        return float(math.sqrt(max(np.trace(self.cov[:3, :3]), 0.0) / 3))

    def residuals(self, pts: np.ndarray) -> np.ndarray:
        return np.linalg.norm(pts - self.center, axis=1) - self.radius


def _cap(dirs: np.ndarray) -> float:
    m = dirs.mean(axis=0)
    if np.linalg.norm(m) < 1e-9:
        return 180.0
    return float(np.degrees(np.arccos(np.clip((dirs @ unit(m)).min(), -1.0, 1.0))))


def fit_sphere_ls(pts: np.ndarray, center0, radius0: float, name: str = "face") -> SphereLS:
    """Geometric LS sphere (LM) started from the algebraic sphere (or the nominal when that is off by > 5×)."""
    n = len(pts)
    if n < 5:
        raise Degenerate(f"{name}: only {n} points (at least 5 needed for a sphere)")
    sv = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
    if sv[0] <= 1e-12 or sv[2] <= 1e-9 * sv[0]:
        raise Degenerate(f"{name}: the {n} points are coplanar (or collinear): a sphere is undefined")
    c0, r0 = np.asarray(center0, float).reshape(3), float(radius0)
    first = sphere_kernel.algebraic_sphere(pts)
    if first is not None and 0.2 * r0 < first[1] < 5 * r0:
        c0, r0 = first
    kf = sphere_kernel.fit(pts, guess={"centre": c0, "radius": r0}, max_points=max(n, 1))
    if not kf.ok:
        raise Degenerate(f"{name}: the sphere fit did not converge")
    centre, r = kf.params["centre"], float(kf.params["radius"])
    q = pts - centre
    d = np.maximum(np.linalg.norm(q, axis=1), 1e-15)
    sigma, cov = _cov(d - r, np.column_stack([-q / d[:, None], -np.ones(n)]), n, 4)
    if not np.isfinite(cov[3, 3]) or math.sqrt(max(cov[3, 3], 0)) > r or r > 100 * max(radius0, 1e-6):
        raise Degenerate(f"{name}: the points do not determine a sphere (radius {r:.4g} mm unstable)")
    dirs = q / d[:, None]
    return SphereLS(centre.copy(), r, sigma, cov, _cap(dirs), n)


@dataclass(frozen=True)
class SphereSurface:
    """A spherical face after the outlier loop: LS sphere, inlier points, filter and filtered points."""

    fit: SphereLS
    points: np.ndarray
    filter: SurfaceFilter
    filtered_points: np.ndarray
    outliers: int


def _sphere_coords(fit: SphereLS, pts: np.ndarray) -> tuple:
    """Azimuthal-equidistant coordinates (mm) about the points' mean direction, residuals, unit directions."""
    q = pts - fit.center
    rho = np.maximum(np.linalg.norm(q, axis=1), 1e-15)
    dirs = q / rho[:, None]
    m = dirs.mean(axis=0)
    w = unit(m) if np.linalg.norm(m) > 1e-9 else np.array([0, 0, 1.0])
    e1, e2 = frame(w)
    th = np.arccos(np.clip(dirs @ w, -1, 1))
    phi = np.arctan2(dirs @ e2, dirs @ e1)
    coords = fit.radius * np.column_stack([th * np.cos(phi), th * np.sin(phi)])
    return coords, rho - fit.radius, dirs


def sphere_surface(pts: np.ndarray, params: dict, name: str = "face") -> SphereSurface:
    """Robust LS sphere and filtered surface of a spherical face's points (nominal ``params``: center, radius)."""
    fit = fit_sphere_ls(pts, params["center"], float(params["radius"]), name)
    outliers = 0
    for it in range(4):
        coords, r, dirs = _sphere_coords(fit, pts)
        filt = filter_residuals(coords, r, (None, None), degree=3)
        if not filt.outliers or it == 3:
            break
        outliers += filt.outliers
        pts = pts[filt.inliers]
        fit = fit_sphere_ls(pts, fit.center, fit.radius, name)
    keep = filt.inliers
    fp = pts + dirs * (filt.filtered - r)[:, None]
    return SphereSurface(fit, pts[keep], filt, fp[keep], outliers + int((~keep).sum()))


# ------------------------------------------------------------------------------------------------ cone
@dataclass(frozen=True)
class ConeLS:
    """LS cone: unit axis (sign of the nominal: from the apex into the face), axis point ``center`` at the points'
    mean axial position, radius there, half angle α (rad), apex, residual std σ, 6×6 covariance (tilt a, b;
    offset x, y; radius; α), axial extent [z0, z1] of the points about ``center``, number of points."""

    axis: np.ndarray
    center: np.ndarray
    radius: float
    half_angle: float
    sigma: float
    cov: np.ndarray
    z_range: tuple
    n: int

    @property
    def apex(self) -> np.ndarray:
        return self.center - self.axis * self.radius / math.tan(self.half_angle)

    @property
    def half_angle_u(self) -> float:
        return float(math.sqrt(max(self.cov[5, 5], 0.0)))

    @property
    def tilt_u(self) -> float:
        return float(math.sqrt(max(self.cov[0, 0] + self.cov[1, 1], 0.0) / 2))

    @property
    def lateral_u(self) -> float:
        return float(math.sqrt(max(self.cov[2, 2] + self.cov[3, 3], 0.0) / 2))

    @property
    def length(self) -> float:
        """Length of the generatrix covered by the points (mm)."""
        return float((self.z_range[1] - self.z_range[0]) / max(math.cos(self.half_angle), 1e-9))

    def radius_var(self, s: float) -> float:
        """Variance (mm²) of the cone's radius r + s·tan α at axial station ``s`` from its centre (from the
        covariance of the radius at the centre and of α)."""
        sec2 = 1.0 / math.cos(self.half_angle) ** 2
        c = self.cov
        return float(max(c[4, 4] + (s * sec2) ** 2 * c[5, 5] + 2 * s * sec2 * c[4, 5], 0.0))

    def residuals(self, pts: np.ndarray) -> np.ndarray:
        q = pts - self.center
        z = q @ self.axis
        rho = np.linalg.norm(q - np.outer(z, self.axis), axis=1)
        return (rho - self.radius - z * math.tan(self.half_angle)) * math.cos(self.half_angle)


def fit_cone_ls(pts: np.ndarray, axis0, apex0, half_angle0: float, name: str = "face") -> ConeLS:
    """Geometric LS cone (LM) started from the nominal axis/apex/half angle."""
    n = len(pts)
    if n < 8:
        raise Degenerate(f"{name}: only {n} points (at least 8 needed for a cone)")
    alpha0 = float(half_angle0)
    if not 1e-4 < alpha0 < math.pi / 2 - 1e-4:
        raise Degenerate(f"{name}: nominal half angle {math.degrees(alpha0):.4g}° is not a cone's")
    w = unit(axis0)
    u, v = frame(w)
    apex0 = np.asarray(apex0, float).reshape(3)
    zbar = float((pts.mean(axis=0) - apex0) @ w)
    c0 = apex0 + w * zbar
    q0 = pts - c0
    r0 = max(zbar * math.tan(alpha0), 1e-6)
    if np.ptp(q0 @ w) < max(0.05 * r0, 1e-6):
        raise Degenerate(f"{name}: the points span {np.ptp(q0 @ w):.3g} mm only along the cone axis (radius "
                         f"{r0:.3g} mm): no length along the cone axis, the angle is undefined")

    def geometry(p):
        a, b, x, y, r, al = p
        d = unit(w + a * u + b * v)
        q = pts - (c0 + x * u + y * v)
        z = q @ d
        rho = np.linalg.norm(q - np.outer(z, d), axis=1)
        return (rho - r - z * math.tan(al)) * math.cos(al)

    kf = cone_kernel.fit(pts, guess={"point": c0, "axis": w, "radius_at_point": r0, "half_angle": alpha0},
                         max_points=max(n, 1))
    if not kf.ok or float(kf.params["axis"] @ w) <= 1e-12:  # failed, or its opening turned away from the nominal's
        raise Degenerate(f"{name}: the cone fit did not converge"
                         + (f" ({kf.reason})" if not kf.ok and "half-angle" in kf.reason else ""))
    d, al = kf.params["axis"], float(kf.params["half_angle"])
    dw = float(d @ w)
    foot = kf.params["point"] + d * (float((c0 - kf.params["point"]) @ w) / dw)  # the axis meets the plane ⊥ w at c0
    r_foot = kf.params["radius_at_point"] + float((foot - kf.params["point"]) @ d) * math.tan(al)
    x_min = np.array([float(d @ u) / dw, float(d @ v) / dw, float((foot - c0) @ u), float((foot - c0) @ v), r_foot, al])
    a, b, x, y, r, al = x_min
    if not 0 < al < math.pi / 2:
        raise Degenerate(f"{name}: the cone fit did not converge (half angle {math.degrees(al):.4g}°)")
    sigma, cov = _cov(geometry(x_min), _forward_jacobian(geometry, x_min), n, 6)
    if not np.isfinite(cov[5, 5]) or math.sqrt(max(cov[5, 5], 0)) > 0.2:
        raise Degenerate(f"{name}: the points do not determine the cone's angle (too short or too few)")
    d = unit(w + a * u + b * v)
    c = c0 + x * u + y * v
    # re-centre at the points' mean axial position
    shift = float((pts.mean(axis=0) - c) @ d)
    c, r = c + d * shift, float(r + shift * math.tan(al))
    if r <= 0:
        raise Degenerate(f"{name}: the cone fit put the apex inside the face")
    zz = (pts - c) @ d
    return ConeLS(d, c, r, float(al), sigma, cov, (float(zz.min()), float(zz.max())), n)


@dataclass(frozen=True)
class ConeSurface:
    """A conical face after the outlier loop: LS cone, inlier points, filter and filtered points."""

    fit: ConeLS
    points: np.ndarray
    filter: SurfaceFilter
    filtered_points: np.ndarray
    outliers: int


def cone_surface(pts: np.ndarray, params: dict, name: str = "face") -> ConeSurface:
    """Robust LS cone and filtered surface of a conical face's points (nominal ``params``: axis, apex, half_angle)."""
    fit = fit_cone_ls(pts, params["axis"], params["apex"], float(params["half_angle"]), name)
    outliers = 0
    for it in range(4):
        q = pts - fit.center
        z = q @ fit.axis
        radv = q - np.outer(z, fit.axis)
        rho = np.maximum(np.linalg.norm(radv, axis=1), 1e-15)
        e1, e2 = frame(fit.axis)
        th = np.arctan2(radv @ e2, radv @ e1)
        # surface normal (outward from the axis) for moving points onto the filtered surface
        nrm = (radv / rho[:, None]) * math.cos(fit.half_angle) - np.outer(np.ones(len(z)), fit.axis) * \
            math.sin(fit.half_angle)
        r = fit.residuals(pts)
        coords = np.column_stack([np.mod(th, 2 * np.pi) * fit.radius, z / math.cos(fit.half_angle)])
        gap = _max_gap(th)
        filt = filter_residuals(coords, r, (2 * np.pi * fit.radius if gap < 90 else None, None), degree=3)
        if not filt.outliers or it == 3:
            break
        outliers += filt.outliers
        pts = pts[filt.inliers]
        fit = fit_cone_ls(pts, fit.axis, fit.apex, fit.half_angle, name)
    keep = filt.inliers
    fp = pts + nrm * (filt.filtered - r)[:, None]
    return ConeSurface(fit, pts[keep], filt, fp[keep], outliers + int((~keep).sum()))


def _max_gap(th: np.ndarray) -> float:
    t = np.sort(th)
    if len(t) < 2:
        return 360.0
    return float(np.degrees(np.diff(np.concatenate([t, t[:1] + 2 * np.pi])).max()))

