"""Location tolerances relative to a datum reference frame (ISO 5459 / ISO 1101): position of a cylinder
axis (or of a plane) and surface profile relative to planar datums A|B|C, and coaxiality/concentricity
and runout relative to a datum axis.

Datum reference frame (DRF): A primary — its LS plane fixes axis 1 = n_A and the origin along it;
B secondary — axis 2 = n_B orthogonalised to n_A, B's plane placed at the mean of its points along that
axis; C tertiary — axis 3 = n_A × axis 2 (sign of n_C), C's plane at the mean of its points along it.
The origin is the intersection of the three datum planes. A datum axis (a cylinder, or the common axis A-B of
coaxial cylinders) fixes a direction and the two locations across it; a pattern of parallel holes as one datum
feature (ASME Y14.5-2018 §7.8) its common direction, its centre across it and a clocking direction — as primary
all three, parallel to a primary plane the centre and the clocking. A missing datum leaves its degrees of freedom
to the CAD frame (the alignment), identically for the nominal and the measured frame. The nominal DRF
is built the same way from the nominal datum faces, and the nominal feature is expressed in it.

Position of an axis (the value): the measured LS axis, limited to the feature length (its end points
E₁, E₂ = the extreme projections of the face's points), is expressed in the measured DRF and compared
with the nominal axis in the nominal DRF: value = 2·max(dist(E₁), dist(E₂)) from the nominal axis, the
diameter of the smallest cylindrical zone coaxial with the true position that contains the (straight)
derived axis — the distance to a line is convex along a segment, so the ends are the worst points.
Position of a plane: 2·max |distance| of the robust filtered points from the nominal plane.
Surface profile (plane or cylinder face): 2·max |deviation| of the robust filtered points from the nominal
surface, in the DRF — without datums in the CAD frame, i.e. relative to the best-fit alignment of the
whole scan (the usual "best-fit profile"). Coaxiality: the same as position with the datum's LS axis as
the true position. Circular runout: in sections along
the datum axis, max − min of the robust points' distances to it, worst section; total runout over the
whole face.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from freecad_voxinspect.measure.fitting import cylinder_surface, plane_surface, unit
from freecad_voxinspect.measure.result import Degenerate, FacePoints, Measurement, as_points, guarded
from freecad_voxinspect.measure.uncertainty import INSTRUMENT_U, expanded, mean_u, zone_u

MAX_SECTIONS = 25


@dataclass(frozen=True)
class DatumFrame:
    """Rows of ``rotation`` are the DRF axes in CAD coordinates; ``origin`` in CAD coordinates; ``offset_u``
    the standard uncertainty (mm) of each datum plane's location, ``tilt_u`` of the primary's normal (rad);
    ``pivot`` the coordinate along axis 1 about which the primary's tilt turns the frame (0 for a plane, the
    datum's centre for an axis or a pattern: the lever of ``tilt_u`` is the distance along the axis from it)."""

    rotation: np.ndarray
    origin: np.ndarray
    names: tuple
    offset_u: tuple = ()
    tilt_u: float = 0.0
    pivot: float = 0.0

    def to_local(self, pts: np.ndarray) -> np.ndarray:
        return (np.atleast_2d(pts) - self.origin) @ self.rotation.T

    def direction(self, v: np.ndarray) -> np.ndarray:
        return self.rotation @ np.asarray(v, float)


def _fallback_axis(n_a: np.ndarray) -> np.ndarray:
    """The CAD axis least aligned with the nominal primary normal (used when B is missing)."""
    return np.eye(3)[int(np.argmin(np.abs(n_a)))]


