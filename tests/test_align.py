"""The fine alignment's point-to-plane ICP against open3d's registration_icp (same algorithm, same loss)."""

import numpy as np
from scipy.spatial.transform import Rotation

from freecad_voxinspect.register.align import icp_point_to_plane
from freecad_voxinspect.nominal.sampling import sample_surface


def test_icp_matches_open3d_and_recovers_the_motion(part_nominal):
    import open3d as o3d

    nominal = part_nominal("latching_lever")
    target = sample_surface(nominal, spacing=0.1, rng=np.random.default_rng(0))
    rng = np.random.default_rng(1)
    pick = rng.choice(len(target), 8000, replace=False)
    scan = target.points[pick] + rng.normal(0, 0.004, (8000, 1)) * target.normals[pick]  # σ = 4 µm
    truth = np.eye(4)
    truth[:3, :3] = Rotation.from_euler("xyz", [0.4, -0.3, 0.5], degrees=True).as_matrix()
    truth[:3, 3] = [0.05, -0.04, 0.03]
    moved = scan @ truth[:3, :3].T + truth[:3, 3]  # scan pose; ICP must bring it back: T ≈ truth⁻¹
    distances = (0.6, 0.2, 0.1)
    ours = icp_point_to_plane(moved, target, np.eye(4), distances)

    src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(moved))
    tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(target.points))
    tgt.normals = o3d.utility.Vector3dVector(target.normals)
    ref = np.eye(4)
    for dist in distances:
        est = o3d.pipelines.registration.TransformationEstimationPointToPlane(
            o3d.pipelines.registration.TukeyLoss(k=dist))
        crit = o3d.pipelines.registration.ICPConvergenceCriteria(relative_fitness=1e-7, relative_rmse=1e-7,
                                                                 max_iteration=30)
        ref = np.asarray(o3d.pipelines.registration.registration_icp(src, tgt, dist, ref, est, crit).transformation)

    back = np.linalg.inv(truth)
    assert np.abs(ours - back).max() < 5e-4  # noise-limited (measured 1.3e-4)
    assert np.abs(ours - ref).max() < 1e-7   # the same minimum as open3d's (measured 6e-9)
    # deterministic: the same input gives the same transform, bit for bit
    again = icp_point_to_plane(moved, target, np.eye(4), distances)
    assert np.array_equal(ours, again)


def test_icp_never_returns_a_non_finite_transform(part_nominal):
    """No correspondences (the scan 1 m away) or a degenerate scan (one point repeated: a singular system)
    leave the transform as it was — finite, never NaN."""
    nominal = part_nominal("latching_lever")
    target = sample_surface(nominal, spacing=0.2, rng=np.random.default_rng(0))
    far = target.points[:500] + 1000.0
    T = icp_point_to_plane(far, target, np.eye(4), (0.6, 0.1))
    assert np.array_equal(T, np.eye(4))
    one = np.repeat(target.points[:1], 50, axis=0)
    T = icp_point_to_plane(one, target, np.eye(4), (0.6, 0.1))
    assert np.all(np.isfinite(T))


def _scan_features(nominal, T, slide: float):
    """The nominal's plane/cylinder features as a scan at pose ``scan = T·cad`` would give them, each point slid
    ``slide`` mm along its face (a cluster's foot point is anywhere on the face)."""
    from freecad_voxinspect.register.align import _Feature, nominal_features

    R, t = T[:3, :3], T[:3, 3]
    out = []
    for f in nominal_features(nominal):
        along = np.cross(f.direction, [0.3, 0.5, 0.8])
        along /= np.linalg.norm(along)
        p = f.point + slide * (along if f.kind == "plane" else f.direction)
        out.append(_Feature(f.kind, R @ f.direction, R @ p + t, f.radius, f.weight, f.name))
    return out


def test_drafted_faces_vote_the_right_translation(part_nominal):
    """Draft box (1° drafts): with the right rotation, the translation voted from plane offsets is exact however
    far along its face a scan feature's point lies (voting e·Δp was off by tan 1° × that distance: 5 mm wrong
    for the draft box's scan, ICP then failed and the pose was refused)."""
    from freecad_voxinspect.register.align import _vote_translation, dominant_directions, frame_from_directions
    from freecad_voxinspect.register.align import nominal_features

    nominal = part_nominal("draft_box")
    nom = nominal_features(nominal)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [40, -25, 110], degrees=True).as_matrix()
    T[:3, 3] = [-45.0, 5.0, 60.0]
    scan = _scan_features(nominal, T, slide=60.0)
    R = T[:3, :3].T
    frame = frame_from_directions(dominant_directions(nom)[0])
    t = _vote_translation(R, scan, nom, frame, 0.2, np.cos(np.radians(2.0)))
    assert np.linalg.norm(t - (-R @ T[:3, 3])) < 0.02, t - (-R @ T[:3, 3])


def test_snap_rotation_removes_a_small_rotation_error(part_nominal):
    """A candidate rotation 2° off (from the IRS of a drafted, filleted box) is snapped onto the faces."""
    from freecad_voxinspect.register.align import nominal_features, snap_rotation

    nominal = part_nominal("draft_box")
    nom = nominal_features(nominal)
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("zyx", [70, 10, -35], degrees=True).as_matrix()
    scan = _scan_features(nominal, T, slide=0.0)
    truth = T[:3, :3].T
    off = Rotation.from_rotvec(np.radians(2.0) * np.array([0.6, -0.48, 0.64])).as_matrix() @ truth
    snapped = snap_rotation(off, scan, nom)
    err = np.degrees(Rotation.from_matrix(snapped @ truth.T).magnitude())
    assert err < 0.01, err
    # all pairs parallel (one direction): the turn about it is not determined, R is left alone
    planes = [f for f in scan if f.kind == "plane" and abs(float((truth @ f.direction)[2])) > 0.999]
    assert np.allclose(snap_rotation(off, planes, nom), off)
