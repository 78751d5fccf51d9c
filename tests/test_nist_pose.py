"""#11 alignment: a virtual scan of a PERFECT NIST AP242 part aligns and is measured; wrong poses are still refused.

Before: on nist_ctc_01 (800×450×150 mm, 117 faces) the pose search's best candidate went to a translation of
−3·10^16 mm in the ICP (its last 0.1 mm window found a handful of pairs among nominal samples 3.7 mm apart: a
near-singular system) and a wrong pose won, "13 % of the points off the CAD"; and even the TRUE pose left 2.1 %
of the points "off the CAD" (3.0 % on ftc_10, refused by the 3 % gate) because the distance to the CAD was the
distance to the nearest of 120 000 random samples — gaps between samples and the tangent-plane error h²/2R on
curved faces. Now the distances are exact (the faces' analytic surfaces) and the ICP never moves along what a
near-singular system leaves unconstrained (the exact fit also keeps each step within twice its window). Scans are ~2·10^5 points, seeded.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from freecad_voxinspect.nominal.sampling import sample_surface
from freecad_voxinspect.register.align import Alignment, icp_point_to_plane, pose_quality, screen_outliers

DATA = Path(__file__).resolve().parent / "data" / "nist-pmi"
CTC01 = DATA / "nist_ctc_01_asme1_ap242-e1.stp"
FTC10 = DATA / "nist_ftc_10_asme1_ap242-e2.stp"

pytestmark = [pytest.mark.freecad]  # the STEP reader is the FreeCAD shell's

#: pose failures that refuse a whole scan (pipeline.inspection.pose_failure): none may appear on a perfect part
POSE_REFUSALS = ("off the CAD", "no reliable pose", "lies on the CAD after alignment", "no pose", "non-finite")


@pytest.fixture(scope="module")
def ctc01(nist_part):
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    nominal, plan = nist_part(CTC01)
    scan = virtual_scan(nominal, spacing=1.9, sigma=0.004, seed=5)
    return nominal, plan, scan


def _inspection_samples(nominal):
    """The nominal samples the inspection aligns against (pipeline.inspection.inspect: ~120 000 points)."""
    area = sum(f.area for f in nominal.faces)
    return sample_surface(nominal, spacing=max(0.03, float(np.sqrt(area / 120_000))), rng=np.random.default_rng(0))


def _pose_error(T, truth) -> tuple:
    return float(np.abs(T[:3, :3] - truth[:3, :3]).max()), float(np.linalg.norm(T[:3, 3] - truth[:3, 3]))


def test_perfect_ctc01_aligns_and_its_characteristics_are_measured(ctc01):
    import freecad_voxinspect.pipeline.inspection as pipeline  # (FreeCAD's import puts stdlib inspect in globals)

    nominal, plan, scan = ctc01
    assert 1.5e5 < len(scan) < 3e5
    res = pipeline.inspect(nominal, scan.points, plan, seed=0)
    a = res["alignment"]
    assert a["matrix"] is not None and np.all(np.isfinite(a["matrix"]))
    rot, shift = _pose_error(np.array(a["matrix"]), np.linalg.inv(scan.transform))
    assert rot < 1e-4 and shift < 0.01, (rot, shift)          # the true pose (measured 1e-5, 1 µm)
    assert a["off_cad"] < 0.01 and a["fitness"] > 0.95       # before: 13 % off, fitness 0.54
    assert not [w for w in res["warnings"] if any(r in w for r in POSE_REFUSALS)], res["warnings"]
    chars = res["characteristics"]
    assert len(chars) == len(plan.characteristics)
    for c in chars:  # nothing refused for the pose's sake; what is not measured says its own reason
        assert not any(r in (c.get("reason") or "") for r in POSE_REFUSALS), c
    measured = [c for c in chars if c["verdict"] != "not measured"]
    assert len(measured) >= 0.75 * len(chars), [(c["id"], c["reason"]) for c in chars if c not in measured]


def test_true_pose_of_a_large_part_is_on_the_cad_and_wrong_poses_are_not(ctc01):
    """The gate on exact distances: the perfect part at its true pose leaves only its outliers off the CAD
    (before, against the nearest of the coarse samples: 2.1 %); a 180° turn about the plate's normal, the plate
    upside down and a 2 mm shift along it are refused."""
    from freecad_voxinspect.pipeline.inspection import pose_failure

    nominal, _, scan = ctc01
    samples = _inspection_samples(nominal)
    assert samples.spacing > 2.0  # ~2.6 mm between samples: the case that broke the nearest-sample distances
    pts = scan.points[::4]
    sigma = screen_outliers(scan.points).sigma
    truth = np.linalg.inv(scan.transform)

    def quality(T):
        q = pose_quality(pts, samples, T, sigma)
        return q, pose_failure(Alignment(T, 0.004, 0.9, 1.0, 0.0, False, 1, (), q))

    q, why = quality(truth)
    assert why == "" and q.off_cad < 0.005 and q.explained > 0.99, q
    c = nominal.bbox.mean(axis=0)
    for R, t in ((np.diag([-1.0, -1.0, 1.0]), None), (np.diag([1.0, -1.0, -1.0]), None),
                 (np.eye(3), np.array([2.0, 0.0, 0.0]))):
        wrong = np.eye(4)
        wrong[:3, :3] = R
        wrong[:3, 3] = c - R @ c if t is None else t
        q, why = quality(wrong @ truth)
        assert why, f"a wrong pose passed the gate: {q}"


def test_icp_on_sparse_samples_never_diverges_and_finds_the_pose(ctc01):
    """The ICP of the pose search against 60 000 samples of the 800 mm plate — one every 3.7 mm. A window of
    0.1 mm holds a handful of pairs, sometimes all on one plane (a system of condition 10^21): before, the
    translation then went to ~10^16 mm (1 of these 20 subsets; the pose search's own best candidate on the
    4·10^5-point scan). Now directions the pairs leave unconstrained do not move; the exact
    distances (``exact=True``, the pairs searched within the window + 2.5 sample spacings) find the pose from
    1.5 mm and 0.2° off."""
    from scipy.spatial.transform import Rotation

    nominal, _, scan = ctc01
    coarse = _inspection_samples(nominal).every(2)
    assert coarse.spacing > 3.0
    truth = np.linalg.inv(scan.transform)
    near = truth.copy()
    near[:3, 3] += [0.02, -0.02, 0.015]
    for seed in range(20):
        pts = scan.points[np.sort(np.random.default_rng(seed).choice(len(scan), 2000, replace=False))]
        T = icp_point_to_plane(pts, coarse, near, (0.1,))
        assert np.all(np.isfinite(T)) and np.linalg.norm(T[:3, 3] - truth[:3, 3]) < 0.5, (seed, T)
    rng = np.random.default_rng(3)
    pts = scan.points[np.sort(rng.choice(len(scan), 5000, replace=False))]
    off = np.eye(4)
    off[:3, :3] = Rotation.from_euler("xyz", [0.2, -0.1, 0.15], degrees=True).as_matrix()
    off[:3, 3] = [1.5, -1.0, 0.5]
    tol = 0.005 * float(np.linalg.norm(nominal.bbox[1] - nominal.bbox[0]))
    T = icp_point_to_plane(pts, coarse, off @ truth, (3 * tol, tol, 0.1), exact=True)
    rot, shift = _pose_error(T, truth)
    assert rot < 1e-5 and shift < 0.002, (rot, shift)  # measured 5e-7, 0.3 µm (the plain ICP: 12 µm)


def test_exact_signed_distance_on_every_surface_kind(nist_part):
    """Surfaces.signed_distance on ftc_10 (planes, cylinders, cones, spheres, tori): 0 on the samples, the offset
    along the sample's normal off them, and the sample's own normal."""
    nominal, _ = nist_part(FTC10)
    kinds = {f.kind for f in nominal.faces}
    assert {"plane", "cylinder", "cone", "sphere", "torus"} <= kinds
    s = sample_surface(nominal, count=100_000, rng=np.random.default_rng(0))
    res, nrm = s.surfaces.signed_distance(s.points, s.face)
    analytic = np.array([nominal.faces[i].kind != "other" for i in s.face])
    assert np.array_equal(np.isfinite(res), analytic)
    assert np.abs(res[analytic]).max() < 1e-9
    assert np.einsum("ij,ij->i", nrm[analytic], s.normals[analytic]).min() > 1 - 1e-9
    for delta in (0.02, -0.02):
        res, _ = s.surfaces.signed_distance(s.points + delta * s.normals, s.face)
        assert np.abs(res[analytic] - delta).max() < 1e-9
    for kind in ("cylinder", "cone", "sphere", "torus"):  # every kind was exercised
        assert any(nominal.faces[i].kind == kind for i in np.unique(s.face))