def _datum_feature(dat: FacePoints, measured: bool) -> tuple:
    """(kind, direction, location points (k,3), offset σ, tilt σ, clocking direction or None) of one datum: a plane
    (normal) or a cylinder (its axis: a datum axis fixes a direction and the two locations across it), or a
    pattern of parallel cylinders (:func:`_pattern_feature`: its common axis, its centre and a clocking direction)."""
    if dat.kind == "plane":
        n0 = unit(dat.params["normal"])
        if measured:
            s = plane_surface(as_points(dat, 3, "a datum plane"), n0, dat.name)
            return "plane", s.fit.normal, s.points, mean_u(s.fit.sigma, s.fit.n), float(np.max(s.fit.tilt_u)), None
        return "plane", n0, np.asarray(dat.params["point"], float)[None, :], 0.0, 0.0, None
    if dat.kind == "cylinder":
        a0 = unit(dat.params["axis"])
        if measured:
            cy = cylinder_surface(as_points(dat, 6, "a datum cylinder"), dat.params, dat.name).fit
            axis = unit(cy.axis) * (1.0 if np.dot(cy.axis, a0) >= 0 else -1.0)
            return "cylinder", axis, np.asarray(cy.center, float)[None, :], cy.lateral_u, cy.tilt_u, None
        return "cylinder", a0, np.asarray(dat.params["center"], float)[None, :], 0.0, 0.0, None
    if dat.kind == "pattern":
        return _pattern_feature(dat, measured)
    raise Degenerate(f"datum {dat.name} is a {dat.kind}: only planar and cylindrical datums are supported")


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector ``a`` onto unit vector ``b`` (Rodrigues)."""
    v, c = np.cross(a, b), float(np.dot(a, b))
    if c < -1 + 1e-12:
        raise Degenerate("a datum pattern's measured axis is opposite to its nominal one")
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def _pattern_feature(dat: FacePoints, measured: bool) -> tuple:
    """A pattern of parallel holes/pins as one datum feature (ASME Y14.5-2018 §7.8 / ISO 5459): its members fitted
    simultaneously as one rigid pattern at their basic relative locations from the CAD. Direction: the members'
    LS axes averaged (weighted by their point counts); in the plane across it, the nominal axis points (centres)
    are fitted to the measured ones as a rigid 2-D pattern (least squares: centroid on centroid, rotation of the
    Procrustes solution). Returns the common direction, the pattern's centre (the fitted centroid — the datum
    axis of the pattern) and the clocking direction (nominal: from the pattern's centre to its first member; measured:
    that direction turned by the fitted rotation)."""
    members = dat.params["members"]
    if len(members) < 2:
        raise Degenerate(f"datum {dat.name}: a pattern needs at least two features")
    a0 = unit(dat.params["axis"])
    c0 = np.array([np.asarray(m["center"], float) for m in members])
    cbar0 = c0.mean(axis=0)
    f1 = c0[0] - cbar0
    f1 = f1 - a0 * np.dot(f1, a0)
    if np.linalg.norm(f1) < 1e-9:
        raise Degenerate(f"datum {dat.name}: its members are coaxial — a common axis, not a pattern")
    f1 = unit(f1)
    if not measured:
        return "pattern", a0, cbar0[None, :], 0.0, 0.0, f1
    idx = np.asarray(dat.params["index"])
    fits = []
    for i, m in enumerate(members):
        sub = FacePoints(f"{dat.name}[{i + 1}]", "cylinder", m, np.asarray(dat.points)[idx == i])
        fits.append(cylinder_surface(as_points(sub, 6, "a datum pattern's cylinder"), m, sub.name).fit)
    axes = np.array([unit(f.axis) * (1.0 if np.dot(f.axis, a0) >= 0 else -1.0) for f in fits])
    w = np.array([1.0 / max(f.tilt_u, 1e-9) ** 2 for f in fits])  # the simultaneous fit weighs each by its information
    d = unit((axes * w[:, None]).sum(axis=0))
    rot = _rotation_between(a0, d)
    e1 = rot @ f1
    e2 = np.cross(d, e1)
    f2 = np.cross(a0, f1)
    cm = np.array([np.asarray(f.center, float) for f in fits])
    cbar = cm.mean(axis=0)
    q = np.c_[(c0 - cbar0) @ f1, (c0 - cbar0) @ f2]
    p = np.c_[(cm - cbar) @ e1, (cm - cbar) @ e2]
    theta = math.atan2(float(np.sum(q[:, 0] * p[:, 1] - q[:, 1] * p[:, 0])), float(np.sum(q * p)))
    clock = math.cos(theta) * e1 + math.sin(theta) * e2
    # uncertainties: the members' own (RMS, not reduced by their number: their errors need not be independent),
    # or the scatter of the members about the fitted pattern when larger (a poorly scanned deep hole whose fitted
    # tilt is far outside its own σ)
    k = len(fits)
    cos_t, sin_t = math.cos(theta), math.sin(theta)
    fitted = np.c_[cos_t * q[:, 0] - sin_t * q[:, 1], sin_t * q[:, 0] + cos_t * q[:, 1]]
    lat = max(math.sqrt(sum(f.lateral_u ** 2 for f in fits) / k),
              float(np.sqrt(np.sum((p - fitted) ** 2) / max(2 * k - 3, 1))) / math.sqrt(k))
    spread = np.linalg.norm(axes - d, axis=1)
    tilt = max(math.sqrt(sum(f.tilt_u ** 2 for f in fits) / k), float(np.sqrt(np.sum(spread ** 2) / (k - 1)) / math.sqrt(k)))
    return "pattern", d, cbar[None, :], lat, tilt, clock


def datum_frame(datums: list, measured: bool = True) -> DatumFrame:
    """DRF from up to three datums (FacePoints, in precedence order) — planes and/or cylinder axes — measured
    from their points or nominal from their parameters.

    Directions: the primary's normal/axis; the secondary's normal/axis orthogonalised (a secondary axis
    parallel to the primary, e.g. a bore in datum plane A, fixes no direction: the tertiary does, else a CAD
    axis). Origin: each datum, in precedence order, fixes the coordinates the higher-precedence ones left free (a
    plane its offset, an axis the two coordinates across it); a coordinate no datum fixes keeps the nominal (CAD)
    value, identically in the measured and the nominal frame."""
    if not datums:
        raise Degenerate("a datum reference frame needs at least one datum")
    feats = [_datum_feature(d, measured) for d in datums[:3]]
    for k, f in enumerate(feats[1:], start=1):
        # a pattern clocks the frame about its own centre: right as primary, or as secondary after a plane; after a
        # datum axis (which already fixes the location across it) the clocking would be a rotation about that
        # axis, and as tertiary about the origin the others fix — fits not made here
        if f[0] == "pattern" and (k == 2 or feats[0][0] != "plane"):
            raise Degenerate(f"datum {datums[k].name}: a pattern as {'tertiary' if k == 2 else 'secondary'} datum "
                             f"after {'an axis' if feats[0][0] != 'plane' else 'two datums'} is not supported yet")
    # which datum fixes the second direction is decided on the NOMINAL directions, identically for the measured
    # and the nominal frame: a measured axis parallel to the primary is tilted by noise, and its noise must not
    # become a DRF axis (a bore in datum plane A as secondary, ftc_10 |D|E|B|)
    nominal_dirs = [_datum_feature(d, False)[1] for d in datums[:3]] if measured else [f[1] for f in feats]
    n1 = unit(nominal_dirs[0])
    d1 = unit(feats[0][1])
    d2 = None
    if feats[0][0] == "pattern":  # a primary pattern fixes its own clocking (ASME Y14.5-2018 §7.8)
        d2 = unit(feats[0][5] - d1 * np.dot(feats[0][5], d1))
    for k, f in enumerate(feats[1:], start=1):
        if d2 is not None:
            break
        vn = nominal_dirs[k] - n1 * np.dot(nominal_dirs[k], n1)
        if np.linalg.norm(vn) > 1e-3:
            d2 = unit(f[1] - d1 * np.dot(f[1], d1))
            break
        if f[0] == "pattern":  # a pattern parallel to the primary: its clocking fixes the rotation about it
            d2 = unit(f[5] - d1 * np.dot(f[5], d1))
            break
        if f[0] == "plane":
            raise Degenerate(f"datum {datums[k].name} is parallel to {datums[0].name}: it cannot be secondary")
    if d2 is None and len(feats) > 2 and feats[1][0] == "cylinder" and feats[2][0] == "cylinder":
        v = feats[2][2][0] - feats[1][2][0]  # two parallel axes: the line joining them
        v = v - d1 * np.dot(v, d1)
        if np.linalg.norm(v) > 1e-6:
            d2 = unit(v)
    if d2 is None:
        fb = _fallback_axis(unit(datums[0].params.get("normal", datums[0].params.get("axis"))))
        d2 = unit(fb - d1 * np.dot(fb, d1))
    d3 = np.cross(d1, d2)
    if len(feats) > 2 and feats[2][0] == "plane":
        if abs(np.dot(feats[2][1], d3)) < 1e-6 and abs(np.dot(feats[2][1], d2)) < 1e-6:
            raise Degenerate(f"datum {datums[2].name} does not constrain a third direction")
        if np.dot(nominal_dirs[2], d3) < 0:  # the sense from the nominal: noise must not flip it
            d3 = -d3
    rot = np.array([d1, d2, d3])
    # locations in precedence order: each datum fixes the DRF axes a higher-precedence datum left free (ISO 5459 /
    # ASME Y14.5 §7: a tertiary bore parallel to the secondary one fixes the rotation only, not the origin along
    # the line joining them — averaging the two, 200 mm apart, let a 1 mrad tilt of a short measured bore move the
    # origin along the primary normal by 0.4 mm)
    rows, rhs, fixed = [], [], set()
    for kind, direction, pts, *_ in feats:
        if kind == "plane":  # locates the origin along the DRF axis it defines (the one its normal is closest to)
            i = int(np.argmax(np.abs(rot @ direction)))
            if i not in fixed:
                fixed.add(i)
                rows.append(rot[i])
                rhs.append(float(np.mean(pts @ rot[i])))
        else:
            # a datum axis is simulated in the frame's orientation (the simulator of a secondary bore is
            # perpendicular to the primary plane): its measured tilt must not carry its centre, found at the
            # bore's mid-height, to the far plane the origin lies on (a 1.9 mm deep bore tilted 2.5 mrad by the
            # noise moved a datum D 77 mm away by 0.2 mm)
            k = int(np.argmax(np.abs(rot @ direction)))
            if abs(float(rot[k] @ direction)) > 0.99:
                direction = rot[k]
            for i, e in enumerate(rot):
                if abs(np.dot(e, direction)) < 0.999 and i not in fixed:
                    fixed.add(i)
                    e_perp = unit(e - direction * np.dot(e, direction))
                    rows.append(e_perp)
                    rhs.append(float(pts[0] @ e_perp))
    # minimum-norm least squares: a coordinate no datum fixes stays at the CAD origin's, in both frames
    origin, *_ = np.linalg.lstsq(np.array(rows), np.array(rhs), rcond=None)
    offsets = tuple(f[3] for f in feats)
    pivot = 0.0 if feats[0][0] == "plane" else float((feats[0][2][0] - origin) @ rot[0])
    return DatumFrame(rot, origin, tuple(d.name for d in datums[:3]), offsets, feats[0][4], pivot)


def _point_line(p: np.ndarray, c: np.ndarray, d: np.ndarray) -> np.ndarray:
    q = p - c
    return q - np.outer(q @ d, d)


@guarded
def position(feature: FacePoints, datums: list, instrument: float = INSTRUMENT_U) -> Measurement:
    """Position (mm, diameter of the zone for an axis, width for a plane) relative to a datum reference frame of
    planes and/or cylinder axes."""
    drf_m = datum_frame(datums, measured=True)
    drf_n = datum_frame(datums, measured=False)
    offs = list(drf_m.offset_u[1:]) + [0.0] * (2 - len(drf_m.offset_u[1:]))
    if feature.kind == "cylinder":
        cy = cylinder_surface(as_points(feature, 6, "a cylinder"), feature.params, feature.name).fit
        ends = drf_m.to_local(cy.ends())
        c_n = drf_n.to_local(np.asarray(feature.params["center"], float))[0]
        a_n = unit(drf_n.direction(feature.params["axis"]))
        dev = _point_line(ends, c_n, a_n)
        dist = np.linalg.norm(dev, axis=1)
        value = 2 * float(dist.max())
        mid = dev.mean(axis=0)
        height = float(np.max(np.abs(ends[:, 0] - drf_m.pivot)))  # lever of the primary's tilt
        half = cy.length / 2
        u_r = math.sqrt(cy.lateral_u ** 2 + (half * cy.tilt_u) ** 2 + (offs[0] ** 2 + offs[1] ** 2) / 2
                        + (height * drf_m.tilt_u) ** 2)
        methods = {"least_squares": value, "end_1": float(2 * dist[0]), "end_2": float(2 * dist[1]),
                   "deviation": {"a": float(mid[0]), "b": float(mid[1]), "c": float(mid[2])},
                   "length": cy.length}
        return Measurement(value, expanded(2 * u_r, instrument), cy.n, methods)
    if feature.kind == "plane":
        s = plane_surface(as_points(feature, 3, "a plane"), feature.params.get("normal"), feature.name)
        q = drf_m.to_local(s.filtered_points)
        n_n = unit(drf_n.direction(feature.params["normal"]))
        p_n = drf_n.to_local(np.asarray(feature.params["point"], float))[0]
        dist = (q - p_n) @ n_n
        value = 2 * float(np.abs(dist).max())
        u = math.sqrt(zone_u(s.filter.local_sigma, s.filter.cells) ** 2 / 2 + mean_u(s.fit.sigma, s.fit.n) ** 2
                      + (offs[0] ** 2 + offs[1] ** 2) / 2 + (s.fit.extent * drf_m.tilt_u) ** 2)
        methods = {"robust_minimum_zone": value, "mean_deviation": float(np.mean(dist)),
                   "max_deviation": float(dist[np.argmax(np.abs(dist))])}
        return Measurement(value, expanded(2 * u, instrument), len(s.points), methods)
    raise Degenerate(f"position of a {feature.kind} face ({feature.name}) is not supported yet")


@guarded
def coaxiality(feature: FacePoints, datum: FacePoints, instrument: float = INSTRUMENT_U) -> Measurement:
    """Coaxiality / concentricity (mm, zone diameter) of a cylinder's axis relative to a datum cylinder's."""
    if feature.kind != "cylinder" or datum.kind != "cylinder":
        raise Degenerate(f"coaxiality needs two cylindrical faces ({feature.name}: {feature.kind}, "
                         f"{datum.name}: {datum.kind})")
    cf = cylinder_surface(as_points(feature, 6, "a cylinder"), feature.params, feature.name).fit
    cd = cylinder_surface(as_points(datum, 6, "a cylinder"), datum.params, datum.name).fit
    dist = np.linalg.norm(_point_line(cf.ends(), cd.center, cd.axis), axis=1)
    value = 2 * float(dist.max())
    far = float(np.max(np.abs((cf.ends() - cd.center) @ cd.axis)))
    u_r = math.sqrt(cf.lateral_u ** 2 + (cf.length / 2 * cf.tilt_u) ** 2 + cd.lateral_u ** 2 + (far * cd.tilt_u) ** 2)
    return Measurement(value, expanded(2 * u_r, instrument), cf.n + cd.n,
                       {"least_squares": value, "end_1": float(2 * dist[0]), "end_2": float(2 * dist[1])})


@guarded
def runout(feature: FacePoints, datum: FacePoints, total: bool = False,
           instrument: float = INSTRUMENT_U) -> Measurement:
    """Circular (or total) radial runout (mm) of a cylindrical face about a datum cylinder's axis."""
    if feature.kind != "cylinder" or datum.kind != "cylinder":
        raise Degenerate(f"radial runout needs two cylindrical faces ({feature.name}: {feature.kind}, "
                         f"{datum.name}: {datum.kind})")
    sf = cylinder_surface(as_points(feature, 12, "runout"), feature.params, feature.name)
    cd = cylinder_surface(as_points(datum, 6, "a cylinder"), datum.params, datum.name).fit
    q = sf.filtered_points - cd.center
    z = q @ cd.axis
    rho = np.linalg.norm(q - np.outer(z, cd.axis), axis=1)
    total_runout = float(np.ptp(rho))
    thick = max(2 * sf.filter.bandwidth, np.ptp(z) / 200, 1e-6)
    n_sec = int(min(MAX_SECTIONS, max(1, np.floor(np.ptp(z) / thick))))
    centres = np.linspace(z.min() + thick / 2, z.max() - thick / 2, n_sec) if n_sec > 1 else [float(np.mean(z))]
    circ = [float(np.ptp(rho[np.abs(z - c) <= thick / 2])) for c in centres if np.sum(np.abs(z - c) <= thick / 2) >= 12]
    circular = max(circ) if circ else total_runout
    value = total_runout if total else circular
    far = float(np.max(np.abs(z)))
    u = math.sqrt(zone_u(sf.filter.local_sigma, sf.filter.cells) ** 2 + 2 * cd.lateral_u ** 2
                  + 2 * (far * cd.tilt_u) ** 2)
    return Measurement(value, expanded(u, instrument), len(sf.points),
                       {"circular": circular, "total": total_runout, "sections": len(circ)})


