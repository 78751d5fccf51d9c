"""Segmentation on virtual scans of the thesis' case-study parts (σ = 4 µm, 0.15 % outliers, random pose)."""

import json

import numpy as np
import pytest

from freecad_voxinspect.segment.pipeline import segment

PARTS = {  # part: point spacing (mm) of the virtual scan
    "gauge_block": 0.05,
    "latching_lever": 0.05,
    "din_rail_clip": 0.05,
    "flange": 0.2,
    "thin_box": 0.05,
}


@pytest.fixture(scope="module")
def segmented(part_scan):
    cache = {}

    def get(name):
        if name not in cache:
            scan = part_scan(name, spacing=PARTS[name], seed=11)
            cache[name] = (scan, segment(scan.points, seed=0))
        return cache[name]

    return get


def face_iou(scan, seg):
    """{face index: (points, best IoU, best cluster id)} for every true face."""
    out = {}
    truth, labels = scan.face, seg.labels
    for f in np.unique(truth[truth >= 0]):
        m = truth == f
        ids, counts = np.unique(labels[m], return_counts=True)
        best, best_id = 0.0, None
        for c, inter in zip(ids, counts):
            if c < 0:
                continue
            union = m.sum() + np.count_nonzero(labels == c) - inter
            if inter / union > best:
                best, best_id = inter / union, int(c)
        out[int(f)] = (int(m.sum()), best, best_id)
    return out


@pytest.mark.parametrize("name", list(PARTS))
def test_every_face_is_found(segmented, name):
    scan, seg = segmented(name)
    ious = face_iou(scan, seg)
    big = {f: v for f, v in ious.items() if v[0] >= 100}
    assert big, "the scan has no face with 100 points"
    for f, (n, iou, _) in big.items():
        assert iou >= 0.95, f"{name} Face{f + 1} ({n} points): IoU {iou:.3f}"
    assert np.mean([v[1] for v in big.values()]) >= 0.97


@pytest.mark.parametrize("name", list(PARTS))
def test_parameters_match_the_truth(segmented, part_nominal, name):
    """Normals within 0.01°, radii within 2 µm, for faces with ≥ 2000 points (the Ø2 pins included)."""
    scan, seg = segmented(name)
    nominal = part_nominal(name)
    rot = scan.transform[:3, :3]
    checked = 0
    for f, (n, iou, cid) in face_iou(scan, seg).items():
        face = nominal.faces[f]
        if n < 2000 or face.kind not in ("plane", "cylinder"):
            continue
        cluster = seg.clusters[cid]
        assert cluster.type == face.kind, f"{name} {face.name}"
        if face.kind == "plane":
            true_n = rot @ face.params["normal"]
            angle = np.degrees(np.arccos(min(1.0, abs(float(true_n @ cluster.normal)))))
            # A narrow face (a 0.8 mm strip) cannot give its normal to 0.01° with σ = 4 µm: the statistical
            # bound σ / sqrt(N·λ) (λ = in-plane variance across the strip) is then allowed, 4 standard errors.
            pts = scan.points[cluster.points]
            lam = np.linalg.eigvalsh(np.cov((pts - pts.mean(0)).T))[1]
            bound = np.degrees(4 * 0.004 / np.sqrt(len(pts) * lam))
            assert angle <= max(0.01, bound), f"{name} {face.name}: normal off by {angle:.4f}° (bound {bound:.4f}°)"
        else:
            assert abs(cluster.radius - face.params["radius"]) <= 0.002, f"{name} {face.name}: R {cluster.radius}"
            true_a = rot @ face.params["axis"]
            angle = np.degrees(np.arccos(min(1.0, abs(float(true_a @ cluster.axis)))))
            assert angle <= 0.05, f"{name} {face.name}: axis off by {angle:.4f}°"
        checked += 1
    assert checked >= 5


def test_pins_are_two_micrometre_cylinders(segmented):
    scan, seg = segmented("latching_lever")
    pins = [c for c in seg.clusters if c.type == "cylinder" and abs(c.radius - 1.0) < 0.1]
    assert len(pins) >= 2
    for c in pins:
        assert abs(2 * c.radius - 2.0) <= 0.004  # diameter within 4 µm ⇔ radius within 2 µm


