"""The virtual laser scanner: visibility and occlusion, true labels, noise, outliers, misalignment, CLI."""

from __future__ import annotations

import math

import numpy as np
import pytest

from freecad_voxinspect.cli import main as cli_main
from freecad_voxinspect.cloud.io import read_cloud
from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.cloud.virtualscan import default_directions, scan_to_cad, virtual_scan

SIGMA = 0.004


def _face_index(nominal, kind, **match):
    out = []
    for i, f in enumerate(nominal.faces):
        if f.kind != kind:
            continue
        if all(np.allclose(f.params[k], v, atol=1e-9) for k, v in match.items()):
            out.append(i)
    return out


def _distance(face, points):
    p = face.params
    if face.kind == "plane":
        return points @ p["normal"] - p["offset"]
    w = points - p["center"]
    r = w - np.outer(w @ p["axis"], p["axis"])
    return (np.linalg.norm(r, axis=1) - p["radius"]) * (1.0 if p["convex"] else -1.0)


def _normal(face, points):
    p = face.params
    if face.kind == "plane":
        return np.broadcast_to(p["normal"], points.shape)
    w = points - p["center"]
    r = w - np.outer(w @ p["axis"], p["axis"])
    return r / np.linalg.norm(r, axis=1)[:, None] * (1.0 if p["convex"] else -1.0)


def test_default_directions_are_axes_and_cube_diagonals():
    d = default_directions()
    assert d.shape == (14, 3) and np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert len({tuple(np.round(v, 6)) for v in d}) == 14
    assert np.sum(np.isclose(np.abs(d).max(axis=1), 1.0)) == 6


@pytest.mark.parametrize("name", ["latching_lever", "din_rail_clip", "thin_box"])
def test_true_labels_noise_and_normals(name, part_nominal, part_scan):
    nominal = part_nominal(name)
    scan = part_scan(name, spacing=0.1)
    cad = scan_to_cad(scan)
    R = scan.transform[:3, :3]
    cad_normals = scan.normals @ R
    inl = scan.face >= 0
    assert scan.face.dtype == np.int32 and scan.points.dtype == np.float64
    assert set(np.unique(scan.face[inl])) == set(range(len(nominal.faces)))
    residuals = []
    for i, f in enumerate(nominal.faces):
        m = scan.face == i
        d = _distance(f, cad[m])
        assert np.abs(d).max() < 7 * SIGMA, f.name  # every point sits on the face it is labelled with
        assert np.abs(cad_normals[m] - _normal(f, cad[m])).max() < 1e-9, f.name
        residuals.append(d)
    r = np.concatenate(residuals)
    assert r.std() == pytest.approx(SIGMA, rel=0.03) and abs(r.mean()) < 5e-5


def test_every_face_of_the_lever_is_seen_at_full_density(part_nominal, part_scan):
    nominal = part_nominal("latching_lever")
    scan = part_scan("latching_lever")  # the shared default scan: 0.05 mm spacing, σ 4 µm, 0.15 % outliers
    counts = np.bincount(scan.face[scan.face >= 0], minlength=len(nominal.faces))
    for f, c in zip(nominal.faces, counts):
        if f.kind == "plane" or f.params["convex"]:
            assert c == pytest.approx(f.area / 0.05 ** 2, rel=0.01), f.name
    pins = _face_index(nominal, "cylinder", convex=True, radius=1.0)
    assert len(pins) == 2 and all(counts[i] >= 2000 for i in pins)
    hole = _face_index(nominal, "cylinder", convex=False)[0]  # a Ø3 hole only 2 mm deep is seen through
    assert counts[hole] == pytest.approx(nominal.faces[hole].area / 0.05 ** 2, rel=0.01)
    clip = part_nominal("din_rail_clip")
    deep = _face_index(clip, "cylinder", convex=False)[0]  # but a Ø3.5 hole 7.4 mm deep is partly hidden
    seen = (part_scan("din_rail_clip", spacing=0.1).face == deep).sum()
    assert 0.3 < seen / (clip.faces[deep].area / 0.1 ** 2) < 0.9


