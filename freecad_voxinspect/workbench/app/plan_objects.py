"""The inspection plan inside a FreeCAD document: an "Inspection plan" group (``App::DocumentObjectGroup``)
holding one ``App::FeaturePython`` per characteristic and one per datum.

Characteristic objects carry ``CharacteristicId``, ``Characteristic``, ``Nominal``, ``Lower``, ``Upper``
(NaN where the plan has none), ``Features`` (``App::PropertyLinkSubList`` to faces of the nominal
object) plus ``FeatureNames`` (the plan's face names, in order), ``Datums``, ``Modifiers``, ``Basic``
and ``CharacteristicLabel`` (the PMI label; the object's own ``Label`` is a display name FreeCAD keeps
unique). Datum objects carry ``DatumLabel``, ``Features``/``FeatureNames`` and ``Targets`` (JSON).

Everything is plain properties, so the plan works headless (no ViewObject) and survives FCStd
save/load even where this module cannot be imported; the proxy class lives here (importable by
module path at load time) and keeps no state (``__getstate__``/``dumps`` return None, for FreeCAD 0.20
and 1.x). Writers run inside one document transaction, aborted on failure.
"""

from __future__ import annotations

import json
import math

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.workbench.app import Stateless, import_freecad, transaction
from freecad_voxinspect.plan.model import Characteristic, Datum, DatumTarget, Plan, validate_against_faces

GROUP_NAME = "InspectionPlan"
GROUP_LABEL = "Inspection plan"
CHAR_TYPE = "PlanCharacteristic"
DATUM_TYPE = "PlanDatum"
GROUP_TYPE = "InspectionPlan"
NAN = float("nan")


class PlanObjectProxy(Stateless):
    """Proxy of a plan characteristic or datum: no recompute logic, no state."""

    Type = "VoxInspect::PlanObject"

    def __init__(self, obj=None):
        if obj is not None:
            obj.Proxy = self

    def execute(self, obj):
        pass

    def onChanged(self, obj, prop):
        pass


def _add(obj, kind: str, name: str, doc: str, value, group: str = "Inspection plan") -> None:
    if name not in obj.PropertiesList:
        obj.addProperty(kind, name, group, doc)
    setattr(obj, name, value)


def _f(x) -> float:
    return NAN if x is None else float(x)


def _opt(x: float):
    return None if x is None or (isinstance(x, float) and math.isnan(x)) else float(x)


def _face_count(nominal_obj) -> int:
    shape = getattr(nominal_obj, "Shape", None)
    if shape is None:
        raise InputError(f"object '{nominal_obj.Label}' has no shape to attach an inspection plan to")
    return len(shape.Faces)


def plan_group(doc, create: bool = False):
    """The document's "Inspection plan" group (created if ``create``), or None."""
    for o in doc.Objects:
        if getattr(o, "VoxInspectType", None) == GROUP_TYPE:
            return o
    if not create:
        return None
    group = doc.addObject("App::DocumentObjectGroup", GROUP_NAME)
    group.Label = GROUP_LABEL
    _add(group, "App::PropertyString", "VoxInspectType", "kind of VoxInspect object", GROUP_TYPE)
    group.setEditorMode("VoxInspectType", 1)
    return group


def _set_group_info(group, nominal_obj, plan: Plan | None) -> None:
    _add(group, "App::PropertyLink", "NominalObject", "the part the plan is about", nominal_obj)
    if plan is not None:
        _add(group, "App::PropertyString", "Source", "where the plan came from (AP242, csv, xlsx, …)", plan.source)
        _add(group, "App::PropertyString", "Part", "part name", plan.part)


def _links(nominal_obj, names) -> list:
    return [(nominal_obj, list(names))] if names else []


