"""Size of a cylindrical face (ISO 14405-1): diameter or radius.

``value`` is the least-squares (GG) size: geometric LS cylinder, Levenberg–Marquardt from the nominal
axis/center/radius (``fitting.py``), its standard uncertainty from the parameter covariance (so a partial
arc is honestly less certain). ``methods`` also holds the maximum inscribed (GX, the mating size of a hole)
and minimum circumscribed (GN, of a pin) sizes: cylinders with a free axis started from the LS one,
found by sequential LP, on the robust filtered surface (the value that
matters for fit; noise would otherwise shrink GX / grow GN by ≈ 2σ√(2 ln N)) and on the raw inliers.
GX/GN need the face seen nearly all round (largest angular gap ≤ 120°); otherwise they are None —
an arc does not bound an inscribed circle.
"""

from __future__ import annotations

import numpy as np

from freecad_voxinspect.measure.fitting import _angles, cylinder_surface
from freecad_voxinspect.measure.result import Degenerate, FacePoints, Measurement, as_points, fnum, guarded
from freecad_voxinspect.measure.uncertainty import INSTRUMENT_U, expanded
from freecad_voxinspect.measure.zone import cylinder_zone

MAX_GAP_ENVELOPE = 120.0


def _envelopes(pts: np.ndarray, center: np.ndarray, axis: np.ndarray, radius: float) -> tuple:
    """(inscribed, circumscribed) cylinder radii of ``pts``, axis free, started from the LS axis."""
    _, d_in = cylinder_zone(pts, axis, center, "inner", radius)
    _, d_out = cylinder_zone(pts, axis, center, "outer", radius)
    return float(d_in.min()), float(d_out.max())


@guarded
def size(face: FacePoints, as_radius: bool = False, instrument: float = INSTRUMENT_U,
         method: str = "least_squares") -> Measurement:
    """Diameter (or radius) of a cylindrical face; ``method`` picks the value: least_squares, max_inscribed,
    min_circumscribed or envelope (inscribed for a hole, circumscribed for a pin)."""
    pts = as_points(face, 6, "a cylinder")
    surf = cylinder_surface(pts, face.params, face.name)
    fit = surf.fit
    f = 1.0 if as_radius else 2.0
    methods = {"least_squares": f * fit.radius, "max_inscribed": None, "min_circumscribed": None,
               "max_inscribed_raw": None, "min_circumscribed_raw": None, "coverage_deg": fnum(fit.coverage),
               "rms": fnum(fit.sigma), "length": fnum(fit.length), "outliers": surf.outliers}
    if fit.max_gap <= MAX_GAP_ENVELOPE and len(surf.points) >= 6:
        mic, mcc = _envelopes(surf.filtered_points, fit.center, fit.axis, fit.radius)
        mic_r, mcc_r = _envelopes(surf.points, fit.center, fit.axis, fit.radius)
        methods.update(max_inscribed=f * mic, min_circumscribed=f * mcc, max_inscribed_raw=f * mic_r,
                       min_circumscribed_raw=f * mcc_r)
    convex = bool(face.params.get("convex", False))
    key = {"envelope": "min_circumscribed" if convex else "max_inscribed"}.get(method, method)
    if key not in ("least_squares", "max_inscribed", "min_circumscribed"):
        raise ValueError(f"unknown size method '{method}'")
    value = methods[key]
    if value is None:
        return Measurement(None, None, len(surf.points), methods,
                           f"{face.name}: seen over {fit.coverage:.0f}° only, {key.replace('_', ' ')} size undefined")
    u = f * fit.radius_u
    return Measurement(float(value), expanded(u, instrument), len(surf.points), methods)


def diameter(face: FacePoints, instrument: float = INSTRUMENT_U, method: str = "least_squares") -> Measurement:
    """Diameter (mm) of a cylindrical face."""
    return size(face, False, instrument, method)


def radius(face: FacePoints, instrument: float = INSTRUMENT_U, method: str = "least_squares") -> Measurement:
    """Radius (mm) of a cylindrical face."""
    return size(face, True, instrument, method)


# ------------------------------------------------------------------------------------------------ torus
MIN_TUBE_ARC = 20.0
"""A torus radius needs the points to span at least this arc (degrees) of the tube's cross-section circle: a
narrower strip does not determine the tube radius (a fillet's radius is its tube radius)."""


