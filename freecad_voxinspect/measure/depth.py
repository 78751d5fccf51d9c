"""Depth of a drilled hole or of a countersink from a plane (ASME Y14.5-2018 §4.6 / ISO 129-1: the depth ↧ of a
blind hole is the depth of its full diameter, measured from the surface it is drilled from; the drill point is not
part of it), for a distance whose sides are a plane and a cone — with or without the hole's cylinder.

Two definitions, chosen by the nominal (the one the CAD's own geometry gives the dimension's nominal value,
:func:`nominal_depth`): ``full_diameter`` — from the plane to the circle where the cone meets the cylinder (a drill
point: NIST FTC-06's ↧ .50 ±.05 of the Ø.250 holes, FTC-10's 35 and 27.5 mm hole depths), and ``apex`` — from the
plane to the cone's apex (a drill point dimensioned to its tip, or a countersink's depth to its vertex). The
measured value uses the same construction on the fitted surfaces: LS plane (``fitting.plane_surface``), LS cone
(``primitive_fits.cone_surface``), LS cylinder (``fitting.cylinder_surface``) — the cone–cylinder circle lies on
the cone's axis where the cone's radius equals the cylinder's — and the depth is that point's distance from the
plane along the plane's normal (a depth gauge on the surface).

>>> import numpy as np
>>> pl = {"normal": np.array([0, 0, 1.0]), "point": np.array([0, 0, 10.0])}
>>> cone = {"axis": np.array([0, 0, 1.0]), "apex": np.zeros(3), "half_angle": np.radians(59)}
>>> cyl = {"axis": np.array([0, 0, 1.0]), "center": np.zeros(3), "radius": 3.0}
>>> {k: round(v, 4) for k, v in nominal_depth(pl, cone, cyl).items()}
{'full_diameter': 8.1974, 'apex': 10.0}
"""

from __future__ import annotations

import math

import numpy as np

from freecad_voxinspect.measure.fitting import cylinder_surface, plane_surface
from freecad_voxinspect.measure.primitive_fits import cone_surface
from freecad_voxinspect.measure.result import Degenerate, FacePoints, Measurement, as_points, guarded
from freecad_voxinspect.measure.uncertainty import INSTRUMENT_U, expanded, mean_u

COAXIAL = math.radians(1.0)
"""A cylinder belongs to the hole of a cone when their axes are within this angle and 1 % of the radius apart."""


DEFINITION_SLACK = 0.02
"""The definition's CAD depth must be the nominal within 2 % (a drawing's rounding), else nothing is measured."""


