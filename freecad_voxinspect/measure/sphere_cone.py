"""Spherical size (ISO 14405-1 applied to a sphere: SØ / SR) and cone angle (ISO 1119) of one face.

Spherical diameter / radius: ``value`` is the least-squares (GG) size of the geometric LS sphere
(``primitive_fits.py``), its standard uncertainty from the parameter covariance (a small cap is honestly less
certain). ``methods`` also holds the maximum inscribed (GX, the mating size of a spherical socket) and minimum
circumscribed (GN, of a ball) spheres — centre free, sequential LP on the robust filtered surface and on the raw
inliers — when the points cover at least a hemisphere around their mean direction (a smaller cap does not bound
an envelope sphere: the circumscribed sphere of a cap is smaller than the ball); otherwise None.

Cone angle (ISO 1119: the included angle between two generatrices in an axial section): ``value`` = 2·α of the LS
cone, in degrees; when the plan's nominal is nearer the half angle α (a drawing dimensioning the angle to the axis),
α. U = k·√(u² + (i/k)²) with u = 2·u_α (u_α for the half angle) and i = √2·instrument / L (instrument / L),
L the generatrix length covered by the points: the included angle spans two generatrices.

>>> import numpy as np
>>> from freecad_voxinspect.measure import FacePoints
>>> rng = np.random.default_rng(1)
>>> z, th = rng.uniform(2, 6, 3000), rng.uniform(0, 2 * np.pi, 3000)
>>> r = z * np.tan(np.radians(30))                     # a 60° cone, apex at the origin, axis +z
>>> pts = np.column_stack([r * np.cos(th), r * np.sin(th), z])
>>> face = FacePoints("F", "cone", {"axis": np.array([0, 0, 1.]), "apex": np.zeros(3), "half_angle": 0.52}, pts)
>>> round(cone_angle(face, 60.0).value, 6)
60.0
"""

from __future__ import annotations

import math

import numpy as np

from freecad_voxinspect.measure.primitive_fits import cone_surface, sphere_surface
from freecad_voxinspect.measure.result import Degenerate, FacePoints, Measurement, as_points, fnum, guarded
from freecad_voxinspect.measure.uncertainty import INSTRUMENT_U, angle_instrument, expanded
from freecad_voxinspect.measure.zone import sequential_zone

MIN_CAP_ENVELOPE = 89.0
"""Envelope spheres need the points to cover (about) a hemisphere: cap half angle ≥ this (degrees)."""


def sphere_envelope(pts: np.ndarray, center: np.ndarray, radius: float, mode: str) -> float:
    """Radius of the maximum inscribed (``mode="inner"``) or minimum circumscribed (``"outer"``) sphere, centre
    free, started from ``center``."""

    def rj(c):
        q = pts - c
        d = np.linalg.norm(q, axis=1)
        return d, -q / np.maximum(d, 1e-15)[:, None]

    _, d = sequential_zone(rj, lambda c, dl: c + dl, np.asarray(center, float), mode, step=0.05 * radius)
    return float(d.min() if mode == "inner" else d.max())


@guarded
def sphere_size(face: FacePoints, as_radius: bool = False, instrument: float = INSTRUMENT_U) -> Measurement:
    """Spherical diameter (or radius) of a spherical face: least squares, with GX/GN in ``methods``."""
    if face.kind != "sphere":
        raise Degenerate(f"a spherical size needs a spherical face ({face.name} is a {face.kind})")
    surf = sphere_surface(as_points(face, 12, "a sphere"), face.params, face.name)
    fit = surf.fit
    f = 1.0 if as_radius else 2.0
    methods = {"least_squares": f * fit.radius, "max_inscribed": None, "min_circumscribed": None,
               "max_inscribed_raw": None, "min_circumscribed_raw": None, "cap_half_angle_deg": fnum(fit.cap_deg),
               "rms": fnum(fit.sigma), "center_u": fnum(fit.center_u), "outliers": surf.outliers}
    if fit.cap_deg >= MIN_CAP_ENVELOPE:
        for key, pts in (("", surf.filtered_points), ("_raw", surf.points)):
            methods["max_inscribed" + key] = f * sphere_envelope(pts, fit.center, fit.radius, "inner")
            methods["min_circumscribed" + key] = f * sphere_envelope(pts, fit.center, fit.radius, "outer")
    return Measurement(f * fit.radius, expanded(f * fit.radius_u, instrument), len(surf.points), methods)


@guarded
def cone_angle(face: FacePoints, nominal: float | None = None, instrument: float = INSTRUMENT_U) -> Measurement:
    """Included angle (degrees) of a conical face from its LS cone (the half angle if ``nominal`` is nearer it)."""
    if face.kind != "cone":
        raise Degenerate(f"a cone angle needs a conical face ({face.name} is a {face.kind})")
    surf = cone_surface(as_points(face, 20, "a cone"), face.params, face.name)
    fit = surf.fit
    included = 2 * math.degrees(fit.half_angle)
    half = nominal is not None and abs(float(nominal) - included / 2) < abs(float(nominal) - included)
    f = 1.0 if half else 2.0
    value = f * math.degrees(fit.half_angle)
    u_fit = f * math.degrees(fit.half_angle_u)
    inst = (1.0 if half else math.sqrt(2.0)) * math.degrees(angle_instrument(instrument, fit.length))
    methods = {"least_squares": value, "included_angle_deg": included, "half_angle_deg": included / 2,
               "apex": [float(x) for x in fit.apex], "axis": [float(x) for x in fit.axis],
               "generatrix_length": fit.length, "rms": fnum(fit.sigma), "outliers": surf.outliers,
               "reported": "half_angle" if half else "included_angle"}
    return Measurement(value, expanded(u_fit, inst), len(surf.points), methods)


