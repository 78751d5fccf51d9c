"""The thesis' case-study parts, built in FreeCAD as clean solids with known true dimensions.

Design: every part is made of planes and cylinders only (no fillets, no splines) and booleans are followed
by ``removeSplitter()`` so each geometric feature is exactly one B-rep face: a clean segmentation target.
Each builder returns ``(shape, truth)`` where ``truth`` holds the dimensions the tests measure against.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Dict, Tuple

from freecad_voxinspect.errors import InputError
from freecad_voxinspect.freecad import import_freecad


def _part():
    import_freecad()
    import Part

    return Part


def _V(x: float, y: float, z: float):
    return import_freecad().Vector(x, y, z)


def _solid(shape):
    """The single solid of a boolean result, with coplanar splits merged; raises if invalid or not closed."""
    shape = shape.removeSplitter()
    solids = shape.Solids
    if len(solids) != 1:
        raise RuntimeError(f"expected one solid, got {len(solids)}")
    solid = solids[0]
    if not solid.isValid() or not solid.Shells[0].isClosed():
        raise RuntimeError("built part is not a valid closed solid")
    return solid


def gauge_block() -> Tuple[object, dict]:
    """A 10 × 25 × 2 mm gauge block (x × y × z), corner at the origin."""
    Part = _part()
    shape = _solid(Part.makeBox(10.0, 25.0, 2.0))
    return shape, {"width": 10.0, "length": 25.0, "thickness": 2.0}


def latching_lever() -> Tuple[object, dict]:
    """A 40 × 16 × 2 plate with two Ø2 pins 3 mm tall on top and a Ø3 through hole."""
    Part = _part()
    length, width, thick = 40.0, 16.0, 2.0
    pin_d, pin_h, hole_d = 2.0, 3.0, 3.0
    pins = [(8.0, 8.0), (16.0, 8.0)]
    hole = (32.0, 8.0)
    shape = Part.makeBox(length, width, thick)
    for x, y in pins:
        shape = shape.fuse(Part.makeCylinder(pin_d / 2, pin_h, _V(x, y, thick)))
    shape = shape.cut(Part.makeCylinder(hole_d / 2, thick + 2.0, _V(hole[0], hole[1], -1.0)))
    truth = {"length": length, "width": width, "thickness": thick, "pin_diameter": pin_d, "pin_height": pin_h,
             "n_pins": len(pins), "pin_spacing": pins[1][0] - pins[0][0], "pin_centers": [list(p) for p in pins],
             "hole_diameter": hole_d, "hole_center": list(hole)}
    return _solid(shape), truth


# DIN rail clip profile in the XZ plane (x, z), extruded along +y: base with an underside groove, a step,
# a 45° slant, a raised step and a 30° slant down to the left end.
_SLANT30_DX = 3.0 / math.tan(math.radians(30.0))
_CLIP_PROFILE = [(0.0, 0.0), (17.0, 0.0), (17.0, 1.5), (21.0, 1.5), (21.0, 0.0), (30.5, 0.0), (30.5, 2.5),
                 (25.0, 2.5), (22.0, 5.5), (14.0, 5.5), (14.0, 7.4), (6.0, 7.4), (6.0 - _SLANT30_DX, 4.4),
                 (0.0, 4.4)]


def din_rail_clip() -> Tuple[object, dict]:
    """A 30.5 × 13.8 × 7.4 bracket (extruded profile): steps, underside groove, 45° and 30° slants, Ø3.5 hole."""
    Part = _part()
    depth, hole_d, hole_xy = 13.8, 3.5, (10.0, 6.9)
    pts = [_V(x, 0.0, z) for x, z in _CLIP_PROFILE]
    wire = Part.makePolygon(pts + [pts[0]])
    body = Part.Face(wire).extrude(_V(0.0, depth, 0.0))
    body = body.cut(Part.makeCylinder(hole_d / 2, 10.0, _V(hole_xy[0], hole_xy[1], -1.0)))
    truth = {"length": 30.5, "depth": depth, "height": 7.4, "base_thickness": 2.5, "groove_width": 4.0,
             "groove_depth": 1.5, "slant_angles_deg": [45.0, 30.0], "step_height": 1.9, "hole_diameter": hole_d,
             "hole_center": list(hole_xy),
             # outward normals of the slanted faces (x, y, z)
             "slant45_normal": [math.sqrt(0.5), 0.0, math.sqrt(0.5)],
             "slant30_normal": [-0.5, 0.0, math.sqrt(3.0) / 2]}
    return _solid(body), truth


def flange() -> Tuple[object, dict]:
    """A Ø120 × 10 disc with a Ø60 hub 15 mm tall, a Ø30 bore and six Ø10 bolt holes on a Ø90 circle."""
    Part = _part()
    od, thick, hub_d, hub_h, bore_d = 120.0, 10.0, 60.0, 15.0, 30.0
    bolt_d, pcd, n = 10.0, 90.0, 6
    shape = Part.makeCylinder(od / 2, thick).fuse(Part.makeCylinder(hub_d / 2, hub_h, _V(0, 0, thick)))
    shape = shape.cut(Part.makeCylinder(bore_d / 2, thick + hub_h + 2.0, _V(0, 0, -1.0)))
    centers = []
    for k in range(n):
        a = 2 * math.pi * k / n
        c = (pcd / 2 * math.cos(a), pcd / 2 * math.sin(a))
        centers.append([c[0], c[1]])
        shape = shape.cut(Part.makeCylinder(bolt_d / 2, thick + 2.0, _V(c[0], c[1], -1.0)))
    truth = {"outer_diameter": od, "thickness": thick, "hub_diameter": hub_d, "hub_height": hub_h,
             "height": thick + hub_h, "bore_diameter": bore_d, "bolt_hole_diameter": bolt_d,
             "bolt_circle_diameter": pcd, "n_bolt_holes": n, "bolt_centers": centers}
    return _solid(shape), truth


def thin_box() -> Tuple[object, dict]:
    """An open box 20 × 15 × 10 outside with 0.8 mm walls and bottom (open at +z)."""
    Part = _part()
    lx, ly, lz, wall = 20.0, 15.0, 10.0, 0.8
    outer = Part.makeBox(lx, ly, lz)
    inner = Part.makeBox(lx - 2 * wall, ly - 2 * wall, lz, _V(wall, wall, wall))
    truth = {"length": lx, "width": ly, "height": lz, "wall": wall, "bottom": wall}
    return _solid(outer.cut(inner)), truth


PARTS: Dict[str, Callable[[], Tuple[object, dict]]] = {
    "gauge_block": gauge_block,
    "latching_lever": latching_lever,
    "din_rail_clip": din_rail_clip,
    "flange": flange,
    "thin_box": thin_box,
}


def build_part(name: str) -> Tuple[object, dict]:
    """Build a registered part by name: ``(shape, truth)``; InputError lists the valid names."""
    try:
        builder = PARTS[name]
    except KeyError:
        raise InputError(f"unknown builtin part '{name}' (valid: {', '.join(PARTS)})", field="part") from None
    return builder()


def save_step(shape, path) -> Path:
    """Write ``shape`` as a STEP file (Part's ``exportStep``) and return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    shape.exportStep(str(path))
    return path