def _u(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def coaxial(cone: dict, cyl: dict) -> bool:
    """The nominal cylinder ``cyl`` shares the nominal cone's axis (a drilled hole and its drill point)."""
    try:
        a, b = _u(cone["axis"]), _u(cyl["axis"])
        if abs(float(a @ b)) < math.cos(COAXIAL):
            return False
        q = np.asarray(cone["apex"], float) - np.asarray(cyl["center"], float)
        off = float(np.linalg.norm(q - b * float(q @ b)))
        return off <= max(1e-3, 0.01 * float(cyl["radius"]))
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return False


def nominal_depth(plane: dict, cone: dict, cyl: dict | None = None) -> dict:
    """The CAD's depths from the nominal ``plane`` (normal, point) of the hole whose drill point is the nominal
    ``cone`` (axis, apex, half_angle) and whose bore is the coaxial ``cyl`` (axis, center, radius) if any:
    {"full_diameter": to the cone–cylinder circle (only with a coaxial cylinder), "apex": to the apex}."""
    n = _u(plane["normal"])
    p0 = np.asarray(plane["point"], float)
    apex = np.asarray(cone["apex"], float)
    out = {}
    if cyl is not None and coaxial(cone, cyl):
        z = float(cyl["radius"]) / math.tan(float(cone["half_angle"]))
        out["full_diameter"] = abs(float(n @ (apex + _u(cone["axis"]) * z - p0)))
    out["apex"] = abs(float(n @ (apex - p0)))
    return out


def _stack(faces: list) -> FacePoints | None:
    if not faces:
        return None
    if len(faces) == 1:
        return faces[0]
    return FacePoints("+".join(f.name for f in faces), faces[0].kind, faces[0].params,
                      np.vstack([np.asarray(f.points, float) for f in faces]))


@guarded
def hole_depth(features: list, nominal: float | None, instrument: float = INSTRUMENT_U) -> Measurement:
    """Depth (mm) of a hole's drill point or a countersink from a plane: ``features`` one plane, one cone and any
    coaxial cylinders (FacePoints); the definition (full diameter or apex) is the one whose CAD value is nearest
    the ``nominal``."""
    planes = [f for f in features if f.kind == "plane"]
    cones = [f for f in features if f.kind == "cone"]
    if len(planes) != 1 or len(cones) != 1:
        raise Degenerate("a hole depth needs one plane and one cone (got "
                         + ", ".join(f"{f.name} ({f.kind})" for f in features) + ")")
    plane, cone = planes[0], cones[0]
    cyls = [f for f in features if f.kind == "cylinder" and coaxial(cone.params, f.params)]
    others = [f for f in features if f not in planes + cones + cyls]
    if others:
        raise Degenerate(f"a hole depth from {plane.name} to {cone.name}: {', '.join(f.name for f in others)} "
                         "is not part of the hole")
    cyl = _stack(cyls)
    nominals = nominal_depth(plane.params, cone.params, cyl.params if cyl is not None else None)
    if nominal is None:
        raise Degenerate(f"a hole depth from {plane.name} to {cone.name} needs the nominal to pick its definition")
    definition = min(nominals, key=lambda k: abs(nominals[k] - float(nominal)))
    if abs(nominals[definition] - float(nominal)) > DEFINITION_SLACK * max(1.0, abs(float(nominal))):
        shown = ", ".join(f"{k.replace('_', ' ')} {v:.6g} mm" for k, v in nominals.items())
        raise Degenerate(f"no depth from {plane.name} to the hole of {cone.name} is {float(nominal):.6g} mm in the "
                         f"CAD ({shown}): not the features the dimension means")
    sp = plane_surface(as_points(plane, 3, "a plane"), plane.params.get("normal"), plane.name)
    sc = cone_surface(as_points(cone, 20, "a cone"), cone.params, cone.name)
    pl, co = sp.fit, sc.fit
    tan_a = math.tan(co.half_angle)
    methods = {"definition": definition, "nominal_depths": {k: float(v) for k, v in nominals.items()},
               "half_angle_deg": math.degrees(co.half_angle), "apex": [float(v) for v in co.apex]}
    if definition == "full_diameter":
        cy = cylinder_surface(as_points(cyl, 6, "a cylinder"), cyl.params, cyl.name).fit
        s = (cy.radius - co.radius) / tan_a  # along the cone's axis from its centre: radius = the bore's
        target = co.center + co.axis * s
        # u of the station: the cone's radius and angle at s, the bore's radius
        var_s = (cy.radius_u ** 2 + co.radius_var(s)) / tan_a ** 2
        methods.update(bore_diameter=2 * cy.radius, station_point=[float(v) for v in target])
        points = pl.n + co.n + cy.n
        lateral_u = co.lateral_u
    else:
        target = co.apex
        s = -co.radius / tan_a
        var_s = co.radius_var(s) / tan_a ** 2
        points = pl.n + co.n
        lateral_u = co.lateral_u
    dc = target - pl.centroid
    value = abs(float(pl.normal @ dc))
    cos_t = abs(float(pl.normal @ co.axis))
    methods["least_squares"] = value
    methods["axis_to_normal_deg"] = math.degrees(math.acos(min(1.0, cos_t)))
    lateral = dc - pl.normal * float(pl.normal @ dc)
    tilt = pl.tilt_u
    u2 = (mean_u(pl.sigma, pl.n) ** 2 + var_s * cos_t ** 2 + (lateral_u * math.sqrt(1 - cos_t ** 2)) ** 2
          + (float(lateral @ pl.e1) * tilt[0]) ** 2 + (float(lateral @ pl.e2) * tilt[1]) ** 2)
    return Measurement(value, expanded(math.sqrt(u2), instrument), int(points), methods)


def hole_depth_instance(sides: list, face, window: tuple) -> tuple | None:
    """(instances, reason, ignored) of a distance whose two sides (lists of feature groups: lists of face names;
    ``face(name)`` → the nominal face) are one plane and a hole's cone with its coaxial cylinders: the one
    instance [plane, cone, cylinders…] when a definition of :func:`nominal_depth` gives a CAD depth within
    ``window`` (lo, hi), a reason when none does; None when the sides are not a plane and a cone (another kind
    of distance)."""
    if len(sides) != 2:
        return None
    for a, b in (sides, sides[::-1]):
        if len(a) != 1 or face(a[0][0]).kind != "plane":
            continue
        cones = [g for g in b if face(g[0]).kind == "cone"]
        if len(cones) != 1:
            continue
        cone = face(cones[0][0]).params
        cyls = [g for g in b if face(g[0]).kind == "cylinder" and coaxial(cone, face(g[0]).params)]
        rest = [g for g in b if g not in cones and g not in cyls]
        if rest:
            return None
        bore = face(cyls[0][0]).params if cyls else None
        depths = nominal_depth(face(a[0][0]).params, cone, bore)
        if not any(window[0] <= d <= window[1] for d in depths.values()):
            shown = ", ".join(f"{k.replace('_', ' ')} {v:.6g} mm" for k, v in depths.items())
            return [], (f"no depth from {'+'.join(a[0])} to the hole of {'+'.join(cones[0])} is the nominal in the "
                        f"CAD ({shown}): not the features the dimension means"), []
        return [[a[0], cones[0], *cyls]], "", []
    return None
