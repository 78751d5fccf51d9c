"""One entry point for "the inspection plan of this part": :func:`load_plan`, used by the CLI, ``inspect_files``,
batch and the workbench's ``api`` (none of them keeps its own list of suffixes).

Plan sources, by file suffix (:data:`PLAN_SOURCES`): ``plan.json`` (:meth:`Plan.read`), a tabular protocol
``.csv``/``.txt``/``.xlsx``/``.xlsm`` (:mod:`.protocol`), the semantic PMI of a STEP AP242 ``.stp``/``.step``
(:mod:`.ap242`, OCP). A plan given explicitly wins; otherwise the plan comes from the CAD file itself: the AP242 PMI
of a STEP, or a plan reader registered for its suffix in :mod:`freecad_voxinspect.nominal.readers` (the FreeCAD
shell registers one for the "Inspection plan" group of an FCStd; this module never imports the shell). QIF is
written (``pmi --qif``), not read: a ``.qif`` plan is refused with that reason.

An explicit plan is checked against the CAD's faces (``faces``: counted from the CAD — STEP/BREP by OCP's
``MapShapes`` order, which is FreeCAD's, other formats through their registered ``faces`` reader —, or a count /
list of names the caller already knows, or None: a hand-written plan is taken as written and unknown faces are
reported per characteristic by the measurement, the way ``inspect_files`` has always done).
"""

from __future__ import annotations

from pathlib import Path

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.plan.model import Plan, validate_against_faces

STEP_SUFFIXES = (".step", ".stp")
PROTOCOL_SUFFIXES = (".csv", ".txt", ".xlsx", ".xlsm")
JSON_SUFFIXES = (".json",)
#: every plan file this loader reads, by kind
PLAN_SOURCES = {"plan.json": JSON_SUFFIXES, "protocol": PROTOCOL_SUFFIXES, "ap242": STEP_SUFFIXES}
#: ``faces=CAD`` (the default of :func:`load_plan`): count the faces of the CAD file
CAD = "cad"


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
    from freecad_voxinspect.nominal import readers

    return readers.face_count(spec)


def plan_kind(plan_path) -> str:
    """"plan.json" | "protocol" | "ap242" for a plan file; InputError for any other suffix."""
    suffix = Path(str(plan_path)).suffix.lower()
    for kind, suffixes in PLAN_SOURCES.items():
        if suffix in suffixes:
            return kind
    if suffix == ".qif":
        raise InputError("QIF plans are written (voxinspect pmi --qif), not read: give the protocol, plan.json or "
                         "the AP242 STEP it was made from", path=plan_path)
    raise InputError(f"unsupported plan file '{Path(str(plan_path)).suffix}' (use a protocol .csv/.txt/.xlsx/.xlsm, "
                     "plan.json or an AP242 .stp)", path=plan_path)


def read_plan_file(plan_path, face_names=None) -> Plan:
    """The plan in ``plan_path`` as written (``face_names``: names or a count, checked per protocol row)."""
    kind = plan_kind(plan_path)
    if kind == "plan.json":
        return Plan.read(Path(plan_path))
    if kind == "protocol":
        from freecad_voxinspect.plan.protocol import read_protocol

        return read_protocol(Path(plan_path), face_names=face_names)
    from freecad_voxinspect.plan.ap242 import read_ap242

    return read_ap242(plan_path)


def load_plan(cad_path, plan_path=None, *, faces=CAD) -> Plan:
    """The plan for ``cad_path``: from ``plan_path`` (any of :data:`PLAN_SOURCES`) or, without one, the AP242 PMI
    of a STEP / the plan a registered reader finds in the CAD file (the plan group of an FCStd).

    ``faces``: what an explicit plan is checked against — :data:`CAD` (default: the faces of ``cad_path``), a face
    count or list of names (``cad_path`` may then be None), or None (a protocol / plan.json taken as written;
    an AP242 plan is still checked against the CAD). A plan read from the CAD itself is checked only against a
    given count / list."""
    if plan_path is not None:
        pp = Path(plan_path)
        if not pp.is_file():
            raise InputError("no such plan file", path=plan_path)
        kind = plan_kind(pp)
        if faces is None and kind != "ap242":
            return read_plan_file(pp)
        n = cad_face_count(cad_path) if faces is None or faces == CAD else faces
        plan = read_plan_file(pp, face_names=n)
        return validate_against_faces(plan, n, path=plan_path)
    if cad_path is None:
        raise InputError("no plan file given", field="plan")
    plan = _plan_in_cad(cad_path)
    if faces is not None and faces != CAD:
        return validate_against_faces(plan, faces, path=cad_path)
    return plan


def _plan_in_cad(cad_path) -> Plan:
    """The plan a CAD file holds itself."""
    cp = Path(str(cad_path))
    suffix = cp.suffix.lower()
    if suffix in STEP_SUFFIXES:
        from freecad_voxinspect.plan.ap242 import read_ap242

        return read_ap242(cad_path)
    from freecad_voxinspect.nominal import readers

    fn = readers.find("plan", cad_path)
    if fn is not None:
        return fn(cad_path)
    if suffix == ".fcstd":
        raise readers.missing(cad_path)
    raise InputError(f"no plan given and a '{cp.suffix}' file holds none (give --plan protocol.csv, "
                     "or use a STEP with AP242 PMI or an FCStd with an inspection plan)", path=cad_path)
