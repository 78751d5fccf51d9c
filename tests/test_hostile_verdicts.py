"""Hostile but fair scans must never give a wrong verdict (issues #16.1, #16.3, #12): a good lever with 10 %
uniform outliers, a scan of another part, a warped lever, a face that was never scanned. Real virtual scans of
the builtin parts (≤ ~10^5 points); each case is either measured right or "not measured" with the reason."""

import numpy as np
import pytest

from freecad_voxinspect.register.align import Alignment, pose_quality, screen_outliers
from freecad_voxinspect.pipeline.inspection import inspect, pose_failure
from freecad_voxinspect.plan.model import Characteristic, Datum, Plan
from freecad_voxinspect.nominal.sampling import sample_surface
from freecad_voxinspect.cloud.virtualscan import bend, scan_to_cad

SPACING = 0.13  # ~92 000 points on the lever


def plan_of(*chars, datums=()):
    return Plan("csv", "mm", [Characteristic(**{"lower": None, **c}) for c in chars],
                [Datum(lab, tuple(f)) for lab, f in datums])


# the demo protocol: Face3 top, Face5 bottom, Face7/Face8 pins, Face9 hole
DEMO = plan_of(
    {"id": "PIN1", "characteristic": "diameter", "features": ["Face7"], "nominal": 2.0, "lower": -0.02, "upper": 0.02},
    {"id": "PIN2", "characteristic": "diameter", "features": ["Face8"], "nominal": 2.0, "lower": -0.02, "upper": 0.02},
    {"id": "HOLE", "characteristic": "diameter", "features": ["Face9"], "nominal": 3.0, "lower": -0.02, "upper": 0.03},
    {"id": "THICK", "characteristic": "distance", "features": ["Face3", "Face5"], "nominal": 2.0, "lower": -0.02,
     "upper": 0.02},
    {"id": "FLAT", "characteristic": "flatness", "features": ["Face5"], "nominal": 0.0, "upper": 0.01},
    {"id": "PAR", "characteristic": "parallelism", "features": ["Face5"], "nominal": 0.0, "upper": 0.01,
     "datums": ["Face3"]},
    {"id": "POS1", "characteristic": "position", "features": ["Face7"], "nominal": 0.0, "upper": 0.05,
     "datums": ["A"]},
    datums=[("A", ["Face3"])])
GOOD = {"PIN1": 2.0, "PIN2": 2.0, "HOLE": 3.0, "THICK": 2.0, "FLAT": 0.0, "PAR": 0.0, "POS1": 0.0}


def by_id(result):
    return {c["id"]: c for c in result["characteristics"]}


def with_box_outliers(points, fraction, seed, grow=1.5):
    """``fraction`` of the result uniform in the scan's bounding box grown ×``grow``."""
    rng = np.random.default_rng(seed)
    lo, hi = points.min(axis=0), points.max(axis=0)
    c, h = (lo + hi) / 2, (hi - lo) / 2 * grow
    n = int(round(len(points) * fraction / (1 - fraction)))
    return np.vstack([points, rng.uniform(c - h, c + h, (n, 3))])


@pytest.fixture(scope="module")
def lever(part_nominal):
    return part_nominal("latching_lever")


def test_ten_percent_outliers_never_give_a_wrong_verdict(lever, part_scan):
    """#16.1: 6 outlier draws; before, the pose depended on the draw (one wrong pose rejected four good
    characteristics, the others gave no pose). Now every draw aligns right and measures the good part."""
    scan = part_scan("latching_lever", spacing=SPACING, seed=40)
    right = 0
    for seed in range(6):
        pts = with_box_outliers(scan.points, 0.10, seed)
        result = inspect(lever, pts, DEMO, seed=0)
        res = by_id(result)
        measured = [c for c in res.values() if c["verdict"] != "not measured"]
        for c in res.values():
            if c["verdict"] == "not measured":
                assert c["reason"], (seed, c["id"])
            else:  # the part is good: a measured value is right and accepted
                assert c["verdict"] == "accept", (seed, c["id"], c["value"])
                assert abs(c["value"] - GOOD[c["id"]]) <= 0.005, (seed, c["id"], c["value"])
        a = result["alignment"]
        if len(measured) == len(res):
            right += 1
            assert np.all(np.isfinite(a["matrix"]))
            T = np.asarray(a["matrix"]) @ scan.transform
            assert np.abs(T - np.eye(4)).max() < 2e-3, seed  # the true pose
            assert a["residual_sigma"] <= 2 * a["noise_sigma"]
            assert abs(a["noise_sigma"] - 0.004) <= 0.001  # σ̂ is the scanner's, not the outliers'
            assert result["outliers_removed"] > 0.8 * 0.1 * len(pts)
    assert right == 6  # measured: 6 of 6 draws (before: 1 of 6 right, 1 wrong, 4 "no pose")


