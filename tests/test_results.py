"""Typed results (#14): results.json read into dataclasses and written back unchanged, and the one limits rule.

The round trips use real documents: the demo's results.json (tests/data/results), the batch report tests'
results dicts (tests/test_report.py) in the batch's own format (indent 2, NaN allowed), a document without a pose.
The limits regression: the three readers that each had their own ``absolute_limits`` (the plan, the batch
summary, the workbench document) give one answer, and a basic dimension has no limits of its own.
"""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import pytest

from freecad_voxinspect.common.vocabulary import INSTRUMENT_U, SEVERITY, VERDICTS, normalise_kind
from freecad_voxinspect.plan.model import Characteristic, Plan, absolute_limits as plan_limits
from freecad_voxinspect.report.summary import CavityOutcome, measurements_of, summarize
from freecad_voxinspect.results import (
    CharacteristicResult,
    InspectionResult,
    absolute_limits,
    entry_limits,
    limits_text,
)

DATA = Path(__file__).resolve().parent / "data" / "results"


def _test_report():
    spec = importlib.util.spec_from_file_location("_report_fixtures", Path(__file__).with_name("test_report.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_demo_results_round_trip_byte_for_byte():
    text = (DATA / "demo_results.json").read_text(encoding="utf-8")
    res = InspectionResult.from_json(text)
    assert res.dumps(indent=1) == text  # exactly as ``voxinspect inspect`` / the demo writes it
    assert InspectionResult.read(DATA / "demo_results.json") == res
    # typed: the demo's rejected pin and its accepted neighbours
    pin = res.characteristic("PIN1")
    assert (pin.kind, pin.verdict, pin.limits) == ("diameter", "reject", (1.98, 2.02))
    assert pin.deviation == pytest.approx(-0.0299, abs=1e-3) and pin.uncertainty >= INSTRUMENT_U
    assert res.alignment.ok and len(res.alignment.matrix) == 4 and res.alignment.rms < 0.01
    assert res.summary == {"verdict": "reject", "counts": {"accept": 6, "reject": 1, "undecided": 0,
                                                           "not measured": 0, "info": 0}}
    assert res.characteristic("FLAT").is_zone and res.characteristic("FLAT").limits == (0.0, 0.01)


def test_batch_results_round_trip_in_the_batch_format():
    rep = _test_report()
    outcomes = [o for o in rep.synthetic_outcomes() if o.ok]
    assert len(outcomes) == 8
    for o in outcomes:
        doc = json.loads(json.dumps(o.results))
        back = InspectionResult.from_json(doc).to_json()
        assert back == doc and list(back) == list(doc)
        assert [list(c) for c in back["characteristics"]] == [list(c) for c in doc["characteristics"]]
        text = json.dumps(o.results, indent=2, allow_nan=True) + "\n"  # batch.write_cavity_results
        assert json.dumps(InspectionResult.from_json(text).to_json(), indent=2, allow_nan=True) + "\n" == text
    # a NaN survives byte for byte, an instance list and unknown keys keep their place
    doc = json.loads(json.dumps(outcomes[0].results))
    ch = doc["characteristics"][1]
    ch.update(uncertainty=float("nan"), instances=[
        {"features": ["Face7"], "value": 1.99, "uncertainty": 0.004, "verdict": "accept", "points_used": 10},
        {"features": ["Face8"], "value": None, "uncertainty": None, "verdict": "not measured", "points_used": 0,
         "reason": "no scan points"}], future_field={"x": 1})
    text = json.dumps(doc, indent=2, allow_nan=True)
    res = InspectionResult.from_json(text)
    assert json.dumps(res.to_json(), indent=2, allow_nan=True) == text
    typed = res.characteristics[1]
    assert [i.measured for i in typed.instances] == [True, False] and typed.extra == {"future_field": {"x": 1}}


def test_a_document_without_a_pose_round_trips():
    doc = {"part": "lever", "scan": "x.ply", "points": 10, "units": "mm", "warnings": ["no pose"],
           "alignment": {"matrix": None, "rms": None, "notes": ["no pose"]},
           "segmentation": {"voxels": [1, 1, 1], "noise_sigma": 0.004, "clusters": 0, "timings": {}},
           "clusters": [], "characteristics": [], "timings": {"total": 0.1}}
    res = InspectionResult.from_json(doc)
    assert res.to_json() == doc and list(res.to_json()) == list(doc) and "faces" not in res.to_json()
    assert not res.alignment.ok and res.verdict == "not measured"


def test_entries_built_from_the_plan_are_the_inspection_entries():
    from freecad_voxinspect.pipeline.inspection import not_measured_entry

    chars = [Characteristic("T", "distance", ("Face1", "Face2"), 2.0, -0.02, 0.02, label="thickness"),
             Characteristic("F", "flatness", ("Face1",), 0.0, None, 0.01),
             Characteristic("B", "distance", ("Face1", "Face2"), 75.0, -0.1, 0.1, basic=True),
             Characteristic("R", "distance", ("Face1", "Face2"), 5.0, -0.1, 0.1, modifiers=("reference",)),
             Characteristic("M", "radius", ("Face3",), 0.2, None, 0.0, modifiers=("max",))]
    for ch in chars:
        assert CharacteristicResult.from_characteristic(ch, "why").to_json() == not_measured_entry(ch, "why")
        entry = not_measured_entry(ch)
        assert list(CharacteristicResult.from_json(entry).to_json()) == list(entry)


def same(got, want) -> bool:
    """Pairs of limits equal to 1e-12 (None and ±inf only equal themselves)."""
    return len(got) == len(want) and all(
        (g is None and w is None) or (g is not None and w is not None and (g == w or abs(g - w) <= 1e-12))
        for g, w in zip(got, want))


def _old_summary_limits(entry):
    """report/summary.py's absolute_limits before #14 (recomputed from the deviations, stored keys ignored)."""
    nom = entry.get("nominal") or 0.0
    if entry["characteristic"] in ("flatness",):
        return 0.0, entry["upper"]
    lo, hi = entry.get("lower"), entry.get("upper")
    return (None if lo is None else nom + lo), (None if hi is None else nom + hi)


def test_the_three_absolute_limits_agree_and_a_basic_dimension_has_none():
    """Regression (#14): plan.absolute_limits gave a basic 75 ± 0.1 distance the limits [74.9, 75.1] (its
    docstring said "no limits"), the batch summary recomputed them from the deviations whatever the results
    said, the workbench took the results' keys. A basic (theoretically exact) dimension has no tolerance of its
    own — that of the geometric tolerance referring to it applies — nor has a reference dimension: all
    readers now say "no limits" (None / ±inf), and they agree on every other characteristic."""
    from freecad_voxinspect.pipeline.inspection import not_measured_entry

    basic = Characteristic("B", "distance", ("Face1", "Face2"), 75.0, -0.1, 0.1, basic=True)
    ref = Characteristic("R", "distance", ("Face1", "Face2"), 5.0, -0.1, 0.1, modifiers=("reference",))
    bare = Characteristic("N", "distance", ("Face1", "Face2"), 12.5, None, None, basic=True)
    tol = Characteristic("T", "distance", ("Face1", "Face2"), 2.0, -0.02, 0.02)
    one = Characteristic("M", "radius", ("Face3",), 0.2, None, 0.0, modifiers=("max",))
    flat = Characteristic("F", "flatness", ("Face1",), 0.0, None, 0.01)
    assert same(_old_summary_limits(not_measured_entry(basic)), (74.9, 75.1))  # the old, wrong answer
    expected = {"B": (None, None), "R": (None, None), "N": (None, None), "T": (1.98, 2.02), "M": (None, 0.2),
                "F": (0.0, 0.01)}
    plan = Plan("csv", "mm", (basic, ref, bare, tol, one, flat), ())
    results = {"part": "p", "characteristics": [dict(not_measured_entry(c), value=c.nominal + 1e-4,
                                                     uncertainty=0.004, verdict="info") for c in plan.characteristics]}
    rows = {m.characteristic: m for m in measurements_of(CavityOutcome("c1", "s", results), results["characteristics"])}
    fallback = {m.characteristic: m for m in summarize([CavityOutcome("c1", "s", None, "broken")],
                                                       characteristics=_plan_dicts(plan)).measurements}

    def inf(pair):
        return tuple(-math.inf if x is None and k == 0 else math.inf if x is None else x for k, x in enumerate(pair))

    for ch in plan.characteristics:
        want = expected[ch.id]
        entry = not_measured_entry(ch)
        assert same(absolute_limits(ch.characteristic, ch.nominal, ch.lower, ch.upper,
                                    informational=ch.informational), want), ch.id  # the rule
        assert same(plan_limits(ch), inf(want)), ch.id  # the plan (the inspection decides on these)
        assert same((entry["lower_limit"], entry["upper_limit"]), want), ch.id  # results.json
        assert same((rows[ch.id].lower_limit, rows[ch.id].upper_limit), want), ch.id  # batch summary
        assert same((fallback[ch.id].lower_limit, fallback[ch.id].upper_limit), want), ch.id  # no cavity inspected
        assert same(entry_limits(ch.to_dict()), want), ch.id  # a plan.json entry (basic, modifiers)
        assert same(entry_limits(entry, infinite=True), inf(want)), ch.id  # the workbench's form
    from freecad_voxinspect.workbench.app import import_freecad

    import_freecad()  # the workbench document module needs FreeCAD (real, as everywhere in the tests)
    from freecad_voxinspect.workbench.app import document

    for ch in plan.characteristics:
        assert same(document.absolute_limits(not_measured_entry(ch)), inf(expected[ch.id])), ch.id


def _plan_dicts(plan):
    from freecad_voxinspect.pipeline.batch import _plan_characteristics

    return _plan_characteristics(plan)


def test_limits_text_and_vocabulary():
    assert limits_text(1.98, 2.02) == "[1.9800, 2.0200]"
    assert limits_text(0.0, 0.02, zone=True) == "≤ 0.0200"
    assert limits_text(None, 0.2) == "≤ 0.2000" and limits_text(3.0, None) == "≥ 3.0000"
    assert list(VERDICTS) == ["accept", "reject", "undecided", "not measured", "info"]
    assert max(VERDICTS, key=SEVERITY.get) == "reject" and min(VERDICTS, key=SEVERITY.get) == "info"
    # one alias table: the plan and the measurement fold every spelling the same way
    from freecad_voxinspect.measure import _normalise
    from freecad_voxinspect.plan.model import normalise_characteristic

    for name in ("coaxiality", "Coaxial", "circularity", "planarity", "Profile of a surface", "profile-of-line",
                 "runout", "totalrunout", "thickness", "length", "position"):
        assert _normalise(name) == normalise_characteristic(name) == normalise_kind(name)
    assert normalise_characteristic("coaxiality") == "concentricity"
    assert _normalise("profile") == "surface_profile" and normalise_characteristic("profile") == "profile"


def test_module_examples():
    import doctest

    from freecad_voxinspect import results
    from freecad_voxinspect.common import vocabulary

    for mod in (vocabulary, results):
        assert doctest.testmod(mod).failed == 0, mod.__name__
