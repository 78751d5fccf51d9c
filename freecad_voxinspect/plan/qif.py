"""The inspection plan as a QIF 3.0 document (``plan.qif``), and QIF schema validation with lxml.

Layout: ``DatumDefinitions`` / ``DatumReferenceFrames`` from the plan's datums and frames; one QIF
feature per CAD face (``Features``: definition, nominal, item named ``FaceN``; plane and cylinder
geometry when a :class:`~freecad_voxinspect.nominal.faces.Nominal` is given, otherwise an
``OtherSurfaceFeature``); one ``…CharacteristicDefinition`` / ``…Nominal`` / ``…Item`` triple per
characteristic, the item ``Name`` being the characteristic id and its ``FeatureItemIds`` the faces.
Ids are assigned in a fixed order, so the same plan always gives the same document.

Validation loads the QIF 3.0 XSD set offline (by default the copy in ``freecad_voxinspect/resources/qif``,
see its SOURCE.md): the ``../QIFLibrary/`` includes are resolved in the
given folder and the xmldsig import (a web address in ``QIFDocument.xsd``) is pointed at the local
``xmldsig-core-schema.xsd``, whose copy was moved into the qif3 namespace and is moved back.
"""

from __future__ import annotations

import math
import os
import uuid
from functools import lru_cache
from pathlib import Path

from lxml import etree

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.plan.model import Plan, parse_datum_ref

QIF_NS = "http://qifstandards.org/xsd/qif3"
DS_NS = "http://www.w3.org/2000/09/xmldsig#"
XSI_NS = "http://www.w3.org/2001/XMLSchema-instance"

#: our characteristic → (QIF element stem, family)
QIF_KINDS = {
    "distance": ("DistanceBetween", "linear"), "diameter": ("Diameter", "linear"),
    "radius": ("Radius", "linear"), "angle": ("AngleBetween", "angular"),
    "flatness": ("Flatness", "form"), "straightness": ("Straightness", "form"),
    "roundness": ("Circularity", "form"), "cylindricity": ("Cylindricity", "form"),
    "parallelism": ("Parallelism", "orientation"), "perpendicularity": ("Perpendicularity", "orientation"),
    "angularity": ("Angularity", "orientation"), "position": ("Position", "position"),
    "concentricity": ("Concentricity", "location"), "symmetry": ("Symmetry", "location"),
    "circular_runout": ("CircularRunout", "runout"), "total_runout": ("TotalRunout", "runout"),
    "line_profile": ("LineProfile", "profile"), "surface_profile": ("SurfaceProfile", "profile"),
}
_WITH_DRF = ("orientation", "position", "location", "runout", "profile")
_PRECEDENCE = ("PRIMARY", "SECONDARY", "TERTIARY")


def _q(tag: str) -> str:
    return f"{{{QIF_NS}}}{tag}"


def _num(x: float) -> str:
    return repr(float(x)) if float(x) != int(x) or abs(x) >= 1e15 else f"{float(x):.1f}"


def _sub(parent, tag: str, text=None, **attrs):
    el = etree.SubElement(parent, _q(tag), {k: str(v) for k, v in attrs.items()})
    if text is not None:
        el.text = text if isinstance(text, str) else _num(text)
    return el


def _vec(v) -> str:
    return " ".join(_num(float(c)) for c in v)


def _unit(v) -> list:
    n = math.sqrt(sum(float(c) ** 2 for c in v)) or 1.0
    return [float(c) / n for c in v]


class _Ids:
    """QIF ids: positive integers unique in the document, from ``start``."""

    def __init__(self, start: int = 1):
        self.n = start - 1

    def __call__(self) -> int:
        self.n += 1
        return self.n


def _material(mods) -> str:
    return "MAXIMUM" if "M" in mods else "LEAST" if "L" in mods else "NONE"


