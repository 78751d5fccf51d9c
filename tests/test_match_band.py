"""The widened match band (#11; register/match.py, ``inspection.widen_clipped``) must not take a neighbouring surface
that is not in the CAD.

A face cut off by the ±0.3 mm band is matched again with the band doubled up to ±2.4 mm (``FaceMatch.beyond``). A
moulded part may carry material the CAD does not have right beside a toleranced face: a rib, a boss, a flash. Its
points are then the face's nearest CAD surface, beyond the default band: they make the face look cut off, and the
widened band would take them as the face's own. The latching lever (σ 4 µm, random pose, spacing 0.15 mm) with the
points of a real extra surface added to its virtual scan, each characteristic compared with the clean scan's:
its value may not move by more than its uncertainty, or it is "not measured" — never another accept/reject.

* rib: a thin (0.1 mm) partial cylinder wall coaxial with pin Face7 (Ø2, z 2…5), 0.5 and 1.5 mm beside it, over
  140° and z 2…4, both sides scanned; with the pin behind it scanned (a double layer) and hidden (the rib's points
  touch the pin's only along the rib's edges). Before the fix (register/match.py ``detached_mask``) the 0.5 mm
  rib was taken by the ±1.2 mm band and measured as the pin — three wrong rejects: with this module's scans, pin
  behind scanned, D1 Ø2.4219 (clean 1.9996, U 0.023), cylindricity 0.745, position 0.775; pin behind hidden, D1
  Ø2.4508, cylindricity 0.554, position 0.950. Now, when every point beyond the default band is detached (pin
  behind scanned), the pin is measured from its points within the default band (as on the clean scan); when some
  are not (pin behind hidden), it is "not measured" with the reason. The ribs 1.0 and 1.5 mm away lie beyond the reach of the ±0.6 band and never
  started the widening;
* flash: a 0.1 mm fin out of side face Face2 at mid height, 12 mm long, 0.5 and 1.5 mm out: the band is widened
  to ±1.2 mm, the fin's points beyond the default band are detached, none is continuous with the face: Face2 is measured
  from its points within the default band, W, Face2's flatness and the position to datum C stay measured;
* a pad: a 1.5 × 3 × 0.5 block on the top face 0.5 / 1.0 mm beside pin Face8.

And the control: pin Face7 really moved 0.4 mm sideways (beyond the ±0.3 band) is still measured through the widened
band — its position rejected at ≈ 0.8, its diameter accepted — the check tells a moved face from a detached surface.
"""

from __future__ import annotations

import numpy as np
import pytest

from freecad_voxinspect.pipeline.inspection import inspect
from freecad_voxinspect.plan.model import Characteristic, Datum, Plan
from freecad_voxinspect.register.match import BAND, detached_mask

SPACING = 0.15
SIGMA = 0.004


def plan() -> Plan:
    C = Characteristic
    chars = [C(id="D1", characteristic="diameter", features=("Face7",), nominal=2.0, lower=-0.02, upper=0.02),
             C(id="D2", characteristic="diameter", features=("Face8",), nominal=2.0, lower=-0.02, upper=0.02),
             C(id="H", characteristic="diameter", features=("Face9",), nominal=3.0, lower=-0.04, upper=0.04),
             C(id="W", characteristic="distance", features=("Face2", "Face4"), nominal=16.0, lower=-0.05, upper=0.05),
             C(id="T", characteristic="distance", features=("Face3", "Face5"), nominal=2.0, lower=-0.03, upper=0.03),
             C(id="F2", characteristic="flatness", features=("Face2",), nominal=0.0, lower=None, upper=0.02),
             C(id="F", characteristic="flatness", features=("Face3",), nominal=0.0, lower=None, upper=0.02),
             C(id="CY1", characteristic="cylindricity", features=("Face7",), nominal=0.0, lower=None, upper=0.02),
             C(id="POS", characteristic="position", features=("Face7",), nominal=0.0, lower=None, upper=0.05,
               datums=("A", "B", "C"))]
    return Plan("csv", "mm", chars, [Datum("A", ("Face3",)), Datum("B", ("Face1",)), Datum("C", ("Face2",))])


