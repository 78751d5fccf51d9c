"""Measurement of real PMI on NIST AP242 parts (#11): a virtual scan of the PERFECT part (σ 4 µm, seeded) put on
the CAD with its TRUE transform — no segmentation, no alignment (those are test_real_pmi's) — then matched and
measured exactly as ``inspection.inspect`` does (``match_faces``, ``widen_clipped``, ``measure_plan``). On a perfect
part every characteristic is measured, none rejected, sizes within a few µm, geometric values ≤ 15 µm, basic
dimensions "info".

Regressions covered (CTC-03, both AP242 editions; FTC-06):

* its bores are 1.9 mm deep; the nominal samples of so large a part are 1.7 mm apart, and the match decided the
  0.15 mm edge margin and the point density of a face from them: every bore (datum B and C among them) was "not
  scanned", 15–19 of 22 characteristics not measured. Then the rim plane's points within the band of a bore's
  wall were kept as wall points (Ø27.051 measured 27.216, rejected);
* the datum reference frame |D|B|C| (D a plane 77 mm above the short bores B and C): the tertiary bore C averaged
  the origin with B's, and B's noise tilt carried its centre up to D — a perfect hole at position 0.16–0.42 mm,
  surface profiles of perfect faces 0.6–0.84 mm (rejected).

CTC-05's basic 31.75 × 50.8 dimensions are the sizes of its datum target rectangles C1 / D1: "info" with the
target named, not "not measured — needs two features".
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import freecad_voxinspect.pipeline.inspection as inspection

NIST = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "nist-pmi" / "NIST_CTC_STEP_PMI"
CTC03 = ("nist_ctc_03_asme1_ap242-e1.stp", "nist_ctc_03_asme1_ap242-e2.stp")

pytestmark = [pytest.mark.freecad, pytest.mark.skipif(not NIST.is_dir(), reason="../shared/data/nist-pmi not present")]


def measured(nist_part, name: str, spacing: float, seed: int = 3):
    """(plan, {id: results.json entry}) of the perfect part's virtual scan measured in the CAD frame."""
    from freecad_voxinspect.cloud.virtualscan import scan_to_cad, virtual_scan
    from freecad_voxinspect.nominal.sampling import sample_surface
    from freecad_voxinspect.register.match import match_faces

    nominal, plan = nist_part(NIST / name)
    scan = virtual_scan(nominal, spacing=spacing, sigma=0.004, outlier_fraction=0.0015, seed=seed)
    pts = scan_to_cad(scan)
    area = sum(f.area for f in nominal.faces)
    samples = sample_surface(nominal, spacing=max(0.03, float(np.sqrt(area / 120_000))),
                             rng=np.random.default_rng(0))  # as inspection.inspect samples the nominal

    def match(band):
        return match_faces(pts, nominal, samples, [], band=band, edge_margin=0.15, scan_spacing=spacing)[0]

    matches = inspection.widen_clipped(match(0.3), set(plan.faces()), [], match, 0.3)
    chars = inspection.measure_plan(plan, nominal, matches, pts, seed=0)
    return plan, {e["id"]: e for e in chars}


@pytest.fixture(scope="module", params=CTC03, ids=("e1", "e2"))
def ctc03(request, nist_part):
    return request.param, *measured(nist_part, request.param, 0.9)


def test_ctc03_bores_and_the_frames_on_them_are_measured_right(ctc03):
    name, plan, got = ctc03
    by_kind = {}
    for ch in plan.characteristics:
        by_kind.setdefault(ch.characteristic, []).append(got[ch.id])
    # every diameter (the 1.9 mm deep bores B, C and the 4× pattern among them) measured, within 5 µm or its
    # uncertainty (a bore this short holds ~70 points at this coarse spacing: U up to 14 µm)
    for e in by_kind["diameter"]:
        assert e["verdict"] == "accept", e
        for inst in e.get("instances") or [e]:
            assert abs(inst["value"] - e["nominal"]) < max(0.005, inst["uncertainty"]), (e["id"], inst)
    # positions and surface profiles in frames on B and C (A|B, A|B|C, D|B|C): measured, ≤ 25 µm at this coarse
    # spacing (15 µm at 10^6 points; they were 0.16–0.42 mm, and 52–63 mm with the rim points in the bores)
    framed = by_kind["position"] + by_kind["surface_profile"]
    assert len(framed) >= 7
    for e in framed:
        assert e["value"] is not None and e["value"] <= 0.025, e
    for e in by_kind["perpendicularity"]:
        assert e["value"] is not None and e["value"] <= 0.015, e
    # never a reject on the perfect part
    assert not [e["id"] for e in got.values() if e["verdict"] == "reject"]
    if name.endswith("-e2.stp"):  # e1's tolerances are written in inches with a mm unit: flatness 0.005 mm
        assert all(e["verdict"] in ("accept", "info") for k, e in got.items() if k != "D8"), \
            {k: (e["verdict"], e["reason"][:80]) for k, e in got.items() if e["verdict"] not in ("accept", "info")}


def test_ctc05_datum_target_sizes_are_info(nist_part):
    plan, got = measured(nist_part, "nist_ctc_05_asme1_ap242-e1.stp", 2.0)
    for cid, target, size in (("D3", "C1", 31.75), ("D5", "C1", 50.8), ("D4", "D1", 31.75), ("D6", "D1", 50.8)):
        e = got[cid]
        assert e["verdict"] == "info" and e["methods"]["datum_target"] == target, e
        assert abs(e["value"] - size) < 1e-9 and "datum target" in e["reason"], e
    # a measurable distance is still measured (D2: 127 ± 0.2032 between the two sides the STEP names)
    assert got["D2"]["verdict"] == "accept", got["D2"]


def test_ftc06_spheres_and_cones_are_matched(nist_part):
    """FTC-06's Ø31.75 spherical ends, R12.7 socket and the cones of datums G and H: the match banded spheres and
    cones by the distance to their nearest nominal sample (1.5 mm apart), so 90 % of their points fell out and
    they were "not scanned" (D3, D11, T6, T9–T12 not measured). Now measured, right, and ≤ 15 µm."""
    plan, got = measured(nist_part, "nist_ftc_06_asme1_ap242-e1.stp", 1.1)
    for cid in ("D3", "D11", "T6", "T9", "T10", "T11", "T12"):
        e = got[cid]
        assert e["verdict"] == ("info" if plan.characteristic(cid).informational else "accept"), (cid, e["reason"])
    assert abs(got["D3"]["value"] - 31.75) < 0.005 and abs(got["D11"]["value"] - 12.7) < 0.005
    assert all(got[c]["value"] <= 0.015 for c in ("T6", "T9", "T10", "T11", "T12")), \
        {c: got[c]["value"] for c in ("T6", "T9", "T10", "T11", "T12")}
    assert not [k for k, e in got.items() if e["verdict"] == "reject"]
