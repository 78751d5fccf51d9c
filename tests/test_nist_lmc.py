"""Ⓛ (least material condition, ASME Y14.5-2018 §7.3.5 / ISO 2692 LMR) on a NIST AP242 part (#11 "Tests must
show"): the bonus from the actual size departing from LMC turns a reject into an accept, and only then.

Where the Ⓛ comes from. NIST's own Ⓛ callouts are FTC-10 ``T27`` (3× Ø3.5 ± 0.2, position Ø0 Ⓛ to H|K|L), CTC-02
``T15``/``T21``/``T22``: the perfect FTC-10 scan is refused today by the alignment's 3 % off-CAD gate
(test_real_pmi's xfail) and CTC-02 is not inspected by the test suite (its size, and datum-targets of its own), so a
defect planted there would test the gate, not the bonus. The Ⓛ is therefore planted on FTC-06's ``T13`` — the callout
test_nist_defects.py uses for Ⓜ: 4× Ø10.541 ± 0.2032 (``D8``), position Ø0.635 to A|B|C — in a copy of the file's
own plan, three times side by side so that one inspection evaluates the same hole under each material condition:

* ``T13`` with Ⓛ instead of Ⓜ (the planted callout);
* ``T13_RFS``: the same callout without a modifier (the control: no bonus, the tolerance as stated);
* ``T13_M``: the file's own Ⓜ (a second control: the bonus comes from the other envelope and the other limit).

Hole ``Face81``+``Face82`` (axis y) moved 0.45 mm along x: true position Ø0.90, beyond Ø0.635.

* at its perfect size Ø10.541 the Ⓛ bonus is LMC 10.7442 − 10.541 = 0.203 (zone 0.838 < 0.90): reject — as at Ⓜ
  (10.541 − MMC 10.3378 = 0.203) and RFS;
* the same hole made 0.15 mm smaller, Ø10.391 (D8 still accepted, within 10.3378–10.7442): the departure from LMC
  is 0.353 (zone 0.988 ≥ 0.90): Ⓛ accepts; RFS still rejects (0.90 > 0.635), and so does Ⓜ, whose bonus shrank to
  10.391 − 10.3378 = 0.053 (zone 0.688). A bonus taken from the wrong envelope or the wrong limit would flip one of
  these.

The hole at Ⓛ is judged by its actual minimum material size, the minimum circumscribed diameter (the smallest
cylinder containing the hole's surface); the size characteristic ``D8`` is the plan's, unchanged. Scan: FTC-06 at
spacing 1.1 mm (~2·10^5 points, σ 4 µm, random pose), as test_nist_defects.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

import freecad_voxinspect.pipeline.inspection as inspection
from test_nist_defects import FTC06, NIST, changed, enlarge, entry, planted, verdict_map

SPACING = 1.1
HOLE, SHIFT = ("Face81", "Face82"), np.array([0.45, 0.0, 0.0])
MMC, LMC, TOL = 10.541 - 0.2032, 10.541 + 0.2032, 0.635
SMALLER = 0.15  # mm on the diameter

pytestmark = [pytest.mark.freecad,  # needs FreeCAD (the STEP reader)
              pytest.mark.skipif(not NIST.is_dir(), reason="../shared/data/nist-pmi not present")]


def lmc_plan(plan):
    """The file's plan with T13 at Ⓛ, plus T13_RFS (no modifier) and T13_M (the file's Ⓜ) on the same faces."""
    t13 = next(c for c in plan.characteristics if c.id == "T13")
    assert (t13.upper, t13.datums, "M" in t13.modifiers) == (TOL, ("A", "B", "C"), True)
    rest = tuple(m for m in t13.modifiers if m != "M")
    chars = [dataclasses.replace(c, modifiers=("L", *rest)) if c.id == "T13" else c for c in plan.characteristics]
    chars += [dataclasses.replace(t13, id="T13_RFS", modifiers=rest), dataclasses.replace(t13, id="T13_M")]
    return dataclasses.replace(plan, characteristics=tuple(chars))


def resize(by_diameter: float):
    """Move a cylinder's points radially by half of ``by_diameter`` (negative: a smaller hole), then ``SHIFT``."""
    grow = enlarge(by_diameter)
    return lambda p, f: grow(p, f) + SHIFT


