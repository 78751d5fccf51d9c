"""Profile of a line (ISO 1101:2017 §18.7–18.8; ASME Y14.5-2018 §11.3.1.2) of one face.

Definition: in each section of the face by a plane parallel to the intersection plane, the extracted profile line
shall lie between two lines enveloping circles of diameter ``t`` whose centres lie on the theoretically exact
line — the nominal face's section — located by the datums (equal-bilateral zone). The value reported is the
smallest such zone: ``2·max |in-section deviation|`` over all sections.

Sections: planes with unit normal ``section_normal`` (the intersection plane's normal, CAD coordinates) every
``spacing`` mm (default 1 mm, at most ``MAX_SECTIONS``) across the face, each a slab one filter width thick; by
default the normal is the face's principal direction — a cylinder's, cone's or torus' axis (the sections are
circles), a plane's longest in-plane axis (the sections are straight lines across it), a sphere's mean direction
of the points (circles of latitude).

Deviation: the robust (noise-filtered) points' signed distance ``d`` to the nominal surface, from the face's
analytic parameters (plane, cylinder, cone, sphere, torus; a face without parameters is not measured), converted
to the distance within the section plane, ``d / √(1 − (n·s)²)`` (n the nominal surface normal, s the section
normal; points where the surface runs nearly parallel to the section, |n·s| > 0.9, lie on no section line and
are left out). With datums the nominal is located in the datum reference frame (``position.datum_frame``);
without, in the CAD frame of the best-fit alignment — the same convention as the surface profile. ``methods``
also gives ``section_range`` (the worst section's max − min: the width if the zone could float along the normal).

>>> import numpy as np
>>> from freecad_voxinspect.measure import FacePoints
>>> rng = np.random.default_rng(0)
>>> u, v = rng.uniform(-10, 10, 6000), rng.uniform(-3, 3, 6000)
>>> z = 0.010 * np.exp(-(u - 2.0) ** 2 / 2) + rng.normal(0, 0.004, 6000)  # a 10 µm ridge at u = 2, σ 4 µm
>>> face = FacePoints("F", "plane", {"normal": np.array([0, 0, 1.]), "point": np.zeros(3)},
...                   np.column_stack([u, v, z]))
>>> m = line_profile(face, [])
>>> abs(m.value - 0.020) < 0.004, m.methods["sections"]
(True, 21)
"""

from __future__ import annotations

import math

import numpy as np

from freecad_voxinspect.measure.filtering import filter_residuals
from freecad_voxinspect.measure.fitting import cylinder_surface, frame, plane_surface, unit
from freecad_voxinspect.measure.position import DatumFrame, datum_frame
from freecad_voxinspect.measure.primitive_fits import cone_surface, sphere_surface
from freecad_voxinspect.measure.result import Degenerate, FacePoints, Measurement, as_points, fnum, guarded
from freecad_voxinspect.measure.uncertainty import INSTRUMENT_U, expanded, mean_u, zone_u

MAX_SECTIONS = 200
MIN_SECTION_POINTS = 10
TANGENT_COS = 0.9
KINDS = ("plane", "cylinder", "cone", "sphere", "torus")


def _local_nominal(face: FacePoints, drf: DatumFrame) -> dict:
    """The face's nominal parameters expressed in the (nominal) datum frame."""
    p = {}
    for key in ("normal", "axis"):
        if key in face.params:
            p[key] = unit(drf.direction(face.params[key]))
    for key in ("point", "center", "apex"):
        if key in face.params:
            p[key] = drf.to_local(np.asarray(face.params[key], float))[0]
    for key in ("radius", "half_angle", "major_radius", "minor_radius"):
        if key in face.params:
            p[key] = float(face.params[key])
    return p


def deviation(kind: str, p: dict, q: np.ndarray) -> tuple:
    """(signed distance of points ``q`` to the nominal surface ``p`` (outward positive), unit surface normals)."""
    if kind == "plane":
        n = p["normal"]
        return (q - p["point"]) @ n, np.broadcast_to(n, q.shape)
    if kind in ("cylinder", "cone", "torus"):
        a = p["axis"]
        base = p["apex"] if kind == "cone" else p["center"]
        r = q - base
        z = r @ a
        radv = r - np.outer(z, a)
        rho = np.maximum(np.linalg.norm(radv, axis=1), 1e-15)
        e = radv / rho[:, None]
        if kind == "cylinder":
            return rho - p["radius"], e
        if kind == "cone":
            al = p["half_angle"]
            return (rho - z * math.tan(al)) * math.cos(al), e * math.cos(al) - np.outer(np.ones(len(z)), a) * \
                math.sin(al)
        dr, dz = rho - p["major_radius"], z
        tube = np.maximum(np.hypot(dr, dz), 1e-15)
        return tube - p["minor_radius"], (e * dr[:, None] + np.outer(dz, a)) / tube[:, None]
    if kind == "sphere":
        r = q - p["center"]
        rho = np.maximum(np.linalg.norm(r, axis=1), 1e-15)
        return rho - p["radius"], r / rho[:, None]
    raise Degenerate(f"line profile of a {kind} face: its nominal surface is not known analytically")