def _tube_angles(params: dict, pts: np.ndarray) -> np.ndarray:
    """Tube angle φ (degrees) of points about a torus (centre, axis, major_radius)."""
    from freecad_voxinspect.primitives.revolution import meridian

    h, rho = meridian(pts, np.asarray(params["centre"], float), np.asarray(params["axis"], float))
    return np.degrees(np.arctan2(h, rho - float(params["major_radius"])))


@guarded
def torus_radius(face: FacePoints, as_diameter: bool = False, instrument: float = INSTRUMENT_U) -> Measurement:
    """Radius (or diameter) of a toroidal face — a fillet or a round edge of a revolved part, dimensioned R on the
    drawing: the minor (tube) radius of the geometric LS torus (``primitives/torus.py``, started from the nominal
    centre/axis/radii), as ISO 14405-1's LS (GG) size applied to the tube's cross-section circle. A robust loop
    drops isolated points beyond 4·1.4826·MAD. Standard uncertainty of r from the covariance of the solve's
    parameters at the minimum (centre 3, axis tilt 2, R, r). Not measured when the points span less than
    MIN_TUBE_ARC of the tube circle (the radius is then undetermined)."""
    from freecad_voxinspect.common.arrays import orthonormal_frame
    from freecad_voxinspect.measure.primitive_fits import _cov, _forward_jacobian
    from freecad_voxinspect.primitives import torus as torus_kernel
    from freecad_voxinspect.primitives.revolution import meridian, tilted

    if face.kind != "torus":
        raise Degenerate(f"a torus radius needs a toroidal face ({face.name} is a {face.kind})")
    pts = as_points(face, 12, "a torus")
    p = face.params
    guess = {"centre": np.asarray(p.get("center", p.get("centre")), float), "axis": np.asarray(p["axis"], float),
             "major_radius": float(p["major_radius"]), "minor_radius": float(p["minor_radius"])}
    outliers = 0
    for _ in range(3):
        kf = torus_kernel.fit(pts, guess=guess, max_points=max(len(pts), 1))
        if not kf.ok:
            raise Degenerate(f"{face.name}: the torus fit failed ({kf.reason})")
        res = kf.residuals(pts)
        mad = float(np.median(np.abs(res - np.median(res)))) * 1.4826
        keep = np.abs(res) <= max(4 * mad, 1e-9)
        if keep.all() or keep.sum() < 12:
            break
        outliers += int((~keep).sum())
        pts, guess = pts[keep], kf.params
    prm = kf.params
    phi = np.radians(_tube_angles(prm, pts))
    arc = _angles(np.column_stack([np.cos(phi), np.sin(phi)]))[0]
    if arc < MIN_TUBE_ARC:
        raise Degenerate(f"{face.name}: the points span {arc:.1f}° of the tube's section only (at least "
                         f"{MIN_TUBE_ARC:.0f}° needed): the torus radius is undetermined")
    c0, u0 = np.asarray(prm["centre"], float), np.asarray(prm["axis"], float)
    e1, e2 = orthonormal_frame(u0)

    def geometry(x):
        u = tilted(u0, x[0], x[1], (e1, e2))
        h, rho = meridian(pts, c0 + x[2] * e1 + x[3] * e2 + x[4] * u0, u)
        return np.hypot(rho - x[5], h) - x[6]

    x_min = np.array([0.0, 0.0, 0.0, 0.0, 0.0, float(prm["major_radius"]), float(prm["minor_radius"])])
    sigma, cov = _cov(geometry(x_min), _forward_jacobian(geometry, x_min), len(pts), 7)
    r_u = float(np.sqrt(max(cov[6, 6], 0.0)))
    if not np.isfinite(r_u) or r_u > 0.25 * float(prm["minor_radius"]):
        raise Degenerate(f"{face.name}: the points do not determine the torus radius (u = {r_u:.3g} mm)")
    f = 2.0 if as_diameter else 1.0
    value = f * float(prm["minor_radius"])
    methods = {"least_squares": value, "minor_radius": float(prm["minor_radius"]),
               "major_radius": float(prm["major_radius"]), "tube_arc_deg": arc, "rms": fnum(sigma),
               "outliers": outliers, "center": [float(v) for v in c0], "axis": [float(v) for v in u0]}
    return Measurement(value, expanded(f * r_u, instrument), len(pts), methods)
