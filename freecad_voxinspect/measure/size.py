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

from freecad_voxinspect.measure.fitting import cylinder_surface
from freecad_voxinspect.measure.result import FacePoints, Measurement, as_points, fnum, guarded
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