def _feature(defs, noms, items, ids: _Ids, name: str, face) -> int:
    """Definition, nominal and item of one CAD face; returns the item id."""
    kind = getattr(face, "kind", "other") if face is not None else "other"
    params = getattr(face, "params", {}) if face is not None else {}
    d_id, n_id, i_id = ids(), ids(), ids()
    if kind == "plane" and "normal" in params:
        _sub(defs, "PlaneFeatureDefinition", id=d_id)
        n = _sub(noms, "PlaneFeatureNominal", id=n_id)
        _sub(n, "FeatureDefinitionId", str(d_id))
        _sub(n, "Location", _vec(params.get("point", (0, 0, 0))))
        _sub(n, "Normal", _vec(_unit(params["normal"])))
        stem = "Plane"
    elif kind == "cylinder" and "axis" in params:
        d = _sub(defs, "CylinderFeatureDefinition", id=d_id)
        _sub(d, "InternalExternal", "EXTERNAL" if params.get("convex", True) else "INTERNAL")
        _sub(d, "Diameter", 2.0 * float(params["radius"]))
        n = _sub(noms, "CylinderFeatureNominal", id=n_id)
        _sub(n, "FeatureDefinitionId", str(d_id))
        ax = _sub(n, "Axis")
        _sub(ax, "AxisPoint", _vec(params.get("center", (0, 0, 0))))
        _sub(ax, "Direction", _vec(_unit(params["axis"])))
        stem = "Cylinder"
    else:
        _sub(defs, "OtherSurfaceFeatureDefinition", id=d_id)
        n = _sub(noms, "OtherSurfaceFeatureNominal", id=n_id)
        _sub(n, "FeatureDefinitionId", str(d_id))
        stem = "OtherSurface"
    it = _sub(items, f"{stem}FeatureItem", id=i_id)
    _sub(it, "FeatureNominalId", str(n_id))
    _sub(it, "FeatureName", name)
    _sub(_sub(_sub(_sub(it, "DeterminationMode"), "Checked"), "CheckDetails"), "Measured")
    return i_id


def _datum_el(parent, tag: str, def_id: int, mods) -> None:
    el = _sub(parent, tag)
    _sub(el, "DatumDefinitionId", str(def_id))
    _sub(el, "MaterialModifier", _material(mods))
    _sub(el, "ReferencedComponent", "ACTUAL")
    return el


def document_root(key: str, created: str | None = None, standard: tuple = ("ISO", "1101", "2017")) -> tuple:
    """A ``QIFDocument`` with what every voxinspect QIF file starts with — QPId (a UUID from ``key``), version,
    header, the tolerancing standard and mm/degree units. Returns (root, id generator, standard id)."""
    ids = _Ids()
    root = etree.Element(_q("QIFDocument"), nsmap={None: QIF_NS, "xsi": XSI_NS})
    root.set("versionQIF", "3.0.0")
    _sub(root, "QPId", str(uuid.uuid5(uuid.NAMESPACE_URL, key)))
    if created:
        _sub(_sub(root, "Version"), "TimeCreated", created)
    app = _sub(_sub(root, "Header"), "Application")
    _sub(app, "Name", "voxinspect")
    _sub(app, "Organization", "voxinspect (FreeCAD workbench)")
    std_id = ids()
    std = _sub(_sub(root, "StandardsDefinitions", n=1), "Standard", id=std_id)
    _sub(_sub(std, "Organization"), "StandardsOrganizationEnum", standard[0])
    _sub(std, "Designator", standard[1])
    _sub(std, "Year", standard[2])
    units = _sub(_sub(root, "FileUnits"), "PrimaryUnits")
    ang = _sub(units, "AngularUnit")
    _sub(ang, "SIUnitName", "radian")
    _sub(ang, "UnitName", "degree")
    _sub(_sub(ang, "UnitConversion"), "Factor", "0.017453292519943295")
    lin = _sub(units, "LinearUnit")
    _sub(lin, "SIUnitName", "meter")
    _sub(lin, "UnitName", "mm")
    _sub(_sub(lin, "UnitConversion"), "Factor", "0.001")
    return root, ids, std_id


