"""The result objects and their make function: :func:`write_results` writes inspection results (the results.json
dict of ``freecad_voxinspect.pipeline.inspection``) into a FreeCAD document. Works headless.

One call of :func:`write_results` is one transaction, so a single Undo removes everything it did:
- a result group per scan/cavity (``App::DocumentObjectGroupPython``) holding the alignment, the face verdicts
  and their colours as properties (so headless runs keep them), and one ``App::FeaturePython`` result object per
  characteristic (``CharacteristicId``, ``Verdict``, ``Value``, ``Uncertainty``, ``Lower``, ``Upper``, ``Methods``
  JSON plus one float per method value), each with a 3D ``App::Annotation`` near its face (text:
  :mod:`~freecad_voxinspect.workbench.app.labels`);
- when a GUI is up, the GUI's ``"results"`` view hook (:mod:`~freecad_voxinspect.workbench.app.viewhooks`) attaches
  the view providers and colours the nominal object's faces by the worst verdict of their characteristics (a
  characteristic evaluated per feature instance colours each instance's faces by that instance's verdict;
  "info" — a basic/reference value, nothing decided — is neutral light blue and never hides another verdict).
Headless (no ViewObject) the same objects and properties are written; colours are applied when the document
is opened in the GUI (see :func:`apply_face_colors`).

Saved documents name the proxies by module path: ``ResultProxy`` / ``ResultGroupProxy`` stay importable from
``freecad_voxinspect.freecad.document`` and ``freecad_voxinspect.workbench.app.document`` (older files).
"""

from __future__ import annotations

import json
from pathlib import Path

import FreeCAD

from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.measure.decide import SEVERITY
from freecad_voxinspect.workbench.app import Stateless, settings, transaction, viewhooks
from freecad_voxinspect.workbench.app.labels import (
    VERDICTS,
    absolute_limits,
    annotation_text,
    face_index,
    face_verdicts,
    flatten_methods,
    worst_verdict,
)

RESULT_TYPE = "Result"
GROUP_TYPE = "ResultGroup"
NAN = float("nan")


def face_colors(verdicts: dict, n_faces: int, colors: dict | None = None) -> list:
    """Per-face RGBA floats in FreeCAD's face order; faces without a characteristic keep a neutral grey."""
    colors = colors or settings.verdict_colors()
    out = []
    for i in range(1, n_faces + 1):
        v = verdicts.get(f"Face{i}")
        rgb = colors[v] if v else settings.UNTOLERANCED_COLOR
        out.append((float(rgb[0]), float(rgb[1]), float(rgb[2]), 0.0))
    return out


def _num(x) -> float:
    return NAN if x is None else float(x)


# --------------------------------------------------------------------------------------------- proxies
class ResultProxy(Stateless):
    """Proxy of a result object (one characteristic's measurement and verdict); no recompute logic."""

    Type = "VoxInspect::" + RESULT_TYPE

    def __init__(self, obj):
        obj.Proxy = self

    def execute(self, obj):
        pass


class ResultGroupProxy(ResultProxy):
    """Proxy of a result group (one scan/cavity)."""

    Type = "VoxInspect::" + GROUP_TYPE


# --------------------------------------------------------------------------------------------- queries
def is_result(obj) -> bool:
    """True for a VoxInspect result object (also when its proxy module is missing)."""
    return getattr(obj, "VoxInspectType", None) == RESULT_TYPE


def is_result_group(obj) -> bool:
    """True for a VoxInspect result group."""
    return getattr(obj, "VoxInspectType", None) == GROUP_TYPE


def result_groups(doc, nominal_obj=None) -> list:
    """The result groups of ``doc`` (of ``nominal_obj`` only, if given), in creation order."""
    return [o for o in doc.Objects if is_result_group(o) and (nominal_obj is None or o.Nominal == nominal_obj)]


def results_of(group) -> list:
    """The result objects of a group, in characteristic order."""
    return [o for o in group.Group if is_result(o)]


def group_results(group) -> dict:
    """The results dict stored in the group (the inspect format)."""
    return json.loads(group.ResultsJson or "{}")


# --------------------------------------------------------------------------------------------- write-back
def _add(obj, kind: str, name: str, group: str, doc: str, value, readonly: bool = True):
    obj.addProperty(kind, name, group, doc)
    setattr(obj, name, value)
    if readonly:
        obj.setEditorMode(name, 1)


def face_anchor(shape, faces: list):
    """A point on the first existing face and its outward normal (for the annotation)."""
    for name in faces:
        try:
            idx = int(str(name)[4:]) - 1
        except ValueError:
            continue
        if 0 <= idx < len(shape.Faces):
            face = shape.Faces[idx]
            u0, u1, v0, v1 = face.ParameterRange
            if type(face.Surface).__name__ == "Plane":
                point = face.CenterOfMass
                u, v = face.Surface.parameter(point)
            else:
                u, v = 0.5 * (u0 + u1), 0.5 * (v0 + v1)
                point = face.valueAt(u, v)
            try:
                normal = face.normalAt(u, v)
            except Exception:  # noqa: BLE001 (degenerate parametrisation)
                normal = FreeCAD.Vector(0, 0, 1)
            return point, normal
    bb = shape.BoundBox
    return FreeCAD.Vector(bb.XMax, bb.YMax, bb.ZMax), FreeCAD.Vector(0, 0, 1)


