"""CAD shapes in, :class:`~freecad_voxinspect.nominal.faces.Nominal` out: the FreeCAD side of the nominal model.

Design: FreeCAD is asked only for what it alone knows (surface type and parameters, face orientation,
area, adjacency, a conforming tessellation); everything is converted at once into plain numpy data so the
core never sees a FreeCAD object. Normals are made *outward* from the face's own ``normalAt`` (which
honours ``Orientation == 'Reversed'``), checked by majority vote on the largest triangles, and every
triangle is re-wound to agree with the analytic outward normal. STEP goes through ``Part.read`` only
(``Import.insert`` segfaults headless on real files).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Optional

import numpy as np

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.workbench.app import import_freecad
from freecad_voxinspect.nominal.faces import Nominal, NominalFace


STEP_SUFFIXES = (".step", ".stp")
BREP_SUFFIXES = (".brep", ".brp")
IGES_SUFFIXES = (".iges", ".igs")
FCSTD_SUFFIXES = (".fcstd",)
BUILTIN_PREFIX = "builtin:"

_KIND_BY_SURFACE = {"Plane": "plane", "Cylinder": "cylinder", "Cone": "cone", "Sphere": "sphere",
                    "Toroid": "torus"}


def _part():
    import_freecad()
    import Part

    return Part


# --------------------------------------------------------------------------------------------- loading
def load_shape(path, object_name: Optional[str] = None):
    """Read a STEP/STP, BREP, IGES or FCStd file (or ``builtin:NAME``) into a ``Part.Shape``; InputError if unusable."""
    spec = str(path)
    if spec.startswith(BUILTIN_PREFIX):
        from freecad_voxinspect.workbench.app.parts import build_part

        return build_part(spec[len(BUILTIN_PREFIX):])[0]
    p = Path(spec)
    if not p.exists():
        raise InputError("file not found", path=p)
    if not p.is_file() or not os.access(p, os.R_OK):
        raise InputError("not a readable file", path=p)
    suffix = p.suffix.lower()
    if suffix in FCSTD_SUFFIXES:
        shape = _load_fcstd(p, object_name)
    elif suffix in STEP_SUFFIXES + BREP_SUFFIXES + IGES_SUFFIXES:
        shape = _read_cad(p, suffix)
    else:
        raise InputError(f"unsupported CAD format '{p.suffix}' (use .step/.stp, .FCStd, .brep/.brp or .iges/.igs)",
                         path=p)
    if shape is None or shape.isNull() or len(shape.Faces) == 0:
        raise InputError("the CAD file contains no faces (tessellated-only or empty model?)", path=p)
    return shape


def _read_cad(p: Path, suffix: str):
    Part = _part()
    if suffix in STEP_SUFFIXES + IGES_SUFFIXES:
        with open(p, "rb") as fh:
            head = fh.read(256).lstrip()
        if suffix in STEP_SUFFIXES and not head.upper().startswith(b"ISO-10303-21"):
            raise InputError("not a STEP file (missing 'ISO-10303-21' header)", path=p)
        if suffix in STEP_SUFFIXES:
            with open(p, "rb") as fh:
                fh.seek(max(0, p.stat().st_size - 4096))
                tail = fh.read()
            if b"END-ISO-10303-21" not in tail.upper():
                raise InputError("truncated STEP file (no 'END-ISO-10303-21;' at the end)", path=p)
    from freecad_voxinspect.common.cadguard import guard

    guard(p, "freecad")  # a file that would end this process is an InputError instead
    try:
        shape = Part.read(str(p))
    except Exception as exc:  # FreeCAD raises RuntimeError / Part.OCCError with a terse text
        raise InputError(f"cannot read CAD file ({exc})", path=p) from None
    return shape


def _load_fcstd(p: Path, object_name: Optional[str]):
    FreeCAD = import_freecad()
    Part = _part()
    doc, opened_here = None, False
    for d in FreeCAD.listDocuments().values():
        try:
            if d.FileName and os.path.samefile(d.FileName, str(p)):
                doc = d
        except OSError:
            continue
    if doc is None:
        from freecad_voxinspect.common.cadguard import guard

        guard(p, "fcstd")  # entity bombs, crashes and hangs of FreeCAD's reader become an InputError
        try:
            try:
                doc = FreeCAD.openDocument(str(p), True)
            except TypeError:
                doc = FreeCAD.openDocument(str(p))
        except Exception as exc:
            raise InputError(f"cannot open FreeCAD document ({exc})", path=p) from None
        opened_here = True
    try:
        candidates = []
        for obj in doc.Objects:
            if not obj.isDerivedFrom("Part::Feature"):
                continue
            try:
                shape = Part.getShape(obj) if hasattr(Part, "getShape") else obj.Shape
            except Exception:
                shape = obj.Shape
            if shape.isNull() or not shape.Solids:
                continue
            visible = bool(getattr(obj, "Visibility", True))
            candidates.append((obj.Name, obj.Label, visible, abs(shape.Volume), shape))
        if object_name is not None:
            chosen = [c for c in candidates if object_name in (c[0], c[1])]
            if not chosen:
                names = ", ".join(c[0] for c in candidates) or "none"
                raise InputError(f"no solid object '{object_name}' (solid objects: {names})", path=p)
        else:
            chosen = [c for c in candidates if c[2]] or candidates
            if not chosen:
                raise InputError("the FreeCAD document contains no solid Part object", path=p)
        best = max(chosen, key=lambda c: c[3])
        return best[4].copy()
    finally:
        if opened_here:
            FreeCAD.closeDocument(doc.Name)


# ----------------------------------------------------------------------------------------- conversion
def _vec(v) -> np.ndarray:
    return np.array([v.x, v.y, v.z], dtype=float)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def _bbox(shape) -> np.ndarray:
    """FreeCAD's axis-aligned box (2,3): exact for planes/cylinders, possibly loose for curved or free-form faces."""
    bb = shape.BoundBox
    return np.array([[bb.XMin, bb.YMin, bb.ZMin], [bb.XMax, bb.YMax, bb.ZMax]], dtype=float)


