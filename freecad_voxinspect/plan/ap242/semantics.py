"""The semantics of AP242 PMI, read from the file text (:mod:`~freecad_voxinspect.plan.p21`): shape
aspects followed down to B-rep items, dimensions, geometric tolerances and datums turned into
:class:`~freecad_voxinspect.plan.model.Characteristic` keyword records and
:class:`~freecad_voxinspect.plan.model.Datum` objects; faces resolved through :mod:`.brep`.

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

from freecad_voxinspect.plan import iso286 as fits
from freecad_voxinspect.plan.ap242.brep import _Geometry
from freecad_voxinspect.plan.ap242.units import _Units
from freecad_voxinspect.plan.model import Datum, DatumTarget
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
_MATERIAL = {".MAXIMUM_MATERIAL_REQUIREMENT.": "M", ".LEAST_MATERIAL_REQUIREMENT.": "L",
             ".MAXIMUM_MATERIAL_CONDITION.": "M", ".LEAST_MATERIAL_CONDITION.": "L"}


def _enum_word(enum: str) -> str:
    return _MATERIAL.get(enum, enum.strip(".").lower())


def _num(x: float) -> str:
    return f"{x:.6g}"


def _clean(x):
    """Round away unit-conversion noise (``0.254000000000003`` → ``0.254``)."""
    return None if x is None else float(f"{x:.10g}") + 0.0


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