def plan_document(plan: Plan, nominal=None, *, created: str | None = None,
                  standard: tuple = ("ISO", "1101", "2017")) -> etree._ElementTree:
    """The QIF 3.0 ``QIFDocument`` of ``plan`` (faces typed from ``nominal`` if given); ``standard`` =
    (organisation, designator, year) of the tolerancing standard, e.g. ``("ASME", "Y14.5", "2009")``."""
    key = plan.to_json(indent=None)
    root, ids, std_id = document_root("voxinspect-plan:" + key, created, standard)
    # datums: every label named by the plan (defined datums first, then labels only used in frames)
    labels = [d.label for d in plan.datums]
    for c in plan.characteristics:
        for comp in c.datums:
            for lab, _ in parse_datum_ref(comp):
                if lab not in labels:
                    labels.append(lab)
    datum_ids = {}
    if labels:
        dd = _sub(root, "DatumDefinitions", n=len(labels))
        for lab in labels:
            datum_ids[lab] = ids()
            _sub(_sub(dd, "DatumDefinition", id=datum_ids[lab]), "DatumLabel", lab)
    frames = []
    for c in plan.characteristics:
        if c.datums and c.datums not in frames:
            frames.append(c.datums)
    frame_ids = {}
    if frames:
        fr = _sub(root, "DatumReferenceFrames", n=len(frames))
        for frame in frames:
            frame_ids[frame] = ids()
            f = _sub(fr, "DatumReferenceFrame", id=frame_ids[frame])
            ds = _sub(f, "Datums", n=min(len(frame), 3))
            for k, comp in enumerate(frame[:3]):
                d = _sub(ds, "Datum")
                refs = parse_datum_ref(comp)
                if len(refs) == 1:
                    _datum_el(d, "SimpleDatum", datum_ids[refs[0][0]], refs[0][1])
                else:
                    cd = _sub(d, "CompoundDatum", n=len(refs))
                    for j, (lab, mods) in enumerate(refs, start=1):
                        sd = _sub(cd, "Datum")
                        _datum_el(sd, "SimpleDatum", datum_ids[lab], mods)
                        _sub(sd, "SequenceNumber", str(j))
                _sub(_sub(d, "Precedence"), "PrecedenceEnum", _PRECEDENCE[k])
            _sub(f, "Name", "|".join(frame))

    # features: one per face, in face order
    faces = plan.faces()
    by_name = {}
    if nominal is not None:
        by_name = {f.name: f for f in nominal.faces}
    feature_items = {}
    if faces:
        feats = _sub(root, "Features")
        fdefs = _sub(feats, "FeatureDefinitions", n=len(faces))
        fnoms = _sub(feats, "FeatureNominals", n=len(faces))
        fitems = _sub(feats, "FeatureItems", n=len(faces))
        for name in faces:
            feature_items[name] = _feature(fdefs, fnoms, fitems, ids, name, by_name.get(name))

    chars = _sub(root, "Characteristics")
    _sub(chars, "FormalStandardId", str(std_id))
    defs = _sub(chars, "CharacteristicDefinitions", n=len(plan.characteristics))
    noms = _sub(chars, "CharacteristicNominals", n=len(plan.characteristics))
    items = _sub(chars, "CharacteristicItems", n=len(plan.characteristics))
    for c in plan.characteristics:
        stem, family = QIF_KINDS[c.characteristic]
        def_id, nom_id, item_id = ids(), ids(), ids()
        d = _sub(defs, f"{stem}CharacteristicDefinition", id=def_id)
        _sub(d, "Name", c.id)
        if family in ("linear", "angular"):
            if c.lower is None and c.upper is None:
                _sub(d, "NonTolerance", "MEASURED")
            else:
                tol = _sub(d, "Tolerance")
                if c.upper is not None:
                    _sub(tol, "MaxValue", c.upper)
                if c.lower is not None:
                    _sub(tol, "MinValue", c.lower)
                _sub(tol, "DefinedAsLimit", "false")
        else:
            _sub(d, "ToleranceValue", c.upper)
            if family in _WITH_DRF and c.datums:
                _sub(d, "DatumReferenceFrameId", str(frame_ids[c.datums]))
            if family in ("orientation", "position"):
                _sub(d, "MaterialCondition", _material(c.modifiers))
            zone = "DiametricalZone" if "diameter_zone" in c.modifiers else \
                "SphericalZone" if "spherical_zone" in c.modifiers else None
            if family == "position":
                _sub(_sub(d, "ZoneShape"), zone or "NonDiametricalZone")
            elif family == "orientation":
                _sub(_sub(d, "ZoneShape"), "DiametricalZone" if zone == "DiametricalZone" else "PlanarZone")
            elif stem in ("Straightness", "Concentricity"):
                _sub(_sub(d, "ZoneShape"), zone if zone == "DiametricalZone" else "NonDiametricalZone")
        n = _sub(noms, f"{stem}CharacteristicNominal", id=nom_id)
        _sub(n, "CharacteristicDefinitionId", str(def_id))
        _sub(n, "Name", c.id)
        if family in ("linear", "angular"):
            _sub(n, "TargetValue", c.nominal)
        if stem in ("DistanceBetween", "AngleBetween"):
            _sub(n, "AnalysisMode", "THREEDIMENSIONAL")
        elif stem == "LineProfile":
            _sub(n, "Vector", "0 0 1")  # the section direction is not part of the plan
        elif stem == "Angularity":
            _sub(n, "Angle", 0.0)  # the basic angle lives in the CAD, not in the plan
        it = _sub(items, f"{stem}CharacteristicItem", id=item_id)
        attrs = {"voxinspect_characteristic": c.characteristic, "features": ";".join(c.features),
                 "modifiers": ";".join(c.modifiers), "label": c.label, "basic": "true" if c.basic else ""}
        attrs = {k: v for k, v in attrs.items() if v}
        a = _sub(it, "Attributes", n=len(attrs))
        for k, v in attrs.items():
            _sub(a, "AttributeStr", name=k, value=v)
        _sub(it, "Name", c.id)
        _sub(_sub(it, "CharacteristicDesignator"), "Designator", c.id)
        fids = [feature_items[f] for f in c.features if f in feature_items]
        if fids:
            el = _sub(it, "FeatureItemIds", n=len(fids))
            for i in fids:
                _sub(el, "Id", str(i))
        _sub(it, "CharacteristicNominalId", str(nom_id))
    root.set("idMax", str(ids.n))
    return etree.ElementTree(root)


