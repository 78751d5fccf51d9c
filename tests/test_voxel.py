"""The voxel structure: CSR layout, auto resolution, offset γ, adjacency."""

import numpy as np
import pytest

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.segment.localfit import local_fits
from freecad_voxinspect.segment.threshold import iterative_threshold
from freecad_voxinspect.segment.voxel import parse_voxels, voxelize


def box_surface(n=60000, size=(40.0, 20.0, 5.0), sigma=0.004, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(0, 1, (n, 3)) * size
    face = rng.integers(0, 6, n)
    axis, side = face // 2, face % 2
    pts[np.arange(n), axis] = np.array(size)[axis] * side + rng.normal(0, sigma, n)
    return pts


def test_csr_holds_every_point_once():
    pts = box_surface()
    g = voxelize(pts, "32x16x4")
    assert g.shape == (32, 16, 4)
    assert np.array_equal(np.sort(g.order), np.arange(len(pts)))
    assert g.offsets[-1] == len(pts) and np.all(np.diff(g.offsets) > 0)
    ijk = np.floor((pts - g.origin) / g.size).astype(int).clip(0, np.array(g.shape) - 1)
    assert np.array_equal(g.coords()[g.point_voxel], ijk)
    for v in (0, len(g.keys) // 2, len(g.keys) - 1):
        assert np.all(g.point_voxel[g.points_of(v)] == v)


def test_auto_resolution_is_near_cubic_with_30_to_60_points():
    pts = box_surface(200000)
    g = voxelize(pts, "auto")
    assert all(k & (k - 1) == 0 for k in g.shape)
    assert g.size.max() / g.size.min() < 2.0 + 1e-9
    assert 25 <= g.counts.mean() <= 65


def test_gamma_puts_planes_mid_voxel():
    pts = box_surface()
    planes = [[12.3], [7.7], [2.2]]  # e.g. a rib, a step and a shoulder of the nominal part
    plain = voxelize(pts, "16x16x4")
    g = voxelize(pts, "16x16x4", plane_positions=planes)
    assert np.any(g.gamma > 0) and np.all(g.gamma < 2 * g.size)
    for axis, positions in enumerate(planes):
        frac = ((np.array(positions) - g.origin[axis]) / g.size[axis]) % 1.0
        assert np.all(np.abs(frac - 0.5) < 0.01), (axis, frac)
    assert np.all(g.origin <= plain.origin) and len(g.keys) > 0


def test_adjacency_is_26_neighbourhood():
    pts = np.array([[x, y, z] for x in range(4) for y in range(4) for z in range(4)], float)
    g = voxelize(pts, "4x4x4")
    pairs = g.adjacency()
    centre = g.lookup(np.array([[1, 1, 1]]))[0]
    assert np.count_nonzero((pairs == centre).any(axis=1)) == 26


@pytest.mark.parametrize("spec", ["12x8x8", "8x8", "0x8x8", "banana", "2048x2x2"])
def test_bad_voxel_specs(spec):
    with pytest.raises(InputError, match="voxel"):
        parse_voxels(spec)


def test_local_fits_and_threshold_find_the_planar_voxels():
    pts = box_surface(100000)
    g = voxelize(pts, "auto")
    f = local_fits(pts, g)
    dense = ~f.sparse
    thr = iterative_threshold(f.variance[dense], first_bins=20)
    planar = dense & (f.variance <= thr.value)
    # voxels that cross an edge of the box are curved; the others planar with normal along an axis
    assert 0.8 < planar.sum() / dense.sum() < 0.995
    assert np.all(np.max(np.abs(f.normal[planar]), axis=1) > 0.999)
    assert np.sqrt(np.median(f.variance[planar])) == pytest.approx(0.004, rel=0.25)
    assert thr.bins >= 20 and len(thr.history) >= 2


def test_closed_form_eigen_solver_matches_lapack():
    """symmetric_eigen3 (used for every voxel) against np.linalg.eigh on plane-like, line-like, isotropic and
    empty moment matrices: eigenvalues to 1e-12 of the largest, smallest-eigenvector to 1e-5°."""
    from freecad_voxinspect.segment.localfit import symmetric_eigen3

    rng = np.random.default_rng(3)
    mats = []
    for variance in (1.6e-5, 1e-3, 1e-12, 0.0):
        for _ in range(200):
            rot, _ = np.linalg.qr(rng.normal(size=(3, 3)))
            lam = [rng.uniform(0.01, 0.03), rng.uniform(0.005, 0.03), variance]
            mats.append(rot @ np.diag(lam) @ rot.T)
    cov = np.array(mats)
    w, normal = symmetric_eigen3(cov)
    ref_w, ref_v = np.linalg.eigh(cov)
    assert np.max(np.abs(w - ref_w) / ref_w[:, 2:3]) < 1e-12
    cos = np.abs(np.einsum("ij,ij->i", normal, ref_v[:, :, 0]))
    assert np.degrees(np.arccos(np.clip(cos.min(), 0, 1))) < 1e-5
    # degenerate: an empty voxel's zero matrix and an isotropic one still give finite unit normals
    w0, n0 = symmetric_eigen3(np.array([np.zeros((3, 3)), np.eye(3) * 0.01]))
    assert np.allclose(w0, [[0, 0, 0], [0.01, 0.01, 0.01]]) and np.allclose(np.linalg.norm(n0, axis=1), 1)