STATION_SLACK = 0.5
"""How far (mm, or 10 % of the points' axial span if more) beyond the points' axial extent a cone's gauge station may
lie: the matching leaves a margin along the face's edges, and a countersink is dimensioned at its edge."""


@guarded
def cone_diameter(face: FacePoints, nominal: float | None, as_radius: bool = False,
                  instrument: float = INSTRUMENT_U) -> Measurement:
    """Diameter (or radius) of a conical face as a drawing dimensions it (ASME Y14.5-2018 §5.9 / ISO 3040: a basic
    diameter of a taper at a gauge plane; a countersink's diameter at its edge): the diameter of the LS cone in the
    gauge plane — the plane ⊥ the measured axis through the point of the nominal axis where the nominal cone has
    the dimension's nominal diameter (its station z_g = (D/2)/tan α from the nominal apex). On the perfect part
    this reproduces the nominal exactly wherever the drawing puts the gauge plane (FTC-06's reference Ø1.000 of
    the tapers G and H sits mid-face); on a real part a cone too deep or too wide shows at that fixed station, as
    with a ring gauge. Not measured without a nominal, or when the station is off the face (the nominal is not a
    diameter of this cone: not the feature the callout means). U from the cone's covariance (radius, half angle
    at the station)."""
    if face.kind != "cone":
        raise Degenerate(f"a cone diameter needs a conical face ({face.name} is a {face.kind})")
    if nominal is None or not math.isfinite(float(nominal)) or float(nominal) <= 0:
        raise Degenerate(f"{face.name}: a cone's diameter needs the nominal to place its gauge plane")
    f = 1.0 if as_radius else 2.0
    r_nom = float(nominal) / f
    pts = as_points(face, 20, "a cone")
    axis0 = np.asarray(face.params["axis"], float)
    axis0 = axis0 / np.linalg.norm(axis0)
    apex0 = np.asarray(face.params["apex"], float)
    alpha0 = float(face.params["half_angle"])
    z_g = r_nom / math.tan(alpha0)
    zp = (pts - apex0) @ axis0
    slack = max(STATION_SLACK, 0.1 * float(np.ptp(zp)))
    if not zp.min() - slack <= z_g <= zp.max() + slack:
        lo, hi = f * zp.min() * math.tan(alpha0), f * zp.max() * math.tan(alpha0)
        raise Degenerate(f"{face.name}: the nominal {nominal:.6g} mm is not a {'radius' if as_radius else 'diameter'}"
                         f" of this cone (its points span {lo:.4g}–{hi:.4g} mm): not the feature the callout means")
    surf = cone_surface(pts, face.params, face.name)
    fit = surf.fit
    gauge = apex0 + axis0 * z_g
    s = float((gauge - fit.center) @ fit.axis)
    tan_a = math.tan(fit.half_angle)
    r_s = fit.radius + s * tan_a
    if r_s <= 0:
        raise Degenerate(f"{face.name}: the gauge plane lies beyond the measured cone's apex")
    z = (surf.points - fit.center) @ fit.axis
    methods = {"least_squares": f * r_s, "gauge_station": float(z_g), "gauge_point": [float(v) for v in gauge],
               "at_small_end": f * float(fit.radius + z.min() * tan_a),
               "at_large_end": f * float(fit.radius + z.max() * tan_a),
               "half_angle_deg": math.degrees(fit.half_angle), "rms": fnum(fit.sigma), "outliers": surf.outliers}
    return Measurement(f * r_s, expanded(f * math.sqrt(fit.radius_var(s)), instrument), len(surf.points), methods)


@guarded
def sphere_position(face: FacePoints, datums: list, instrument: float = INSTRUMENT_U) -> Measurement:
    """Position (mm, diameter of the spherical zone SØt, ISO 1101 §18.13 / ASME Y14.5-2018 §10.6) of a sphere's
    centre: 2·|measured LS centre − true position| in the datum reference frame."""
    from freecad_voxinspect.measure.position import datum_frame

    if face.kind != "sphere":
        raise Degenerate(f"a sphere position needs a spherical face ({face.name} is a {face.kind})")
    if not datums:
        raise Degenerate(f"position of {face.name} needs datums")
    drf_m, drf_n = datum_frame(datums, measured=True), datum_frame(datums, measured=False)
    surf = sphere_surface(as_points(face, 12, "a sphere"), face.params, face.name)
    c_m = drf_m.to_local(surf.fit.center)[0]
    c_n = drf_n.to_local(np.asarray(face.params["center"], float))[0]
    dev = c_m - c_n
    value = 2 * float(np.linalg.norm(dev))
    offs = list(drf_m.offset_u) + [0.0] * (3 - len(drf_m.offset_u))
    height = float(np.max(np.abs(c_m)))
    u_r = math.sqrt(surf.fit.center_u ** 2 + sum(o * o for o in offs) / 3 + (height * drf_m.tilt_u) ** 2)
    methods = {"least_squares": value, "deviation": {"a": float(dev[0]), "b": float(dev[1]), "c": float(dev[2])},
               "radius": surf.fit.radius, "cap_half_angle_deg": fnum(surf.fit.cap_deg)}
    return Measurement(value, expanded(2 * u_r, instrument), len(surf.points), methods)