def test_clean_scan_is_left_untouched_and_reports_alignment_quality(lever, part_scan):
    scan = part_scan("latching_lever", spacing=SPACING, seed=40)
    s = screen_outliers(scan.points)
    assert s.keep is None and s.isolated_share < 0.01  # 0.15 % outliers: nothing dropped
    assert abs(s.sigma - 0.004) <= 0.0005 and abs(s.spacing - SPACING) <= 0.3 * SPACING
    result = inspect(lever, scan.points, DEMO, seed=0)
    a = result["alignment"]
    for key in ("matrix", "rms", "fitness", "score", "runner_up", "ambiguous", "candidates", "notes"):
        assert key in a  # the existing fields stay
    assert a["pose"] == "bestfit"  # how the pose was found; ``method``: the frame of the datum-referenced
    assert a["method"] == "datums"  # characteristics (--align, default datums: test_align_mode.py)
    assert a["smooth_residual_mm"] < 0.01 and a["off_cad"] < 0.02 and a["smooth_fitness"] > 0.97
    assert all(c["verdict"] == "accept" for c in result["characteristics"])


def test_wrong_pose_is_not_a_pose(lever, part_scan):
    """The gate itself: the true pose passes; wrong poses (two 180° turns, whose plate fits but whose pins
    stick out where the CAD has none, and a 1.5 mm shift along the plate) leave points off the CAD that no
    smooth warp explains, and are refused."""
    scan = part_scan("latching_lever", spacing=SPACING, seed=40)
    samples = sample_surface(lever, spacing=0.11, rng=np.random.default_rng(0))
    raw = with_box_outliers(scan.points, 0.10, 3)
    screening = screen_outliers(raw)
    pts, sigma = raw[screening.keep][::4], screening.sigma
    truth = np.linalg.inv(scan.transform)

    def failure(T):
        q = pose_quality(pts, samples, T, sigma)
        return pose_failure(Alignment(T, 0.004, 0.9, 1.0, 0.0, False, 1, (), q))

    assert failure(truth) == ""
    turn = np.eye(4)
    turn[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    turn[:3, 3] = [40.0, 16.0, 0.0]  # the plate onto itself, pins at the other end
    flip = np.eye(4)
    flip[:3, :3] = np.diag([1.0, -1.0, -1.0])
    flip[:3, 3] = [0.0, 16.0, 2.0]  # upside down: pins below the plate
    shift = np.eye(4)
    shift[0, 3] = 1.5
    for wrong in (turn @ truth, flip @ truth, shift @ truth):
        why = failure(wrong)
        assert why, "a wrong pose passed the gate"


def test_scan_of_another_part_is_not_measured(lever, part_scan):
    """#16.3: a gauge block 10×25×2 against the lever CAD: its top and bottom fit the plate, 8 % of its points
    (its sides) lie off the CAD. Before: THICK, FLAT and PAR accepted; now nothing is measured."""
    scan = part_scan("gauge_block", spacing=0.08, seed=41)
    assert len(scan.points) <= 120_000
    result = inspect(lever, scan.points, DEMO, seed=0)
    for c in result["characteristics"]:
        assert c["verdict"] == "not measured", c
        assert "the scan does not match the CAD (" in c["reason"] and "% of the points off the CAD)" in c["reason"]
    assert result["alignment"]["off_cad"] > 0.05


@pytest.mark.parametrize("bow", [0.15, 0.3])
def test_bent_lever_is_inspected(lever, part_scan, bow):
    """#12: the lever bent along its length (z += k·(x − 20)², bow 0.15 / 0.3 mm). Before: every
    characteristic "not measured" (fitness 0.28 / 0.23 against the 0.5 gate). Now the pose is accepted (the
    residuals are large but smooth), the alignment quality is reported and the warped part's values come out:
    the flatness of the bowed bottom is — rightly — rejected, sizes are accepted."""
    scan = bend(part_scan("latching_lever", spacing=SPACING, seed=42), bow, length=40.0, x0=0.0)
    result = inspect(lever, scan.points, DEMO, seed=0)
    a = result["alignment"]
    assert a["fitness"] < 0.5  # the rigid share within 3σ alone would have refused it
    assert a["smooth_fitness"] > 0.95 and a["residual_sigma"] <= 2 * a["noise_sigma"]
    assert 0.5 * bow <= a["smooth_residual_mm"] <= 1.5 * bow
    res = by_id(result)
    for cid in ("PIN1", "PIN2", "HOLE", "THICK"):
        assert res[cid]["verdict"] == "accept", res[cid]
        assert abs(res[cid]["value"] - GOOD[cid]) <= 0.005
    assert res["FLAT"]["verdict"] == "reject" and abs(res["FLAT"]["value"] - bow) <= 0.2 * bow
    assert res["PAR"]["verdict"] == "reject"


def test_warped_outlier_and_other_part_are_told_apart(lever, part_scan):
    """The three cases at once: warped good part → inspected; outliers → the right pose; other part → not
    measured (the gates of #16.1/#16.3 hold with the smoothness test of #12)."""
    warped = inspect(lever, bend(part_scan("latching_lever", spacing=SPACING, seed=42), 0.3).points, DEMO)
    other = inspect(lever, part_scan("gauge_block", spacing=0.08, seed=41).points, DEMO)
    assert by_id(warped)["THICK"]["verdict"] == "accept"
    assert by_id(other)["THICK"]["verdict"] == "not measured"
    assert warped["alignment"]["off_cad"] < 0.05 < other["alignment"]["off_cad"]


UNSCANNED = plan_of(
    {"id": "THICK", "characteristic": "distance", "features": ["Face3", "Face5"], "nominal": 2.0, "lower": -0.02,
     "upper": 0.02},
    {"id": "FLAT", "characteristic": "flatness", "features": ["Face5"], "nominal": 0.0, "upper": 0.01},
    {"id": "LEN", "characteristic": "distance", "features": ["Face1", "Face6"], "nominal": 40.0, "lower": -0.05,
     "upper": 0.05},
    {"id": "WID", "characteristic": "distance", "features": ["Face2", "Face4"], "nominal": 16.0, "lower": -0.05,
     "upper": 0.05},
    {"id": "PIN1", "characteristic": "diameter", "features": ["Face7"], "nominal": 2.0, "lower": -0.02,
     "upper": 0.02},
    {"id": "HOLE", "characteristic": "diameter", "features": ["Face9"], "nominal": 3.0, "lower": -0.02,
     "upper": 0.03})


@pytest.mark.parametrize("face,box,n_fake,lost", [
    ("Face5", ([0.5, 0.5, -0.2], [39.5, 15.5, 0.2]), 35, ("THICK", "FLAT")),    # the bottom, on the table
    ("Face5", ([0.5, 0.5, -0.2], [39.5, 15.5, 0.2]), 100, ("THICK", "FLAT")),
    ("Face1", ([-0.2, 0.5, 0.2], [0.2, 15.5, 1.8]), 60, ("LEN",)),             # a 16×2 end face
])
def test_face_never_scanned_is_not_measured(lever, part_scan, face, box, n_fake, lost):
    """#12: a face that lay on the table — no scan points — with n_fake outliers in its match band. Before:
    a thickness to the bottom came out 2.007 mm "accept". Now that face is "not measured — not scanned"
    (its band holds scattered points and its neighbours' edge points, which cover little of it at a few % of
    the scan's density); every other face, the narrow ones included, is measured."""
    scan = part_scan("latching_lever", spacing=SPACING, seed=43)
    cad = scan_to_cad(scan)
    keep = scan.face != lever.face_names.index(face)
    rng = np.random.default_rng(n_fake)
    fake = rng.uniform(box[0], box[1], (n_fake, 3))
    pts = np.vstack([cad[keep], fake]) @ scan.transform[:3, :3].T + scan.transform[:3, 3]
    result = inspect(lever, pts, UNSCANNED, seed=0)
    res = by_id(result)
    for cid, c in res.items():
        if cid in lost:
            assert c["verdict"] == "not measured" and "not scanned" in c["reason"], c
        else:
            assert c["verdict"] == "accept", c
    assert "not scanned" in result["faces"][face]["reason"]
    assert all(not f["reason"] for name, f in result["faces"].items() if name != face)


def test_scanner_outliers_near_the_surface_never_give_a_wrong_verdict(lever, part_scan):
    """10 % of the scanner's own outliers (0.05–1 mm off the surface along its normal: not isolated, so not
    screened; they inflate the segmentation's noise estimate). Whatever the pose search makes of it, every
    characteristic is right or "not measured" with the reason — never a wrong accept/reject."""
    for seed in (50, 51, 52):
        scan = part_scan("latching_lever", spacing=SPACING, outlier_fraction=0.10, seed=seed)
        for c in inspect(lever, scan.points, DEMO, seed=0)["characteristics"]:
            if c["verdict"] == "not measured":
                assert c["reason"], (seed, c["id"])
            else:
                assert c["verdict"] == "accept" and abs(c["value"] - GOOD[c["id"]]) <= 0.005, (seed, c)