#: an alias under the name the batch/report code looks for
qif_document = plan_document


def write_qif(plan: Plan, path, nominal=None) -> Path:
    """Write ``plan.qif``."""
    path = Path(path)
    plan_document(plan, nominal).write(str(path), xml_declaration=True, encoding="UTF-8", pretty_print=True)
    return path


#: the QIF 3.0 XSD set shipped in the package (Boost licence: ``resources/qif/SOURCE.md``, ``LICENSE.md``)
PACKAGE_XSD_DIR = Path(__file__).resolve().parents[1] / "resources" / "qif"


def default_xsd_dir() -> Path:
    """``$VOXINSPECT_QIF_XSD`` or the package's own QIF 3.0 XSD set (``freecad_voxinspect/resources/qif``)."""
    env = os.environ.get("VOXINSPECT_QIF_XSD")
    if env:
        return Path(env)
    return PACKAGE_XSD_DIR


@lru_cache(maxsize=4)
def _schema(xsd_dir: str) -> etree.XMLSchema:
    xsd = Path(xsd_dir)
    entry = xsd / "QIFDocument.xsd"
    if not entry.is_file():
        raise InputError("QIF schema entry point QIFDocument.xsd not found", path=xsd)

    class _Local(etree.Resolver):
        def resolve(self, url, pubid, context):
            name = os.path.basename(url)
            if "xmldsig" in name:
                text = (xsd / "xmldsig-core-schema.xsd").read_text(encoding="utf-8")
                head, sep, body = text.partition("<xs:schema")
                for attr in ("xmlns", "xmlns:t", "targetNamespace"):
                    body = body.replace(f'{attr}="{QIF_NS}"', f'{attr}="{DS_NS}"', 1)
                return self.resolve_string(sep + body, context)
            if (xsd / name).is_file():
                return self.resolve_filename(str(xsd / name), context)
            return None

    parser = etree.XMLParser(no_network=True)
    parser.resolvers.add(_Local())
    return etree.XMLSchema(etree.parse(str(entry), parser))


def qif_schema(xsd_dir=None) -> etree.XMLSchema:
    """The QIF 3.0 schema from ``xsd_dir`` (default :func:`default_xsd_dir`), loaded offline and cached."""
    return _schema(str(Path(xsd_dir) if xsd_dir is not None else default_xsd_dir()))


def validate_qif(doc, xsd_dir=None) -> list:
    """Schema errors of ``doc`` (a path, ElementTree or Element) as ``line N: message``; [] when valid."""
    if isinstance(doc, (str, Path)):
        try:
            tree = etree.parse(str(doc))
        except (OSError, etree.XMLSyntaxError) as exc:
            raise InputError(f"not readable as XML ({exc})", path=doc) from None
    else:
        tree = doc
    schema = qif_schema(xsd_dir)
    if schema.validate(tree):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


def read_qif_characteristics(doc) -> list:
    """``[(name, QIF stem, features)]`` of the characteristic items of a plan document (for checks)."""
    tree = etree.parse(str(doc)) if isinstance(doc, (str, Path)) else doc
    root = tree.getroot() if hasattr(tree, "getroot") else tree
    names = {}
    for it in root.iter():
        if isinstance(it.tag, str) and it.tag.endswith("FeatureItem") and it.get("id"):
            names[it.get("id")] = it.findtext(_q("FeatureName"))
    out = []
    for items in root.iter(_q("CharacteristicItems")):
        for it in items:
            if not isinstance(it.tag, str):
                continue
            stem = etree.QName(it).localname[: -len("CharacteristicItem")]
            fids = [e.text for e in it.iterfind(f"{_q('FeatureItemIds')}/{_q('Id')}")]
            out.append((it.findtext(_q("Name")), stem, [names.get(i) for i in fids]))
    return out


__all__ = ["QIF_KINDS", "plan_document", "qif_document", "write_qif", "qif_schema", "validate_qif",
           "default_xsd_dir", "read_qif_characteristics"]