def _new_characteristic(doc, group, nominal_obj, ch: Characteristic):
    obj = doc.addObject("App::FeaturePython", "PlanCharacteristic")
    PlanObjectProxy(obj)
    obj.Label = f"{ch.id} {ch.characteristic}"
    _add(obj, "App::PropertyString", "VoxInspectType", "kind of VoxInspect object", CHAR_TYPE)
    _add(obj, "App::PropertyString", "CharacteristicId", "characteristic id", ch.id)
    _add(obj, "App::PropertyString", "Characteristic", "distance, diameter, flatness, …", ch.characteristic)
    _add(obj, "App::PropertyFloat", "Nominal", "nominal (mm or degrees; 0 for geometric tolerances)", ch.nominal)
    _add(obj, "App::PropertyFloat", "Lower", "lower deviation from nominal (NaN: none)", _f(ch.lower))
    _add(obj, "App::PropertyFloat", "Upper", "upper deviation / zone width (NaN: none)", _f(ch.upper))
    _add(obj, "App::PropertyLinkSubList", "Features", "toleranced faces of the nominal object",
         _links(nominal_obj, ch.features))
    _add(obj, "App::PropertyStringList", "FeatureNames", "toleranced faces as named in the plan", list(ch.features))
    _add(obj, "App::PropertyStringList", "Datums", "datum reference frame (A, B(M), A-B, or a face)", list(ch.datums))
    _add(obj, "App::PropertyStringList", "Modifiers", "tolerance modifiers (M, L, all_around, …)", list(ch.modifiers))
    _add(obj, "App::PropertyBool", "Basic", "basic (theoretically exact) dimension", ch.basic)
    _add(obj, "App::PropertyString", "CharacteristicLabel", "label from the PMI / protocol", ch.label)
    obj.setEditorMode("VoxInspectType", 1)
    group.addObject(obj)
    return obj


def _new_datum(doc, group, nominal_obj, d: Datum):
    obj = doc.addObject("App::FeaturePython", "PlanDatum")
    PlanObjectProxy(obj)
    obj.Label = f"Datum {d.label}"
    _add(obj, "App::PropertyString", "VoxInspectType", "kind of VoxInspect object", DATUM_TYPE)
    _add(obj, "App::PropertyString", "DatumLabel", "datum label", d.label)
    _add(obj, "App::PropertyLinkSubList", "Features", "faces of the datum feature", _links(nominal_obj, d.features))
    _add(obj, "App::PropertyStringList", "FeatureNames", "datum faces as named in the plan", list(d.features))
    _add(obj, "App::PropertyString", "Targets", "datum targets (JSON)", json.dumps([t.to_dict() for t in d.targets]))
    obj.setEditorMode("VoxInspectType", 1)
    group.addObject(obj)
    return obj


def _members(group, kind: str) -> list:
    return [o for o in group.Group if getattr(o, "VoxInspectType", None) == kind]


def write_plan(doc, nominal_obj, plan: Plan):
    """Replace the document's inspection plan by ``plan`` (faces checked against ``nominal_obj``);
    returns the group. One transaction: on any error nothing changes."""
    validate_against_faces(plan, _face_count(nominal_obj))
    with transaction(doc, "VoxInspect: inspection plan"):
        group = plan_group(doc, create=True)
        for o in list(group.Group):
            group.removeObject(o)
            doc.removeObject(o.Name)
        _set_group_info(group, nominal_obj, plan)
        for ch in plan.characteristics:
            _new_characteristic(doc, group, nominal_obj, ch)
        for d in plan.datums:
            _new_datum(doc, group, nominal_obj, d)
        doc.recompute()
    return group


