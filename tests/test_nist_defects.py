"""Planted defects on NIST AP242 parts (#11 "Tests must show"): each changes exactly the expected verdict and nothing
else. The perfect part is scanned once per module (σ 4 µm, random pose, coarse: ~1–2·10^5 points) and inspected
with the file's own PMI; each defect moves the scan points of the chosen face(s) in the CAD frame (the scan is
``T·cad``) and the full verdict map — every characteristic and every instance — is compared with the perfect
part's: only the planted characteristic may change.

The chosen callouts (read from the STEP PMI with ``read_ap242``; T4/T5/T13 are NIST's atomic test cases 89, 88,
87 of NIST-FTC-PMI-Definitions.xlsx: 4X Ø.281 ±.008 ⌖Ø.015|E|A|B, 2X Ø.563 ±.008 ⌖Ø.015|C|A|B,
2X Ø.415 ±.008 ⌖Ø.025Ⓜ|A|B|C):

* pattern position: FTC-06 ``T5`` — 2× Ø14.2748 ± 0.2032, position Ø0.381 to C|A|B (RFS): one hole moved 0.2 mm
  sideways (true position 0.4);
* orientation: FTC-06 ``T15`` — perpendicularity 0.3048 to A of the two end faces of the 304.8 width (datum B,
  one instance per face): one end face tilted about its centre line so that it spans 0.40 mm along its normal over
  its 85.09 mm height;
* Ⓜ bonus: FTC-06 ``T13`` — 4× Ø10.541 ± 0.2032, position Ø0.635 Ⓜ to A|B|C: one hole moved 0.45 mm (true
  position 0.90): at its perfect size (bonus 0.20, zone 0.838) it is rejected; the same hole enlarged to Ø10.691
  (within its size limits: bonus 0.353, zone 0.988) is accepted. (FTC-10 ``T39``, Ø0 Ⓜ to A|B|C, would be the
  textbook case, but the perfect FTC-10 scan is refused by the alignment's off-CAD gate today: test_real_pmi.)

* angularity: CTC-03 ``T2`` — angularity 1.016 to A of the 45° face Face111, tilted to span 1.30 mm.

Scan sizes: FTC-06 at spacing 1.1 mm, CTC-03 at 1.2 mm (~2·10^5 points); each test inspects one or two planted
scans. Two planted defects gave WRONG verdicts before the match band grew for faces it cut off
(``inspection.widen_clipped``; regression tests below): a face moved farther than the 0.3 mm match band lost the
points beyond it — CTC-03's 45° face tilted 1.3 mm past its angularity 1.016 was measured 0.63 and accepted;
FTC-06 T13's shifted and enlarged hole was seen over 233° only, its mating size undefined, the Ⓜ bonus dropped
and the conforming hole rejected.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import freecad_voxinspect.pipeline.inspection as inspection

NIST = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "nist-pmi" / "NIST_CTC_STEP_PMI"
FTC06 = "nist_ftc_06_asme1_ap242-e1.stp"
#: file → scan spacing (mm): coarse enough for the test suite
SPACING = {FTC06: 1.1}

pytestmark = pytest.mark.skipif(not NIST.is_dir(), reason="../shared/data/nist-pmi not present")


def _perfect(nist_part, name: str):
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    nominal, plan = nist_part(NIST / name)
    scan = virtual_scan(nominal, spacing=SPACING[name], sigma=0.004, seed=1)
    return nominal, plan, scan, inspection.inspect(nominal, scan.points, plan, seed=0)


@pytest.fixture(scope="module")
def ftc06(nist_part):
    return _perfect(nist_part, FTC06)


def verdict_map(res: dict) -> dict:
    """``{id: verdict}`` plus ``{(id, features…): verdict}`` for every instance of an n× characteristic."""
    out = {}
    for c in res["characteristics"]:
        out[c["id"]] = c["verdict"]
        for i in c.get("instances") or ():
            out[(c["id"], *i["features"])] = i["verdict"]
    return out


def entry(res: dict, cid: str, features=None) -> dict:
    c = next(c for c in res["characteristics"] if c["id"] == cid)
    if features is None:
        return c
    return next(i for i in c["instances"] if tuple(i["features"]) == tuple(features))


def planted(nominal, scan, faces, move) -> np.ndarray:
    """The scan with the points of ``faces`` moved by ``move(cad_points, face) -> cad_points`` in the CAD frame."""
    T = scan.transform
    cad = (scan.points - T[:3, 3]) @ T[:3, :3]  # scan = T·cad
    for name in faces:
        f = nominal.face(name)
        sel = scan.face == f.index - 1
        assert np.count_nonzero(sel) > 50, name
        cad[sel] = move(cad[sel], f)
    return cad @ T[:3, :3].T + T[:3, 3]


def shift(vector):
    v = np.asarray(vector, float)
    return lambda p, f: p + v


def enlarge(by_diameter: float):
    """Push a cylinder's points radially out by half of ``by_diameter`` (a hole that much larger)."""
    def move(p, f):
        a = np.asarray(f.params["axis"], float)
        q = p - np.asarray(f.params["center"], float)
        radial = q - np.outer(q @ a, a)
        return p + 0.5 * by_diameter * radial / np.linalg.norm(radial, axis=1)[:, None]
    return move


