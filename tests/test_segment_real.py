"""Segmentation on real-world data beside the repository (``../shared/data``): the DESICOS real scans of
cylindrical shells and the Fit4CAD test clouds (bench/segment_data.py reads them; bench/segment.py compares
with CloudCompare in the same run)."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
DATA = REPO.parent / "shared" / "data"
pytestmark = pytest.mark.skipif(not (DATA / "desicos-cylinders").is_dir() or not (DATA / "fit4cad").is_dir(),
                                reason=f"shared real-world data not found at {DATA} (read-only data beside the repo)")


def _data():
    spec = importlib.util.spec_from_file_location("segment_data", REPO / "bench" / "segment_data.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)  # by path: bench/ on sys.path would shadow the stdlib's inspect
    return mod


DESICOS = ["rtu_2014_r15_msi.xyz", "rtu_2014_r16_msi.xyz", "rtu_2014_r15_LASER_msi.txt",
           "rtu_2014_SST_1_LASER_msi.txt"]


@pytest.mark.parametrize("name", DESICOS)
def test_a_real_shell_is_one_cylinder(name):
    """Real shells with 0.2–0.3 mm rms form deviation (far above the local noise): one cylinder holding ≥ 90 %
    of the points, radius within 0.05 mm of the reference (ccs.py's rbot; the LS fit for the laser files)."""
    from freecad_voxinspect.segment.pipeline import segment

    points, reference = _data().load_desicos(name)
    seg = segment(points, seed=0)
    big = max(seg.clusters, key=lambda c: len(c.points))
    assert big.type == "cylinder"
    assert len(big.points) >= 0.9 * len(points), f"{len(big.points) / len(points):.1%} in the largest cluster"
    assert abs(big.radius - reference) <= 0.05, big.radius


def _mean_iou(face: np.ndarray, labels: np.ndarray) -> float:
    """Mean over every true primitive of its best cluster's IoU (points on several primitives left out)."""
    keep = face != -2
    face, labels = face[keep], labels[keep]
    nf, nc = int(face.max()) + 1, max(int(labels.max()) + 1, 1)
    fs = np.bincount(face[face >= 0], minlength=nf)
    cs = np.bincount(labels[labels >= 0], minlength=nc)
    both = (face >= 0) & (labels >= 0)
    inter = np.bincount(face[both] * nc + labels[both], minlength=nf * nc).reshape(nf, nc)
    return float(np.mean([np.max(inter[f] / np.maximum(fs[f] + cs - inter[f], 1)) for f in range(nf) if fs[f]]))


# mean IoU of this segmentation (deterministic) as measured when the floor was set, and CloudCompare 2.11
# RANSAC's in the same bench run (bench/segment.py --real fit4cad; CloudCompare has no seed, it varies)
# (PC6, PC8, PC13, PC15 raised when free-form regions got seeded surfaces and rough facets of a cylinder give it
# their points on it: 0.407/0.388/0.564/0.327 before, 0.662/0.827/0.617/0.637 after — each now at or above
# CloudCompare's in the bench run of that day: 0.436/0.536/0.558/0.564)
FIT4CAD_FLOOR = {"PC3": (0.67, 0.630), "PC4": (0.70, 0.603), "PC6": (0.65, 0.436), "PC7": (0.44, 0.090),
                 "PC8": (0.81, 0.535), "PC13": (0.60, 0.599), "PC15": (0.62, 0.563), "PC20": (0.41, 0.330),
                 "PC30": (0.67, 0.480), "PC33": (0.99, 0.609)}


@pytest.mark.parametrize("name", sorted(FIT4CAD_FLOOR))
def test_fit4cad_mean_iou_does_not_fall_back(name):
    """Regression floor per Fit4CAD cloud; where it is at or above CloudCompare's the floor says so too."""
    from freecad_voxinspect.segment.pipeline import segment

    points, face, _ = _data().load_fit4cad(name)
    iou = _mean_iou(face, segment(points, seed=0).labels)
    floor, cloudcompare = FIT4CAD_FLOOR[name]
    assert iou >= floor, f"{name}: mean IoU {iou:.3f} < {floor} (CloudCompare {cloudcompare})"


def test_fit4cad_sphere_of_pc33_is_a_sphere():
    """PC33's sphere (a 1.5 mm-high cap of radius 10.837 in a 1 500-point cloud) comes out as a sphere."""
    from freecad_voxinspect.segment.pipeline import segment

    points, face, types = _data().load_fit4cad("PC33")
    seg = segment(points, seed=0)
    k = types.index("Sphere")
    mine = face == k
    best = max(seg.clusters, key=lambda c: np.count_nonzero(mine[c.points]) / (mine.sum() + len(c.points)))
    assert best.type == "sphere" and abs(best.params["radius"] - 10.837) < 0.01, (best.type, best.params)
