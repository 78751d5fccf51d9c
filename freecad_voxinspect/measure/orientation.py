"""Orientation tolerances (ISO 1101) and the angle between two faces.

Zone orientation comes from the CAD: the nominal angle θ between the feature's direction (plane normal
or cylinder axis) and the datum's (plane normal or axis) — 0 for parallelism of two planes, 90° for
perpendicularity, the drawn angle for angularity — so one routine serves all three.

* Planar feature: the zone is two parallel planes whose normal m makes the angle θ with the measured
  datum direction d; with a single datum the azimuth of m about d is free and chosen to minimise the
  width (sequential LP), with a planar secondary datum it is fixed by the DRF. The width is the Chebyshev
  width of the robust filtered points along m (``filtering.py``: raw noise would add ≈ 2σ√(2 ln N)).
* Cylinder axis: the derived axis is taken as the LS axis within the feature length (segment of
  length L); the zone is a cylinder (Ø) whose axis makes θ with d: value = L·|sin(ψ − θ)|, ψ the measured
  axis-to-d angle (for θ = 90° relative to a plane this is the two-plane zone |d·L|).
* Datum: the LS plane (or axis) of the datum's robust points (the "Gaussian" datum; ISO 5459's default
  is the Chebyshev tangent plane — for orientation the difference is below the filter's noise here).

``angle``: the angle (degrees) between two faces' LS directions — two planes, two axes or a plane and
an axis. Between planes: the angle α between the outward normals or its supplement 180° − α (the angle
between the faces on the material side), whichever the nominal geometry makes nearest the nominal value
(ties, i.e. 90°, take the supplement) — the branch never depends on the measured value.
"""

from __future__ import annotations

import math

import numpy as np

from freecad_voxinspect.measure.fitting import cylinder_surface, frame, plane_surface, unit
from freecad_voxinspect.measure.position import datum_frame
from freecad_voxinspect.measure.result import Degenerate, FacePoints, Measurement, as_points, guarded
from freecad_voxinspect.measure.uncertainty import INSTRUMENT_U, angle_instrument, expanded, zone_u
from freecad_voxinspect.measure.zone import sequential_zone


def _nominal_direction(face: FacePoints) -> np.ndarray:
    if face.kind == "plane":
        return unit(face.params["normal"])
    if face.kind == "cylinder":
        return unit(face.params["axis"])
    raise Degenerate(f"{face.name} is a {face.kind}: orientation needs a plane or a cylinder")


class _Direction:
    """A face's measured direction (plane normal / axis) with its tilt uncertainty and lever arm."""

    def __init__(self, face: FacePoints):
        self.face = face
        if face.kind == "plane":
            self.surface = plane_surface(as_points(face, 3, "a plane"), face.params.get("normal"), face.name)
            fit = self.surface.fit
            self.vector, self.lever, self.n = fit.normal, fit.extent, fit.n
        elif face.kind == "cylinder":
            self.surface = cylinder_surface(as_points(face, 6, "a cylinder"), face.params, face.name)
            fit = self.surface.fit
            self.vector, self.lever, self.n = fit.axis, max(fit.length, 1e-6), fit.n
        else:
            raise Degenerate(f"{face.name} is a {face.kind}: orientation needs a plane or a cylinder")

    def tilt_u(self, g: np.ndarray | None = None) -> float:
        """Standard uncertainty (rad) of the direction's tilt along ``g`` (⟂ direction), or the worst one."""
        fit = self.surface.fit
        if self.face.kind == "plane":
            t = fit.tilt_u
            if g is None:
                return float(t.max())
            return float(math.hypot(np.dot(g, fit.e1) * t[0], np.dot(g, fit.e2) * t[1]))
        if g is None:
            return float(math.sqrt(max(fit.cov[0, 0], fit.cov[1, 1], 0.0)))
        return fit.tilt_u_along(g)


def _fold(angle: float) -> float:
    """An angle between undirected lines, folded into [0, π/2]."""
    angle = abs(angle) % math.pi
    return min(angle, math.pi - angle)


def _angle(a: np.ndarray, b: np.ndarray) -> float:
    return math.acos(max(-1.0, min(1.0, float(np.dot(unit(a), unit(b))))))


def _free_azimuth_zone(q: np.ndarray, d: np.ndarray, theta: float, start: np.ndarray) -> np.ndarray:
    """Zone normal m at angle θ to d minimising the width of points q along m."""
    e1, e2 = frame(d)
    p = start - d * np.dot(start, d)
    phi0 = math.atan2(float(np.dot(p, e2)), float(np.dot(p, e1))) if np.linalg.norm(p) > 1e-12 else 0.0
    st, ct = math.sin(theta), math.cos(theta)

    def m_of(phi):
        return ct * d + st * (math.cos(phi) * e1 + math.sin(phi) * e2)

    def rj(state):
        phi = state[0]
        dm = st * (-math.sin(phi) * e1 + math.cos(phi) * e2)
        return q @ m_of(phi), (q @ dm)[:, None]

    state, _ = sequential_zone(rj, lambda s, dl: s + dl, np.array([phi0]), "zone", step=0.05)
    return m_of(state[0])