def add_characteristic(doc, nominal_obj, ch: Characteristic):
    """Add one characteristic to the plan (creating the group if needed); InputError if the id exists
    or a face is unknown. Returns the new object."""
    validate_against_faces(Plan("fcstd", "mm", (ch,), ()), _face_count(nominal_obj))
    group = plan_group(doc)
    if group is not None and any(o.CharacteristicId == ch.id for o in _members(group, CHAR_TYPE)):
        raise InputError(f"the inspection plan already has a characteristic '{ch.id}'", field="id")
    with transaction(doc, f"VoxInspect: add {ch.id}"):
        group = plan_group(doc, create=True)
        if "NominalObject" not in group.PropertiesList or group.NominalObject is None:
            _set_group_info(group, nominal_obj, None)
        obj = _new_characteristic(doc, group, nominal_obj, ch)
        doc.recompute()
    return obj


def remove_characteristic(doc, characteristic) -> None:
    """Remove a characteristic (its id, or its object) from the plan; InputError if there is none."""
    group = plan_group(doc)
    ident = characteristic if isinstance(characteristic, str) else getattr(characteristic, "CharacteristicId", None)
    objs = [o for o in _members(group, CHAR_TYPE) if o.CharacteristicId == ident] if group is not None else []
    if not objs:
        raise InputError(f"the inspection plan has no characteristic '{ident}'", field="id")
    with transaction(doc, f"VoxInspect: remove {ident}"):
        for o in objs:
            group.removeObject(o)
            doc.removeObject(o.Name)
        doc.recompute()


def characteristic_objects(doc) -> list:
    """The characteristic objects of the plan, in plan order."""
    group = plan_group(doc)
    return _members(group, CHAR_TYPE) if group is not None else []


def _names(obj) -> tuple:
    names = tuple(getattr(obj, "FeatureNames", ()) or ())
    if names:
        return names
    out = []
    for _linked, subs in obj.Features or ():
        out.extend(subs if isinstance(subs, (list, tuple)) else (subs,))
    return tuple(out)


def read_plan(doc) -> Plan | None:
    """The document's inspection plan (source ``fcstd``), or None if it has no "Inspection plan" group."""
    group = plan_group(doc)
    if group is None:
        return None
    chars = []
    for o in _members(group, CHAR_TYPE):
        chars.append(Characteristic(id=o.CharacteristicId, characteristic=o.Characteristic, features=_names(o),
                                    nominal=o.Nominal, lower=_opt(o.Lower), upper=_opt(o.Upper),
                                    datums=tuple(getattr(o, "Datums", ()) or ()),
                                    modifiers=tuple(getattr(o, "Modifiers", ()) or ()),
                                    basic=bool(getattr(o, "Basic", False)),
                                    label=getattr(o, "CharacteristicLabel", "") or ""))
    datums = []
    for o in _members(group, DATUM_TYPE):
        targets = tuple(DatumTarget.from_dict(t) for t in json.loads(getattr(o, "Targets", "") or "[]"))
        datums.append(Datum(label=o.DatumLabel, features=_names(o), targets=targets))
    part = getattr(group, "Part", "") or ""
    return Plan(source="fcstd", units="mm", characteristics=tuple(chars), datums=tuple(datums), part=part)


def nominal_object(doc):
    """The nominal object the plan is attached to (None if unknown)."""
    group = plan_group(doc)
    return getattr(group, "NominalObject", None) if group is not None else None


def read_fcstd_plan(path) -> Plan:
    """Open an FCStd (hidden, headless-safe), read its plan and close it; InputError if it has none."""
    from pathlib import Path

    FreeCAD = import_freecad()
    p = Path(path)
    if not p.is_file():
        raise InputError("no such file", path=path)
    try:
        try:
            doc = FreeCAD.openDocument(str(p), True)  # hidden (FreeCAD >= 0.19)
        except TypeError:
            doc = FreeCAD.openDocument(str(p))
    except Exception as exc:  # FreeCAD raises plain exceptions for unreadable files
        raise InputError(f"FreeCAD cannot open this document ({exc})", path=path) from None
    try:
        plan = read_plan(doc)
    finally:
        FreeCAD.closeDocument(doc.Name)
    if plan is None:
        raise InputError("the document has no 'Inspection plan' group", path=path)
    return plan