def _robust(face: FacePoints) -> tuple:
    """(inlier points, filtered points, filter, fit standard uncertainty, lever arm) of the face."""
    if face.kind == "plane":
        s = plane_surface(as_points(face, 12, "a line profile"), face.params.get("normal"), face.name)
        return s.points, s.filtered_points, s.filter, mean_u(s.fit.sigma, s.fit.n), s.fit.extent
    if face.kind == "cylinder":
        s = cylinder_surface(as_points(face, 12, "a line profile"), face.params, face.name)
        return s.points, s.filtered_points, s.filter, s.fit.lateral_u, s.fit.length
    if face.kind == "cone":
        s = cone_surface(as_points(face, 20, "a line profile"), face.params, face.name)
        return s.points, s.filtered_points, s.filter, s.fit.lateral_u, s.fit.length
    if face.kind == "sphere":
        s = sphere_surface(as_points(face, 12, "a line profile"), face.params, face.name)
        return s.points, s.filtered_points, s.filter, s.fit.center_u, 2 * s.fit.radius
    if face.kind == "torus":  # no LS torus: filter the deviations from the nominal over (azimuth, tube) arcs
        pts = as_points(face, 12, "a line profile")
        p = {k: face.params[k] for k in ("axis", "center", "major_radius", "minor_radius")}
        p["axis"] = unit(p["axis"])
        d, n = deviation("torus", p, pts)
        r = pts - p["center"]
        z = r @ p["axis"]
        e1, e2 = frame(p["axis"])
        phi = np.arctan2(r @ e2, r @ e1)
        psi = np.arctan2(z, np.linalg.norm(r - np.outer(z, p["axis"]), axis=1) - p["major_radius"])
        filt = filter_residuals(np.column_stack([phi * p["major_radius"], psi * p["minor_radius"]]), d, (None, None), 3)
        keep = filt.inliers
        fp = pts + n * (filt.filtered - d)[:, None]
        return pts[keep], fp[keep], filt, mean_u(filt.sigma, int(keep.sum())), 2 * p["major_radius"]
    raise Degenerate(f"line profile of a {face.kind} face ({face.name}): its nominal surface is not known "
                     f"analytically (supported: {', '.join(KINDS)})")


def _default_section_normal(face: FacePoints, inliers: np.ndarray) -> np.ndarray:
    """The face's principal direction (CAD coordinates)."""
    if face.kind in ("cylinder", "cone", "torus"):
        return unit(face.params["axis"])
    if face.kind == "sphere":
        m = (inliers - np.asarray(face.params["center"], float)).mean(axis=0)
        return unit(m) if np.linalg.norm(m) > 1e-9 else np.array([0, 0, 1.0])
    return plane_surface(inliers, face.params.get("normal"), face.name).fit.e1


def _frames(datums: list) -> tuple:
    """(measured datum frame, nominal datum frame, the 3 offset standard uncertainties); without datums the CAD
    frame twice and zero offsets."""
    if datums:
        drf_m, drf_n = datum_frame(datums, measured=True), datum_frame(datums, measured=False)
        offs = list(drf_m.offset_u) + [0.0] * (3 - len(drf_m.offset_u))
    else:
        drf_m = drf_n = DatumFrame(np.eye(3), np.zeros(3), ())
        offs = [0.0, 0.0, 0.0]
    return drf_m, drf_n, offs


def _zone_std_u(filt, cells: float, fit_u: float, offs: list, lever: float, drf_m: DatumFrame) -> float:
    """Standard uncertainty of a zone width: the filter's zone term over ``cells`` cells, the fit, the datum
    offsets and the datum tilt over the lever arm."""
    return math.sqrt(zone_u(filt.local_sigma, cells) ** 2 / 2 + fit_u ** 2 + sum(o * o for o in offs) / 3
                     + (lever * drf_m.tilt_u) ** 2)