@guarded
def orientation(kind: str, feature: FacePoints, datums: list, instrument: float = INSTRUMENT_U) -> Measurement:
    """Parallelism / perpendicularity / angularity zone (mm) of a planar face or cylinder axis relative to
    the first datum (a planar secondary datum fixes the zone's azimuth)."""
    if not datums:
        raise Degenerate(f"{kind} of {feature.name} needs a datum")
    primary = datums[0]
    f0, d0 = _nominal_direction(feature), _nominal_direction(primary)
    theta = _fold(_angle(f0, d0))
    feat = _Direction(feature)
    dat = _Direction(primary)
    d = dat.vector
    fixed = None
    if theta > 1e-9 and len(datums) > 1 and all(x.kind == "plane" for x in datums[:2]):
        drf_n, drf_m = datum_frame(datums[:2], measured=False), datum_frame(datums[:2], measured=True)
        fixed = unit(drf_m.rotation.T @ drf_n.direction(f0))
    methods = {"nominal_angle_deg": math.degrees(theta),
               "angle_deg": math.degrees(_fold(_angle(feat.vector, d)))}
    if feature.kind == "plane":
        surf = feat.surface
        q = surf.filtered_points - surf.filtered_points.mean(axis=0)
        if fixed is not None:
            m = fixed
        elif theta <= 1e-9:
            m = d
        else:
            m = _free_azimuth_zone(q, d, theta, feat.vector if np.dot(feat.vector, d) >= 0 else -feat.vector)
        value = float(np.ptp(q @ m))
        raw = surf.points - surf.points.mean(axis=0)
        methods.update(robust_minimum_zone=value, minimum_zone=float(np.ptp(raw @ m)),
                       noise_sigma=surf.filter.sigma, outliers=surf.outliers)
        u = math.hypot(zone_u(surf.filter.local_sigma, surf.filter.cells), dat.tilt_u() * feat.lever)
        return Measurement(value, expanded(u, instrument), len(surf.points), methods)
    fit = feat.surface.fit
    seg = fit.axis * fit.length
    if fixed is not None:
        value = float(np.linalg.norm(seg - fixed * np.dot(seg, fixed)))
    else:
        psi = _fold(_angle(fit.axis, d))
        value = float(fit.length * abs(math.sin(psi - theta)))
    methods.update(least_squares=value, length=fit.length)
    u = fit.length * math.hypot(fit.tilt_u, dat.tilt_u())
    return Measurement(value, expanded(u, instrument), fit.n, methods)


@guarded
def angle(face_a: FacePoints, face_b: FacePoints, nominal: float | None = None,
          instrument: float = INSTRUMENT_U) -> Measurement:
    """Angle (degrees) between two faces (planes and/or cylinder axes), on the branch nearest ``nominal``."""
    a, b = _Direction(face_a), _Direction(face_b)
    mixed = (face_a.kind == "plane") != (face_b.kind == "plane")
    between = math.degrees(_angle(a.vector, b.vector))
    nominal_between = math.degrees(_angle(_nominal_direction(face_a), _nominal_direction(face_b)))
    if mixed:  # plane–axis: the angle to the plane is 90° minus the angle to its normal, in [0°, 90°]
        value = abs(90.0 - between)
    else:
        # branch chosen on the nominal geometry (not on the measured value), so that a measured 89.95° and
        # 90.05° stay distinct: the angle between the normals or its supplement (the angle between the faces
        # on the material side for outward normals); a tie (90° nominal) takes the supplement
        target = nominal_between if nominal is None else float(nominal)
        d_normals, d_supp = abs(target - nominal_between), abs(target - (180.0 - nominal_between))
        value = between if d_normals < d_supp - 1e-6 else 180.0 - between
    # tilt of each direction in the plane of the two directions
    ga = b.vector - a.vector * np.dot(b.vector, a.vector)
    gb = a.vector - b.vector * np.dot(a.vector, b.vector)
    ua = a.tilt_u(unit(ga)) if np.linalg.norm(ga) > 1e-9 else a.tilt_u()
    ub = b.tilt_u(unit(gb)) if np.linalg.norm(gb) > 1e-9 else b.tilt_u()
    u_fit = math.degrees(math.hypot(ua, ub))
    inst = math.degrees(angle_instrument(instrument, min(a.lever, b.lever)))
    methods = {"least_squares": value, "between_directions_deg": math.degrees(_angle(a.vector, b.vector))}
    return Measurement(float(value), expanded(u_fit, inst), a.n + b.n, methods)