def _remove_tree(doc, obj) -> None:
    for child in list(getattr(obj, "Group", [])):
        _remove_tree(doc, child)
    doc.removeObject(obj.Name)


def _matrix(rows) -> "FreeCAD.Matrix":
    m = FreeCAD.Matrix()
    if rows:
        flat = [float(x) for row in rows for x in row]
        if len(flat) == 16:
            m = FreeCAD.Matrix(*flat)
    return m


def write_results(doc, nominal_obj, results: dict, *, name: str | None = None, colors: dict | None = None,
                  deviation: tuple | None = None) -> list:
    """Write ``results`` (inspect format) into ``doc`` for ``nominal_obj`` in one transaction; returns the result
    objects in characteristic order. An earlier group of the same ``name`` (default: the scan's file stem) for
    the same object is replaced. ``deviation`` = (scan points in CAD coordinates, signed deviations) adds the
    scan coloured by deviation with a colour bar."""
    if not hasattr(nominal_obj, "Shape") or nominal_obj.Shape.isNull():
        raise VoxInspectError(f"{getattr(nominal_obj, 'Label', nominal_obj)}: not a part with a shape")
    chars = results.get("characteristics")
    if chars is None:
        raise VoxInspectError("results have no 'characteristics' (not the inspect format)")
    name = name or Path(str(results.get("scan") or "scan")).stem
    colors = colors or settings.verdict_colors()
    shape = nominal_obj.Shape
    n_faces = len(shape.Faces)
    verdicts = {f: v for f, v in face_verdicts(chars).items() if face_index(f, n_faces) is not None}
    fcolors = face_colors(verdicts, n_faces, colors)
    diag = shape.BoundBox.DiagonalLength or 1.0

    with transaction(doc, f"VoxInspect: results {name}"):
        for old in result_groups(doc, nominal_obj):
            if old.ResultName == name:
                _remove_tree(doc, old)
        group = doc.addObject("App::DocumentObjectGroupPython", "VoxInspectResults")
        ResultGroupProxy(group)
        group.Label = f"Results {name}"
        _add(group, "App::PropertyString", "VoxInspectType", "VoxInspect", "kind of VoxInspect object", GROUP_TYPE)
        _add(group, "App::PropertyString", "ResultName", "VoxInspect", "scan / cavity name", name)
        _add(group, "App::PropertyLinkGlobal", "Nominal", "VoxInspect", "the inspected part", nominal_obj)
        _add(group, "App::PropertyString", "Scan", "VoxInspect", "scan file", str(results.get("scan") or ""))
        _add(group, "App::PropertyString", "Part", "VoxInspect", "part name", str(results.get("part") or ""))
        _add(group, "App::PropertyInteger", "Points", "VoxInspect", "points in the scan", int(results.get("points") or 0))
        alignment = results.get("alignment") or {}
        _add(group, "App::PropertyMatrix", "AlignmentMatrix", "Alignment", "scan → CAD (4×4)",
             _matrix(alignment.get("matrix")))
        _add(group, "App::PropertyFloat", "AlignmentRms", "Alignment", "RMS of the fine alignment (mm)",
             _num(alignment.get("rms")))
        _add(group, "App::PropertyMap", "FaceVerdicts", "Verdicts", "worst verdict per face", dict(verdicts))
        _add(group, "App::PropertyColorList", "FaceColors", "Verdicts", "colour per face (face order)", fcolors)
        summary = {v: str(sum(1 for c in chars if c.get("verdict") == v)) for v in VERDICTS}
        _add(group, "App::PropertyMap", "Summary", "Verdicts", "characteristics per verdict", summary)
        _add(group, "App::PropertyString", "Worst", "Verdicts", "worst verdict of all characteristics",
             worst_verdict([c.get("verdict") for c in chars]))
        _add(group, "App::PropertyString", "ResultsJson", "VoxInspect", "the full results (inspect format)",
             json.dumps(results, default=float))
        _add(group, "App::PropertyStringList", "Warnings", "VoxInspect", "warnings of the inspection",
             [str(w) for w in results.get("warnings") or ()])
        notes = doc.addObject("App::DocumentObjectGroup", "VoxInspectNotes")
        notes.Label = f"Annotations {name}"
        group.addObject(notes)

        objs, slots = [], {}
        for ch in chars:  # notes anchored on the same face are stacked, never drawn on top of each other
            anchor = next((f for f in map(str, ch.get("features") or ()) if face_index(f, n_faces) is not None), "")
            slots[anchor] = slots.get(anchor, -1) + 1
            objs.append(_write_characteristic(doc, group, notes, nominal_obj, ch, name, colors, diag, slots[anchor]))
        if deviation is not None and len(deviation[0]):
            from freecad_voxinspect.workbench.app.deviation import write_deviation

            write_deviation(doc, group, name, shape, deviation[0], deviation[1])
        if FreeCAD.GuiUp:  # view providers and view colours: the GUI's decorator (headless: nothing)
            viewhooks.call("results", group, objs, notes, nominal_obj, fcolors, colors)
        doc.recompute()
    return objs