def _tight_bbox(box: np.ndarray, vertices: np.ndarray, deflection: float) -> np.ndarray:
    """Shrink a (possibly loose) box to the tessellation's extent padded by the deflection (still a superset)."""
    if len(vertices) == 0:
        return box
    lo = np.maximum(box[0], vertices.min(axis=0) - deflection)
    hi = np.minimum(box[1], vertices.max(axis=0) + deflection)
    return np.array([np.minimum(lo, hi), np.maximum(lo, hi)])


def _radial(points: np.ndarray, axis: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Unit vectors from the axis (through ``base``) to ``points``, perpendicular to it."""
    w = points - base
    r = w - np.outer(w @ axis, axis)
    n = np.linalg.norm(r, axis=-1, keepdims=True)
    return r / np.where(n > 0, n, 1.0)


def natural_normals(kind: str, params: dict, points: np.ndarray) -> Optional[np.ndarray]:
    """Unsigned analytic normals (plane axis, radial for cylinder/sphere/cone/torus) at ``points``; None for other."""
    points = np.atleast_2d(points)
    if kind == "plane":
        return np.broadcast_to(params["normal"], points.shape).copy()
    if kind == "cylinder":
        return _radial(points, params["axis"], params["center"])
    if kind == "sphere":
        return _unit_rows(points - params["center"])
    if kind == "cone":
        a, alpha = params["axis"], params["half_angle"]
        r = _radial(points, a, params["apex"])
        return math.cos(alpha) * r - math.sin(alpha) * a
    if kind == "torus":
        a, c = params["axis"], params["center"]
        m = c + params["major_radius"] * _radial(points, a, c)
        return _unit_rows(points - m)
    return None


def _unit_rows(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.where(n > 0, n, 1.0)


def _face_normal_at(face, point: np.ndarray) -> Optional[np.ndarray]:
    """FreeCAD's oriented normal of ``face`` at the surface parameters of ``point`` (None if undefined)."""
    FreeCAD = import_freecad()
    try:
        u, v = face.Surface.parameter(FreeCAD.Vector(*point))
        n = _vec(face.normalAt(u, v))
    except Exception:
        return None
    norm = np.linalg.norm(n)
    return n / norm if norm > 0 and np.all(np.isfinite(n)) else None


def _tessellation(face, deflection: float):
    verts, tris = face.tessellate(deflection)
    v = np.array([[p.x, p.y, p.z] for p in verts], dtype=float).reshape(-1, 3)
    t = np.array(tris, dtype=np.int64).reshape(-1, 3)
    if len(t):
        cross = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
        area2 = np.linalg.norm(cross, axis=1)
        keep = area2 > 1e-14 * max(1.0, float(np.max(area2)))
        t, cross, area2 = t[keep], cross[keep], area2[keep]
        normals = cross / area2[:, None]
    else:
        normals = np.zeros((0, 3))
    return v, t, normals


def _face_params(face, kind: str) -> dict:
    """Analytic parameters (orientation-free part) of the face's surface."""
    S = face.Surface
    com = _vec(face.CenterOfMass)
    if kind == "plane":
        n = _unit(_vec(S.Axis))
        base = _vec(S.Position)
        return {"normal": n, "point": com - n * float((com - base) @ n)}
    if kind in ("cylinder", "sphere"):
        c0 = _vec(S.Center)
        if kind == "sphere":
            return {"center": c0, "radius": float(S.Radius)}
        a = _unit(_vec(S.Axis))
        return {"axis": a, "center": c0 + a * float((com - c0) @ a), "radius": float(S.Radius)}
    if kind == "cone":
        a = _unit(_vec(S.Axis))
        apex = _vec(S.Apex)
        if float((com - apex) @ a) < 0:
            a = -a
        return {"axis": a, "apex": apex, "half_angle": abs(float(S.SemiAngle))}
    if kind == "torus":
        return {"axis": _unit(_vec(S.Axis)), "center": _vec(S.Center), "major_radius": float(S.MajorRadius),
                "minor_radius": float(S.MinorRadius)}
    return {}


def _orientation_sign(face, kind: str, params: dict, v, t, tri_normals, flip: float) -> float:
    """+1 if the unsigned analytic normal is outward, -1 if not: majority vote of ``normalAt`` on big triangles."""
    if len(t) == 0:
        return 1.0 if face.Orientation != "Reversed" else -1.0
    area = np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
    order = np.argsort(-area)[:5]
    cent = v[t[order]].mean(axis=1)
    natural = natural_normals(kind, params, cent)
    votes = 0.0
    for k, c in enumerate(cent):
        n = _face_normal_at(face, c)
        if n is not None:
            votes += math.copysign(1.0, float(n @ natural[k]))
    if votes == 0.0:
        votes = 1.0 if face.Orientation != "Reversed" else -1.0
    return math.copysign(1.0, votes) * flip


def _winding_sign(face, v, t, tri_n) -> float:
    """+1 if the tessellation's winding agrees with FreeCAD's oriented ``normalAt`` (majority of big triangles)."""
    if len(t) == 0:
        return 1.0
    area = np.linalg.norm(np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]]), axis=1)
    order = np.argsort(-area)[:5]
    votes = 0.0
    for k in order:
        n = _face_normal_at(face, v[t[k]].mean(axis=0))
        if n is not None:
            votes += math.copysign(1.0, float(n @ tri_n[k]))
    return -1.0 if votes < 0 else 1.0


