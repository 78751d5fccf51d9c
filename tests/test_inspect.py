"""From scan to verdict on virtual scans (σ = 4 µm, 0.15 % outliers, random pose): accuracy, verdicts,
merged poses, units and bad inputs."""

import numpy as np
import pytest

from freecad_voxinspect.pipeline.inspection import inspect
from freecad_voxinspect.plan.model import Characteristic, Datum, Plan
from freecad_voxinspect.cloud.virtualscan import virtual_scan


def plan_of(*chars, datums=()):
    return Plan("csv", "mm", [Characteristic(**{"lower": None, **c}) for c in chars], [Datum(l, tuple(f)) for l, f in datums])


def by_id(result):
    return {c["id"]: c for c in result["characteristics"]}


def lever_shape(pin_d=2.0, hole_d=3.0):
    """The latching lever with a given pin and hole diameter (a real deviation, not a perturbed cloud)."""
    from freecad_voxinspect.workbench.app import import_freecad

    FreeCAD = import_freecad()
    import Part

    shape = Part.makeBox(40.0, 16.0, 2.0)
    for x in (8.0, 16.0):
        shape = shape.fuse(Part.makeCylinder(pin_d / 2, 3.0, FreeCAD.Vector(x, 8.0, 2.0)))
    shape = shape.cut(Part.makeCylinder(hole_d / 2, 4.0, FreeCAD.Vector(32.0, 8.0, -1.0)))
    return shape.removeSplitter()


@pytest.fixture(scope="module")
def lever(part_nominal):
    return part_nominal("latching_lever")


def test_gauge_block_thickness_within_half_a_micrometre(part_nominal, part_scan):
    nominal = part_nominal("gauge_block")
    scan = part_scan("gauge_block", spacing=0.05, seed=21)
    plan = plan_of({"id": "T", "characteristic": "distance", "features": ["Face5", "Face6"], "nominal": 2.0,
                    "lower": -0.01, "upper": 0.01},
                   {"id": "W", "characteristic": "distance", "features": ["Face1", "Face2"], "nominal": 10.0,
                    "lower": -0.05, "upper": 0.05},
                   {"id": "L", "characteristic": "distance", "features": ["Face3", "Face4"], "nominal": 25.0,
                    "lower": -0.05, "upper": 0.05})
    res = by_id(inspect(nominal, scan.points, plan, seed=0))
    assert abs(res["T"]["value"] - 2.0) <= 0.0005
    assert abs(res["W"]["value"] - 10.0) <= 0.002
    assert abs(res["L"]["value"] - 25.0) <= 0.002
    for c in res.values():
        assert c["verdict"] == "accept"
        assert {"least_squares", "gauge", "min_max", "p10_90"} <= set(c["methods"])
        assert c["uncertainty"] >= 0.0039 and c["points_used"] > 1000


def test_lever_diameters_distances_and_position(lever, part_scan):
    scan = part_scan("latching_lever", spacing=0.05, seed=22)
    plan = plan_of({"id": "PIN", "characteristic": "diameter", "features": ["Face7"], "nominal": 2.0,
                    "lower": -0.02, "upper": 0.02},
                   {"id": "HOLE", "characteristic": "diameter", "features": ["Face9"], "nominal": 3.0,
                    "lower": -0.02, "upper": 0.02},
                   {"id": "T", "characteristic": "distance", "features": ["Face3", "Face5"], "nominal": 2.0,
                    "lower": -0.02, "upper": 0.02},
                   {"id": "POS", "characteristic": "position", "features": ["Face8"], "nominal": 0.0,
                    "upper": 0.05, "datums": ["A", "B", "C"]},
                   {"id": "FL", "characteristic": "flatness", "features": ["Face5"], "nominal": 0.0, "upper": 0.02},
                   datums=[("A", ["Face3"]), ("B", ["Face1"]), ("C", ["Face2"])])
    result = inspect(lever, scan.points, plan, seed=0)
    res = by_id(result)
    assert abs(res["PIN"]["value"] - 2.0) <= 0.003
    assert abs(res["HOLE"]["value"] - 3.0) <= 0.003
    assert abs(res["T"]["value"] - 2.0) <= 0.002
    assert res["POS"]["value"] <= 0.01
    assert res["FL"]["value"] <= 0.005
    assert all(c["verdict"] == "accept" for c in res.values())
    matched = {c["face"] for c in result["clusters"] if c["face"]}
    assert {"Face3", "Face5", "Face7", "Face8", "Face9"} <= matched
    assert np.asarray(result["alignment"]["matrix"]).shape == (4, 4)
    T = np.asarray(result["alignment"]["matrix"]) @ scan.transform
    assert np.abs(T - np.eye(4)).max() < 1e-3  # the lever has no symmetry: the true pose is found