def _write_characteristic(doc, group, notes, nominal_obj, ch: dict, name: str, colors: dict, diag: float,
                          slot: int):
    shape = nominal_obj.Shape
    verdict = ch.get("verdict", "not measured")
    if verdict not in SEVERITY:
        raise VoxInspectError(f"characteristic {ch.get('id')}: unknown verdict '{verdict}'")
    features = [str(f) for f in ch.get("features") or ()]
    valid = [f for f in features if face_index(f, len(shape.Faces)) is not None]
    lo, hi = absolute_limits(ch)
    obj = doc.addObject("App::FeaturePython", "VoxInspectResult")
    ResultProxy(obj)
    obj.Label = f"{name} {ch.get('id')}"
    g = "Result"
    _add(obj, "App::PropertyString", "VoxInspectType", "VoxInspect", "kind of VoxInspect object", RESULT_TYPE)
    _add(obj, "App::PropertyString", "CharacteristicId", g, "characteristic id", str(ch.get("id")))
    _add(obj, "App::PropertyString", "Characteristic", g, "kind (distance, diameter, flatness, …)",
         str(ch.get("characteristic") or ""))
    _add(obj, "App::PropertyLinkSubListGlobal", "Features", g, "toleranced faces",
         [(nominal_obj, valid)] if valid else [])
    _add(obj, "App::PropertyStringList", "FeatureNames", g, "toleranced faces as in the plan", features)
    _add(obj, "App::PropertyStringList", "Datums", g, "datum references",
         [str(d) for d in (ch.get("datums") or ([ch["datum"]] if ch.get("datum") else []))])
    _add(obj, "App::PropertyString", "Verdict", g, "accept | reject | undecided | not measured | info", verdict)
    _add(obj, "App::PropertyFloat", "Value", g, "measured value (NaN: not measured)", _num(ch.get("value")))
    _add(obj, "App::PropertyFloat", "Uncertainty", g, "expanded uncertainty U (k = 2)", _num(ch.get("uncertainty")))
    _add(obj, "App::PropertyFloat", "Nominal", g, "nominal value", _num(ch.get("nominal")))
    _add(obj, "App::PropertyFloat", "Lower", g, "lower deviation as in the plan (NaN: none)", _num(ch.get("lower")))
    _add(obj, "App::PropertyFloat", "Upper", g, "upper deviation / zone as in the plan", _num(ch.get("upper")))
    _add(obj, "App::PropertyFloat", "LowerLimit", g, "absolute lower limit", lo)
    _add(obj, "App::PropertyFloat", "UpperLimit", g, "absolute upper limit", hi)
    _add(obj, "App::PropertyString", "Reason", g, "why (e.g. not measured: face occluded)", str(ch.get("reason") or ""))
    _add(obj, "App::PropertyInteger", "PointsUsed", g, "scan points used", int(ch.get("points_used") or 0))
    _add(obj, "App::PropertyString", "Instances", g, "per feature instance: features, value, uncertainty, "
         "verdict (JSON; empty when the characteristic is one feature)",
         json.dumps(ch.get("instances") or [], default=float))
    _add(obj, "App::PropertyString", "Scan", g, "scan / cavity name", name)
    methods = ch.get("methods") or {}
    _add(obj, "App::PropertyString", "Methods", "Methods", "all method values (JSON)", json.dumps(methods, default=float))
    taken = set(obj.PropertiesList)
    for prop, value in flatten_methods(methods).items():
        prop = prop if prop not in taken else "Method" + prop
        if prop in taken:
            continue
        _add(obj, "App::PropertyFloat", prop, "Methods", f"method value {prop}", value)
        taken.add(prop)
    group.addObject(obj)

    point, normal = face_anchor(shape, valid)
    note = doc.addObject("App::Annotation", "VoxInspectNote")
    note.Label = f"{name} {ch.get('id')} note"
    note.LabelText = [annotation_text(ch)]
    note.Position = point + normal * (0.04 * diag) + FreeCAD.Vector(0, 0, 0.022 * diag * slot)
    notes.addObject(note)
    _add(obj, "App::PropertyLinkGlobal", "Annotation", g, "the 3D annotation", note)
    return obj


def apply_face_colors(group) -> bool:
    """Colour the nominal object's faces from a group's stored ``FaceColors`` (GUI only); False headless."""
    nominal = group.Nominal
    if nominal is None or getattr(nominal, "ViewObject", None) is None:
        return False
    colors = [tuple(float(c) for c in rgba[:3]) + (0.0,) for rgba in group.FaceColors]
    if len(colors) != len(nominal.Shape.Faces):
        return False
    nominal.ViewObject.DiffuseColor = colors
    return True
