"""QIF 3.0 results of a batch: ``results.qif`` with one ``MeasurementResults`` per cavity.

The document carries the plan's characteristics (``CharacteristicDefinitions`` / ``Nominals`` /
``Items``, the item ``Name`` is the characteristic id) and, under ``Results``, one
``MeasurementResults`` per cavity whose ``CharacteristicMeasurements`` reference those items; each
cavity is also an ``ActualComponent`` (``SerialNumber`` = cavity name). When the plan's own QIF export
(:mod:`freecad_voxinspect.plan.qif`) provides the characteristics, they are reused as they are and only
the results are appended, so plan and results share ids.

Verdicts map to QIF statuses: accept → PASS, reject → FAIL, undecided → INDETERMINATE,
not measured → NOT_ANALYZED. U (k = 2) is written as ``combinedUncertainty`` = U/2 (a standard
uncertainty) with the expanded value as an attribute. Units: mm and degrees.

Validation (:func:`validate_qif`) is the plan's: the QIF 3.0 XSD set loaded offline with lxml (by default the
package's own copy, ``freecad_voxinspect/resources/qif``).
"""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
from typing import Sequence

from lxml import etree

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.common.outputs import atomic_path, xml_text
from freecad_voxinspect.plan.qif import QIF_KINDS, _Ids, _num, _q, document_root
from freecad_voxinspect.plan.qif import _sub as _plan_sub
from freecad_voxinspect.report.summary import GEOMETRIC, Measurement, Summary

_AFTER_RESULTS = ("Statistics", "ManufacturingProcessTraceabilities", "Rules", "UserDataXML", "Signature")
STATUS = {"accept": "PASS", "reject": "FAIL", "undecided": "INDETERMINATE", "not measured": "NOT_ANALYZED",
          "info": "BASIC_OR_THEORETIC_EXACT_DIMENSION"}  # QIF 3:2018 5.10.2.6
KINDS = QIF_KINDS  # our characteristic name → (QIF element stem, family), shared with the plan export


def _sub(parent, tag: str, text=None, **attrs):
    """An element whose text and attributes are XML 1.0 text (a NUL or control character in an id, a cavity
    name or an error message becomes U+FFFD instead of failing the whole file)."""
    if isinstance(text, str):
        text = xml_text(text)
    return _plan_sub(parent, tag, text, **{k: xml_text(v) if isinstance(v, str) else v for k, v in attrs.items()})


def _ids(parent, tag: str, ids: Sequence[int]):
    el = _sub(parent, tag, n=len(ids))
    for i in ids:
        _sub(el, "Id", str(i))
    return el


def _attributes(parent, strings: dict = (), doubles: dict = ()):
    items = [(k, v) for k, v in dict(strings).items() if v not in (None, "")]
    dbl = [(k, v) for k, v in dict(doubles).items() if v is not None]
    if not items and not dbl:
        return None
    el = _sub(parent, "Attributes", n=len(items) + len(dbl))
    for k, v in items:
        _sub(el, "AttributeStr", name=k, value=v)
    for k, v in dbl:
        _sub(el, "AttributeD1", name=k, value=_num(v))
    return el


def qif_schema(xsd_dir: str | Path | None = None) -> etree.XMLSchema:
    """The QIF 3.0 schema loaded offline (shared with the plan's QIF export, cached)."""
    from freecad_voxinspect.plan.qif import qif_schema as _plan_schema

    return _plan_schema(xsd_dir)


def validate_qif(doc, xsd_dir: str | Path | None = None) -> list:
    """Schema errors of ``doc`` (path, ElementTree or Element) as strings; empty when valid."""
    from freecad_voxinspect.plan.qif import validate_qif as _plan_validate

    return _plan_validate(doc, xsd_dir)