def _nominal_face(face, index: int, deflection: float, neighbours: tuple, flip: float, bbox) -> NominalFace:
    surface_type = type(face.Surface).__name__
    kind = _KIND_BY_SURFACE.get(surface_type, "other")
    v, t, tri_n = _tessellation(face, deflection)
    params = _face_params(face, kind)
    if kind != "other":
        sign = _orientation_sign(face, kind, params, v, t, tri_n, flip)
        if kind == "plane":
            params["normal"] = params["normal"] * sign
            params["offset"] = float(params["normal"] @ params["point"])
        else:
            params["convex"] = bool(sign > 0)
        ref = natural_normals(kind, params, v[t].mean(axis=1)) * (1.0 if kind == "plane" else sign) \
            if len(t) else np.zeros((0, 3))
    else:  # BRepMesh winds a face's triangles consistently: one vote on the largest ones decides for all
        sign = _winding_sign(face, v, t, tri_n) * flip
        ref = tri_n * sign
    if len(t):
        wrong = np.einsum("ij,ij->i", tri_n, ref) < 0
        if np.any(wrong):
            t = t.copy()
            t[wrong] = t[wrong][:, [0, 2, 1]]
            tri_n = tri_n.copy()
            tri_n[wrong] *= -1.0
    return NominalFace(name=f"Face{index}", kind=kind, params=params, area=float(face.Area),
                       bbox=_tight_bbox(bbox, v, deflection),
                       neighbours=neighbours, vertices=v, triangles=t, triangle_normals=tri_n)