def test_hidden_faces_get_no_points(part_nominal):
    block = part_nominal("gauge_block")
    scan = virtual_scan(block, spacing=0.1, directions=[[0, 0, 1]], sigma=0.0, outlier_fraction=0.0,
                        misalign=False)
    top = _face_index(block, "plane", normal=[0, 0, 1])[0]
    assert set(np.unique(scan.face)) == {top}
    assert len(scan) == round(250.0 / 0.01)
    box = part_nominal("thin_box")
    scan = virtual_scan(box, spacing=0.1, directions=[[0, 0, 1]], sigma=0.0, outlier_fraction=0.0, misalign=False)
    rim = _face_index(box, "plane", normal=[0, 0, 1], offset=10.0)[0]
    floor = _face_index(box, "plane", normal=[0, 0, 1], offset=0.8)[0]
    counts = np.bincount(scan.face, minlength=len(box.faces))
    assert set(np.flatnonzero(counts)) == {rim, floor}
    assert counts[floor] == pytest.approx(box.faces[floor].area / 0.01, abs=1)
    # at a low elevation the inner wall facing the light is lit only where the opposite wall lets it:
    # rising 0.3 per mm across the 18.4 mm cavity, a ray from height z clears the 10 mm rim iff z ≥ 4.48
    scan = virtual_scan(box, spacing=0.1, directions=[[-1, 0, 0.3]], sigma=0.0, outlier_fraction=0.0,
                        misalign=False)
    counts = np.bincount(scan.face, minlength=len(box.faces))
    lit_inner = _face_index(box, "plane", normal=[-1, 0, 0], offset=-19.2)[0]
    z = scan.points[scan.face == lit_inner][:, 2]
    assert z.min() == pytest.approx(10.0 - 0.3 * 18.4, abs=0.02)
    assert len(z) == pytest.approx(box.faces[lit_inner].area / 0.01 * (10.0 - z.min()) / 9.2, rel=0.01)
    assert counts[_face_index(box, "plane", normal=[0, 0, -1])[0]] == 0
    assert counts[_face_index(box, "plane", normal=[1, 0, 0], offset=20.0)[0]] == 0


def test_pins_cast_shadows(part_nominal, part_shape):
    nominal = part_nominal("latching_lever")
    _, truth = part_shape("latching_lever")
    d = np.array([1.0, 0.0, 1.0]) / math.sqrt(2)
    scan = virtual_scan(nominal, spacing=0.05, directions=[d], sigma=0.0, outlier_fraction=0.0, misalign=False)
    top = _face_index(nominal, "plane", normal=[0, 0, 1], offset=2.0)[0]
    p = scan.points[scan.face == top]
    cx, cy = truth["pin_centers"][0]
    band = np.abs(p[:, 1] - cy) < 0.5
    shadow = band & (p[:, 0] > cx - 3.6) & (p[:, 0] < cx - 1.0)
    lit = band & (p[:, 0] > cx + 1.2) & (p[:, 0] < cx + 3.5)
    assert shadow.sum() == 0
    assert lit.sum() == pytest.approx(1.0 * 2.3 / 0.05 ** 2, rel=0.1)
    pin = _face_index(nominal, "cylinder", convex=True, center=[cx, cy, 3.5])[0]
    q = scan.points[scan.face == pin] - [cx, cy, 0]
    cos_t = q[:, 0] / np.hypot(q[:, 0], q[:, 1])
    assert len(q) > 0 and cos_t.min() >= math.cos(math.radians(70.0)) * math.sqrt(2) - 1e-9
    assert not np.any(scan.face == _face_index(nominal, "plane", normal=[0, 0, -1])[0])


def test_max_incidence_angle(part_nominal):
    clip = part_nominal("din_rail_clip")
    s45 = _face_index(clip, "plane", normal=[math.sqrt(0.5), 0, math.sqrt(0.5)])[0]
    s30 = _face_index(clip, "plane", normal=[-0.5, 0, math.sqrt(3) / 2])[0]
    kw = dict(spacing=0.1, directions=[[0, 0, 1]], sigma=0.0, outlier_fraction=0.0, misalign=False)
    narrow = np.bincount(virtual_scan(clip, max_incidence_deg=40.0, **kw).face, minlength=len(clip.faces))
    wide = np.bincount(virtual_scan(clip, max_incidence_deg=50.0, **kw).face, minlength=len(clip.faces))
    assert narrow[s45] == 0 and narrow[s30] > 0
    assert wide[s45] == pytest.approx(clip.faces[s45].area / 0.01, abs=1)


def test_outliers_are_labelled_and_off_the_surface(part_nominal):
    import open3d as o3d

    block = part_nominal("gauge_block")
    scan = virtual_scan(block, spacing=0.05, outlier_fraction=0.002, seed=5)
    out = scan.face == -1
    assert out.sum() / len(scan) == pytest.approx(0.002, abs=1.0 / len(scan))
    v, t, _, _ = block.mesh()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(t.astype(np.uint32)))
    dist = scene.compute_distance(o3d.core.Tensor(scan_to_cad(scan).astype(np.float32))).numpy()
    assert dist[~out].max() < 7 * SIGMA
    assert np.mean(dist[out] > 0.04) > 0.9 and dist[out].max() <= 1.0 + 1e-4
    clean = virtual_scan(block, spacing=0.2, outlier_fraction=0.0)
    assert np.all(clean.face >= 0) and len(clean) == round(sum(f.area for f in block.faces) / 0.04)