@pytest.mark.parametrize("name,face_a,face_b,angle", [("din_rail_clip", None, None, None)])
def test_angles_between_slanted_planes(part_nominal, part_scan, name, face_a, face_b, angle):
    nominal = part_nominal(name)
    planes = [f for f in nominal.faces if f.kind == "plane"]
    base = next(f for f in planes if np.allclose(f.params["normal"], [0, 0, -1]) and f.area > 100)
    slants = [f for f in planes if 0.1 < abs(f.params["normal"][2]) < 0.99]
    assert len(slants) == 2
    chars = []
    for f in slants:
        true = np.degrees(np.arccos(abs(float(np.dot(f.params["normal"], base.params["normal"])))))
        chars.append({"id": f.name, "characteristic": "angle", "features": [base.name, f.name],
                      "nominal": round(true), "lower": -0.5, "upper": 0.5})
    scan = part_scan(name, spacing=0.05, seed=23)
    res = by_id(inspect(nominal, scan.points, plan_of(*chars), seed=0))
    for c in chars:
        got = res[c["id"]]["value"]
        assert min(abs(got - c["nominal"]), abs(180 - got - c["nominal"])) <= 0.01, (c["id"], got)


def test_large_diameters_on_the_flange(part_nominal, part_scan):
    nominal = part_nominal("flange")
    cyl = {round(2 * f.params["radius"]): f.name for f in nominal.faces if f.kind == "cylinder"}
    chars = [{"id": f"D{d}", "characteristic": "diameter", "features": [cyl[d]], "nominal": float(d),
              "lower": -0.05, "upper": 0.05} for d in (120, 60, 30, 10)]
    scan = part_scan("flange", spacing=0.2, seed=24)
    res = by_id(inspect(nominal, scan.points, plan_of(*chars), seed=0))
    for d in (120, 60, 30, 10):
        assert abs(res[f"D{d}"]["value"] - d) <= 0.003, res[f"D{d}"]


def test_warped_face_flatness(lever):
    """A top face bowed by 30 µm (paraboloid): the minimum-zone flatness is found within 5 µm."""
    scan = virtual_scan(lever, spacing=0.05, sigma=0.004, outlier_fraction=0.0015, misalign=False, seed=25)
    top = lever.face_names.index("Face5")
    pts = scan.points.copy()
    on = scan.face == top
    u = (pts[on, 0] - 20.0) / 20.0
    v = (pts[on, 1] - 8.0) / 8.0
    bow = 0.03
    pts[on, 2] += bow * (u ** 2 + v ** 2) / 2  # 0 at the centre, 30 µm at the far corners
    # the true minimum zone of the visible (edge-margin) region: the bowl cannot be tilted away
    inner = on & (np.abs(pts[:, 0] - 20) < 19.85) & (np.abs(pts[:, 1] - 8) < 7.85)
    uu, vv = (pts[inner, 0] - 20) / 20, (pts[inner, 1] - 8) / 8
    w = bow * (uu ** 2 + vv ** 2) / 2
    truth = w.max() - w.min()
    plan = plan_of({"id": "FL", "characteristic": "flatness", "features": ["Face5"], "nominal": 0.0,
                    "upper": 0.05})
    res = by_id(inspect(lever, pts, plan, seed=0))["FL"]
    assert abs(res["value"] - truth) <= 0.005, (res["value"], truth)
    assert "minimum_zone" in res["methods"]


@pytest.mark.freecad
def test_verdicts_on_deviating_parts(lever):
    """A lever moulded with Ø1.97 pins and a Ø3.04 hole, inspected against the nominal Ø2 / Ø3."""
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape

    made = nominal_from_shape(lever_shape(pin_d=1.97, hole_d=3.04), "made")
    scan = virtual_scan(made, spacing=0.05, sigma=0.004, outlier_fraction=0.0015, seed=26)
    plan = plan_of({"id": "PIN", "characteristic": "diameter", "features": ["Face7"], "nominal": 2.0,
                    "lower": -0.02, "upper": 0.02},
                   {"id": "PIN_WIDE", "characteristic": "diameter", "features": ["Face7"], "nominal": 2.0,
                    "lower": -0.05, "upper": 0.05},
                   {"id": "HOLE", "characteristic": "diameter", "features": ["Face9"], "nominal": 3.0,
                    "lower": -0.02, "upper": 0.02},
                   {"id": "EDGE", "characteristic": "diameter", "features": ["Face9"], "nominal": 3.0,
                    "lower": -0.02, "upper": 0.04})
    res = by_id(inspect(lever, scan.points, plan, seed=0))
    truth = {"PIN": 1.97, "PIN_WIDE": 1.97, "HOLE": 3.04, "EDGE": 3.04}
    for cid, c in res.items():
        lo, hi = c["lower_limit"], c["upper_limit"]
        u = c["uncertainty"]
        assert abs(c["value"] - truth[cid]) <= 0.003
        if truth[cid] > hi + u or truth[cid] < lo - u:
            assert c["verdict"] != "accept", cid
        if lo + u <= truth[cid] <= hi - u:
            assert c["verdict"] != "reject", cid
    assert res["PIN"]["verdict"] == "reject" and res["PIN_WIDE"]["verdict"] == "accept"
    assert res["HOLE"]["verdict"] == "reject"
    assert res["EDGE"]["verdict"] == "undecided"  # 3.04 sits on the upper limit: ± U straddles it