def _adjacency(faces) -> list:
    """For each face, the sorted 0-based indices of the other faces that share one of its edges."""
    by_hash: dict = {}
    for i, f in enumerate(faces):
        for e in f.Edges:
            if getattr(e, "Degenerated", False):
                continue
            by_hash.setdefault(e.hashCode(), []).append((i, e))
    neigh = [set() for _ in faces]
    for entries in by_hash.values():
        for a in range(len(entries)):
            for b in range(a + 1, len(entries)):
                (i, ei), (j, ej) = entries[a], entries[b]
                if i != j and ei.isSame(ej):
                    neigh[i].add(j)
                    neigh[j].add(i)
    return [sorted(n) for n in neigh]


def nominal_from_shape(shape, name: str = "part", deflection: float = 0.02) -> Nominal:
    """Convert a ``Part.Shape`` into a :class:`Nominal` (faces ``FaceN`` in ``shape.Faces`` order, outward normals)."""
    if shape is None or shape.isNull() or len(shape.Faces) == 0:
        raise InputError(f"shape '{name}' has no faces")
    if not deflection > 0:
        raise InputError(f"deflection must be > 0 (got {deflection})", field="deflection")
    shape = shape.copy()  # without its triangulation: exact bounding boxes, and the caller's shape is untouched
    solids = list(shape.Solids)
    volume = float(sum(s.Volume for s in solids))
    flip = -1.0 if solids and volume < 0 else 1.0
    if solids:
        w = np.array([abs(s.Volume) for s in solids])
        com = np.sum([_vec(s.CenterOfMass) * wi for s, wi in zip(solids, w)], axis=0) / max(w.sum(), 1e-300)
    else:
        com = _vec(shape.CenterOfMass) if hasattr(shape, "CenterOfMass") else _bbox(shape).mean(axis=0)
    faces = list(shape.Faces)
    # boxes before meshing (OCC pads the boxes of meshed faces by the deflection)
    boxes = [_bbox(f) for f in faces]
    try:
        shape.tessellate(deflection)  # mesh the whole shape first so that face meshes share their edges
    except Exception:
        pass
    neigh = _adjacency(faces)
    nfaces = tuple(_nominal_face(f, i + 1, deflection, tuple(f"Face{j + 1}" for j in neigh[i]), flip, boxes[i])
                   for i, f in enumerate(faces))
    part_box = np.array([np.min([f.bbox[0] for f in nfaces], axis=0), np.max([f.bbox[1] for f in nfaces], axis=0)])
    return Nominal(name=name, faces=nfaces, volume=abs(volume), center_of_mass=np.asarray(com, dtype=float),
                   bbox=part_box)


def load_nominal(path, object_name: Optional[str] = None, deflection: float = 0.02) -> Nominal:
    """:func:`load_shape` then :func:`nominal_from_shape`, named after the file stem (or the builtin part)."""
    spec = str(path)
    name = spec[len(BUILTIN_PREFIX):] if spec.startswith(BUILTIN_PREFIX) else Path(spec).stem
    return nominal_from_shape(load_shape(path, object_name=object_name), name=name, deflection=deflection)


# ------------------------------------------------------------------------- the readers the core calls
# (registered, lazily bound, by ``workbench.app.register_readers`` when the shell's package is imported)
def _face_count(path) -> int:
    """Faces ``Face1…FaceN`` of a CAD file in FreeCAD's numbering (``Shape.Faces``)."""
    return len(load_shape(path).Faces)


def _fcstd_plan(path):
    """The plan in an FCStd's "Inspection plan" group (guarded read: entity bombs, crashes and hangs of
    FreeCAD's reader become an InputError)."""
    from freecad_voxinspect.common.cadguard import guard
    from freecad_voxinspect.workbench.app.plan_objects import read_fcstd_plan

    p = Path(str(path))
    if p.is_file():
        guard(p, "fcstd")
    return read_fcstd_plan(path)


def _child_read(reader: str, path: str) -> int:
    """The guarded child read of :mod:`~freecad_voxinspect.common.cadguard`: read ``path`` as this process would."""
    FreeCAD = import_freecad()
    Part = _part()
    if reader == "freecad":
        return len(Part.read(path).Faces)
    try:
        doc = FreeCAD.openDocument(path, True)
    except TypeError:
        doc = FreeCAD.openDocument(path)
    n = sum(len(o.Shape.Faces) for o in doc.Objects if o.isDerivedFrom("Part::Feature"))
    FreeCAD.closeDocument(doc.Name)
    return n
