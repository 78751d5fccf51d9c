"""QIF 3.0 results: schema-valid against the package's XSD set, one MeasurementResults per cavity whose
measurements reference the plan's characteristic items, statuses and values as in the summary."""

from __future__ import annotations

from pathlib import Path

import pytest
from lxml import etree

from freecad_voxinspect.report import CavityOutcome, summarize
from freecad_voxinspect.report.qif_results import KINDS, STATUS, qif_schema, results_document, validate_qif, write_results_qif

from conftest import QIF_SAMPLES

XSD = Path(__file__).resolve().parents[1] / "freecad_voxinspect" / "resources" / "qif"  # the package's copy
QIF = "{http://qifstandards.org/xsd/qif3}"
ALL_KINDS = sorted(KINDS)


def _plan():
    plan = []
    for i, kind in enumerate(ALL_KINDS, 1):
        if kind in ("distance", "diameter", "radius", "angle"):
            nominal = {"distance": 40.0, "diameter": 2.0, "radius": 1.5, "angle": 90.0}[kind]
            plan.append({"id": str(i), "characteristic": kind, "features": ["Face1", "Face2"][: 2 if kind in
                         ("distance", "angle") else 1], "nominal": nominal, "lower": -0.05, "upper": 0.05})
        else:
            plan.append({"id": str(i), "characteristic": kind, "features": ["Face3"], "nominal": 0.0, "lower": None,
                         "upper": 0.03, "datums": ["A"]})
    return plan


def _outcomes():
    plan = _plan()
    verdicts = ["accept", "reject", "undecided", "not measured"]
    outs = []
    for c in range(1, 4):
        chars = []
        for k, p in enumerate(plan):
            verdict = verdicts[(k + c) % 4]
            value = None if verdict == "not measured" else p["nominal"] + 0.001 * (k + 1) * c
            chars.append({**p, "value": value, "uncertainty": 0.004, "verdict": verdict, "reason": "", "methods": {},
                          "points_used": 100})
        outs.append(CavityOutcome(f"cavity_{c}", f"cavity_{c}.ply",
                                  {"part": "lever", "scan": "x", "points": 1, "alignment": {}, "clusters": [],
                                   "characteristics": chars, "timings": {}}))
    outs.append(CavityOutcome("cavity_4", "cavity_4.ply", None, "not a PLY file"))
    return outs


@pytest.fixture(scope="module")
def summary():
    return summarize(_outcomes())


def test_results_qif_is_schema_valid_and_references_the_plan(tmp_path, summary):
    path = write_results_qif(summary, tmp_path / "results.qif", date="2024-05-02T09:30:00", mould="M-204",
                             note="T1")
    assert validate_qif(path, XSD) == []
    root = etree.parse(str(path)).getroot()
    assert root.get("versionQIF") == "3.0.0"
    ids = [int(e.get("id")) for e in root.iter() if isinstance(e.tag, str) and e.get("id")]
    assert len(ids) == len(set(ids)) and int(root.get("idMax")) == max(ids)
    items = {e.get("id"): e for e in root.find(f"{QIF}Characteristics/{QIF}CharacteristicItems")}
    assert sorted(e.findtext(f"{QIF}Name") for e in items.values()) == sorted(str(i) for i in range(1, 19))
    mrs = root.findall(f"{QIF}Results/{QIF}MeasurementResultsSet/{QIF}MeasurementResults")
    assert len(mrs) == 4  # one per cavity, the failed one included
    serial = {e.get("id"): e.findtext(f"{QIF}SerialNumber")
              for e in root.iter(f"{QIF}ActualComponent")}
    for mr in mrs:
        cavity = serial[mr.findtext(f"{QIF}ActualComponentIds/{QIF}Id")]
        attrs = {a.get("name"): a.get("value") for a in mr.iter(f"{QIF}AttributeStr")}
        assert attrs["cavity"] == cavity and attrs["mould"] == "M-204" and attrs["note"] == "T1"
        status = mr.findtext(f"{QIF}InspectionStatus/{QIF}InspectionStatusEnum")
        if cavity == "cavity_4":
            assert status == "SYSERROR" and attrs["error"] == "not a PLY file"
        else:
            assert status == "FAIL"  # every cavity here has a reject
        meas = mr.find(f"{QIF}MeasuredCharacteristics/{QIF}CharacteristicMeasurements")
        assert int(meas.get("n")) == len(meas) == 18
        for m in meas:
            item = items[m.findtext(f"{QIF}CharacteristicItemId")]
            char_id = item.findtext(f"{QIF}Name")
            # the measurement element matches the item's type (DiameterCharacteristicMeasurement → …Item)
            assert etree.QName(m).localname.replace("Measurement", "Item") == etree.QName(item).localname
            expected = summary.measurement(cavity, char_id)
            assert m.findtext(f"{QIF}Status/{QIF}CharacteristicStatusEnum") == STATUS[expected.verdict]
            value = m.find(f"{QIF}Value")
            if expected.value is None:
                assert value is None
            else:
                assert float(value.text) == pytest.approx(expected.value, abs=1e-12)
                assert float(value.get("combinedUncertainty")) == pytest.approx(0.002)


