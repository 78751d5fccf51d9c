"""Semantic PMI of a STEP AP242 file → :class:`~freecad_voxinspect.plan.model.Plan` (OCP, never FreeCAD).

Design. OpenCASCADE (``STEPCAFControl_Reader`` in GD&T mode) reads the B-rep into an XCAF document;
the root shape's face map (``TopExp.MapShapes(root, FACE)``, = FreeCAD's ``Part.read(f).Faces``
order) names faces ``FaceN``. XCAF's ``DimTolTool`` alone is not enough: OCCT 7.8 stores the lower
deviation unsigned, ignores limits-and-fits classes, drops tolerances that share a toleranced
feature (composite frames) or carry a per-unit-area zone, and loses datum features given through
``ITEM_IDENTIFIED_REPRESENTATION_USAGE``. So the semantics are read from the file text
(:mod:`~freecad_voxinspect.plan.p21`), following AP242's shape aspects down to the B-rep items, and
every item is turned into faces through OCCT's own transfer map (``STEPConstruct.FindShape``) — the
same link XCAF uses. XCAF's GD&T is kept as a cross-check and as a fallback for face references.

Mapping (AP242 → our names): ``DIMENSIONAL_SIZE`` named diameter/radius → diameter/radius
(``spherical``/``toroidal`` kept as a modifier), any other size (thickness, length, width, …) and
every ``DIMENSIONAL_LOCATION`` (linear/curved distance, …) → distance; angular size/location → angle
(degrees). ``*_TOLERANCE`` entities → flatness … surface_profile (coaxiality → concentricity with
modifier ``coaxiality``). Lengths are converted to mm from each measure's own unit.

Modifiers (strings): ``M``/``L`` material condition; ``diameter_zone``/``spherical_zone``; ``all_around``;
``all_over`` (a tolerance on the whole part: every face);
``projected=<mm>``; ``unequally_disposed=<mm>``; ``per_unit=<mm>`` / ``per_area=<a>x<b>``; other
STEP modifier names lower-cased (``free_state``, ``tangent_plane``, …); ``composite`` (composite
frame); for dimensions ``fit=G6``, ``reference`` (auxiliary), ``max``/``min``/``avg``, ``sides=n+m``
(faces of the first and second side of a distance; the faces themselves are ``Characteristic.sides``), ``edge_reference`` (PMI attached to edges:
features are the adjacent faces), ``<kind>`` of a sized feature (``spherical``, ``thickness``, …).
A lower deviation written unsigned (positive and not below the upper one) is read as negative.
Dimensions without any value (presentation-only) are skipped and listed in ``Ap242Read.skipped``.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from freecad_voxinspect.common.errors import InputError, VoxInspectError
from freecad_voxinspect.plan import iso286 as fits
from freecad_voxinspect.plan.model import Characteristic, Datum, DatumTarget, Plan
from freecad_voxinspect.plan.p21 import P21File, Ref, Typed

log = logging.getLogger(__name__)

SIZE_TYPES = ("DIMENSIONAL_SIZE", "DIMENSIONAL_SIZE_WITH_PATH", "ANGULAR_SIZE")
LOCATION_TYPES = ("DIMENSIONAL_LOCATION", "DIMENSIONAL_LOCATION_WITH_PATH", "ANGULAR_LOCATION",
                  "DIRECTED_DIMENSIONAL_LOCATION")
TOLERANCE_TYPES = {
    "FLATNESS_TOLERANCE": "flatness", "STRAIGHTNESS_TOLERANCE": "straightness",
    "ROUNDNESS_TOLERANCE": "roundness", "CYLINDRICITY_TOLERANCE": "cylindricity",
    "PARALLELISM_TOLERANCE": "parallelism", "PERPENDICULARITY_TOLERANCE": "perpendicularity",
    "ANGULARITY_TOLERANCE": "angularity", "POSITION_TOLERANCE": "position",
    "CONCENTRICITY_TOLERANCE": "concentricity", "COAXIALITY_TOLERANCE": "concentricity",
    "SYMMETRY_TOLERANCE": "symmetry", "CIRCULAR_RUNOUT_TOLERANCE": "circular_runout",
    "TOTAL_RUNOUT_TOLERANCE": "total_runout", "LINE_PROFILE_TOLERANCE": "line_profile",
    "SURFACE_PROFILE_TOLERANCE": "surface_profile",
}
DATUM_TARGET_TYPES = ("DATUM_TARGET", "PLACED_DATUM_TARGET_FEATURE")
_DATUMISH = {"DATUM", "DATUM_TARGET", "PLACED_DATUM_TARGET_FEATURE"}
_COMPOSITE = {"COMPOSITE_SHAPE_ASPECT", "COMPOSITE_GROUP_SHAPE_ASPECT", "ALL_AROUND_SHAPE_ASPECT",
              "CONTINUOUS_SHAPE_ASPECT", "COMMON_DATUM", "COMPOSITE_UNIT_SHAPE_ASPECT", "BETWEEN_SHAPE_ASPECT"}
_REVOLUTION = {"diameter", "radius", "roundness", "cylindricity", "concentricity", "circular_runout",
               "total_runout"}
_PLANAR = {"distance", "angle", "flatness"}
_SI_PREFIX = {".EXA.": 1e18, ".PETA.": 1e15, ".TERA.": 1e12, ".GIGA.": 1e9, ".MEGA.": 1e6, ".KILO.": 1e3,
              ".HECTO.": 1e2, ".DECA.": 1e1, ".DECI.": 1e-1, ".CENTI.": 1e-2, ".MILLI.": 1e-3, ".MICRO.": 1e-6,
              ".NANO.": 1e-9, ".PICO.": 1e-12, ".FEMTO.": 1e-15, ".ATTO.": 1e-18}
_MATERIAL = {".MAXIMUM_MATERIAL_REQUIREMENT.": "M", ".LEAST_MATERIAL_REQUIREMENT.": "L",
             ".MAXIMUM_MATERIAL_CONDITION.": "M", ".LEAST_MATERIAL_CONDITION.": "L"}


def _enum_word(enum: str) -> str:
    return _MATERIAL.get(enum, enum.strip(".").lower())


def _num(x: float) -> str:
    return f"{x:.6g}"


def _clean(x):
    """Round away unit-conversion noise (``0.254000000000003`` → ``0.254``)."""
    return None if x is None else float(f"{x:.10g}") + 0.0


@dataclass
class Ap242Read:
    """Everything :func:`read_ap242_detailed` found: the plan plus facts for reports and cross-checks
    (``entities``: characteristic id → STEP entity number; ``skipped``: ``(entity, why)``;
    ``xcaf_list``: OCCT's own tolerances as ``(name, value, label, face indices)``)."""

    plan: Plan
    schema: str
    length_unit: str
    n_faces: int
    xcaf_tolerances: dict = field(default_factory=dict)
    xcaf_dimensions: int = 0
    skipped: list = field(default_factory=list)
    entities: dict = field(default_factory=dict)
    xcaf_list: list = field(default_factory=list)
    seconds: float = 0.0
    geometry: object = None


# --------------------------------------------------------------------------------------------- units
class _Units:
    """Length (→ mm) and plane-angle (→ degrees) factors of the file's unit entities."""

    def __init__(self, p: P21File):
        self.p = p
        self._cache: dict = {}
        self.global_length = (1.0, "mm")
        self._find_global()

    def _find_global(self) -> None:
        for i in self.p.ids_of("GLOBAL_UNIT_ASSIGNED_CONTEXT"):
            units = self.p.args(i, "GLOBAL_UNIT_ASSIGNED_CONTEXT")[0]
            for u in units:
                if isinstance(u, Ref):
                    kind, fac = self.factor(u)
                    if kind == "length":
                        self.global_length = (fac, self._unit_name(u.id))
                        return

    def _unit_name(self, uid: int) -> str:
        parts = self.p.parts(uid)
        if "CONVERSION_BASED_UNIT" in parts:
            return str(parts["CONVERSION_BASED_UNIT"][0]).lower()
        if "SI_UNIT" in parts:
            a = parts["SI_UNIT"]
            prefix, name = a[-2], a[-1]
            short = {".MILLI.": "m", ".CENTI.": "c", ".MICRO.": "u", ".KILO.": "k", ".DECI.": "d"}
            if name == ".METRE.":
                return (short.get(prefix, "") if prefix else "") + "m"
            return str(name).strip(".").lower()
        return "?"

    def factor(self, unit) -> tuple:
        """``(kind, factor)`` of a unit reference: kind ``length`` (factor to mm), ``angle`` (to degrees)
        or ``other`` (factor 1)."""
        if not isinstance(unit, Ref) or unit.id not in self.p:
            return "other", 1.0
        got = self._cache.get(unit.id)
        if got is not None:
            return got
        self._cache[unit.id] = ("other", 1.0)  # guards against cycles
        parts = self.p.parts(unit.id)
        kind = "length" if "LENGTH_UNIT" in parts else "angle" if "PLANE_ANGLE_UNIT" in parts else None
        fac = 1.0
        if "SI_UNIT" in parts:
            a = parts["SI_UNIT"]
            prefix, name = a[-2], a[-1]
            scale = _SI_PREFIX.get(prefix, 1.0) if isinstance(prefix, str) else 1.0
            if name == ".METRE.":
                kind, fac = "length", scale * 1000.0
            elif name == ".RADIAN.":
                kind, fac = "angle", scale * 180.0 / math.pi
            else:
                kind, fac = kind or "other", scale
        elif "CONVERSION_BASED_UNIT" in parts:
            conv = parts["CONVERSION_BASED_UNIT"][1]
            value, k = self.measure(conv)
            fac = value if value is not None else 1.0
            kind = kind or k
        got = (kind or "other", fac)
        self._cache[unit.id] = got
        return got

    def measure(self, ref) -> tuple:
        """``(value, kind)`` of a measure entity (``…MEASURE_WITH_UNIT``/``MEASURE_REPRESENTATION_ITEM``),
        converted to mm / degrees; ``(None, None)`` if there is none."""
        if not isinstance(ref, Ref) or ref.id not in self.p:
            return None, None
        parts = self.p.parts(ref.id)
        pair = None
        for name, a in parts.items():
            if name == "MEASURE_REPRESENTATION_ITEM" and len(a) == 3:
                pair = (a[1], a[2])
                break
            if name.endswith("MEASURE_WITH_UNIT") and len(a) == 2:
                pair = (a[0], a[1])
        if pair is None:
            return None, None
        value, unit = pair
        vtype = ""
        if isinstance(value, Typed):
            vtype = value.type
            value = value.args[0] if value.args else None
        if not isinstance(value, float):
            return None, None
        kind, fac = self.factor(unit)
        if kind == "other" and not isinstance(unit, Ref):
            if "LENGTH" in vtype:
                kind, fac = "length", self.global_length[0]
            elif "ANGLE" in vtype:
                kind, fac = "angle", 1.0
        if kind == "other":
            kind = "length" if "LENGTH" in vtype else "angle" if "ANGLE" in vtype else "other"
        return value * fac, kind


# ------------------------------------------------------------------------------------------ geometry
class _Geometry:
    """The B-rep read by OCCT (XCAF, GD&T mode): ``FaceN`` indices of STEP items."""

    def __init__(self, path: Path, p: P21File):
        from OCP.IFSelect import IFSelect_RetDone
        from OCP.STEPCAFControl import STEPCAFControl_Reader
        from OCP.TCollection import TCollection_ExtendedString
        from OCP.TDocStd import TDocStd_Document
        from OCP.XCAFDoc import XCAFDoc_DocumentTool

        self.p = p
        self.doc = TDocStd_Document(TCollection_ExtendedString("XmlOcaf"))
        reader = STEPCAFControl_Reader()
        reader.SetGDTMode(True)
        if reader.ReadFile(str(path)) != IFSelect_RetDone:
            raise InputError("OpenCASCADE cannot read this STEP file (syntax errors?)", path=path)
        if not reader.Transfer(self.doc):
            raise InputError("OpenCASCADE found no shape to transfer in this STEP file", path=path)
        self.reader = reader
        self.shape_tool = XCAFDoc_DocumentTool.ShapeTool_s(self.doc.Main())
        self.dimtol_tool = XCAFDoc_DocumentTool.DimTolTool_s(self.doc.Main())
        self.root = self._root_shape()
        from OCP.TopAbs import TopAbs_FACE
        from OCP.TopExp import TopExp
        from OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as IMap

        self.face_map = IMap()
        TopExp.MapShapes_s(self.root, TopAbs_FACE, self.face_map)
        self.n_faces = self.face_map.Size()
        ws = reader.ChangeReader().WS()
        self.model = ws.Model()
        self.tp = ws.TransferReader().TransientProcess()
        self.aligned = self.model.NbEntities() == len(p.ids())
        if not self.aligned:
            log.warning("%s: OCCT's model has %d entities, the file %d: face references unavailable",
                        path, self.model.NbEntities(), len(p.ids()))
        self._ancestors = None
        self._boxes = None
        self._cache: dict = {}
        self.length_factor = 1.0

    def _root_shape(self):
        from OCP.BRep import BRep_Builder
        from OCP.TopoDS import TopoDS_Compound
        from OCP.collections import Sequence_TDF_Label

        free = Sequence_TDF_Label()
        self.shape_tool.GetFreeShapes(free)
        shapes = [self.shape_tool.GetShape_s(free.Value(i)) for i in range(1, free.Length() + 1)]
        shapes = [s for s in shapes if not s.IsNull()]
        if len(shapes) == 1:
            return shapes[0]
        comp = TopoDS_Compound()
        builder = BRep_Builder()
        builder.MakeCompound(comp)
        for s in shapes:
            builder.Add(comp, s)
        return comp

    def shape_of(self, item_id: int):
        """The OCCT shape transferred from STEP item ``#item_id`` (None if not transferred)."""
        if not self.aligned or item_id not in self.p:
            return None
        from OCP.STEPConstruct import STEPConstruct

        ent = self.model.Value(self.p.position(item_id))
        try:
            sh = STEPConstruct.FindShape_s(self.tp, ent)
        except TypeError:
            return None
        return None if sh.IsNull() else sh

    def face_index(self, face) -> int:
        i = self.face_map.FindIndex(face)
        if i:
            return i
        for k in range(1, self.n_faces + 1):
            if self.face_map.FindKey(k).IsPartner(face):
                return k
        return 0

    def _ancestor_map(self):
        if self._ancestors is None:
            from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_VERTEX
            from OCP.TopExp import TopExp
            from OCP.collections import \
                IndexedDataMap_TopoDS_Shape_List_TopoDS_Shape_TopTools_ShapeMapHasher as DMap

            edges, verts = DMap(), DMap()
            TopExp.MapShapesAndAncestors_s(self.root, TopAbs_EDGE, TopAbs_FACE, edges)
            TopExp.MapShapesAndAncestors_s(self.root, TopAbs_VERTEX, TopAbs_FACE, verts)
            self._ancestors = (edges, verts)
        return self._ancestors

    def faces_of_item(self, item_id: int) -> tuple:
        """``(face indices, how)`` of a STEP item. ``how``: ``face`` (faces, shells, solids), ``edge`` or
        ``circle`` (edges/vertices of the solid: their adjacent faces; ``circle`` if every edge is a
        circle), ``free`` (a curve/point outside the solid: the faces it lies on), ``none``."""
        if item_id in self._cache:
            return self._cache[item_id]
        from OCP.TopAbs import TopAbs_EDGE, TopAbs_FACE, TopAbs_VERTEX
        from OCP.TopExp import TopExp
        from OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as IMap

        sh = self.shape_of(item_id)
        out: list = []
        how = "none"
        if sh is None:
            free = self.shape_from_geometry(item_id, self.length_factor)
            if free is not None:
                out, how = self.faces_near(free), "free"
        elif sh.ShapeType() == TopAbs_FACE:
            out, how = [self.face_index(sh)], "face"
        else:
            faces = IMap()
            TopExp.MapShapes_s(sh, TopAbs_FACE, faces)
            if faces.Size():
                out, how = [self.face_index(faces.FindKey(k)) for k in range(1, faces.Size() + 1)], "face"
            else:
                edges_map, verts_map = self._ancestor_map()
                subs = IMap()
                TopExp.MapShapes_s(sh, TopAbs_EDGE, subs)
                dmap = edges_map
                if not subs.Size():
                    TopExp.MapShapes_s(sh, TopAbs_VERTEX, subs)
                    dmap = verts_map
                circles = subs.Size() > 0 and dmap is edges_map
                for k in range(1, subs.Size() + 1):
                    j = dmap.FindIndex(subs.FindKey(k))
                    if j:
                        out.extend(self.face_index(f) for f in dmap.FindFromIndex(j))
                    if circles:
                        circles = self._is_circle(subs.FindKey(k))
                how = ("circle" if circles else "edge") if out else "none"
                if not out:
                    out = self.faces_near(sh)
                    how = "free" if out else "none"
        got = (tuple(dict.fromkeys(i for i in out if i)), how)
        self._cache[item_id] = got
        return got

    def faces_of_set(self, item_ids) -> list:
        """Faces a set of free curves/points lies on (or, for circles off the surface, is coaxial with)."""
        from OCP.BRep import BRep_Builder
        from OCP.TopoDS import TopoDS_Compound

        comp = TopoDS_Compound()
        builder = BRep_Builder()
        builder.MakeCompound(comp)
        n = 0
        for i in item_ids:
            sh = self.shape_of(i) or self.shape_from_geometry(i, self.length_factor)
            if sh is not None:
                builder.Add(comp, sh)
                n += 1
        return self.faces_near(comp) if n else []

    @staticmethod
    def _is_circle(edge) -> bool:
        from OCP.BRepAdaptor import BRepAdaptor_Curve
        from OCP.GeomAbs import GeomAbs_Circle
        from OCP.TopoDS import TopoDS

        return BRepAdaptor_Curve(TopoDS.Edge(edge)).GetType() == GeomAbs_Circle

    def is_planar(self, index: int) -> bool:
        from OCP.BRepAdaptor import BRepAdaptor_Surface
        from OCP.GeomAbs import GeomAbs_Plane
        from OCP.TopoDS import TopoDS

        return BRepAdaptor_Surface(TopoDS.Face(self.face_map.FindKey(index))).GetType() == GeomAbs_Plane

    def _face_boxes(self):
        if self._boxes is None:
            from OCP.Bnd import Bnd_Box
            from OCP.BRepBndLib import BRepBndLib

            boxes = []
            whole = Bnd_Box()
            for k in range(1, self.n_faces + 1):
                b = Bnd_Box()
                BRepBndLib.Add_s(self.face_map.FindKey(k), b)
                boxes.append(b)
                BRepBndLib.Add_s(self.face_map.FindKey(k), whole)
            diag = math.sqrt(whole.SquareExtent()) if not whole.IsVoid() else 1.0
            self._boxes = (boxes, max(1e-3 * diag, 0.01))
        return self._boxes

    def _near_one(self, vertex) -> list:
        from OCP.Bnd import Bnd_Box
        from OCP.BRepBndLib import BRepBndLib
        from OCP.BRepExtrema import BRepExtrema_DistShapeShape

        boxes, tol = self._face_boxes()
        box = Bnd_Box()
        BRepBndLib.Add_s(vertex, box)
        box.Enlarge(tol)
        found = []
        for k, b in enumerate(boxes, start=1):
            if box.IsOut(b):
                continue
            d = BRepExtrema_DistShapeShape(vertex, self.face_map.FindKey(k))
            if d.IsDone() and d.Value() <= tol:
                found.append((d.Value(), k))
        if not found:
            return []
        best = min(v for v, _ in found)
        return [k for v, k in sorted(found) if v <= best + 1e-6]

    def faces_near(self, shape) -> list:
        """Faces a free-standing vertex or curve lies on (within 0.1 % of the part size): e.g. a
        datum-target point, or a profile's line; a curve is sampled at interior points."""
        from OCP.BRepAdaptor import BRepAdaptor_Curve
        from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeVertex
        from OCP.TopAbs import TopAbs_EDGE, TopAbs_VERTEX
        from OCP.TopExp import TopExp
        from OCP.TopoDS import TopoDS
        from OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as IMap

        if shape.ShapeType() == TopAbs_VERTEX:
            return self._near_one(shape)
        edges = IMap()
        TopExp.MapShapes_s(shape, TopAbs_EDGE, edges)
        votes: dict = {}
        n = 0
        for k in range(1, edges.Size() + 1):
            c = BRepAdaptor_Curve(TopoDS.Edge(edges.FindKey(k)))
            a, b = c.FirstParameter(), c.LastParameter()
            if not (math.isfinite(a) and math.isfinite(b)):
                continue
            for t in (0.1, 0.3, 0.5, 0.7, 0.9):
                v = BRepBuilderAPI_MakeVertex(c.Value(a + t * (b - a))).Vertex()
                n += 1
                for f in self._near_one(v):
                    votes[f] = votes.get(f, 0) + 1
        found = [f for f, c in sorted(votes.items()) if c * 2 >= n] if n else []
        return found or self._coaxial(edges)

    def _coaxial(self, edges) -> list:
        """Cylinders coaxial with the circles among ``edges``, of the radius closest to theirs (a
        cosmetic thread's circle stands for the threaded hole or shaft)."""
        from OCP.BRepAdaptor import BRepAdaptor_Curve, BRepAdaptor_Surface
        from OCP.GeomAbs import GeomAbs_Circle, GeomAbs_Cylinder
        from OCP.TopoDS import TopoDS

        circles = []
        for k in range(1, edges.Size() + 1):
            c = BRepAdaptor_Curve(TopoDS.Edge(edges.FindKey(k)))
            if c.GetType() == GeomAbs_Circle:
                circles.append(c.Circle())
        if not circles:
            return []
        _, tol = self._face_boxes()
        best: dict = {}
        for j in range(1, self.n_faces + 1):
            srf = BRepAdaptor_Surface(TopoDS.Face(self.face_map.FindKey(j)))
            if srf.GetType() != GeomAbs_Cylinder:
                continue
            cyl = srf.Cylinder()
            axis = cyl.Axis()
            for circ in circles:
                if not axis.Direction().IsParallel(circ.Axis().Direction(), 1e-6):
                    continue
                p, o, d = circ.Location(), axis.Location(), axis.Direction()
                v = (p.X() - o.X(), p.Y() - o.Y(), p.Z() - o.Z())
                along = v[0] * d.X() + v[1] * d.Y() + v[2] * d.Z()
                off = math.sqrt(max(sum(c * c for c in v) - along * along, 0.0))
                if off <= tol:
                    best.setdefault(round(abs(cyl.Radius() - circ.Radius()), 9), []).append(j)
        return best[min(best)] if best else []

    def faces_near_point(self, xyz) -> list:
        from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeVertex
        from OCP.gp import gp_Pnt

        return self._near_one(BRepBuilderAPI_MakeVertex(gp_Pnt(*xyz)).Vertex())

    def shape_from_geometry(self, item_id: int, length_factor: float):
        """An OCCT edge/vertex built from a STEP curve or point that OCCT did not transfer (annotation
        geometry a PMI item points at), in mm; None for anything else."""
        if not self.aligned or item_id not in self.p:
            return None
        from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeEdge, BRepBuilderAPI_MakeVertex
        from OCP.StepData import StepData_Factors
        from OCP.StepGeom import StepGeom_CartesianPoint, StepGeom_Curve
        from OCP.StepToGeom import StepToGeom

        ent = self.model.Value(self.p.position(item_id))
        factors = StepData_Factors()
        factors.InitializeFactors(length_factor, 1.0, 1.0)
        try:
            if isinstance(ent, StepGeom_Curve):
                curve = StepToGeom.MakeCurve_s(ent, factors)
                if curve is None:
                    return None
                mk = BRepBuilderAPI_MakeEdge(curve)
                return mk.Edge() if mk.IsDone() else None
            if isinstance(ent, StepGeom_CartesianPoint):
                pnt = StepToGeom.MakeCartesianPoint_s(ent, factors)
                return BRepBuilderAPI_MakeVertex(pnt.Pnt()).Vertex() if pnt is not None else None
        except Exception as exc:  # OCCT raises Standard_Failure subclasses on odd geometry
            log.debug("#%d: cannot build geometry: %s", item_id, exc)
        return None

    def xcaf(self) -> tuple:
        """OCCT's own reading: ``(tolerance counts by our name, semantic dimension count, tolerance list)``
        with the list as ``[(name, value, label, faces)]`` in OCCT's order (fallback for face references)."""
        from OCP.XCAFDoc import XCAFDoc_DimTolTool, XCAFDoc_Dimension, XCAFDoc_GeomTolerance
        from OCP.collections import Sequence_TDF_Label

        names = {"Flatness": "flatness", "Straightness": "straightness", "CircularityOrRoundness": "roundness",
                 "Cylindricity": "cylindricity", "Parallelism": "parallelism",
                 "Perpendicularity": "perpendicularity", "Angularity": "angularity", "Position": "position",
                 "Concentricity": "concentricity", "Coaxiality": "concentricity", "Symmetry": "symmetry",
                 "CircularRunout": "circular_runout", "TotalRunout": "total_runout",
                 "ProfileOfLine": "line_profile", "ProfileOfSurface": "surface_profile"}
        counts: dict = {}
        tols = []
        seq = Sequence_TDF_Label()
        self.dimtol_tool.GetGeomToleranceLabels(seq)
        for i in range(1, seq.Length() + 1):
            lab = seq.Value(i)
            obj = XCAFDoc_GeomTolerance.Set_s(lab).GetObject()
            t = names.get(obj.GetType().name.replace("XCAFDimTolObjects_GeomToleranceType_", ""))
            if t is None:
                continue
            counts[t] = counts.get(t, 0) + 1
            name = obj.GetSemanticName()
            tols.append((t, obj.GetValue(), name.ToCString() if name is not None else "", self._xcaf_faces(lab)))
        seq = Sequence_TDF_Label()
        self.dimtol_tool.GetDimensionLabels(seq)
        ndim = 0
        for i in range(1, seq.Length() + 1):
            obj = XCAFDoc_Dimension.Set_s(seq.Value(i)).GetObject()
            tname = obj.GetType().name
            if "DimensionPresentation" in tname or "CommonLabel" in tname or "Location_None" in tname:
                continue
            ndim += 1
        return counts, ndim, tols

    def _xcaf_faces(self, lab) -> tuple:
        from OCP.TopAbs import TopAbs_FACE
        from OCP.TopExp import TopExp
        from OCP.XCAFDoc import XCAFDoc_DimTolTool
        from OCP.collections import IndexedMap_TopoDS_Shape_TopTools_ShapeMapHasher as IMap
        from OCP.collections import Sequence_TDF_Label

        first, second = Sequence_TDF_Label(), Sequence_TDF_Label()
        XCAFDoc_DimTolTool.GetRefShapeLabel_s(lab, first, second)
        out = []
        for s in (first, second):
            for i in range(1, s.Length() + 1):
                sh = self.shape_tool.GetShape_s(s.Value(i))
                sub = IMap()
                TopExp.MapShapes_s(sh, TopAbs_FACE, sub)
                out.extend(self.face_index(sub.FindKey(k)) for k in range(1, sub.Size() + 1))
        return tuple(dict.fromkeys(i for i in out if i))


# ------------------------------------------------------------------------------------- the semantics
class _Semantics:
    """AP242 PMI read from the file text; faces resolved through :class:`_Geometry`."""

    def __init__(self, p: P21File, geo: _Geometry | None):
        self.p = p
        self.geo = geo
        self.units = _Units(p)
        if geo is not None:
            geo.length_factor = self.units.global_length[0]
        self.skipped: list = []
        self._index()

    # indexes of the relationship entities, keyed by the entity they point at
    def _index(self) -> None:
        p = self.p
        self.usage: dict = {}
        for i in p.ids_of("GEOMETRIC_ITEM_SPECIFIC_USAGE", "ITEM_IDENTIFIED_REPRESENTATION_USAGE"):
            parts = p.parts(i)
            a = parts.get("ITEM_IDENTIFIED_REPRESENTATION_USAGE") or parts.get("GEOMETRIC_ITEM_SPECIFIC_USAGE")
            if not a or len(a) < 5 or not isinstance(a[2], Ref):
                continue
            item = a[4]
            items = []
            if isinstance(item, Ref):
                items = [item.id]
            elif isinstance(item, Typed):
                items = [r.id for r in (item.args[0] if item.args and isinstance(item.args[0], tuple) else item.args)
                         if isinstance(r, Ref)]
            elif isinstance(item, tuple):
                items = [r.id for r in item if isinstance(r, Ref)]
            self.usage.setdefault(a[2].id, []).extend(items)
        self.children: dict = {}   # relating → [related]
        self.parents: dict = {}    # related → [(relating, name)]
        self.derived: dict = {}    # derived aspect → [base aspects]
        for i in p.ids_of("SHAPE_ASPECT_RELATIONSHIP", "SHAPE_ASPECT_DERIVING_RELATIONSHIP"):
            parts = p.parts(i)
            a = parts.get("SHAPE_ASPECT_RELATIONSHIP")
            if not a or len(a) < 4 or not isinstance(a[2], Ref) or not isinstance(a[3], Ref):
                continue
            if "SHAPE_ASPECT_DERIVING_RELATIONSHIP" in parts:
                self.derived.setdefault(a[2].id, []).append(a[3].id)
                continue
            self.children.setdefault(a[2].id, []).append(a[3].id)
            self.parents.setdefault(a[3].id, []).append((a[2].id, str(a[1] or "")))
        self.target_feature: dict = {}
        for i in p.ids_of("FEATURE_FOR_DATUM_TARGET_RELATIONSHIP"):
            a = p.args(i, "FEATURE_FOR_DATUM_TARGET_RELATIONSHIP")
            if len(a) >= 4 and isinstance(a[2], Ref) and isinstance(a[3], Ref):
                self.target_feature.setdefault(a[3].id, []).append(a[2].id)
        self.dcr: dict = {}
        for i in p.ids_of("DIMENSIONAL_CHARACTERISTIC_REPRESENTATION"):
            a = p.args(i, "DIMENSIONAL_CHARACTERISTIC_REPRESENTATION")
            if len(a) >= 2 and isinstance(a[0], Ref) and isinstance(a[1], Ref):
                self.dcr[a[0].id] = a[1].id
        self.pmt: dict = {}
        for i in p.ids_of("PLUS_MINUS_TOLERANCE"):
            a = p.args(i, "PLUS_MINUS_TOLERANCE")
            if len(a) >= 2 and isinstance(a[0], Ref) and isinstance(a[1], Ref):
                self.pmt[a[1].id] = a[0].id
        self.zones: dict = {}      # tolerance → (zone id, form name)
        for i in p.ids_of("TOLERANCE_ZONE"):
            a = p.args(i, "TOLERANCE_ZONE")
            if len(a) < 6:
                continue
            form = ""
            if isinstance(a[5], Ref) and a[5].id in p:
                form = str(p.args(a[5].id)[0] or "")
            for t in a[4] if isinstance(a[4], tuple) else (a[4],):
                if isinstance(t, Ref):
                    self.zones[t.id] = (i, form)
        self.projected: dict = {}
        for i in p.ids_of("PROJECTED_ZONE_DEFINITION"):
            a = p.args(i, "PROJECTED_ZONE_DEFINITION")
            if a and isinstance(a[0], Ref):
                length = a[-1] if len(a) >= 4 else None
                self.projected[a[0].id] = self.units.measure(length)[0] if isinstance(length, Ref) else None
        self.composite: set = set()
        for i in p.ids_of("GEOMETRIC_TOLERANCE_RELATIONSHIP"):
            a = p.args(i, "GEOMETRIC_TOLERANCE_RELATIONSHIP")
            if len(a) >= 4 and str(a[0]).lower() == "composite":
                self.composite.update(r.id for r in a[2:4] if isinstance(r, Ref))
        self.prop_defs: dict = {}
        for i in p.ids_of("PROPERTY_DEFINITION"):
            a = p.args(i, "PROPERTY_DEFINITION")
            if len(a) >= 3 and isinstance(a[2], Ref):
                self.prop_defs.setdefault(a[2].id, []).append(i)
        self.sdr: dict = {}
        for i in p.ids_of("SHAPE_DEFINITION_REPRESENTATION"):
            a = p.args(i, "SHAPE_DEFINITION_REPRESENTATION")
            if len(a) >= 2 and isinstance(a[0], Ref) and isinstance(a[1], Ref):
                self.sdr.setdefault(a[0].id, []).append(a[1].id)

    # ---------------------------------------------------------------------------- shape aspects
    def items(self, sa: int, _seen=None) -> list:
        """The B-rep item ids a shape aspect (or dimension, datum, …) stands for."""
        seen = _seen if _seen is not None else set()
        if sa in seen or sa not in self.p:
            return []
        seen.add(sa)
        parts = self.p.parts(sa)
        names = set(parts)
        out = []
        for it in self.usage.get(sa, ()):
            if it in self.p and {"GEOMETRIC_CURVE_SET", "GEOMETRIC_SET"} & set(self.p.type_names(it)):
                a = self.p.parts(it).get("GEOMETRIC_CURVE_SET") or self.p.parts(it).get("GEOMETRIC_SET")
                out.append(("SET", tuple(r.id for r in a[1] if isinstance(r, Ref))))
            else:
                out.append(it)
        if names & set(SIZE_TYPES) and not names & set(LOCATION_TYPES):
            base = next(parts[t] for t in SIZE_TYPES if t in parts)
            if base and isinstance(base[0], Ref):
                out.extend(self.items(base[0].id, seen))
            return out
        if names & set(LOCATION_TYPES):
            base = parts.get("DIMENSIONAL_LOCATION") or next(parts[t] for t in LOCATION_TYPES if t in parts)
            for r in base[2:4]:
                if isinstance(r, Ref):
                    out.extend(self.items(r.id, seen))
            return out
        if "DATUM" in names:
            for feat, name in self.parents.get(sa, ()):
                if name.lower() == "datum target" or set(self.p.type_names(feat)) & set(DATUM_TARGET_TYPES):
                    continue
                out.extend(self.items(feat, seen))
            return out
        if "PRODUCT_DEFINITION_SHAPE" in names:
            return ["ALL"]
        if names & _COMPOSITE or not out:
            for child in self.children.get(sa, ()):
                if set(self.p.type_names(child)) & _DATUMISH:
                    continue
                out.extend(self.items(child, seen))
        for base in self.derived.get(sa, ()):
            out.extend(self.items(base, seen))
        return out

    def faces(self, sa: int, characteristic: str = "") -> tuple:
        """``(FaceN names, via_edges)`` of a shape aspect. Faces reached through edges are the edges'
        adjacent faces; of those only the curved ones are kept for a feature of revolution (a
        diameter, radius, form or runout tolerance, or any feature whose edges are all circles)."""
        if self.geo is None:
            return (), False
        direct, by_edge, via, circles = [], [], False, True
        for it in self.items(sa):
            if it == "ALL":
                direct.extend(range(1, self.geo.n_faces + 1))
                continue
            if isinstance(it, tuple):  # a set of curves/points (e.g. a cosmetic thread)
                direct.extend(self.geo.faces_of_set(it[1]))
                continue
            f, how = self.geo.faces_of_item(it)
            if how in ("edge", "circle"):
                by_edge.extend(f)
                via = True
                circles = circles and how == "circle"
            else:
                direct.extend(f)
        if by_edge:
            revolution = characteristic in _REVOLUTION or (circles and characteristic not in _PLANAR)
            if revolution:
                curved = [f for f in by_edge if not self.geo.is_planar(f)]
                by_edge = curved or by_edge
        idx = dict.fromkeys(direct + by_edge)
        return tuple(f"Face{i}" for i in idx), via

    # ---------------------------------------------------------------------------------- dimensions
    def dimensions(self) -> list:
        """``[(entity id, Characteristic kwargs)]`` of every dimension with a value, in file order."""
        out = []
        for i in self.p.ids_of(*SIZE_TYPES, *LOCATION_TYPES):
            rec = self._dimension(i)
            if rec is not None:
                out.append((i, rec))
        return out

    def _dimension(self, i: int):
        parts = self.p.parts(i)
        names = set(parts)
        is_location = bool(names & set(LOCATION_TYPES))
        mods = []
        if is_location:
            base = parts.get("DIMENSIONAL_LOCATION") or next(parts[t] for t in LOCATION_TYPES if t in parts)
            dname = str(base[0] or "").strip().lower()
            angular = "ANGULAR_LOCATION" in names
            kind = "angle" if angular else "distance"
            if not angular and dname not in ("", "linear distance"):
                mods.append(dname.replace(" ", "_"))
            label = str(base[1] or "") if len(base) > 1 and isinstance(base[1], str) else ""
        else:
            base = next(parts[t] for t in SIZE_TYPES if t in parts)
            dname = str(base[1] if len(base) > 1 else "").strip().lower()
            angular = "ANGULAR_SIZE" in names
            label = ""
            if angular:
                kind = "angle"
            elif "diameter" in dname:
                kind = "diameter"
            elif "radius" in dname:
                kind = "radius"
            else:
                kind = "distance"
            extra = dname.replace("diameter", "").replace("radius", "").strip()
            if extra or kind == "distance":
                mods.append((extra or dname or "size").replace(" ", "_"))
        if "DIMENSIONAL_SIZE_WITH_PATH" in names or "DIMENSIONAL_LOCATION_WITH_PATH" in names:
            mods.append("with_path")
        sdr = self.dcr.get(i)
        values = self._sdr_values(sdr) if sdr is not None else {}
        tol = self.pmt.get(i)
        if values.get("nominal") is None and tol is None and "upper" not in values and "lower" not in values:
            self.skipped.append((i, f"{kind} dimension without a value"))
            return None
        nominal = values.get("nominal")
        lower = upper = None
        if "upper" in values or "lower" in values:
            hi, lo = values.get("upper"), values.get("lower")
            if nominal is None:
                nominal = (hi + lo) / 2.0 if hi is not None and lo is not None else (hi if hi is not None else lo)
            lower = lo - nominal if lo is not None else None
            upper = hi - nominal if hi is not None else None
        if tol is not None:
            tparts = self.p.parts(tol)
            if "TOLERANCE_VALUE" in tparts:
                lo_ref, hi_ref = tparts["TOLERANCE_VALUE"][:2]
                lo_v, hi_v = self.units.measure(lo_ref)[0], self.units.measure(hi_ref)[0]
                if lo_v is not None and hi_v is not None and lo_v > 0 and lo_v >= hi_v:
                    lo_v = -lo_v  # an unsigned lower deviation (as OCCT itself writes them)
                lower, upper = lo_v, hi_v
            elif "LIMITS_AND_FITS" in tparts:
                a = tparts["LIMITS_AND_FITS"]
                form, zone, grade = (str(x or "") for x in a[:3])
                text = (form + grade).replace(" ", "")
                mods.append(f"fit={text}")
                try:
                    letters, g, hole = fits.parse_fit(text, zone)
                    lower, upper = fits.fit_deviations(float(nominal), letters, g, hole)
                except (ValueError, TypeError) as exc:
                    log.warning("dimension #%d: fit %s: %s", i, text, exc)
        if nominal is None:
            self.skipped.append((i, f"{kind} dimension without a nominal value"))
            return None
        for q in values.get("qualifiers", ()):
            mods.append(q)
            if lower is None and upper is None and q in ("max", "min"):
                upper, lower = (0.0, None) if q == "max" else (None, 0.0)
        if values.get("note") == "auxiliary":
            mods.append("reference")
        basic = values.get("note") == "theoretical"
        if kind in ("diameter", "radius") and nominal <= 0:
            self.skipped.append((i, f"{kind} dimension with nominal {nominal:g}"))
            return None
        if is_location:
            side1 = self.faces(base[2].id, kind)[0] if isinstance(base[2], Ref) else ()
            side2 = self.faces(base[3].id, kind)[0] if len(base) > 3 and isinstance(base[3], Ref) else ()
            feats = tuple(dict.fromkeys(side1 + side2))
            via = any(self.faces(r.id, kind)[1] for r in base[2:4] if isinstance(r, Ref))
            if len(side1) + len(side2) > 2 or len(feats) != len(side1) + len(side2):
                mods.append(f"sides={len(side1)}+{len(side2)}")
            sides = (side1, side2) if side1 and side2 else ()
        else:
            feats, via = self.faces(i, kind)
            sides = ()
        if via:
            mods.append("edge_reference")
        return dict(characteristic=kind, features=feats, nominal=nominal, lower=lower, upper=upper,
                    modifiers=tuple(dict.fromkeys(mods)), basic=basic, label=label, sides=sides)

    def _sdr_values(self, sdr: int) -> dict:
        out: dict = {}
        if sdr not in self.p:
            return out
        a = self.p.args(sdr)
        items = a[1] if len(a) > 1 and isinstance(a[1], tuple) else ()
        for r in items:
            if not isinstance(r, Ref) or r.id not in self.p:
                continue
            parts = self.p.parts(r.id)
            if "DESCRIPTIVE_REPRESENTATION_ITEM" in parts:
                n, d = (parts["DESCRIPTIVE_REPRESENTATION_ITEM"] + ("", ""))[:2]
                if str(n).lower() == "dimensional note":
                    out["note"] = str(d).lower()
                continue
            name = ""
            if "REPRESENTATION_ITEM" in parts:
                name = str(parts["REPRESENTATION_ITEM"][0] or "")
            elif "MEASURE_REPRESENTATION_ITEM" in parts and len(parts["MEASURE_REPRESENTATION_ITEM"]) == 3:
                name = str(parts["MEASURE_REPRESENTATION_ITEM"][0] or "")
            value, _ = self.units.measure(r)
            if value is None:
                continue
            key = {"nominal value": "nominal", "upper limit": "upper", "lower limit": "lower"}.get(name.lower())
            if key is None:
                key = "nominal" if "nominal" not in out else None
            if key:
                out[key] = value
            if "QUALIFIED_REPRESENTATION_ITEM" in parts:
                for q in parts["QUALIFIED_REPRESENTATION_ITEM"][0] or ():
                    if isinstance(q, Ref) and q.id in self.p and "TYPE_QUALIFIER" in self.p.parts(q.id):
                        word = str(self.p.args(q.id, "TYPE_QUALIFIER")[0]).lower()
                        out.setdefault("qualifiers", []).append({"maximum": "max", "minimum": "min",
                                                                 "average": "avg"}.get(word, word))
        return out

    # --------------------------------------------------------------------------- geometric tolerances
    def tolerances(self) -> list:
        """``[(entity id, Characteristic kwargs)]`` of every geometric tolerance, in file order."""
        out = []
        for i in self.p.ids_of(*TOLERANCE_TYPES):
            rec = self._tolerance(i)
            if rec is not None:
                out.append((i, rec))
        return out

    def _tolerance(self, i: int):
        parts = self.p.parts(i)
        ttype = next(t for t in TOLERANCE_TYPES if t in parts)
        name = TOLERANCE_TYPES[ttype]
        base = parts.get("GEOMETRIC_TOLERANCE") or parts[ttype]
        if len(base) < 4:
            self.skipped.append((i, f"{name} tolerance with too few attributes"))
            return None
        label, _descr, magnitude, target = base[:4]
        mods = []
        if ttype == "COAXIALITY_TOLERANCE":
            mods.append("coaxiality")
        value, _ = self.units.measure(magnitude)
        if value is None:
            self.skipped.append((i, f"{name} tolerance without a zone value"))
            return None
        ds = None
        if "GEOMETRIC_TOLERANCE_WITH_DATUM_REFERENCE" in parts:
            ds = parts["GEOMETRIC_TOLERANCE_WITH_DATUM_REFERENCE"][0]
        elif len(parts[ttype]) > 4:
            ds = parts[ttype][4]
        datums = self._datum_frame(ds) if ds else ()
        for key in ("GEOMETRIC_TOLERANCE_WITH_MODIFIERS",):
            if key in parts:
                for m in parts[key][0] or ():
                    mods.append(_enum_word(str(m)))
        if "MODIFIED_GEOMETRIC_TOLERANCE" in parts:
            mods.append(_enum_word(str(parts["MODIFIED_GEOMETRIC_TOLERANCE"][0])))
        if "GEOMETRIC_TOLERANCE_WITH_DEFINED_AREA_UNIT" in parts:
            a = parts["GEOMETRIC_TOLERANCE_WITH_DEFINED_AREA_UNIT"]
            u1 = self.units.measure(parts.get("GEOMETRIC_TOLERANCE_WITH_DEFINED_UNIT", (None,))[0])[0]
            u2 = self.units.measure(a[1])[0] if len(a) > 1 else None
            shape = str(a[0]).strip(".").lower()
            mods.append(f"per_area={_num(u1) if u1 else '?'}x{_num(u2 if u2 else u1) if u1 else '?'}"
                        + ("" if shape in ("rectangular", "square") else f"({shape})"))
        elif "GEOMETRIC_TOLERANCE_WITH_DEFINED_UNIT" in parts:
            u1 = self.units.measure(parts["GEOMETRIC_TOLERANCE_WITH_DEFINED_UNIT"][0])[0]
            mods.append(f"per_unit={_num(u1) if u1 else '?'}")
        if "GEOMETRIC_TOLERANCE_WITH_MAXIMUM_TOLERANCE" in parts:
            mx = self.units.measure(parts["GEOMETRIC_TOLERANCE_WITH_MAXIMUM_TOLERANCE"][0])[0]
            if mx is not None:
                mods.append(f"max={_num(mx)}")
        if "UNEQUALLY_DISPOSED_GEOMETRIC_TOLERANCE" in parts:
            disp = self.units.measure(parts["UNEQUALLY_DISPOSED_GEOMETRIC_TOLERANCE"][0])[0]
            mods.append(f"unequally_disposed={_num(disp) if disp is not None else '?'}")
        zone = self.zones.get(i)
        if zone:
            form = zone[1].lower()
            if "spher" in form:
                mods.append("spherical_zone")
            elif "cylindrical" in form or "circular" in form:
                mods.append("diameter_zone")
            proj = self.projected.get(zone[0], False)
            if proj is not False:
                mods.append(f"projected={_num(proj)}" if proj is not None else "projected")
        if i in self.composite:
            mods.append("composite")
        feats, via = (), False
        if isinstance(target, Ref):
            tnames = self.p.type_names(target.id) if target.id in self.p else ()
            if "ALL_AROUND_SHAPE_ASPECT" in tnames:
                mods.append("all_around")
            if "PRODUCT_DEFINITION_SHAPE" in tnames:
                mods.append("all_over")
            feats, via = self.faces(target.id, name)
        if via:
            mods.append("edge_reference")
        return dict(characteristic=name, features=feats, nominal=0.0, lower=None, upper=value,
                    datums=datums, modifiers=tuple(dict.fromkeys(mods)), label=str(label or ""))

    def _datum_label(self, ref) -> str:
        if isinstance(ref, Ref) and ref.id in self.p and "DATUM" in self.p.parts(ref.id):
            a = self.p.args(ref.id, "DATUM")
            return str(a[4]) if len(a) > 4 else "?"
        return "?"

    def _drm(self, mods) -> list:
        out = []
        for m in mods if isinstance(mods, tuple) else ():
            if isinstance(m, Typed):
                out.append(_enum_word(str(m.args[0])) if m.args else m.type.lower())
            elif isinstance(m, Ref) and m.id in self.p:
                parts = self.p.parts(m.id)
                a = parts.get("DATUM_REFERENCE_MODIFIER_WITH_VALUE")
                if a:
                    v = self.units.measure(a[1])[0] if len(a) > 1 else None
                    out.append(f"{_enum_word(str(a[0]))}={_num(v) if v is not None else '?'}")
            elif isinstance(m, str):
                out.append(_enum_word(m))
        return out

    def _datum_frame(self, systems) -> tuple:
        comps = []
        refs = [r for r in (systems if isinstance(systems, tuple) else (systems,)) if isinstance(r, Ref)]
        old_style = []
        for r in refs:
            if r.id not in self.p:
                continue
            parts = self.p.parts(r.id)
            if "DATUM_SYSTEM" in parts:
                for c in parts["DATUM_SYSTEM"][4] or ():
                    if isinstance(c, Ref) and c.id in self.p:
                        comps.append(self._compartment(c.id))
            elif "DATUM_REFERENCE" in parts:
                a = parts["DATUM_REFERENCE"]
                old_style.append((a[0] if isinstance(a[0], float) else 0.0, self._datum_label(a[1])))
        comps.extend(lab for _, lab in sorted(old_style))
        return tuple(c for c in comps if c)

    def _compartment(self, cid: int) -> str:
        parts = self.p.parts(cid)
        a = parts.get("DATUM_REFERENCE_COMPARTMENT") or parts.get("DATUM_REFERENCE_ELEMENT")
        if not a or len(a) < 5:
            return ""
        base, mods = a[4], (a[5] if len(a) > 5 else None)
        elements = []
        if isinstance(base, Ref):
            bparts = self.p.parts(base.id) if base.id in self.p else {}
            if "DATUM" in bparts:
                elements.append((self._datum_label(base), self._drm(mods)))
            elif "DATUM_REFERENCE_ELEMENT" in bparts:
                elements.append((self._compartment(base.id), self._drm(mods)))
        else:
            lst = base.args[0] if isinstance(base, Typed) and base.args else base
            for e in lst if isinstance(lst, tuple) else ():
                if isinstance(e, Ref) and e.id in self.p:
                    elements.append((self._compartment(e.id), []))
            if mods:
                elements = [(lab, m + self._drm(mods)) for lab, m in elements]
        text = []
        for lab, m in elements:
            text.append(f"{lab}({','.join(dict.fromkeys(m))})" if m and "(" not in lab else lab)
        return "-".join(text)

    # ------------------------------------------------------------------------------------- datums
    def datums(self) -> list:
        """Datums (merged by label, in order of first appearance) with faces and targets."""
        by_label: dict = {}
        for i in self.p.ids_of("DATUM"):
            label = self._datum_label(Ref(i))
            feats = list(self.faces(i)[0])
            targets = []
            for t, name in self.parents.get(i, ()):
                if not (name.lower() == "datum target" or set(self.p.type_names(t)) & set(DATUM_TARGET_TYPES)):
                    continue
                targets.append(self._target(t, label))
            entry = by_label.setdefault(label, ([], []))
            entry[0].extend(feats)
            for tg in targets:
                if tg.name not in {x.name for x in entry[1]}:
                    entry[1].append(tg)
        out = []
        for label, (feats, targets) in by_label.items():
            feats = list(dict.fromkeys(feats))
            if not feats:
                feats = list(dict.fromkeys(f for t in targets for f in t.features))
            out.append(Datum(label=label, features=tuple(feats), targets=tuple(targets)))
        return out

    def _target(self, t: int, label: str) -> DatumTarget:
        parts = self.p.parts(t)
        a = next((parts[k] for k in DATUM_TARGET_TYPES if k in parts), None) or next(iter(parts.values()))
        kind = str(a[1] or "").strip().lower() if len(a) > 1 and isinstance(a[1], str) else ""
        tid = str(a[4]) if len(a) > 4 and a[4] is not None else ""
        feats: list = []
        for f in self.target_feature.get(t, ()):
            feats.extend(self.faces(f)[0])
        if not feats:
            feats.extend(self.faces(t)[0])
        point, size = self._target_geometry(t)
        if not feats and point is not None and self.geo is not None:
            feats = [f"Face{k}" for k in self.geo.faces_near_point(point)]
        return DatumTarget(name=f"{label}{tid}", kind=kind or "target", features=tuple(dict.fromkeys(feats)),
                           point=tuple(_clean(c) for c in point) if point is not None else None,
                           size=tuple(_clean(v) for v in size))

    def _target_geometry(self, t: int) -> tuple:
        point, size = None, []
        for pd in self.prop_defs.get(t, ()):
            for rep in self.sdr.get(pd, ()):
                if rep not in self.p:
                    continue
                ra = self.p.args(rep)
                for r in ra[1] if len(ra) > 1 and isinstance(ra[1], tuple) else ():
                    if not isinstance(r, Ref) or r.id not in self.p:
                        continue
                    parts = self.p.parts(r.id)
                    if "AXIS2_PLACEMENT_3D" in parts and point is None:
                        loc = parts["AXIS2_PLACEMENT_3D"][1]
                        if isinstance(loc, Ref) and loc.id in self.p and "CARTESIAN_POINT" in self.p.parts(loc.id):
                            xyz = self.p.args(loc.id, "CARTESIAN_POINT")[1]
                            fac = self.units.global_length[0]
                            point = tuple(float(c) * fac for c in xyz) + (0.0,) * (3 - len(xyz))
                    else:
                        v, kind = self.units.measure(r)
                        if v is not None and kind == "length":
                            size.append(v)
        return point, tuple(size)


# ------------------------------------------------------------------------------------------ reading
def has_semantic_pmi(p: P21File) -> bool:
    """True if the file has any semantic dimension, geometric tolerance or datum entity."""
    return any(p.count(t) for t in (*SIZE_TYPES, *LOCATION_TYPES, *TOLERANCE_TYPES, "DATUM"))


def _part_name(p: P21File) -> str:
    for i in p.ids_of("PRODUCT"):
        a = p.args(i, "PRODUCT")
        for x in a[:2]:
            if isinstance(x, str) and x.strip():
                return x.strip()
    return ""


def _no_pmi(path) -> VoxInspectError:
    return VoxInspectError(f"no semantic PMI in {path} (only graphical presentation / geometry)")


def read_ap242_detailed(path, keep_geometry: bool = False) -> Ap242Read:
    """Read the semantic PMI of ``path`` (see :func:`read_ap242`) with the facts behind it; with
    ``keep_geometry`` the OCCT reading (root shape, ``face_map``) is kept in ``.geometry``."""
    t0 = time.perf_counter()
    fpath = Path(path)
    if not fpath.is_file():
        raise InputError("no such file", path=path)
    p = P21File(fpath)
    if not has_semantic_pmi(p):
        raise _no_pmi(path)
    from freecad_voxinspect.common.cadguard import guard

    guard(fpath, "xcaf", p)  # a file that would end this process in OCCT's reader: an InputError instead
    geo = _Geometry(fpath, p)
    if geo.n_faces == 0:
        raise InputError("the STEP file has no B-rep faces to attach PMI to", path=path)
    sem = _Semantics(p, geo)
    xcaf_counts, xcaf_ndim, xcaf_tols = geo.xcaf()
    chars = []
    entities: dict = {}
    used_xcaf = set()
    dims = [(eid, rec) for eid, rec in sem.dimensions()]
    tols = [(eid, rec) for eid, rec in sem.tolerances()]
    for eid, rec in tols:
        if not rec["features"]:
            for j, (name, value, label, faces) in enumerate(xcaf_tols):
                if (j not in used_xcaf and faces and label and label == rec["label"]
                        and name == rec["characteristic"] and abs(value - rec["upper"]) < 1e-9):
                    used_xcaf.add(j)
                    rec["features"] = tuple(f"Face{i}" for i in faces)
                    break
    for prefix, records in (("D", dims), ("T", tols)):
        k = 0
        for eid, rec in records:
            if not rec["features"]:
                sem.skipped.append((eid, f"{rec['characteristic']}: no face found"))
                continue
            k += 1
            for key in ("nominal", "lower", "upper"):
                rec[key] = _clean(rec[key])
            chars.append(Characteristic(id=f"{prefix}{k}", **rec))
            entities[f"{prefix}{k}"] = eid
    datums = sem.datums()
    if not chars and not datums:
        raise _no_pmi(path)
    for eid, why in sem.skipped:
        log.info("%s: #%d skipped: %s", path, eid, why)
    plan = Plan(source="AP242", units="mm", characteristics=tuple(chars), datums=tuple(datums),
                part=_part_name(p))
    return Ap242Read(plan=plan, schema=p.schema, length_unit=sem.units.global_length[1], n_faces=geo.n_faces,
                     xcaf_tolerances=xcaf_counts, xcaf_dimensions=xcaf_ndim, skipped=sem.skipped,
                     entities=entities, xcaf_list=xcaf_tols, seconds=time.perf_counter() - t0,
                     geometry=geo if keep_geometry else None)


def read_ap242(path) -> Plan:
    """The inspection plan in a STEP AP242 file's semantic PMI, faces named ``FaceN`` (FreeCAD order),
    lengths in mm. Raises InputError for a missing/non-STEP/truncated file and VoxInspectError
    ``no semantic PMI in FILE (…)`` when the file holds only geometry or graphical PMI."""
    try:
        return read_ap242_detailed(path).plan
    except (ValueError, IndexError, KeyError, TypeError, AttributeError) as exc:
        # an instance whose arguments are not what AP242 prescribes (a damaged or hand-edited file): one line
        log.debug("reading the PMI of %s failed", path, exc_info=True)
        raise InputError(f"cannot interpret the PMI in this STEP file: an entity has unexpected arguments "
                         f"({type(exc).__name__}: {exc})", path=path) from None
