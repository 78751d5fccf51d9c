"""Form tolerances of one face (ISO 1101 zones): flatness, straightness, roundness, cylindricity.

Every form figure is reported three ways in ``methods`` — the least-squares range (residual range from
the LS feature), the minimum zone (Chebyshev, LP) of the raw points, and the *robust* minimum zone:
the minimum zone of the robust point set, i.e. isolated outliers removed and probing noise filtered
(``filtering.py``, the ISO 12781/12181/12780/12180 filtered extracted feature). ``value`` is the robust
minimum zone: on raw scan points noise alone would add ≈ 2σ√(2 ln N) (≈ 30 µm at σ = 4 µm).

Straightness (no direction in the data): of a planar face, line elements along its two principal in-plane
directions, length and width (strips ≈ 2 filter widths wide; the value is the worst line element of
either direction, both are reported); of a cylindrical face, its generatrices (angular sectors). Roundness: minimum-zone circles in up to
25 sections perpendicular to the LS axis (worst section); when the face is seen over less than ~270°
the centre is held on the LS axis (a free centre would fit the arc, not the part).
"""

from __future__ import annotations

import numpy as np

from freecad_voxinspect.measure.fitting import (
    CylinderSurface,
    PlaneSurface,
    azimuth_frame,
    cylinder_surface,
    frame,
    plane_surface,
)
from freecad_voxinspect.measure.result import FacePoints, Measurement, as_points, fnum, guarded
from freecad_voxinspect.measure.uncertainty import INSTRUMENT_U, expanded, zone_u
from freecad_voxinspect.measure.zone import circle_zone, cylinder_zone, line_zone, plane_zone

MAX_SECTIONS = 25


def zone_uncertainty(filt, instrument: float) -> float:
    """U of a zone figure computed on the filtered surface."""
    return expanded(zone_u(filt.local_sigma, filt.cells), instrument)


def _common(filt, outliers: int) -> dict:
    return {"noise_sigma": fnum(filt.sigma), "filter_sigma": fnum(filt.local_sigma),
            "filter_width": fnum(filt.bandwidth), "outliers": int(outliers)}


# ---------------------------------------------------------------------------------------------- flatness
@guarded
def flatness(face: FacePoints, instrument: float = INSTRUMENT_U) -> Measurement:
    """Flatness zone width (mm); value = robust minimum zone."""
    pts = as_points(face, 4, "flatness")
    surf = plane_surface(pts, face.params.get("normal"), face.name)
    return _flatness(pts, surf, instrument)


def _flatness(pts: np.ndarray, surf: PlaneSurface, instrument: float) -> Measurement:
    fit = surf.fit
    ls_range = float(np.ptp(fit.heights(pts)))
    mz_all, _ = plane_zone(pts, fit.normal)
    mz_in, _ = plane_zone(surf.points, fit.normal)
    robust, _ = plane_zone(surf.filtered_points, fit.normal)
    methods = {"least_squares": ls_range, "minimum_zone": mz_all, "minimum_zone_inliers": mz_in,
               "robust_minimum_zone": robust, **_common(surf.filter, surf.outliers)}
    return Measurement(robust, zone_uncertainty(surf.filter, instrument), len(surf.points), methods)


# ------------------------------------------------------------------------------------------ straightness
def _strip_straightness(t: np.ndarray, across: np.ndarray, h: np.ndarray, width: float) -> tuple:
    """Worst and mean minimum-zone straightness of line elements (strips of ``width`` across)."""
    idx = np.rint(across / width).astype(np.int64)
    vals = []
    for k in np.unique(idx):
        sel = idx == k
        if sel.sum() >= 10 and np.ptp(t[sel]) > 0:
            vals.append(line_zone(t[sel] - t[sel].mean(), h[sel]))
    return (max(vals), float(np.mean(vals)), len(vals)) if vals else (None, None, 0)


