"""The inspection plan: what to measure on which CAD faces (:mod:`.model`), read from AP242 PMI
(:mod:`.ap242`, OCP), a tabular protocol (:mod:`.protocol`) or an FCStd document (the FreeCAD shell's
``plan_objects``), written as plan.json, CSV/XLSX or QIF 3.0 (:mod:`.qif`). :func:`load_plan` picks
the source for a CAD file. Nothing here imports FreeCAD or OCP at import time."""

from freecad_voxinspect.plan.model import (
    CHARACTERISTICS,
    DIMENSIONS,
    GEOMETRIC,
    Characteristic,
    Datum,
    DatumTarget,
    Plan,
    absolute_limits,
    normalise_characteristic,
    validate_against_faces,
)
from freecad_voxinspect.plan.load import cad_face_count, load_plan
from freecad_voxinspect.plan.protocol import read_protocol, write_protocol


def read_ap242(path) -> Plan:
    """The plan in a STEP AP242 file's semantic PMI (see :func:`freecad_voxinspect.plan.ap242.read_ap242`)."""
    from freecad_voxinspect.plan.ap242 import read_ap242 as _read

    return _read(path)


def write_qif(plan: Plan, path, nominal=None):
    """Write the plan as QIF 3.0 (see :func:`freecad_voxinspect.plan.qif.write_qif`)."""
    from freecad_voxinspect.plan.qif import write_qif as _write

    return _write(plan, path, nominal)


__all__ = ["CHARACTERISTICS", "DIMENSIONS", "GEOMETRIC", "Characteristic", "Datum", "DatumTarget", "Plan",
           "absolute_limits", "normalise_characteristic", "validate_against_faces", "load_plan", "cad_face_count",
           "read_protocol", "write_protocol", "read_ap242", "write_qif"]
