"""Real drawings, right verdicts (#11 features/patterns/sides, #16.4 info): NIST AP242 parts with their own
semantic PMI, a virtual scan of the PERFECT part (σ 4 µm, random pose), inspected end to end.

The scans are coarse (~3–5·10^5 points; the 2·10^6-point runs belong to bench/), cached for the session. On a
perfect part none of these may happen: a distance measured between two pieces of one plane (≈ 0 mm), a basic /
reference / limitless value accepted or rejected ("info" instead), a size or distance rejected, or an n× callout
evaluated on its first face only. Position and profile rejects that remain on these parts come from the datum
reference frame (datum features of size, cone datums: the "Datums and evaluation" part of #11), not asserted here.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from freecad_voxinspect.measure.decide import VERDICTS, worst_verdict
from freecad_voxinspect.pipeline.inspection import characteristic_instances, inspect
from freecad_voxinspect.plan.model import absolute_limits

NIST = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "nist-pmi" / "NIST_CTC_STEP_PMI"
#: file → scan spacing (mm) giving ~3–5·10^5 points
PARTS = {
    "nist_ftc_11_asme1_ap242-e1.stp": 0.11,
    "nist_ctc_01_asme1_ap242-e1.stp": 1.37,
    "nist_ctc_03_asme1_ap242-e2.stp": 0.91,
    "nist_ctc_05_asme1_ap242-e1.stp": 1.42,
    "nist_ftc_06_asme1_ap242-e1.stp": 0.81,
    "nist_ftc_10_asme1_ap242-e2.stp": 0.34,
}
SIZES = ("distance", "diameter", "radius")

pytestmark = [pytest.mark.freecad,  # needs FreeCAD (the shell's readers)
              pytest.mark.skipif(not NIST.is_dir(), reason="../shared/data/nist-pmi not present")]


@pytest.fixture(scope="session")
def nist(nist_part):
    """Factory ``nist(name) -> (nominal, plan, scan, results)``, each part scanned and inspected once."""
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    cache: dict = {}

    def get(name: str):
        if name not in cache:
            nominal, plan = nist_part(NIST / name)
            scan = virtual_scan(nominal, spacing=PARTS[name], sigma=0.004, seed=1)
            cache[name] = (nominal, plan, scan, inspect(nominal, scan.points, plan, seed=0))
        return cache[name]

    return get


@pytest.mark.parametrize("name", sorted(PARTS))
def test_perfect_part_no_wrong_verdict_from_sizes_sides_info_or_patterns(nist, name):
    nominal, plan, scan, res = nist(name)
    assert 1.5e5 < len(scan) < 7e5
    chars = {c["id"]: c for c in res["characteristics"]}
    assert set(chars) == {c.id for c in plan.characteristics}
    for ch in plan.characteristics:
        e = chars[ch.id]
        assert e["verdict"] in VERDICTS
        if ch.informational:  # basic / reference / no limits: measured, never decided
            assert e["verdict"] in ("info", "not measured"), (ch.id, e["verdict"])
        else:
            assert e["verdict"] != "info", ch.id
        if ch.characteristic in SIZES and e["value"] is not None:
            # never between two pieces of one plane, never on the wrong faces: the perfect part's own value
            lo, hi = absolute_limits(ch)
            lo = lo if math.isfinite(lo) else ch.nominal
            hi = hi if math.isfinite(hi) else ch.nominal
            for inst in e.get("instances") or [e]:
                if inst["value"] is not None:
                    assert lo - 0.02 <= inst["value"] <= hi + 0.02, (ch.id, inst["value"], ch.nominal)
            if lo <= ch.nominal <= hi:  # (ftc_10's Ø3.5 G6 is modelled at 3.5, outside its own 3.504…3.512)
                assert e["verdict"] != "reject", (ch.id, e["value"])
        # a callout on n features is evaluated on each of them (the worst one decides)
        instances, _, _ = characteristic_instances(ch, nominal, *absolute_limits(ch))
        if "composite" in ch.modifiers:
            continue  # a composite position tier evaluates its whole pattern at once (measure/composite.py)
        if len(instances) > 1 and "instances" not in e:  # stopped before measuring (e.g. an unsupported datum)
            assert e["verdict"] == "not measured" and e["reason"] and e["points_used"] == 0, ch.id
        elif len(instances) > 1:
            assert len(e["instances"]) == len(instances), ch.id
            assert {f for i in e["instances"] for f in i["features"]} == {f for i in instances for g in i for f in g}
            assert e["verdict"] == worst_verdict(i["verdict"] for i in e["instances"])
            for i in e["instances"]:
                assert set(i) >= {"features", "value", "uncertainty", "verdict"}
        elif e["value"] is not None:
            assert "instances" not in e, ch.id


def test_location_sides_match_the_cad_where_it_has_a_distance(nist):
    """The two sides the STEP names for a distance are the features the dimension means: the CAD's own
    distance between them is the dimension's nominal (checked on every part that has located distances).
    (Was xfail: the perfect FTC-10 scan was refused by the 3 % off-CAD gate — 3.0 % of its points beyond the
    nearest of the coarse nominal samples at a right pose; the gate now takes exact distances: 0.2 %.)"""
    checked = 0
    for name in ("nist_ftc_06_asme1_ap242-e1.stp", "nist_ftc_10_asme1_ap242-e2.stp"):
        nominal, plan, _, res = nist(name)
        chars = {c["id"]: c for c in res["characteristics"]}
        for ch in plan.characteristics:
            if ch.characteristic != "distance" or not ch.sides:
                continue
            instances, reason, _ = characteristic_instances(ch, nominal, *absolute_limits(ch))
            if instances:
                checked += 1
                e = chars[ch.id]
                for inst in e.get("instances") or [e]:
                    if inst["value"] is not None:
                        assert inst["value"] == pytest.approx(ch.nominal, abs=max(0.02, (ch.upper or 0)))
            elif "datum_target" in chars[ch.id]["methods"]:  # between two datum targets (FTC-06 D21/D22): info
                assert chars[ch.id]["verdict"] == "info" and ch.informational
            else:
                assert chars[ch.id]["verdict"] == "not measured" and chars[ch.id]["reason"] == reason
    assert checked >= 8


def test_ftc06_hole_patterns_are_evaluated_per_hole(nist):
    _, plan, _, res = nist("nist_ftc_06_asme1_ap242-e1.stp")
    chars = {c["id"]: c for c in res["characteristics"]}
    d7 = chars["D7"]  # 4× Ø10.16 ± 0.254: four holes, each two half cylinders
    assert len(d7["features"]) == 8 and len(d7["instances"]) == 4
    assert all(len(i["features"]) == 2 for i in d7["instances"])
    measured = [i for i in d7["instances"] if i["value"] is not None]
    assert len(measured) >= 3
    assert all(abs(i["value"] - 10.16) < 0.02 and i["verdict"] == "accept" for i in measured)


def test_basic_and_reference_dimensions_are_info(nist):
    _, _, _, res = nist("nist_ftc_06_asme1_ap242-e1.stp")
    chars = {c["id"]: c for c in res["characteristics"]}
    for cid in ("D21", "D22"):  # 28.0924 reference distances
        assert chars[cid]["verdict"] in ("info", "not measured")
        assert chars[cid]["lower_limit"] is None and chars[cid]["upper_limit"] is None
    _, _, _, res = nist("nist_ftc_11_asme1_ap242-e1.stp")
    d4 = {c["id"]: c for c in res["characteristics"]}["D4"]  # Ø63 without limits
    assert d4["verdict"] == "info" and d4["value"] == pytest.approx(63.0, abs=0.01)


def test_planted_oversize_hole_of_a_pattern_rejects_only_that_instance(nist):
    """One hole of ftc_06's 4× Ø10.16 ± 0.254 pattern 0.4 mm too large (its scan points pushed out radially):
    exactly that instance is rejected, the other holes stay accepted, the characteristic is rejected."""
    nominal, plan, scan, res = nist("nist_ftc_06_asme1_ap242-e1.stp")
    base = {c["id"]: c for c in res["characteristics"]}["D7"]
    target = next(i for i in base["instances"] if i["verdict"] == "accept")
    T = scan.transform
    cad = (scan.points - T[:3, 3]) @ T[:3, :3]  # scan = T·cad
    for face in target["features"]:
        f = nominal.face(face)
        sel = scan.face == f.index - 1
        a = np.asarray(f.params["axis"], float)
        q = cad[sel] - np.asarray(f.params["center"], float)
        radial = q - np.outer(q @ a, a)
        cad[sel] += 0.2 * radial / np.linalg.norm(radial, axis=1)[:, None]
    points = cad @ T[:3, :3].T + T[:3, 3]
    got = inspect(nominal, points, plan, seed=0)
    d7 = {c["id"]: c for c in got["characteristics"]}["D7"]
    by_faces = {tuple(i["features"]): i for i in d7["instances"]}
    hit = by_faces[tuple(target["features"])]
    assert hit["verdict"] == "reject" and hit["value"] == pytest.approx(10.16 + 0.4, abs=0.03)
    others = [i for k, i in by_faces.items() if k != tuple(target["features"])]
    assert all(i["verdict"] == base_i["verdict"] for i, base_i in
               zip(others, [j for j in base["instances"] if j is not target]))
    assert d7["verdict"] == "reject" and d7["value"] == hit["value"]


def test_workbench_colours_each_instance_and_info_is_neutral(nist):
    from freecad_voxinspect.workbench.app import document, preferences

    _, _, _, res = nist("nist_ftc_11_asme1_ap242-e1.stp")
    chars = res["characteristics"]
    d4 = next(c for c in chars if c["id"] == "D4")  # Ø63 without limits: info
    verdicts = document.face_verdicts([d4])
    assert set(verdicts.values()) == {"info"}
    colors = preferences.verdict_colors()
    assert colors["info"] not in (colors["accept"], colors["reject"], colors["undecided"])
    rgb = document.face_colors(verdicts, 8, colors)[int(d4["features"][0][4:]) - 1][:3]
    assert rgb == pytest.approx(colors["info"])
    # info never hides a decided verdict on the same face
    assert document.face_verdicts([d4, dict(d4, id="X", verdict="reject")])[d4["features"][0]] == "reject"
    assert document.annotation_text(d4).endswith("\u2139") and document.annotation_text(d4, symbol=False).endswith(
        " info")
    # an n× characteristic: each instance's faces get that instance's own verdict
    _, _, _, res = nist("nist_ftc_06_asme1_ap242-e1.stp")
    d7 = dict(next(c for c in res["characteristics"] if c["id"] == "D7"))
    d7["instances"] = [dict(i) for i in d7["instances"]]
    d7["instances"][0]["verdict"] = "reject"
    d7["verdict"] = "reject"
    fv = document.face_verdicts([d7])
    assert {fv[f] for f in d7["instances"][0]["features"]} == {"reject"}
    assert {fv[f] for i in d7["instances"][1:] for f in i["features"]} <= {"accept", "not measured"}


def test_protocol_rows_without_limits_are_info(tmp_path, part_nominal, part_scan):
    """The same rules from a protocol (#16.4): a basic distance and a diameter without limits are "info" (the
    old code accepted both); a thickness whose first two listed faces are one plane (a face named twice) is
    measured between the two sides, not between the first two faces (≈ 0 mm)."""
    from freecad_voxinspect.plan.protocol import read_protocol

    lever = part_nominal("latching_lever")
    scan = part_scan("latching_lever", spacing=0.05, seed=22)
    top = next(f for f in lever.faces if f.kind == "plane" and f.params["normal"][2] > 0.99)
    bottom = next(f for f in lever.faces if f.kind == "plane" and f.params["normal"][2] < -0.99)
    pin = next(f for f in lever.faces if f.kind == "cylinder" and f.params["convex"])
    csv = tmp_path / "protocol.csv"
    csv.write_text("id,characteristic,features,nominal,lower,upper,datum,basic\n"
                   f"B,distance,{top.name};{bottom.name},2.0,,,,x\n"
                   f"P,diameter,{pin.name},2.0,,,,\n"
                   f"T,distance,{top.name};{top.name};{bottom.name},2.0,-0.02,0.02,,\n")
    plan = read_protocol(csv)
    got = {c["id"]: c for c in inspect(lever, scan.points, plan, seed=0)["characteristics"]}
    assert got["B"]["verdict"] == "info" and got["B"]["value"] == pytest.approx(2.0, abs=0.003)
    assert got["B"]["lower_limit"] is None and got["B"]["upper_limit"] is None
    assert got["P"]["verdict"] == "info" and got["P"]["value"] == pytest.approx(2.0, abs=0.005)
    assert got["T"]["verdict"] == "accept" and got["T"]["value"] == pytest.approx(2.0, abs=0.003)