def test_misalignment_is_rigid_and_scan_to_cad_inverts_it(part_nominal):
    nominal = part_nominal("latching_lever")
    moved = virtual_scan(nominal, spacing=0.2, seed=11)
    still = virtual_scan(nominal, spacing=0.2, seed=11, misalign=False)
    T = moved.transform
    assert T.shape == (4, 4) and np.allclose(T[3], [0, 0, 0, 1])
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12) and np.linalg.det(T[:3, :3]) > 0
    assert 0 < np.linalg.norm(T[:3, 3]) <= 100.0
    assert not np.allclose(T[:3, :3], np.eye(3), atol=0.05)
    assert np.array_equal(still.transform, np.eye(4))
    assert np.abs(scan_to_cad(moved) - still.points).max() < 1e-9
    assert np.array_equal(moved.face, still.face)
    assert np.allclose(moved.normals @ T[:3, :3], still.normals, atol=1e-12)
    rotations = [virtual_scan(nominal, spacing=1.0, seed=s).transform[:3, :3] for s in range(4)]
    assert all(not np.allclose(rotations[0], r, atol=1e-3) for r in rotations[1:])


def test_deterministic_per_seed(part_nominal):
    nominal = part_nominal("din_rail_clip")
    a = virtual_scan(nominal, spacing=0.2, seed=3)
    b = virtual_scan(nominal, spacing=0.2, seed=3)
    c = virtual_scan(nominal, spacing=0.2, seed=4)
    assert np.array_equal(a.points, b.points) and np.array_equal(a.face, b.face)
    assert np.array_equal(a.transform, b.transform)
    assert not np.array_equal(a.transform, c.transform)
    assert abs(len(a) - len(c)) < 0.01 * len(a)
    # points are shuffled: a prefix is a fair sample of every face, not the first face only
    assert len(np.unique(a.face[:2000])) == len(nominal.faces) + 1


def test_poses_are_scanned_separately_and_merged_in_cad_coordinates(part_nominal):
    block = part_nominal("gauge_block")
    flip = np.diag([1.0, -1.0, -1.0, 1.0])  # the part turned upside down (180° about x)
    scan = virtual_scan(block, spacing=0.1, directions=[[0, 0, 1]], sigma=0.0, outlier_fraction=0.0,
                        misalign=False, poses=[np.eye(4), flip])
    top = _face_index(block, "plane", normal=[0, 0, 1])[0]
    bottom = _face_index(block, "plane", normal=[0, 0, -1])[0]
    counts = np.bincount(scan.face, minlength=6)
    assert set(np.flatnonzero(counts)) == {top, bottom}
    assert counts[top] == counts[bottom] == 25000
    assert np.allclose(scan.points[scan.face == bottom][:, 2], 0.0) and np.allclose(scan.directions, [[0, 0, 1]])


def test_bad_arguments_raise_input_error(part_nominal):
    block = part_nominal("gauge_block")
    for kw, field in [({"spacing": 0.0}, "spacing"), ({"sigma": -1.0}, "sigma"),
                      ({"outlier_fraction": 1.0}, "outliers"), ({"max_incidence_deg": 0.0}, "max_incidence"),
                      ({"max_incidence_deg": 95.0}, "max_incidence"), ({"directions": [[0, 0, 0]]}, "directions"),
                      ({"poses": [np.diag([2.0, 2.0, 2.0, 1.0])]}, "poses")]:
        with pytest.raises(InputError, match=field):
            virtual_scan(block, **kw)


@pytest.mark.freecad
def test_cli_scan_writes_cloud_truth_and_step(tmp_path, capsys):
    out, truth, step = tmp_path / "block.ply", tmp_path / "faces.npy", tmp_path / "block.step"
    rc = cli_main(["scan", "builtin:gauge_block", "--out", str(out), "--spacing", "0.2", "--seed", "2",
                   "--truth-out", str(truth), "--step-out", str(step)])
    assert rc == 0
    assert '"points"' in capsys.readouterr().out
    pts = read_cloud(out)
    faces = np.load(truth)
    assert faces.dtype == np.int32 and len(faces) == len(pts) > 0 and (faces == -1).sum() > 0
    from freecad_voxinspect.workbench.app.shapes import load_nominal

    assert len(load_nominal(step).faces) == 6
    ref = virtual_scan(load_nominal("builtin:gauge_block"), spacing=0.2, seed=2)
    assert np.allclose(pts, ref.points) and np.array_equal(faces, ref.face)
    rc = cli_main(["scan", str(step), "--out", str(tmp_path / "b.xyz"), "--spacing", "0.5", "--no-misalign",
                   "--sigma", "0", "--outliers", "0"])
    assert rc == 0
    again = read_cloud(tmp_path / "b.xyz")
    assert again.min(axis=0) == pytest.approx([0, 0, 0], abs=1e-5)
    assert again.max(axis=0) == pytest.approx([10, 25, 2], abs=1e-5)
    capsys.readouterr()
    assert cli_main(["scan", str(tmp_path / "nope.step"), "--out", str(out)]) == 2
    assert "nope.step" in capsys.readouterr().err
    assert cli_main(["scan", "builtin:teapot", "--out", str(out)]) == 2
    assert "teapot" in capsys.readouterr().err
