"""The B-rep of an AP242 file as OCCT reads it (``STEPCAFControl_Reader``, XCAF, GD&T mode): the root
shape's face map names faces ``FaceN`` (FreeCAD's ``Part.read(f).Faces`` order); STEP items are turned
into face indices through OCCT's transfer map (``STEPConstruct.FindShape``), free curves/points by
proximity; XCAF's own GD&T reading is kept for cross-checks and as a face-reference fallback.
OCP is imported inside the methods only."""

from __future__ import annotations

import logging
import math
from pathlib import Path

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.plan.p21 import P21File

log = logging.getLogger(__name__)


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