def changed(base: dict, got: dict) -> dict:
    """Keys whose verdict differs: ``{key: (base, got)}``."""
    return {k: (base.get(k), got.get(k)) for k in set(base) | set(got) if base.get(k) != got.get(k)}


# ---------------------------------------------------------------------------------------------- FTC-06

def test_ftc06_perfect_part_has_the_callouts_the_defects_need(ftc06):
    nominal, plan, scan, res = ftc06
    assert 1e5 < len(scan) < 4e5
    by = {c.id: c for c in plan.characteristics}
    t5, t15 = by["T5"], by["T15"]
    assert (t5.characteristic, t5.upper, t5.datums, "M" in t5.modifiers) == ("position", 0.381, ("C", "A", "B"), False)
    assert (t15.characteristic, t15.upper, t15.datums) == ("perpendicularity", 0.3048, ("A",))
    assert set(t15.features) == {"Face107", "Face22"}
    for cid in ("T5", "T15"):
        e = entry(res, cid)
        assert e["verdict"] == "accept" and len(e["instances"]) == 2, (cid, e["verdict"])
        assert all(i["value"] < 0.02 for i in e["instances"])


def test_ftc06_one_hole_of_a_pattern_shifted_rejects_only_its_position(ftc06):
    """T5: hole Face68+Face69 (axis z) moved 0.2 mm along x: true position Ø0.4 > Ø0.381 — only that instance of
    T5 (and T5) turns reject; its diameter D2 and everything else keeps the perfect part's verdict."""
    nominal, plan, scan, res = ftc06
    hole = ("Face68", "Face69")
    got = inspection.inspect(nominal, planted(nominal, scan, hole, shift([0.2, 0.0, 0.0])), plan, seed=0)
    base = verdict_map(res)
    assert changed(base, verdict_map(got)) == {"T5": ("accept", "reject"), ("T5", *hole): ("accept", "reject")}
    hit = entry(got, "T5", hole)
    assert hit["value"] == pytest.approx(0.4, abs=0.012)
    assert entry(got, "T5")["value"] == hit["value"]
    d2 = entry(got, "D2", hole)
    assert d2["verdict"] == "accept" and d2["value"] == pytest.approx(14.2748, abs=0.02)


def test_ftc06_end_face_tilted_past_its_perpendicularity_rejects_only_that(ftc06):
    """T15: Face22 (plane x = 152.4, 85.09 mm high along A's normal y) sheared about its centre line so that it
    spans 0.40 mm along x over its height: perpendicularity to A 0.40 > 0.3048 — only that instance of T15 (and
    T15) turns reject; the 304.8 width D14 (its mean distance unchanged, local sizes ±0.2 within ±0.254) and the
    positions and profiles located from datum B keep their verdicts."""
    nominal, plan, scan, res = ftc06
    f22 = nominal.face("Face22")
    y = np.asarray(f22.vertices, float)[:, 1]
    y0, height = 0.5 * (y.min() + y.max()), y.max() - y.min()
    assert height == pytest.approx(85.09, abs=0.01)

    def tilt(p, f):
        q = p.copy()
        q[:, 0] += 0.40 * (p[:, 1] - y0) / height
        return q

    got = inspection.inspect(nominal, planted(nominal, scan, ["Face22"], tilt), plan, seed=0)
    assert changed(verdict_map(res), verdict_map(got)) == {"T15": ("accept", "reject"),
                                                          ("T15", "Face22"): ("accept", "reject")}
    hit = entry(got, "T15", ["Face22"])
    assert hit["value"] == pytest.approx(0.40 * (height - 0.3) / height, abs=0.02)  # the edge margins trimmed
    assert entry(got, "T15", ["Face107"])["value"] < 0.02


#: T13's hole Face81+Face82 (axis y) moved 0.45 mm along x: true position Ø0.90
T13_HOLE, T13_SHIFT = ("Face81", "Face82"), np.array([0.45, 0.0, 0.0])
#: match band wide enough for the points of a hole moved 0.45 mm and enlarged 0.15 (≤ 0.525 mm off the CAD)
WIDE_BAND = 0.6


@pytest.fixture(scope="module")
def ftc06_wide(ftc06):
    nominal, plan, scan, _ = ftc06
    return nominal, plan, scan, inspection.inspect(nominal, scan.points, plan, seed=0, band=WIDE_BAND)