def test_thin_walls_are_separate_clusters(segmented, part_nominal):
    """The inner and outer faces of every 0.8 mm wall land in different clusters (Fig 20)."""
    scan, seg = segmented("thin_box")
    nominal = part_nominal("thin_box")
    ious = face_iou(scan, seg)
    planes = [f for f in ious if nominal.faces[f].kind == "plane"]
    pairs = 0
    for a in planes:
        for b in planes:
            fa, fb = nominal.faces[a], nominal.faces[b]
            if a >= b or abs(abs(float(fa.params["normal"] @ fb.params["normal"])) - 1) > 1e-9:
                continue
            gap = abs(float(fa.params["normal"] @ (fb.params["point"] - fa.params["point"])))
            if abs(gap - 0.8) < 1e-6:
                pairs += 1
                assert ious[a][2] != ious[b][2], f"{fa.name} and {fb.name} share cluster {ious[a][2]}"
    assert pairs >= 4


def test_labels_in_input_order_and_deterministic(part_scan):
    scan = part_scan("gauge_block", spacing=0.1, seed=3)
    a = segment(scan.points, seed=5)
    b = segment(scan.points, seed=5)
    assert a.labels.dtype == np.int32 and len(a.labels) == len(scan.points)
    assert np.array_equal(a.labels, b.labels)
    assert [c.to_json() for c in a.clusters] == [c.to_json() for c in b.clusters]
    # a permutation of the input permutes the labels consistently
    perm = np.random.default_rng(0).permutation(len(scan.points))
    c = segment(scan.points[perm], seed=5)
    same = 0
    for cl in a.clusters:
        moved = c.labels[np.argsort(perm)][cl.points]
        same += np.mean(moved == np.bincount(moved[moved >= 0]).argmax()) > 0.99
    assert same == len(a.clusters)


def test_segmentation_json_contract(segmented):
    scan, seg = segmented("latching_lever")
    doc = json.loads(json.dumps(seg.to_json()))
    assert doc["points"] == len(scan.points)
    assert len(doc["voxels"]) == 3 and all(k & (k - 1) == 0 for k in doc["voxels"])
    assert np.allclose(np.array(doc["irs"]) @ np.array(doc["irs"]).T, np.eye(3), atol=1e-9)
    kinds = {c["type"] for c in doc["clusters"]}
    assert kinds == {"plane", "cylinder"}
    for c in doc["clusters"]:
        assert {"id", "type", "points", "rms"} <= set(c)
        assert ({"normal", "offset"} <= set(c)) if c["type"] == "plane" else ({"axis_point", "axis", "radius"} <= set(c))
    assert doc["timings"]["total"] > 0


def test_irs_follows_the_part(segmented):
    """The IRS axes are the part's principal plane directions, whatever the scan's pose."""
    scan, seg = segmented("gauge_block")
    rot = scan.transform[:3, :3]
    for axis in seg.irs:
        cad = rot.T @ axis
        assert np.max(np.abs(cad)) > 1 - 1e-6  # along a CAD axis


@pytest.mark.parametrize("name", ["latching_lever", "thin_box"])
def test_thinned_intermediate_passes_keep_the_faces(part_scan, part_nominal, name):
    """Dense scans run the intermediate point passes on every 3rd point of each voxel (the final assignment
    and refit use all points): faces, the thin walls and the Ø2 pins come out as with every point."""
    scan = part_scan(name, spacing=PARTS[name], seed=11)
    seg = segment(scan.points, seed=0, stride=3)
    ious = face_iou(scan, seg)
    big = {f: v for f, v in ious.items() if v[0] >= 100}
    for f, (n, iou, _) in big.items():
        assert iou >= 0.95, f"{name} Face{f + 1} ({n} points): IoU {iou:.3f}"
    assert np.mean([v[1] for v in big.values()]) >= 0.97
    nominal = part_nominal(name)
    for f, (n, iou, cid) in ious.items():
        face = nominal.faces[f]
        if n >= 2000 and face.kind == "cylinder":
            assert abs(seg.clusters[cid].radius - face.params["radius"]) <= 0.002