def _identity_frame() -> DatumFrame:
    return DatumFrame(np.eye(3), np.zeros(3), ())


@guarded
def profile(feature: FacePoints, datums: list, instrument: float = INSTRUMENT_U) -> Measurement:
    """Surface profile (mm, zone width) of a planar or cylindrical face relative to planar datums (or to the
    CAD frame when there are none)."""
    if datums:
        drf_m, drf_n = datum_frame(datums, measured=True), datum_frame(datums, measured=False)
        offs = list(drf_m.offset_u) + [0.0] * (3 - len(drf_m.offset_u))
    else:
        drf_m = drf_n = _identity_frame()
        offs = [0.0, 0.0, 0.0]
    if feature.kind == "plane":
        s = plane_surface(as_points(feature, 3, "a plane"), feature.params.get("normal"), feature.name)
        filt, n_used, fit_u = s.filter, len(s.points), mean_u(s.fit.sigma, s.fit.n)
        q = drf_m.to_local(s.filtered_points)
        n_n = unit(drf_n.direction(feature.params["normal"]))
        dev = (q - drf_n.to_local(np.asarray(feature.params["point"], float))[0]) @ n_n
        lever = s.fit.extent
    elif feature.kind == "cylinder":
        s = cylinder_surface(as_points(feature, 6, "a cylinder"), feature.params, feature.name)
        filt, n_used, fit_u = s.filter, len(s.points), s.fit.lateral_u
        q = drf_m.to_local(s.filtered_points)
        c_n = drf_n.to_local(np.asarray(feature.params["center"], float))[0]
        a_n = unit(drf_n.direction(feature.params["axis"]))
        dev = np.linalg.norm(_point_line(q, c_n, a_n), axis=1) - float(feature.params["radius"])
        lever = s.fit.length
    else:
        raise Degenerate(f"surface profile of a {feature.kind} face ({feature.name}) is not supported yet")
    value = 2 * float(np.abs(dev).max())
    u = math.sqrt(zone_u(filt.local_sigma, filt.cells) ** 2 / 2 + fit_u ** 2 + sum(o * o for o in offs) / 3
                  + (lever * drf_m.tilt_u) ** 2)
    methods = {"robust_minimum_zone": value, "mean_deviation": float(np.mean(dev)),
               "max_deviation": float(dev[np.argmax(np.abs(dev))]), "range": float(np.ptp(dev))}
    return Measurement(value, expanded(2 * u, instrument), n_used, methods)