def sheet(rng, n, *axes):
    """``n`` points uniform in the box spanned by ``axes`` ((lo, hi) or a constant per coordinate)."""
    return np.column_stack([rng.uniform(*a, n) if isinstance(a, tuple) else np.full(n, float(a)) for a in axes])


def rib(rng, gap, arc=(200.0, 340.0), z=(2.0, 4.0), centre=(8.0, 8.0), r=1.0):
    """Both sides of a 0.1 mm wall coaxial with the pin, ``gap`` beside its surface."""
    out = []
    for rr in (r + gap, r + gap + 0.1):
        n = int(np.radians(arc[1] - arc[0]) * rr * (z[1] - z[0]) / SPACING ** 2)
        th, zz = np.radians(rng.uniform(*arc, n)), rng.uniform(*z, n)
        out.append(np.column_stack([centre[0] + rr * np.cos(th), centre[1] + rr * np.sin(th), zz]))
    return np.vstack(out)


def fin(rng, out, x=(10.0, 22.0), z=1.0, t=0.1):
    """A flash: a 0.1 mm fin ``out`` mm out of side face Face2 (y = 0), its two faces and its edge."""
    n, m = int((x[1] - x[0]) * out / SPACING ** 2), int((x[1] - x[0]) * t / SPACING ** 2) + 1
    return np.vstack([sheet(rng, n, x, (-out, 0.0), z - t / 2), sheet(rng, n, x, (-out, 0.0), z + t / 2),
                      sheet(rng, m, x, -out, (z - t / 2, z + t / 2))])


def pad(rng, gap, h=0.5):
    """A 1.5 × 3 × h block on the top face (z = 2), ``gap`` beside pin Face8 (x = 16 ± 1): its top and near side."""
    x0 = 17.0 + gap
    return np.vstack([sheet(rng, int(1.5 * 3 / SPACING ** 2), (x0, x0 + 1.5), (6.5, 9.5), 2 + h),
                      sheet(rng, int(3 * h / SPACING ** 2), x0, (6.5, 9.5), (2.0, 2 + h))])


@pytest.fixture(scope="module")
def lever(part_nominal, part_scan):
    nominal = part_nominal("latching_lever")
    scan = part_scan("latching_lever", spacing=SPACING, seed=5)
    return nominal, scan, inspect(nominal, scan.points, plan(), seed=0)


def with_extra(scan, extra, seed=3, drop=None):
    """The scan plus ``extra`` CAD-frame points (σ 4 µm), in the scan's pose; ``drop``: a mask of scan points to
    remove (a face hidden behind the extra surface)."""
    T = scan.transform
    e = extra + np.random.default_rng(seed).normal(0, SIGMA, extra.shape)
    pts = scan.points if drop is None else scan.points[~drop]
    return np.vstack([pts, e @ T[:3, :3].T + T[:3, 3]])


def cad_points(scan):
    T = scan.transform
    return (scan.points - T[:3, 3]) @ T[:3, :3]


def compare(base: dict, got: dict) -> list:
    """Characteristics whose value moved by more than its uncertainty or whose verdict changed, except those now
    "not measured"; ``[]`` is the rule of this module."""
    b = {c["id"]: c for c in base["characteristics"]}
    bad = []
    for c in got["characteristics"]:
        ref = b[c["id"]]
        if c["verdict"] == "not measured":
            continue
        moved = abs(c["value"] - ref["value"]) > max(c["uncertainty"], ref["uncertainty"])
        if moved or c["verdict"] != ref["verdict"]:
            bad.append((c["id"], ref["value"], c["value"], c["uncertainty"], ref["verdict"], c["verdict"]))
    return bad


def by_id(res):
    return {c["id"]: c for c in res["characteristics"]}


def test_the_clean_scan_accepts_everything(lever):
    _, scan, res = lever
    assert 4e4 < len(scan.points) < 1.5e5
    assert {c["id"]: c["verdict"] for c in res["characteristics"]} == {c.id: "accept" for c in plan().characteristics}