def test_three_poses_merged_measure_like_one_scan(lever, part_scan):
    plan = plan_of({"id": "PIN", "characteristic": "diameter", "features": ["Face7"], "nominal": 2.0,
                    "lower": -0.02, "upper": 0.02},
                   {"id": "T", "characteristic": "distance", "features": ["Face3", "Face5"], "nominal": 2.0,
                    "lower": -0.02, "upper": 0.02})
    one = by_id(inspect(lever, part_scan("latching_lever", spacing=0.05, seed=27).points, plan, seed=0))
    # three resting poses, each scanned from the upper hemisphere only, merged in the part's frame
    from scipy.spatial.transform import Rotation

    poses = []
    for rot in ([0, 0, 0], [180, 0, 0], [90, 0, 0]):
        T = np.eye(4)
        T[:3, :3] = Rotation.from_euler("xyz", rot, degrees=True).as_matrix()
        poses.append(T)
    up = np.array([[0, 0, 1], [0.5, 0, 0.866], [-0.5, 0, 0.866], [0, 0.5, 0.866], [0, -0.5, 0.866]], float)
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    merged = virtual_scan(lever, spacing=0.08, sigma=0.004, outlier_fraction=0.0015, seed=28, poses=poses,
                          directions=up)
    three = by_id(inspect(lever, merged.points, plan, seed=0))
    for cid in ("PIN", "T"):
        assert abs(three[cid]["value"] - one[cid]["value"]) <= max(three[cid]["uncertainty"], one[cid]["uncertainty"])


def test_scan_in_metres_is_detected_and_converted(part_nominal, part_scan):
    nominal = part_nominal("gauge_block")
    scan = part_scan("gauge_block", spacing=0.08, seed=29)
    plan = plan_of({"id": "T", "characteristic": "distance", "features": ["Face5", "Face6"], "nominal": 2.0,
                    "lower": -0.01, "upper": 0.01})
    res = inspect(nominal, scan.points / 1000.0, plan, seed=0)
    assert any("metres" in w for w in res["warnings"])
    assert abs(by_id(res)["T"]["value"] - 2.0) <= 0.001
    from freecad_voxinspect.common.errors import InspectionError

    with pytest.raises(InspectionError, match="metres"):
        inspect(nominal, scan.points / 1000.0, plan, scan_units="mm")


def test_scan_of_another_part_is_not_measured(lever, part_scan):
    scan = part_scan("din_rail_clip", spacing=0.08, seed=30)
    plan = plan_of({"id": "PIN", "characteristic": "diameter", "features": ["Face7"], "nominal": 2.0,
                    "lower": -0.02, "upper": 0.02})
    res = inspect(lever, scan.points, plan, seed=0)
    c = by_id(res)["PIN"]
    assert c["verdict"] == "not measured" and c["reason"]


def test_unknown_face_and_outliers_never_give_a_wrong_verdict(lever, part_scan):
    plan = plan_of({"id": "GHOST", "characteristic": "flatness", "features": ["Face99"], "nominal": 0.0,
                    "upper": 0.02},
                   {"id": "PIN", "characteristic": "diameter", "features": ["Face7"], "nominal": 2.0,
                    "lower": -0.02, "upper": 0.02})
    scan = part_scan("latching_lever", spacing=0.12, seed=31)
    res = by_id(inspect(lever, scan.points, plan, seed=0))
    assert res["GHOST"]["verdict"] == "not measured" and "Face99" in res["GHOST"]["reason"]
    assert res["PIN"]["verdict"] == "accept"
    # 90 % outliers spread through the part's box
    rng = np.random.default_rng(0)
    lo, hi = scan.points.min(axis=0), scan.points.max(axis=0)
    noise = rng.uniform(lo, hi, (9 * len(scan.points), 3))
    res = by_id(inspect(lever, np.vstack([scan.points, noise]), plan, seed=0))
    assert res["PIN"]["verdict"] in ("accept", "not measured")
    if res["PIN"]["verdict"] == "not measured":
        assert res["PIN"]["reason"]
    else:
        assert abs(res["PIN"]["value"] - 2.0) <= 0.003
