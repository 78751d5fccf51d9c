"""The thesis' case-study parts, built in FreeCAD as clean solids with known true dimensions.

Design: the thesis' parts are made of planes and cylinders only (no fillets, no splines); the moulded parts
of issue #12 add drafts (tilted planes, a cone), fillets (cylinders) and oblique pins. Booleans are followed
by ``removeSplitter()`` so each geometric feature is exactly one B-rep face: a clean segmentation target.
Each builder returns ``(shape, truth)`` where ``truth`` holds the dimensions the tests measure against.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable, Dict, Tuple

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.workbench.app import import_freecad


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


# ---------------------------------------------------------------------------------------------------------------
# Moulded parts (issue #12): drafts (tilted planes, cones), fillets, bosses joined to ribs, pins and bores along
# every axis and at 30°, thin walls. Their truth dicts name the B-rep face of every feature (``"faces"``:
# feature → ``FaceN``), found by geometry after the build, so tests never depend on OCC's face order.

DRAFT_DEG = 1.0
CORE_DRAFT_DEG = 0.5
FILLET_R = 0.5


def _drafted_block(lx: float, ly: float, h: float, draft_deg: float, x0: float = 0.0, y0: float = 0.0,
                   z0: float = 0.0):
    """A block with footprint ``lx × ly`` at ``z0`` whose four side walls lean inward by ``draft_deg`` up to
    ``z0 + h`` (a frustum of planes: ``Part.makeWedge`` built along y, turned so y becomes z)."""
    Part = _part()
    FreeCAD = import_freecad()
    d = h * math.tan(math.radians(draft_deg))
    # wedge "height" axis is y: at y=0 the face spans x∈[0,lx], z∈[0,ly]; at y=h it spans the inset rectangle
    w = Part.makeWedge(0.0, 0.0, 0.0, d, d, lx, h, ly, ly - d, lx - d)
    w.rotate(FreeCAD.Vector(0, 0, 0), FreeCAD.Vector(1, 0, 0), 90.0)  # y → z, z → -y
    w.translate(FreeCAD.Vector(x0, y0 + ly, z0))
    return w


def _faces_where(shape, kind: str, test) -> list:
    """``FaceN`` of every face whose surface type is ``kind`` and for which ``test(face)`` holds."""
    return [f"Face{i}" for i, f in enumerate(shape.Faces, start=1)
            if type(f.Surface).__name__ == kind and test(f)]


def _one(names: list, what: str) -> str:
    if len(names) != 1:
        raise RuntimeError(f"expected one face for {what}, found {names}")
    return names[0]


def _normal(face):
    u0, u1, v0, v1 = face.ParameterRange
    n = face.normalAt(0.5 * (u0 + u1), 0.5 * (v0 + v1))
    return (n.x, n.y, n.z)


def _plane_facing(shape, normal, tol_deg: float = 0.2, where=lambda f: True) -> list:
    c = math.cos(math.radians(tol_deg))
    return _faces_where(shape, "Plane", lambda f: sum(a * b for a, b in zip(_normal(f), normal)) >= c and where(f))


def draft_box() -> Tuple[object, dict]:
    """A moulded 30 × 20 × 8 block: 1° draft on its four side walls (tilted planes), R0.5 fillets on its four
    vertical edges, on top a cored Ø4 × 5 boss joined by a 1.2 mm rib (3 mm tall) running to x = 25, the core
    a blind bore Ø2.0 at its bottom, 4 deep, drafted 0.5° (a cone opening upwards)."""
    Part = _part()
    FreeCAD = import_freecad()
    lx, ly, h = 30.0, 20.0, 8.0
    boss_c, boss_d, boss_h = (8.0, 10.0), 4.0, 5.0
    rib_w, rib_h, rib_x1 = 1.2, 3.0, 25.0
    core_d, core_depth = 2.0, 4.0
    body = _drafted_block(lx, ly, h, DRAFT_DEG)
    vertical = [e for e in body.Edges
                if abs(e.Vertexes[0].Point.z - e.Vertexes[1].Point.z) > h - 1e-6]
    body = body.makeFillet(FILLET_R, vertical)
    boss = Part.makeCylinder(boss_d / 2, boss_h, _V(boss_c[0], boss_c[1], h))
    rib = Part.makeBox(rib_x1 - boss_c[0], rib_w, rib_h, _V(boss_c[0], boss_c[1] - rib_w / 2, h))
    body = body.fuse(boss).fuse(rib)
    top = h + boss_h
    r0 = core_d / 2
    r1 = r0 + core_depth * math.tan(math.radians(CORE_DRAFT_DEG))
    core = Part.makeCone(r0, r1 + 1.0 * math.tan(math.radians(CORE_DRAFT_DEG)), core_depth + 1.0,
                         _V(boss_c[0], boss_c[1], top - core_depth))
    shape = _solid(body.cut(core))
    z = lambda f, v: abs(f.CenterOfMass.z - v) < 1e-6  # noqa: E731
    faces = {
        "top": _one(_plane_facing(shape, (0, 0, 1), where=lambda f: z(f, h)), "top"),
        "bottom": _one(_plane_facing(shape, (0, 0, -1), where=lambda f: z(f, 0.0)), "bottom"),
        "boss_top": _one(_plane_facing(shape, (0, 0, 1), where=lambda f: z(f, top)), "boss top"),
        "rib_top": _one(_plane_facing(shape, (0, 0, 1), where=lambda f: z(f, h + rib_h)), "rib top"),
        "rib_side_neg": _one(_plane_facing(shape, (0, -1, 0), where=lambda f: f.CenterOfMass.z > h), "rib -y"),
        "rib_side_pos": _one(_plane_facing(shape, (0, 1, 0), where=lambda f: f.CenterOfMass.z > h), "rib +y"),
        "rib_end": _one(_plane_facing(shape, (1, 0, 0), where=lambda f: f.CenterOfMass.z > h), "rib end"),
        "boss": _one(_faces_where(shape, "Cylinder", lambda f: abs(f.Surface.Radius - boss_d / 2) < 1e-6), "boss"),
        "core": _one(_faces_where(shape, "Cone", lambda f: True), "core"),
        "core_floor": _one(_plane_facing(shape, (0, 0, 1), where=lambda f: z(f, top - core_depth)), "core floor"),
        "fillets": _faces_where(shape, "Cylinder", lambda f: abs(f.Surface.Radius - FILLET_R) < 1e-6),
    }
    s = math.sin(math.radians(DRAFT_DEG))
    c = math.cos(math.radians(DRAFT_DEG))
    for key, n in (("wall_xneg", (-c, 0, s)), ("wall_xpos", (c, 0, s)), ("wall_yneg", (0, -c, s)),
                   ("wall_ypos", (0, c, s))):
        faces[key] = _one(_plane_facing(shape, n, tol_deg=0.05), key)
    if len(faces["fillets"]) != 4:
        raise RuntimeError(f"expected 4 fillet faces, got {faces['fillets']}")
    truth = {"length": lx, "width": ly, "height": h, "draft_deg": DRAFT_DEG, "fillet_radius": FILLET_R,
             "boss_diameter": boss_d, "boss_center": list(boss_c), "boss_height": boss_h, "rib_width": rib_w,
             "rib_height": rib_h, "core_diameter_bottom": core_d, "core_depth": core_depth,
             "core_half_angle_deg": CORE_DRAFT_DEG, "faces": faces}
    return shape, truth


def bowed_plate() -> Tuple[object, dict]:
    """A 60 × 20 × 2 plate (x × y × z), corner at the origin, with one Ø4 through hole off centre at (12, 7) so
    that its pose is unique (a bare plate matches itself turned over). Its warpage is not modelled in the CAD:
    the structured-light simulation bends the scan (``slscan.sl_scan(..., bow=...)``)."""
    Part = _part()
    lx, ly, t = 60.0, 20.0, 2.0
    hole_d, hole = 4.0, (12.0, 7.0)
    shape = _solid(Part.makeBox(lx, ly, t).cut(Part.makeCylinder(hole_d / 2, t + 2, _V(hole[0], hole[1], -1.0))))
    faces = {"top": _one(_plane_facing(shape, (0, 0, 1)), "top"),
             "bottom": _one(_plane_facing(shape, (0, 0, -1)), "bottom"),
             "end_xneg": _one(_plane_facing(shape, (-1, 0, 0)), "-x"),
             "end_xpos": _one(_plane_facing(shape, (1, 0, 0)), "+x"),
             "side_yneg": _one(_plane_facing(shape, (0, -1, 0)), "-y"),
             "side_ypos": _one(_plane_facing(shape, (0, 1, 0)), "+y"),
             "hole": _one(_faces_where(shape, "Cylinder", lambda f: True), "hole")}
    return shape, {"length": lx, "width": ly, "thickness": t, "hole_diameter": hole_d, "hole_center": list(hole),
                   "faces": faces}


def pin_matrix() -> Tuple[object, dict]:
    """A 30 × 30 × 12 block with Ø2 × 3 pins along +z, +x, +y and at 30° to z (tilted towards +x), and Ø3
    blind bores 4 deep along -z (from the top), +x (from the x = 0 face), +y (from y = 0) and at 30° to z
    (tilted towards +y) — every axis and an oblique one, pins and bores."""
    Part = _part()
    FreeCAD = import_freecad()
    lx = ly = 30.0
    lz = 12.0
    pin_d, pin_l, bore_d, bore_l = 2.0, 3.0, 3.0, 4.0
    a = math.radians(30.0)
    shape = Part.makeBox(lx, ly, lz)
    tilt_pin = FreeCAD.Vector(math.sin(a), 0, math.cos(a))
    tilt_bore = FreeCAD.Vector(0, math.sin(a), -math.cos(a))
    emb = 1.5  # pins start this deep inside the block so the fuse is clean (the tilted pin's rim too)
    pins = {"pin_z": (_V(8, 8, lz - emb), _V(0, 0, 1), pin_l + emb),
            "pin_x": (_V(lx - emb, 8, 6), _V(1, 0, 0), pin_l + emb),
            "pin_y": (_V(8, ly - emb, 6), _V(0, 1, 0), pin_l + emb),
            "pin_30": (_V(20, 8, lz) - tilt_pin * emb, tilt_pin, pin_l + emb)}
    for base, axis, length in pins.values():
        shape = shape.fuse(Part.makeCylinder(pin_d / 2, length, base, axis))
    bores = {"bore_z": (_V(22, 22, lz + 1), _V(0, 0, -1), bore_l + 1),
             "bore_x": (_V(-1, 22, 6), _V(1, 0, 0), bore_l + 1),
             "bore_y": (_V(22, -1, 6), _V(0, 1, 0), bore_l + 1),
             "bore_30": (_V(8, 18, lz) - tilt_bore * 1.0, tilt_bore, bore_l + 1)}
    for base, axis, length in bores.values():
        shape = shape.cut(Part.makeCylinder(bore_d / 2, length, base, axis))
    shape = _solid(shape)

    def cyl(radius, axis):
        def test(f):
            ax = f.Surface.Axis
            return abs(f.Surface.Radius - radius) < 1e-6 and abs(abs(ax.dot(axis)) - 1) < 1e-9
        return test

    faces = {}
    for key, (base, axis, _) in pins.items():
        cands = _faces_where(shape, "Cylinder", cyl(pin_d / 2, axis))
        faces[key] = _one(cands, key)
        faces[key + "_end"] = _one(_plane_facing(shape, (axis.x, axis.y, axis.z), tol_deg=1e-3,
                                                 where=lambda f: f.Area < 4.0), key + " end")
    for key, (base, axis, _) in bores.items():
        faces[key] = _one(_faces_where(shape, "Cylinder", cyl(bore_d / 2, axis)), key)
        faces[key + "_floor"] = _one(_plane_facing(shape, (-axis.x, -axis.y, -axis.z), tol_deg=1e-3,
                                                   where=lambda f: 5.0 < f.Area < 8.0), key + " floor")
    big = lambda f: f.Area > 100.0  # noqa: E731
    for key, n in (("top", (0, 0, 1)), ("bottom", (0, 0, -1)), ("xneg", (-1, 0, 0)), ("xpos", (1, 0, 0)),
                   ("yneg", (0, -1, 0)), ("ypos", (0, 1, 0))):
        faces[key] = _one(_plane_facing(shape, n, tol_deg=1e-3, where=big), key)
    truth = {"length": lx, "width": ly, "height": lz, "pin_diameter": pin_d, "pin_length": pin_l,
             "bore_diameter": bore_d, "bore_depth": bore_l, "oblique_deg": 30.0, "faces": faces}
    return shape, truth


def thin_shell() -> Tuple[object, dict]:
    """A moulded open box 30 × 20 outside at its base, 10 tall, open at +z, with 0.8 mm walls and bottom. Like
    a moulded bucket both wall faces flare outward by 1° towards the opening (draft for a mould opening along
    z), so each wall is 0.8 mm thick measured horizontally at every height (0.8·cos 1° along its normal)."""
    lx, ly, h, wall = 30.0, 20.0, 10.0, 0.8
    outer = _drafted_block(lx, ly, h, -DRAFT_DEG)
    inner = _drafted_block(lx - 2 * wall, ly - 2 * wall, h, -DRAFT_DEG, wall, wall, wall)
    shape = _solid(outer.cut(inner))
    s = math.sin(math.radians(DRAFT_DEG))
    c = math.cos(math.radians(DRAFT_DEG))
    zc = lambda v: (lambda f: abs(f.CenterOfMass.z - v) < 1e-6)  # noqa: E731
    faces = {"rim": _one(_plane_facing(shape, (0, 0, 1), where=zc(h)), "rim"),
             "bottom": _one(_plane_facing(shape, (0, 0, -1)), "bottom"),
             "floor": _one(_plane_facing(shape, (0, 0, 1), where=zc(wall)), "floor")}
    for key, (nx, ny) in (("xneg", (-1, 0)), ("xpos", (1, 0)), ("yneg", (0, -1)), ("ypos", (0, 1))):
        faces["outer_" + key] = _one(_plane_facing(shape, (c * nx, c * ny, -s), tol_deg=0.05), "outer " + key)
        # the inner face of the same wall faces the cavity: the opposite horizontal direction, tilted up
        faces["inner_" + key] = _one(_plane_facing(shape, (-c * nx, -c * ny, s), tol_deg=0.05), "inner " + key)
    truth = {"length": lx, "width": ly, "height": h, "wall": wall, "bottom_thickness": wall,
             "draft_deg": DRAFT_DEG, "faces": faces}
    return shape, truth


PARTS: Dict[str, Callable[[], Tuple[object, dict]]] = {
    "gauge_block": gauge_block,
    "latching_lever": latching_lever,
    "din_rail_clip": din_rail_clip,
    "flange": flange,
    "thin_box": thin_box,
    "draft_box": draft_box,
    "bowed_plate": bowed_plate,
    "pin_matrix": pin_matrix,
    "thin_shell": thin_shell,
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