@guarded
def line_profile(feature: FacePoints, datums: list, instrument: float = INSTRUMENT_U,
                 section_normal=None, spacing: float = 1.0) -> Measurement:
    """Profile of a line (mm, zone width, equal-bilateral) of one face, relative to the datums (or the CAD frame).

    Parameters
    ----------
    feature : FacePoints
        The toleranced face; its ``params`` give the nominal surface.
    datums : list of FacePoints
        The datum reference frame in precedence order (empty: the CAD frame).
    instrument : float
        The scanner's expanded uncertainty (mm).
    section_normal : array_like, optional
        Normal of the intersection plane (CAD coordinates); default the face's principal direction.
    spacing : float
        Distance between sections (mm).

    Returns
    -------
    Measurement
        ``value`` = 2·max |in-section deviation|; ``methods``: sections, spacing, worst section position,
        mean/max deviation, section_range.
    """
    drf_m, drf_n, offs = _frames(datums)
    inliers, filtered, filt, fit_u, lever = _robust(feature)
    s_cad = unit(section_normal) if section_normal is not None else _default_section_normal(feature, inliers)
    s = unit(drf_n.direction(s_cad))
    p = _local_nominal(feature, drf_n)
    q = drf_m.to_local(filtered)
    d, n = deviation(feature.kind, p, q)
    ns = np.abs(n @ s)
    ok = ns <= TANGENT_COS
    if not ok.any():
        raise Degenerate(f"line profile of {feature.name}: the sections (normal {np.round(s_cad, 4).tolist()}) are "
                         "parallel to the face: no section line")
    dev = d[ok] / np.sqrt(1.0 - ns[ok] ** 2)
    t = q[ok] @ s
    span = float(np.ptp(t))
    step = max(float(spacing), span / MAX_SECTIONS, 1e-6)
    half = max(filt.bandwidth, 0.01 * step, 1e-6) / 2
    count = max(1, int(math.floor(span / step)) + 1)
    centres = t.min() + (span - (count - 1) * step) / 2 + step * np.arange(count)
    worst, worst_t, ranges, used = 0.0, None, [], 0
    for c in centres:
        sel = np.abs(t - c) <= half
        if sel.sum() < MIN_SECTION_POINTS:
            continue
        dv = dev[sel]
        used += int(sel.sum())
        ranges.append(float(np.ptp(dv)))
        k = int(np.argmax(np.abs(dv)))
        if abs(dv[k]) >= abs(worst):
            worst, worst_t = float(dv[k]), float(c)
    if not ranges:
        raise Degenerate(f"line profile of {feature.name}: no section with at least {MIN_SECTION_POINTS} points "
                         f"(sections every {step:.3g} mm, {half * 2:.3g} mm thick)")
    value = 2 * abs(worst)
    cells = max(filt.cells * used / max(len(filtered), 1), 2.0)
    u = _zone_std_u(filt, cells, fit_u, offs, lever, drf_m)
    methods = {"robust_minimum_zone": value, "sections": len(ranges), "section_spacing": step,
               "section_normal": [float(x) for x in s_cad], "worst_section": fnum(worst_t),
               "max_deviation": worst, "mean_deviation": float(np.mean(dev)), "section_range": max(ranges),
               "filter_width": fnum(filt.bandwidth)}
    return Measurement(value, expanded(2 * u, instrument), len(inliers), methods)


@guarded
def analytic_surface_profile(feature: FacePoints, datums: list, instrument: float = INSTRUMENT_U) -> Measurement:
    """Profile of a surface (ISO 1101 §18.9–18.10, equal-bilateral) of a cone, sphere or torus face: 2·max |normal
    deviation| of the robust points from the nominal surface, located by the datums (or the CAD frame) — the same
    definition ``position.profile`` applies to planes and cylinders, on the analytic surfaces of :func:`deviation`."""
    if feature.kind not in ("cone", "sphere", "torus"):
        raise Degenerate(f"surface profile of a {feature.kind} face ({feature.name}): not an analytic cone, sphere "
                         "or torus")
    drf_m, drf_n, offs = _frames(datums)
    inliers, filtered, filt, fit_u, lever = _robust(feature)
    d, _ = deviation(feature.kind, _local_nominal(feature, drf_n), drf_m.to_local(filtered))
    value = 2 * float(np.abs(d).max())
    u = _zone_std_u(filt, filt.cells, fit_u, offs, lever, drf_m)
    methods = {"robust_minimum_zone": value, "mean_deviation": float(np.mean(d)),
               "max_deviation": float(d[np.argmax(np.abs(d))]), "range": float(np.ptp(d))}
    return Measurement(value, expanded(2 * u, instrument), len(inliers), methods)