@pytest.fixture(scope="module")
def ftc06_lmc(nist_part):
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    nominal, plan = nist_part(NIST / FTC06)
    plan = lmc_plan(plan)
    scan = virtual_scan(nominal, spacing=SPACING, sigma=0.004, seed=1)
    return nominal, plan, scan, inspection.inspect(nominal, scan.points, plan, seed=0)


def test_perfect_part_accepts_the_planted_lmc_callout(ftc06_lmc):
    nominal, plan, scan, res = ftc06_lmc
    assert 1e5 < len(scan) < 4e5
    for cid in ("T13", "T13_RFS", "T13_M"):
        assert entry(res, cid)["verdict"] == "accept", (cid, entry(res, cid))
    m = entry(res, "T13")["methods"]
    assert m["material_condition"] == "L" and m["mating_method"] == "min_circumscribed"
    assert (m["mmc_size"], m["lmc_size"]) == pytest.approx((MMC, LMC))
    assert m["bonus"] == pytest.approx(LMC - 10.541, abs=0.01)  # every hole at its nominal size: 0.203
    assert entry(res, "T13_RFS")["methods"].get("bonus") is None


def test_lmc_bonus_turns_a_shifted_hole_from_reject_into_accept(ftc06_lmc):
    nominal, plan, scan, res = ftc06_lmc
    base = verdict_map(res)

    # at its nominal size: bonus 0.203, zone 0.838 < true position 0.90 — reject under every condition
    got = inspection.inspect(nominal, planted(nominal, scan, HOLE, resize(0.0)), plan, seed=0)
    t13 = entry(got, "T13")
    assert entry(got, "T13", HOLE)["value"] == pytest.approx(0.90, abs=0.015)
    assert t13["methods"]["bonus"] == pytest.approx(LMC - 10.541, abs=0.01)
    assert t13["methods"]["zone_applied"] == pytest.approx(TOL + t13["methods"]["bonus"])
    flips = {cid: ("accept", "reject") for cid in ("T13", "T13_RFS", "T13_M")}
    flips.update({(cid, *HOLE): ("accept", "reject") for cid in ("T13", "T13_RFS", "T13_M")})
    assert changed(base, verdict_map(got)) == flips

    # 0.15 smaller (Ø10.391, within its size limits): departure from LMC 0.353, zone 0.988 ≥ 0.90 — Ⓛ accepts;
    # the RFS control (zone 0.635) and Ⓜ (bonus 0.053, zone 0.688) still reject
    got = inspection.inspect(nominal, planted(nominal, scan, HOLE, resize(-SMALLER)), plan, seed=0)
    hit, t13 = entry(got, "T13", HOLE), entry(got, "T13")
    assert hit["value"] == pytest.approx(0.90, abs=0.015) and hit["verdict"] == "accept"
    assert entry(got, "D8", HOLE)["value"] == pytest.approx(10.541 - SMALLER, abs=0.015)
    m = t13["methods"]
    assert m["mating_size"] == pytest.approx(10.541 - SMALLER, abs=0.015)
    assert m["bonus"] == pytest.approx(LMC - (10.541 - SMALLER), abs=0.015)
    assert m["zone_applied"] == pytest.approx(TOL + m["bonus"]) and m["zone_applied"] > hit["value"]
    assert t13["uncertainty"] > m["uncertainty_without_bonus"]  # the size's uncertainty enters the decision
    assert entry(got, "T13_M")["methods"]["bonus"] == pytest.approx(10.541 - SMALLER - MMC, abs=0.015)
    flips = {cid: ("accept", "reject") for cid in ("T13_RFS", "T13_M")}
    flips.update({(cid, *HOLE): ("accept", "reject") for cid in ("T13_RFS", "T13_M")})
    assert changed(base, verdict_map(got)) == flips