def test_ftc06_mmc_bonus_turns_a_shifted_hole_from_reject_into_accept(ftc06_wide):
    """T13: 4× Ø10.541 ± 0.2032 (D8), position Ø0.635 Ⓜ to A|B|C. Hole Face81+Face82 moved 0.45 mm: true position
    Ø0.90, beyond the RFS zone 0.635. At its perfect size the bonus is 0.20 (mating size 10.54 − MMC 10.3378: zone
    0.838) and the hole is rejected; the same hole enlarged to Ø10.691 (D8 still accepted, within 10.3378–10.7442)
    gets a bonus of 0.353 (zone 0.988 ≥ 0.90) and is accepted — the perfect part's verdict map. Inspected with a
    0.6 mm match band (``inspect(band=…)``), the perfect part too; the default band, widened where it cuts a face
    off, is the test below."""
    nominal, plan, scan, res = ftc06_wide
    ch = next(c for c in plan.characteristics if c.id == "T13")
    assert (ch.upper, "M" in ch.modifiers, ch.datums) == (0.635, True, ("A", "B", "C"))
    assert np.abs(np.asarray(nominal.face(T13_HOLE[0]).params["axis"], float)) @ [0, 1, 0] == pytest.approx(1.0)
    assert entry(res, "T13")["verdict"] == "accept"
    base = verdict_map(res)

    got = inspection.inspect(nominal, planted(nominal, scan, T13_HOLE, shift(T13_SHIFT)), plan, seed=0, band=WIDE_BAND)
    hit, t13 = entry(got, "T13", T13_HOLE), entry(got, "T13")
    assert hit["value"] == pytest.approx(0.90, abs=0.015) and t13["value"] == hit["value"]
    assert t13["methods"]["bonus"] == pytest.approx(10.541 - 10.3378, abs=0.01)
    assert t13["methods"]["zone_applied"] == pytest.approx(0.635 + t13["methods"]["bonus"])
    assert changed(base, verdict_map(got)) == {"T13": ("accept", "reject"), ("T13", *T13_HOLE): ("accept", "reject")}

    both = lambda p, f: enlarge(0.15)(p, f) + T13_SHIFT
    got = inspection.inspect(nominal, planted(nominal, scan, T13_HOLE, both), plan, seed=0, band=WIDE_BAND)
    hit, t13 = entry(got, "T13", T13_HOLE), entry(got, "T13")
    assert hit["value"] == pytest.approx(0.90, abs=0.015) and hit["verdict"] == "accept"
    assert t13["methods"]["bonus"] == pytest.approx(10.691 - 10.3378, abs=0.01)
    assert entry(got, "D8", T13_HOLE)["value"] == pytest.approx(10.691, abs=0.015)
    assert changed(base, verdict_map(got)) == {}


def test_ftc06_mmc_bonus_with_the_default_match_band(ftc06):
    nominal, plan, scan, res = ftc06
    both = lambda p, f: enlarge(0.15)(p, f) + T13_SHIFT
    got = inspection.inspect(nominal, planted(nominal, scan, T13_HOLE, both), plan, seed=0)
    hit = entry(got, "T13", T13_HOLE)
    assert hit["value"] == pytest.approx(0.90, abs=0.015)
    assert changed(verdict_map(res), verdict_map(got)) == {}


# ---------------------------------------------------------------------------------------------- CTC-03

CTC03 = "nist_ctc_03_asme1_ap242-e2.stp"
SPACING[CTC03] = 1.2


@pytest.fixture(scope="module")
def ctc03(nist_part):
    return _perfect(nist_part, CTC03)


def test_ctc03_face_tilted_past_its_angularity_rejects_it(ctc03):
    """CTC-03 T2: angularity 1.016 to A of the 45° face Face111 (normal (−1, 0, 1)/√2, A = the z = 0 bottom).
    Face111 rotated about its in-plane y direction (which changes its angle to A; a rotation about A's normal would
    not) so that it spans 1.30 mm along its normal over its 61 mm width: angularity 1.30 > 1.016 must reject. Its
    flatness T3 (a tilted plane is still flat) and everything else keep their verdicts."""
    nominal, plan, scan, res = ctc03
    ch = next(c for c in plan.characteristics if c.id == "T2")
    assert (ch.characteristic, ch.upper, ch.datums, ch.features) == ("angularity", 1.016, ("A",), ("Face111",))
    assert entry(res, "T2")["verdict"] == "accept" and entry(res, "T2")["value"] < 0.02
    f = nominal.face("Face111")
    n = np.asarray(f.params["normal"], float)
    u = np.cross([0.0, 1.0, 0.0], n)  # in-plane, perpendicular to y
    v = np.asarray(f.vertices, float) @ u
    u0, width = 0.5 * (v.min() + v.max()), v.max() - v.min()
    assert width == pytest.approx(61.2, abs=0.5)
    tilt = lambda p, face: p + np.outer(1.30 * (p @ u - u0) / width, n)
    got = inspection.inspect(nominal, planted(nominal, scan, ["Face111"], tilt), plan, seed=0)
    t2 = entry(got, "T2")
    # CTC-03's 1.9 mm deep bores hold ~20 points at this coarse spacing, the match's minimum: re-aligned, one may
    # come and go between "not measured" and "accept" (before #11's match fix they were never measured); no other
    # verdict may change, and nothing else may be rejected
    diff = {k: v for k, v in changed(verdict_map(res), verdict_map(got)).items()
            if set(v) != {"not measured", "accept"}}
    assert diff == {"T2": ("accept", "reject")}, t2
    assert t2["value"] == pytest.approx(1.30 * (width - 0.3) / width, abs=0.03)