def _definition(defs, noms, items, ch, ids: _Ids, drf_id) -> int | None:
    """Definition, nominal and item of one characteristic; returns the item id (None if unmapped)."""
    stem, family = KINDS.get(ch.kind, (None, None))
    if stem is None:
        return None
    def_id, nom_id, item_id = ids(), ids(), ids()
    d = _sub(defs, f"{stem}CharacteristicDefinition", id=def_id)
    _sub(d, "Name", ch.id)
    # deviations back from the absolute limits, rounded to undo the float round trip
    lo_dev = None if ch.lower_limit is None else float(f"{ch.lower_limit - (ch.nominal or 0.0):.12g}")
    hi_dev = None if ch.upper_limit is None else float(f"{ch.upper_limit - (ch.nominal or 0.0):.12g}")
    if family in ("linear", "angular"):
        tol = _sub(d, "Tolerance")
        if hi_dev is not None:
            _sub(tol, "MaxValue", hi_dev)
        if lo_dev is not None or hi_dev is None:
            _sub(tol, "MinValue", lo_dev if lo_dev is not None else 0.0)
        _sub(tol, "DefinedAsLimit", "false")
    else:
        _sub(d, "ToleranceValue", ch.upper_limit if ch.upper_limit is not None else 0.0)
        if family in ("orientation", "position", "location", "runout", "profile"):
            _sub(d, "DatumReferenceFrameId", str(drf_id))
        if family == "orientation":
            _sub(d, "MaterialCondition", "NONE")
            _sub(_sub(d, "ZoneShape"), "PlanarZone")
        elif family == "position":
            _sub(d, "MaterialCondition", "NONE")
            _sub(_sub(d, "ZoneShape"), "DiametricalZone")
        elif stem == "Concentricity":
            _sub(_sub(d, "ZoneShape"), "DiametricalZone")
        elif stem == "Straightness":
            _sub(_sub(d, "ZoneShape"), "NonDiametricalZone")
    n = _sub(noms, f"{stem}CharacteristicNominal", id=nom_id)
    _sub(n, "CharacteristicDefinitionId", str(def_id))
    _sub(n, "Name", ch.id)
    if family in ("linear", "angular") and ch.nominal is not None:
        _sub(n, "TargetValue", ch.nominal)
    if stem == "DistanceBetween":
        _sub(n, "AnalysisMode", "THREEDIMENSIONAL")
    elif stem == "AngleBetween":
        _sub(n, "AnalysisMode", "THREEDIMENSIONAL")
    elif stem == "Angularity" and ch.nominal:
        _sub(n, "Angle", ch.nominal)
    elif stem == "LineProfile":
        _sub(n, "Vector", "0 0 1")  # section direction: not part of our plan data
    it = _sub(items, f"{stem}CharacteristicItem", id=item_id)
    _attributes(it, {"features": ";".join(ch.features), "voxinspect_characteristic": ch.kind})
    _sub(it, "Name", ch.id)
    _sub(_sub(it, "CharacteristicDesignator"), "Designator", ch.id)
    _sub(it, "CharacteristicNominalId", str(nom_id))
    return item_id


def _plan_items(root) -> dict:
    """{characteristic id: (item QIF id, element stem)} from a plan document's CharacteristicItems."""
    out = {}
    for items in root.iter(_q("CharacteristicItems")):
        for it in items:
            if not isinstance(it.tag, str) or not it.tag.endswith("CharacteristicItem"):
                continue
            name = it.findtext(_q("Name")) or it.findtext(f"{_q('CharacteristicDesignator')}/{_q('Designator')}")
            if name is not None:
                out[name.strip()] = (int(it.get("id")), etree.QName(it).localname[:-len("CharacteristicItem")])
    return out


def _max_id(root) -> int:
    return max((int(el.get("id")) for el in root.iter() if isinstance(el.tag, str) and
                el.get("id", "").isdigit()), default=0)


def _measurement(parent, m: Measurement, item_id: int, stem: str, ids: _Ids, component_id: int) -> None:
    el = _sub(parent, f"{stem}CharacteristicMeasurement", id=ids())
    _attributes(el, {"reason": m.reason}, {"expanded_uncertainty_k2": m.uncertainty})
    _sub(_sub(el, "Status"), "CharacteristicStatusEnum", STATUS[m.verdict])
    _sub(el, "CharacteristicItemId", str(item_id))
    _sub(el, "ActualComponentId", str(component_id))
    if m.measured:
        v = _sub(el, "Value", m.value)
        if m.uncertainty is not None:
            v.set("combinedUncertainty", _num(abs(m.uncertainty) / 2.0))
            v.set("meanError", "0")


def _cavity_status(summary: Summary, cavity: str) -> str:
    if cavity in summary.errors:
        return "SYSERROR"
    st = summary.cavity(cavity)
    if st.rejected:
        return "FAIL"
    if st.undecided or st.not_measured:
        return "UNKNOWN"
    return "PASS"


