"""Thresholds that tell noise from form: a plate bowed by 0.3–0.5 mm (warpage, a hundred times the σ = 4 µm
noise) keeps each of its big faces as one cluster, while its two faces, 0.8 mm apart, stay apart."""

from __future__ import annotations

import numpy as np
import pytest

L, W, T, SPACING, SIGMA = 40.0, 16.0, 0.8, 0.12, 0.004


def bowed_plate(bow: float, seed: int = 1):
    """(points, face): 0 bottom, 1 top (both bowed z += bow·(1 − (2x/L − 1)²)), 2–3 long sides, 4–5 ends."""
    rng = np.random.default_rng(seed)

    def lift(x):
        return bow * (1 - (2 * x / L - 1) ** 2)

    pts, face = [], []
    n = int(L * W / SPACING ** 2)
    for k, z0 in enumerate((0.0, T)):
        x, y = rng.uniform(0, L, n), rng.uniform(0, W, n)
        pts.append(np.column_stack([x, y, z0 + lift(x) + rng.normal(0, SIGMA, n)]))
        face.append(np.full(n, k))
    m = int(L * T / SPACING ** 2)
    for k, y0 in ((2, 0.0), (3, W)):
        x, z = rng.uniform(0, L, m), rng.uniform(0, T, m)
        pts.append(np.column_stack([x, y0 + rng.normal(0, SIGMA, m), z + lift(x)]))
        face.append(np.full(m, k))
    m = int(W * T / SPACING ** 2)
    for k, x0 in ((4, 0.0), (5, L)):
        y, z = rng.uniform(0, W, m), rng.uniform(0, T, m)
        pts.append(np.column_stack([x0 + rng.normal(0, SIGMA, m), y, z]))
        face.append(np.full(m, k))
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return np.vstack(pts) @ q.T, np.concatenate(face)


@pytest.mark.parametrize("bow", [0.3, 0.5])
def test_a_bowed_plate_keeps_its_faces_whole_and_apart(bow):
    from freecad_voxinspect.segment.pipeline import segment

    points, face = bowed_plate(bow)
    seg = segment(points, seed=0)
    best = {}
    for f in (0, 1):
        mine = face == f
        ious = [(np.count_nonzero(mine[c.points]) / (mine.sum() + len(c.points) - np.count_nonzero(mine[c.points])),
                 c.id) for c in seg.clusters]
        best[f] = max(ious)
        assert best[f][0] >= 0.95, (bow, f, best[f])
    assert best[0][1] != best[1][1], "the two faces 0.8 mm apart must stay apart"


def test_thin_shell_walls_stay_apart(part_shape, part_nominal):
    """The 0.8 mm drafted walls of the moulded shell, scanned like a structured-light scanner (σ 12 µm): the smooth
    growth must not walk around the rim from one wall to the other (it merged them: IoU 0.40–0.49)."""
    from freecad_voxinspect.segment.pipeline import segment
    from freecad_voxinspect.cloud.slscan import sl_scan
    from test_segment import face_iou

    nominal = part_nominal("thin_shell")
    truth = part_shape("thin_shell")[1]
    scan = sl_scan(nominal, spacing=0.16, sigma=0.012, seed=12)
    seg = segment(scan.points, seed=0)
    ious = face_iou(scan, seg)
    walls = [nominal.faces.index(nominal.face(v)) for k, v in truth["faces"].items()
             if k.startswith(("outer_", "inner_"))]
    assert len(walls) == 8
    low = {nominal.faces[f].name: round(ious[f][1], 3) for f in walls if ious[f][1] < 0.95}
    assert not low, f"walls with IoU < 0.95: {low}"
    assert len({ious[f][2] for f in walls}) == 8, "two walls share a cluster"


def test_draft_box_walls_are_single_planes(part_shape, part_nominal):
    """The 1° drafted side walls of the moulded box, seen at grazing incidence (σ up to 30 µm) and cut into thin
    voxel slices: their voxel normals scatter by several degrees, yet each wall is one plane (main: 0.92–0.93)."""
    from freecad_voxinspect.segment.pipeline import segment
    from freecad_voxinspect.cloud.slscan import sl_scan
    from test_segment import face_iou

    nominal = part_nominal("draft_box")
    truth = part_shape("draft_box")[1]
    scan = sl_scan(nominal, spacing=0.16, sigma=0.012, seed=12)
    ious = face_iou(scan, segment(scan.points, seed=0))
    walls = {k: nominal.faces.index(nominal.face(v)) for k, v in truth["faces"].items() if k.startswith("wall_")}
    assert len(walls) == 4
    low = {k: round(ious[f][1], 3) for k, f in walls.items() if ious[f][1] < 0.95}
    assert not low, f"drafted walls with IoU < 0.95: {low}"


def test_volume_noise_stays_unlabelled_and_clean_clouds_are_not_judged_noisy(part_nominal):
    """A scan drowned in 9× as many outliers spread uniformly through the part's box: its isotropic voxels are
    judged volume-filling noise, and the growth and the remainder no longer walk through the box (before, one
    cylinder took 99.6 % of the cloud); ≥ 95 % of the outliers stay unassigned and no cluster holds more points
    than the part's scan. The clean scan and the bowed plate (whose growth that must not touch) are not judged
    noisy: their segmentation takes the unchanged path."""
    from freecad_voxinspect.cloud.virtualscan import virtual_scan
    from freecad_voxinspect.segment.localfit import local_fits, noise_voxels
    from freecad_voxinspect.segment.pipeline import segment
    from freecad_voxinspect.segment.voxel import voxelize

    def judged_noisy(p):
        return noise_voxels(local_fits(p, voxelize(p, "auto"))) is not None

    scan = virtual_scan(part_nominal("latching_lever"), spacing=0.3, seed=31, sigma=SIGMA, outlier_fraction=0.0015,
                        misalign=True)
    p = scan.points
    assert not judged_noisy(p)
    assert not judged_noisy(bowed_plate(0.5)[0])
    rng = np.random.default_rng(0)
    noisy = np.vstack([p, rng.uniform(p.min(axis=0), p.max(axis=0), (9 * len(p), 3))])
    assert judged_noisy(noisy)
    seg = segment(noisy, seed=0)
    assert np.mean(seg.labels[len(p):] < 0) >= 0.95
    assert max((len(c.points) for c in seg.clusters), default=0) <= len(p)