@guarded
def straightness(face: FacePoints, instrument: float = INSTRUMENT_U) -> Measurement:
    """Straightness of line elements (mm) of a planar or cylindrical face; value = worst line element of
    the robust (filtered) surface."""
    if face.kind == "cylinder":
        pts = as_points(face, 12, "straightness")
        surf = cylinder_surface(pts, face.params, face.name)
        fit = surf.fit
        q = surf.filtered_points - fit.center
        z = q @ fit.axis
        e1, e2 = azimuth_frame(fit, surf.points)
        th = np.arctan2(q @ e2, q @ e1)
        rho = np.linalg.norm(q - np.outer(z, fit.axis), axis=1)
        width = max(2 * surf.filter.bandwidth, 1e-6) / fit.radius
        worst, mean, count = _strip_straightness(z, th, rho, width)
        qr = surf.points - fit.center
        zr = qr @ fit.axis
        raw, _, _ = _strip_straightness(zr, np.arctan2(qr @ e2, qr @ e1), fit.radial(surf.points), width)
        methods = {"robust_minimum_zone": fnum(worst), "mean_line_element": fnum(mean), "line_elements": count,
                   "minimum_zone": fnum(raw), **_common(surf.filter, surf.outliers)}
    else:
        pts = as_points(face, 12, "straightness")
        surf = plane_surface(pts, face.params.get("normal"), face.name)
        fit = surf.fit
        uv = fit.uv(surf.filtered_points)
        h = fit.heights(surf.filtered_points)
        width = max(2 * surf.filter.bandwidth, np.ptp(uv[:, 1]) / 50, 1e-6)
        along, mean, count = _strip_straightness(uv[:, 0], uv[:, 1], h, width)
        across, _, _ = _strip_straightness(uv[:, 1], uv[:, 0], h, width)
        worst = max((x for x in (along, across) if x is not None), default=None)
        uvr = fit.uv(surf.points)
        raw_along, _, _ = _strip_straightness(uvr[:, 0], uvr[:, 1], fit.heights(surf.points), width)
        raw_across, _, _ = _strip_straightness(uvr[:, 1], uvr[:, 0], fit.heights(surf.points), width)
        raw = max((x for x in (raw_along, raw_across) if x is not None), default=None)
        methods = {"robust_minimum_zone": fnum(worst), "along_length": fnum(along), "along_width": fnum(across),
                   "mean_line_element": fnum(mean), "line_elements": count, "minimum_zone": fnum(raw),
                   **_common(surf.filter, surf.outliers)}
    if worst is None:
        return Measurement(None, None, len(surf.points), methods,
                           f"{face.name}: no line element with enough points for straightness")
    return Measurement(worst, zone_uncertainty(surf.filter, instrument), len(surf.points), methods)


# -------------------------------------------------------------------------------------- roundness, cyl.
def _section_frame(surf: CylinderSurface, pts: np.ndarray) -> tuple:
    fit = surf.fit
    e1, e2 = frame(fit.axis)
    q = pts - fit.center
    return np.column_stack([q @ e1, q @ e2]), q @ fit.axis


def _roundness_sections(surf: CylinderSurface, pts: np.ndarray, free_centre: bool) -> list:
    fit = surf.fit
    xy, z = _section_frame(surf, pts)
    thick = max(2 * surf.filter.bandwidth, fit.length / 200, 1e-6)
    n_sec = int(min(MAX_SECTIONS, max(1, np.floor(fit.length / thick))))
    centres = np.linspace(fit.z_range[0] + thick / 2, fit.z_range[1] - thick / 2, n_sec) if n_sec > 1 else [np.mean(z)]
    widths = []
    for zc in centres:
        sel = np.abs(z - zc) <= thick / 2
        if sel.sum() < 12:
            continue
        if free_centre:
            _, d = circle_zone(xy[sel], np.zeros(2), "zone", fit.radius)
        else:
            d = np.linalg.norm(xy[sel], axis=1)
        widths.append(float(np.ptp(d)))
    return widths


@guarded
def roundness(face: FacePoints, instrument: float = INSTRUMENT_U) -> Measurement:
    """Roundness (mm) of a cylindrical face: worst section's robust minimum-zone circle."""
    pts = as_points(face, 12, "roundness")
    surf = cylinder_surface(pts, face.params, face.name)
    free = surf.fit.max_gap < 90.0
    robust = _roundness_sections(surf, surf.filtered_points, free)
    if not robust:
        return Measurement(None, None, len(surf.points), {}, f"{face.name}: no section with enough points for roundness")
    raw = _roundness_sections(surf, surf.points, free)
    methods = {"robust_minimum_zone": max(robust), "mean_section": float(np.mean(robust)), "sections": len(robust),
               "minimum_zone": fnum(max(raw) if raw else None), "coverage_deg": surf.fit.coverage,
               "free_centre": 1.0 if free else 0.0, **_common(surf.filter, surf.outliers)}
    return Measurement(max(robust), zone_uncertainty(surf.filter, instrument), len(surf.points), methods)


@guarded
def cylindricity(face: FacePoints, instrument: float = INSTRUMENT_U) -> Measurement:
    """Cylindricity (mm): minimum-zone coaxial cylinders of the robust surface (LS-range for reference)."""
    pts = as_points(face, 12, "cylindricity")
    surf = cylinder_surface(pts, face.params, face.name)
    fit = surf.fit
    ls_range = float(np.ptp(fit.radial(pts)))
    _, d_raw = cylinder_zone(surf.points, fit.axis, fit.center, "zone", fit.radius)
    _, d = cylinder_zone(surf.filtered_points, fit.axis, fit.center, "zone", fit.radius)
    robust = float(np.ptp(d))
    methods = {"least_squares": ls_range, "minimum_zone": float(np.ptp(d_raw)), "robust_minimum_zone": robust,
               "coverage_deg": fit.coverage, **_common(surf.filter, surf.outliers)}
    return Measurement(robust, zone_uncertainty(surf.filter, instrument), len(surf.points), methods)
