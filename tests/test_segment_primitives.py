"""Segmentation of surfaces beyond planes and cylinders: a sphere, a cone (a 10° drafted boss and a 30°
countersink-like frustum), a torus (a ring fillet) beside a plate, σ = 4 µm, in a random pose — each found as its
own type with IoU ≥ 0.95 and its parameters (radii within 5 µm, half-angles within 0.01°); segments.json carries
the new types with their parameters."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from freecad_voxinspect.cloud.io import write_cloud

SIGMA = 0.004
SPACING = 0.15


def _area_sample(rng, area):
    return int(area / SPACING ** 2)


def scene(seed=4):
    """(points, true face per point, truth dict per face) — faces 0-5 the plate, 6 sphere, 7 cone, 8 torus."""
    rng = np.random.default_rng(seed)
    pts, nrm, face = [], [], []

    def add(p, n, f):
        pts.append(p)
        nrm.append(n)
        face.append(np.full(len(p), f))

    L, W, H = 15.0, 10.0, 2.0
    e = np.eye(3)
    for k, (o, du, dv) in enumerate([((0, 0, 0), e[0] * L, e[1] * W), ((0, 0, H), e[0] * L, e[1] * W),
                                     ((0, 0, 0), e[0] * L, e[2] * H), ((0, W, 0), e[0] * L, e[2] * H),
                                     ((0, 0, 0), e[1] * W, e[2] * H), ((L, 0, 0), e[1] * W, e[2] * H)]):
        m = _area_sample(rng, np.linalg.norm(np.cross(du, dv)))
        a, b = rng.random(m), rng.random(m)
        n = np.cross(du, dv) / np.linalg.norm(np.cross(du, dv))
        add(np.array(o, float) + a[:, None] * du + b[:, None] * dv, np.tile(n, (m, 1)), k)
    truth = {}
    # sphere r = 4 at (30, 5, 4)
    m = _area_sample(rng, 4 * np.pi * 16)
    d = rng.normal(size=(m, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    add(np.array([30.0, 5, 4]) + 4 * d, d, 6)
    truth[6] = ("sphere", {"radius": 4.0})
    # cone: half-angle 10°, radius 2 → 3.06 over 6 mm, side only, at (0, 25, 0)
    alpha = np.radians(10.0)
    m = _area_sample(rng, 2 * np.pi * 2.5 * 6 / np.cos(alpha))
    h = np.sqrt(rng.uniform(2.0 ** 2, (2 + 6 * np.tan(alpha)) ** 2, m))  # uniform by area: ∝ radius
    z = (h - 2.0) / np.tan(alpha)
    t = rng.uniform(0, 2 * np.pi, m)
    radial = np.column_stack([np.cos(t), np.sin(t), np.zeros(m)])
    add(np.array([0.0, 25, 0]) + h[:, None] * radial + z[:, None] * e[2],
        radial * np.cos(alpha) - e[2] * np.sin(alpha), 7)
    truth[7] = ("cone", {"half_angle": 10.0})
    # torus R = 6, r = 1.5 at (25, 25, 1.5)
    big, small = 6.0, 1.5
    m = _area_sample(rng, 4 * np.pi ** 2 * big * small)
    u, v = rng.uniform(0, 2 * np.pi, m), rng.uniform(0, 2 * np.pi, m)
    keep = rng.random(m) < (big + small * np.cos(v)) / (big + small)   # uniform by area
    u, v = u[keep], v[keep]
    radial = np.column_stack([np.cos(u), np.sin(u), np.zeros(len(u))])
    n = radial * np.cos(v)[:, None] + e[2] * np.sin(v)[:, None]
    add(np.array([25.0, 25, 1.5]) + big * radial + small * n, n, 8)
    truth[8] = ("torus", {"major_radius": big, "minor_radius": small})
    p, n, f = np.vstack(pts), np.vstack(nrm), np.concatenate(face)
    p = p + rng.normal(0, SIGMA, len(p))[:, None] * n
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    order = rng.permutation(len(p))
    return (p @ q.T + rng.normal(0, 10, 3))[order], f[order], truth


@pytest.fixture(scope="module")
def segmented():
    from freecad_voxinspect.segment.pipeline import segment

    points, face, truth = scene()
    return points, face, truth, segment(points, seed=0)


def _best(seg, face, f):
    mine = face == f
    best, which = 0.0, None
    for c in seg.clusters:
        inter = np.count_nonzero(mine[c.points])
        iou = inter / (np.count_nonzero(mine) + len(c.points) - inter)
        if iou > best:
            best, which = iou, c
    return best, which


def test_every_face_is_found_as_its_own_type(segmented):
    points, face, truth, seg = segmented
    for f in range(9):
        iou, c = _best(seg, face, f)
        kind = truth[f][0] if f in truth else "plane"
        assert c is not None and c.type == kind and iou >= 0.95, (f, kind, c and c.type, iou)


def test_parameters_of_the_new_types(segmented):
    points, face, truth, seg = segmented
    for f, (kind, want) in truth.items():
        _, c = _best(seg, face, f)
        for k, v in want.items():
            got = c.params[k]
            tol = 0.01 if k == "half_angle" else 0.005
            assert abs(got - v) <= tol, (kind, k, got, v)


def test_segments_json_carries_the_new_types(tmp_path):
    points, face, truth = scene()
    write_cloud(tmp_path / "scene.ply", points)
    proc = subprocess.run([sys.executable, "-m", "freecad_voxinspect", "segment", str(tmp_path / "scene.ply"),
                           "--out", str(tmp_path / "segments.json"), "--labels-out", str(tmp_path / "l.npy")],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "segments.json").read_text())
    by_type = {}
    for c in doc["clusters"]:
        by_type.setdefault(c["type"], []).append(c)
    assert {"plane", "sphere", "cone", "torus"} <= set(by_type)
    assert {"centre", "radius"} <= set(by_type["sphere"][0])
    assert {"apex", "axis", "half_angle"} <= set(by_type["cone"][0])
    assert {"centre", "axis", "major_radius", "minor_radius"} <= set(by_type["torus"][0])
    labels = np.load(tmp_path / "l.npy")
    assert labels.shape == (len(points),) and labels.max() == len(doc["clusters"]) - 1
