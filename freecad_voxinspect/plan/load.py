"""One entry point for "the inspection plan of this part": :func:`load_plan`.

A protocol (CSV/XLSX) or plan.json given explicitly wins; otherwise the plan comes from the CAD file
itself: the semantic PMI of a STEP, or the "Inspection plan" group of an FCStd (read through the
FreeCAD shell, imported only then). An explicit plan is checked against the CAD's faces, counted
the way FreeCAD numbers them (OCP's ``MapShapes`` order for STEP/BREP, ``Shape.Faces`` otherwise).
"""

from __future__ import annotations

from pathlib import Path

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.plan.model import Plan, validate_against_faces

STEP_SUFFIXES = (".step", ".stp")
PROTOCOL_SUFFIXES = (".csv", ".txt", ".xlsx", ".xlsm")


def cad_face_count(cad_path) -> int:
    """Number of faces of the CAD part (``Face1…FaceN``)."""
    spec = str(cad_path)
    p = Path(spec)
    suffix = p.suffix.lower()
    if suffix in STEP_SUFFIXES + (".brep", ".brp"):
        if not p.is_file():
            raise InputError("no such file", path=cad_path)
        from OCP.TopAbs import TopAbs_FACE
        from OCP.TopExp import TopExp
        from OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as IMap

        if suffix in STEP_SUFFIXES:
            from OCP.IFSelect import IFSelect_RetDone
            from OCP.STEPControl import STEPControl_Reader

            from freecad_voxinspect.common.cadguard import guard
            from freecad_voxinspect.plan.p21 import P21File

            p21 = P21File(p)  # clear errors for a non-STEP / truncated file
            guard(p, "step", p21)  # damaged files that would end this process: an InputError
            reader = STEPControl_Reader()
            if reader.ReadFile(str(p)) != IFSelect_RetDone:
                raise InputError("OpenCASCADE cannot read this STEP file", path=cad_path)
            reader.TransferRoots()
            shape = reader.OneShape()
        else:
            from OCP.BRep import BRep_Builder
            from OCP.BRepTools import BRepTools
            from OCP.TopoDS import TopoDS_Shape

            from freecad_voxinspect.common.cadguard import guard

            guard(p, "brep")
            shape = TopoDS_Shape()
            if not BRepTools.Read_s(shape, str(p), BRep_Builder()):
                raise InputError("not a readable BREP file", path=cad_path)
        m = IMap()
        TopExp.MapShapes_s(shape, TopAbs_FACE, m)
        return m.Size()
    from freecad_voxinspect.workbench.app.shapes import load_shape

    return len(load_shape(spec).Faces)


def load_plan(cad_path, plan_path=None, *, faces: int | None = None) -> Plan:
    """The plan for ``cad_path``: from ``plan_path`` (``.csv``/``.xlsx``/``.json``, checked against the
    CAD's faces) or, without one, the AP242 PMI of a STEP / the plan group of an FCStd. ``faces``: the face
    count to check against when the part is not (only) a file, e.g. an object of a FreeCAD document."""
    if plan_path is not None:
        pp = Path(plan_path)
        if not pp.is_file():
            raise InputError("no such plan file", path=plan_path)
        suffix = pp.suffix.lower()
        n = cad_face_count(cad_path) if faces is None else int(faces)
        if suffix == ".json":
            plan = Plan.read(pp)
        elif suffix in PROTOCOL_SUFFIXES:
            from freecad_voxinspect.plan.protocol import read_protocol

            plan = read_protocol(pp, face_names=n)
        elif suffix in STEP_SUFFIXES:
            from freecad_voxinspect.plan.ap242 import read_ap242

            plan = read_ap242(pp)
        else:
            raise InputError(f"unknown plan format '{pp.suffix}' (use .csv, .xlsx, .json or an AP242 .stp)",
                             path=plan_path)
        return validate_against_faces(plan, n, path=plan_path)
    cp = Path(str(cad_path))
    suffix = cp.suffix.lower()
    if suffix in STEP_SUFFIXES:
        from freecad_voxinspect.plan.ap242 import read_ap242

        return read_ap242(cad_path)
    if suffix == ".fcstd":
        from freecad_voxinspect.common.cadguard import guard
        from freecad_voxinspect.workbench.app.plan_objects import read_fcstd_plan

        if cp.is_file():
            guard(cp, "fcstd")  # entity bombs, crashes and hangs of FreeCAD's reader become an InputError
        return read_fcstd_plan(cad_path)
    raise InputError(f"no plan given and a '{cp.suffix}' file holds none (give --plan protocol.csv, "
                     "or use a STEP with AP242 PMI or an FCStd with an inspection plan)", path=cad_path)