def test_definitions_carry_nominals_and_limits(summary):
    root = results_document(summary, date="2024-05-02").getroot()
    defs = root.find(f"{QIF}Characteristics/{QIF}CharacteristicDefinitions")
    by_name = {d.findtext(f"{QIF}Name"): d for d in defs}
    diameter = by_name[str(ALL_KINDS.index("diameter") + 1)]
    assert etree.QName(diameter).localname == "DiameterCharacteristicDefinition"
    assert float(diameter.findtext(f"{QIF}Tolerance/{QIF}MaxValue")) == pytest.approx(0.05)
    assert float(diameter.findtext(f"{QIF}Tolerance/{QIF}MinValue")) == pytest.approx(-0.05)
    flat = by_name[str(ALL_KINDS.index("flatness") + 1)]
    assert float(flat.findtext(f"{QIF}ToleranceValue")) == pytest.approx(0.03)
    noms = {n.findtext(f"{QIF}Name"): n for n in root.find(f"{QIF}Characteristics/{QIF}CharacteristicNominals")}
    assert float(noms[str(ALL_KINDS.index("distance") + 1)].findtext(f"{QIF}TargetValue")) == 40.0


def test_a_plan_document_is_reused_with_its_ids(summary):
    """Given the plan's own QIF (here: a results document stripped of its Results), the results reference
    the plan's item ids instead of defining the characteristics again."""
    plan_doc = results_document(summary, date="2024-05-01").getroot()
    plan_doc.remove(plan_doc.find(f"{QIF}Results"))
    plan_items = {e.findtext(f"{QIF}Name"): e.get("id")
                  for e in plan_doc.find(f"{QIF}Characteristics/{QIF}CharacteristicItems")}
    tree = results_document(summary, plan_doc, date="2024-05-02")
    assert validate_qif(tree, XSD) == []
    root = tree.getroot()
    assert len(root.find(f"{QIF}Characteristics/{QIF}CharacteristicItems")) == len(plan_items)
    refs = {m.findtext(f"{QIF}CharacteristicItemId") for m in root.iter()
            if isinstance(m.tag, str) and m.tag.endswith("CharacteristicMeasurement")}
    assert refs == set(plan_items.values())


def test_the_validator_rejects_a_broken_document_and_accepts_the_samples(summary):
    tree = results_document(summary, date="2024-05-02")
    mr = tree.getroot().find(f"{QIF}Results/{QIF}MeasurementResultsSet/{QIF}MeasurementResults")
    mr.remove(mr.find(f"{QIF}InspectionStatus"))  # required
    errors = validate_qif(tree, XSD)
    assert errors and any("InspectionStatus" in e for e in errors)
    samples = QIF_SAMPLES
    for sample in ("QIFwidget/WIDGET_QIF_RESULTS.QIF", "Results/QIF_Results_Sample.QIF"):
        assert validate_qif(samples / sample, XSD) == [], sample
    assert qif_schema(str(XSD)) is qif_schema(str(XSD))  # loaded once


def test_results_reuse_the_plans_own_qif_export(summary):
    """With the plan package's ``plan_document`` (what the batch passes), the results keep the plan's
    definitions, features and item ids and add one MeasurementResults per cavity; still schema-valid."""
    from freecad_voxinspect.plan.model import Characteristic, Datum, Plan
    from freecad_voxinspect.plan.qif import plan_document

    plan = Plan(source="csv", units="mm", characteristics=[Characteristic.from_dict(p) for p in _plan()],
                datums=[Datum(label="A", features=("Face4",))])
    pdoc = plan_document(plan)
    plan_items = {e.findtext(f"{QIF}Name"): e.get("id")
                  for e in pdoc.getroot().find(f"{QIF}Characteristics/{QIF}CharacteristicItems")}
    tree = results_document(summary, pdoc, date="2024-05-02")
    assert validate_qif(tree, XSD) == []
    root = tree.getroot()
    assert root.find(f"{QIF}Features") is not None  # the plan's features survive
    items = root.find(f"{QIF}Characteristics/{QIF}CharacteristicItems")
    assert {e.findtext(f"{QIF}Name"): e.get("id") for e in items} == plan_items
    refs = {}
    for m in root.iter():
        if isinstance(m.tag, str) and m.tag.endswith("CharacteristicMeasurement"):
            refs.setdefault(m.findtext(f"{QIF}CharacteristicItemId"), 0)
            refs[m.findtext(f"{QIF}CharacteristicItemId")] += 1
    assert set(refs) == set(plan_items.values()) and set(refs.values()) == {4}  # 4 cavities each
    assert int(root.get("idMax")) == max(int(e.get("id")) for e in root.iter() if isinstance(e.tag, str) and
                                         e.get("id"))
