"""Generated parts and results dicts (the inspect format) shared by the document tests and the GUI scripts.

``pin_plate()`` is a 30×20×4 plate with a Ø4 pin and a Ø6 through hole; ``synthetic_results`` gives it one
characteristic per verdict, with a rejected pin diameter, so the write-back can be checked without a scan.
"""

from __future__ import annotations

import math

PIN_D, HOLE_D = 4.0, 6.0


def pin_plate():
    """The plate with pin and hole (a ``Part.Shape``, refined so each analytic surface is one face)."""
    import FreeCAD
    import Part

    plate = Part.makeBox(30, 20, 4)
    pin = Part.makeCylinder(PIN_D / 2, 6, FreeCAD.Vector(8, 10, 4))
    hole = Part.makeCylinder(HOLE_D / 2, 4, FreeCAD.Vector(22, 10, 0))
    return plate.fuse(pin).cut(hole).removeSplitter()


def find_face(shape, kind: str, **where) -> str:
    """``FaceN`` of the first face of ``kind`` ("Plane"/"Cylinder") matching ``where``: ``normal=(0,0,1)``,
    ``z=4`` (plane height), ``radius=2``."""
    for i, face in enumerate(shape.Faces, start=1):
        surf = face.Surface
        if type(surf).__name__ != kind:
            continue
        if "radius" in where and abs(surf.Radius - where["radius"]) > 1e-6:
            continue
        if kind == "Plane":
            u, v = surf.parameter(face.CenterOfMass)
            n = face.normalAt(u, v)
            if "normal" in where and (n - type(n)(*where["normal"])).Length > 1e-6:
                continue
            if "z" in where and abs(face.CenterOfMass.z - where["z"]) > 1e-6:
                continue
        return f"Face{i}"
    raise LookupError(f"no {kind} face with {where}")


def plate_faces(shape) -> dict:
    """The named faces of the plate: top, bottom, pin, hole, side (x = 0)."""
    return {
        "top": find_face(shape, "Plane", normal=(0, 0, 1), z=4),
        "bottom": find_face(shape, "Plane", normal=(0, 0, -1)),
        "pin": find_face(shape, "Cylinder", radius=PIN_D / 2),
        "hole": find_face(shape, "Cylinder", radius=HOLE_D / 2),
        "side": find_face(shape, "Plane", normal=(-1, 0, 0)),
    }


def synthetic_results(shape, scan: str = "cavity_1.ply") -> dict:
    """A results dict in the inspect format: T accepted, D1 (pin) rejected, H1 undecided, F1 accepted,
    P1 not measured."""
    f = plate_faces(shape)

    def ch(id_, kind, feats, nominal, lower, upper, value, u, verdict, methods=None, reason=""):
        return {"id": id_, "characteristic": kind, "features": feats, "nominal": nominal, "lower": lower,
                "upper": upper, "value": value, "uncertainty": u, "verdict": verdict, "reason": reason,
                "methods": methods or {}, "points_used": 0 if value is None else 1200}

    chars = [
        ch("T", "distance", [f["top"], f["bottom"]], 4.0, -0.04, 0.04, 4.012, 0.004, "accept",
           {"least_squares": 4.012, "gauge": {"min": 4.006, "mean": 4.0121, "max": 4.018},
            "min_max": {"min": 4.004, "max": 4.02}, "p10_90": {"p10": 4.008, "p90": 4.016}}),
        ch("D1", "diameter", [f["pin"]], PIN_D, -0.03, 0.03, 4.071, 0.005, "reject",
           {"least_squares": 4.069, "minimum_circumscribed": 4.071}),
        ch("H1", "diameter", [f["hole"]], HOLE_D, 0.0, 0.05, 6.048, 0.006, "undecided",
           {"least_squares": 6.05, "maximum_inscribed": 6.048}),
        ch("F1", "flatness", [f["bottom"]], 0.0, None, 0.02, 0.006, 0.003, "accept",
           {"least_squares": 0.007, "minimum_zone": 0.0062, "robust": 0.006}),
        ch("P1", "perpendicularity", [f["side"]], 0.0, None, 0.05, None, None, "not measured",
           reason="face Side not in the scan (occluded)"),
    ]
    return {"part": "pin_plate", "scan": scan, "points": 250000,
            "alignment": {"matrix": [[1, 0, 0, 0.1], [0, 1, 0, -0.2], [0, 0, 1, 0.05], [0, 0, 0, 1]],
                          "rms": 0.0041},
            "clusters": [{"id": 0, "type": "plane", "points": 5000, "face": f["top"]}],
            "characteristics": chars, "timings": {"total": 1.2}}


EXPECTED_FACE_VERDICTS = {"top": "accept", "bottom": "accept", "pin": "reject", "hole": "undecided",
                          "side": "not measured"}


def close(a: float, b: float, tol: float = 1e-9) -> bool:
    return math.isclose(a, b, abs_tol=tol)


def find_faces(shape, kind: str, radius: float) -> list:
    """Every ``FaceN`` of ``kind`` with the given radius, in face order."""
    return [f"Face{i}" for i, face in enumerate(shape.Faces, start=1)
            if type(face.Surface).__name__ == kind and abs(face.Surface.Radius - radius) < 1e-6]


def lever_plan(shape) -> dict:
    """plan.json for parts.latching_lever(): thickness, the two Ø2 pins (D1 toleranced +0.02…+0.05 so a true
    Ø2.000 pin is rejected, D2 ±0.02 accepted), the Ø3 hole and the flatness of the bottom face."""
    pins = find_faces(shape, "Cylinder", 1.0)
    hole = find_faces(shape, "Cylinder", 1.5)
    top = find_face(shape, "Plane", normal=(0, 0, 1), z=2)
    bottom = find_face(shape, "Plane", normal=(0, 0, -1))
    chars = [
        {"id": "T", "characteristic": "distance", "features": [top, bottom], "nominal": 2.0, "lower": -0.03,
         "upper": 0.03},
        {"id": "D1", "characteristic": "diameter", "features": [pins[0]], "nominal": 2.0, "lower": 0.02,
         "upper": 0.05},
        {"id": "D2", "characteristic": "diameter", "features": [pins[1]], "nominal": 2.0, "lower": -0.02,
         "upper": 0.02},
        {"id": "H1", "characteristic": "diameter", "features": hole, "nominal": 3.0, "lower": -0.02, "upper": 0.02},
        {"id": "F1", "characteristic": "flatness", "features": [bottom], "nominal": 0.0, "lower": None,
         "upper": 0.02},
    ]
    return {"source": "json", "units": "mm", "characteristics": chars, "datums": []}