def results_document(summary: Summary, plan_document=None, *, date: str | None = None, mould: str = "",
                     note: str = "") -> etree._ElementTree:
    """The QIF results document; ``plan_document`` (a QIFDocument Element/ElementTree of the plan) is reused."""
    created = date or _dt.datetime.now().replace(microsecond=0).isoformat()
    if plan_document is not None:
        root = plan_document.getroot() if hasattr(plan_document, "getroot") else plan_document
        root = etree.fromstring(etree.tostring(root))
        if root.tag != _q("QIFDocument"):
            raise InputError("the plan's QIF export is not a QIFDocument", field="plan_document")
        for old in root.findall(_q("Results")):
            root.remove(old)
        ids = _Ids(_max_id(root) + 1)
        mapped = _plan_items(root)
    else:
        key = f"voxinspect:{summary.part}:{mould}:{created}:{','.join(summary.cavities)}"
        root, ids, std_id = document_root(key, _xsd_datetime(created))
        drf_id = ids()
        drfs = _sub(root, "DatumReferenceFrames", n=1)
        _sub(drfs, "DatumReferenceFrame", id=drf_id)
        chars = _sub(root, "Characteristics")
        _sub(chars, "FormalStandardId", str(std_id))
        defs = _sub(chars, "CharacteristicDefinitions")
        noms = _sub(chars, "CharacteristicNominals")
        items = _sub(chars, "CharacteristicItems")
        mapped = {}
        for ch in summary.characteristics:
            item = _definition(defs, noms, items, ch, ids, drf_id)
            if item is not None:
                mapped[ch.id] = (item, KINDS[ch.kind][0])
        for el in (defs, noms, items):
            el.set("n", str(len(el)))
        if not len(defs):
            root.remove(chars)
    results = etree.Element(_q("Results"))
    after = next((el for el in root if isinstance(el.tag, str) and etree.QName(el).localname in _AFTER_RESULTS), None)
    if after is not None:  # keep QIFDocument's element order
        after.addprevious(results)
    else:
        root.append(results)
    component_ids = {c: ids() for c in summary.cavities}
    mrs = _sub(results, "MeasurementResultsSet", n=len(summary.cavities))
    for cavity in summary.cavities:
        mr = _sub(mrs, "MeasurementResults", id=ids())
        _attributes(mr, {"cavity": cavity, "mould": mould, "campaign": created, "note": note,
                         "scan": summary.cavity(cavity).scan, "error": summary.errors.get(cavity)})
        rows = [(m, mapped[m.characteristic]) for m in summary.measurements
                if m.cavity == cavity and m.characteristic in mapped]
        if rows:
            cms = _sub(_sub(mr, "MeasuredCharacteristics"), "CharacteristicMeasurements", n=len(rows))
            for m, (item_id, stem) in rows:
                _measurement(cms, m, item_id, stem, ids, component_ids[cavity])
        _sub(_sub(mr, "InspectionStatus"), "InspectionStatusEnum", _cavity_status(summary, cavity))
        _ids(mr, "ActualComponentIds", [component_ids[cavity]])
    sets = _sub(_sub(results, "ActualComponentSets", n=1), "ActualComponentSet", n=len(summary.cavities))
    for cavity in summary.cavities:
        ac = _sub(sets, "ActualComponent", id=component_ids[cavity])
        _attributes(ac, {"cavity": cavity, "mould": mould})
        _sub(ac, "SerialNumber", cavity)
        _sub(_sub(ac, "Status"), "InspectionStatusEnum", _cavity_status(summary, cavity))
    root.set("idMax", str(ids.n))
    return etree.ElementTree(root)


def _xsd_datetime(text: str) -> str:
    """An xs:dateTime for a campaign date given as a date or a date-time."""
    try:
        return _dt.datetime.fromisoformat(text).replace(microsecond=0).isoformat()
    except ValueError:
        return _dt.datetime.now().replace(microsecond=0).isoformat()


def write_results_qif(summary: Summary, path: str | Path, plan_document=None, **kw) -> Path:
    """Write ``results.qif`` (see :func:`results_document`), atomically."""
    path = Path(path)
    tree = results_document(summary, plan_document, **kw)
    with atomic_path(path) as tmp:
        tree.write(str(tmp), xml_declaration=True, encoding="UTF-8", pretty_print=True)
    return path


__all__ = ["GEOMETRIC", "qif_schema", "validate_qif", "results_document", "write_results_qif"]