@pytest.mark.parametrize("gap", [0.5, 1.5])
@pytest.mark.parametrize("hidden", [False, True], ids=["pin-behind-scanned", "pin-behind-hidden"])
def test_a_rib_beside_a_pin_is_not_taken_as_the_pin(lever, gap, hidden):
    nominal, scan, base = lever
    rng = np.random.default_rng(int(gap * 10) + 7 * hidden)
    drop = None
    if hidden:  # the pin's surface behind the rib (its sector, below the rib's top) is not seen
        p = cad_points(scan)
        ang = np.degrees(np.arctan2(p[:, 1] - 8.0, p[:, 0] - 8.0)) % 360
        drop = (scan.face == nominal.face_names.index("Face7")) & (ang > 200) & (ang < 340) & (p[:, 2] < 4.0)
        assert drop.sum() > 100
    got = inspect(nominal, with_extra(scan, rib(rng, gap), drop=drop), plan(), seed=0)
    assert compare(base, got) == []
    d1 = by_id(got)["D1"]
    if gap == 0.5 and hidden:  # the rib's points beyond the band touch no pin point: "not measured", with why
        assert d1["verdict"] == "not measured" and "not in the CAD" in d1["reason"], d1
    else:  # every point beyond the default band is the rib's: the pin is measured from its own (compare: as clean)
        assert d1["verdict"] == "accept", d1
    for cid in ("D2", "H", "W", "T", "F"):  # away from the rib: measured as on the clean scan
        assert by_id(got)[cid]["verdict"] == "accept", cid


@pytest.mark.parametrize("out", [0.5, 1.5])
def test_a_flash_beside_a_side_face(lever, out):
    nominal, scan, base = lever
    got = inspect(nominal, with_extra(scan, fin(np.random.default_rng(int(out * 10)), out)), plan(), seed=0)
    assert compare(base, got) == []
    for cid in ("D1", "D2", "H", "T", "F", "POS"):
        assert by_id(got)[cid]["verdict"] == "accept", cid


@pytest.mark.parametrize("gap", [0.5, 1.0])
def test_a_pad_beside_a_pin(lever, gap):
    nominal, scan, base = lever
    got = inspect(nominal, with_extra(scan, pad(np.random.default_rng(int(gap * 10) + 50), gap)), plan(), seed=0)
    assert compare(base, got) == []
    assert by_id(got)["D1"]["verdict"] == "accept"


def test_a_pin_really_moved_beyond_the_band_is_still_measured(lever):
    """Pin Face7 moved 0.4 mm along y (beyond the ±0.3 band over part of its circumference): the widened band takes
    it (one continuous surface, no detached points) — position ≈ 0.8 rejected, diameter accepted."""
    nominal, scan, base = lever
    T = scan.transform
    p = cad_points(scan)
    on = scan.face == nominal.face_names.index("Face7")
    p[on] += [0.0, 0.4, 0.0]
    got = by_id(inspect(nominal, p @ T[:3, :3].T + T[:3, 3], plan(), seed=0))
    assert got["POS"]["verdict"] == "reject" and got["POS"]["value"] == pytest.approx(0.8, abs=0.02)
    assert got["D1"]["verdict"] == "accept" and got["D1"]["value"] == pytest.approx(2.0, abs=0.01)


def test_detached_mask_finds_a_second_layer_not_a_tilt(part_nominal):
    """The rule itself, on synthetic points of the lever's top face Face3 (z = 2): a layer 0.5 mm above part of
    it is detached; the same face tilted so that it spans 1 mm is not (one surface, slope 0.05)."""
    face = part_nominal("latching_lever").face("Face3")
    rng = np.random.default_rng(0)
    xy = rng.uniform([2, 2], [38, 14], (20000, 2))
    flat = np.column_stack([xy, np.full(len(xy), 2.0)])
    layer = np.column_stack([rng.uniform([10, 4], [14, 8], (600, 2)), np.full(600, 2.5)])
    pts = np.vstack([flat, layer]) + rng.normal(0, SIGMA, (len(flat) + len(layer), 3))
    d = pts[:, 2] - 2.0
    assert detached_mask(face, pts, d, 0.3).sum() >= 500
    tilted = flat + np.outer(1.0 * (flat[:, 0] - 20) / 36, [0, 0, 1.0]) + rng.normal(0, SIGMA, flat.shape)
    assert np.abs(tilted[:, 2] - 2).max() > BAND
    assert detached_mask(face, tilted, tilted[:, 2] - 2.0, 0.3).sum() == 0
