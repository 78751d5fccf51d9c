"""Kasa, Taubin and LM(Kasa) circle fits [thesis Figs 23–26], the LS plane/cylinder fits, and their
invariance to rigid motions."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from freecad_voxinspect.primitives.circle import kasa, lm_circle, lm_kasa, taubin
from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.primitives.cylinder import fit_cylinder
from freecad_voxinspect.primitives.plane import fit_plane


def short_arc(delta, n=30, trials=300, seed=0):
    """The thesis' case: C = (1, 2), R = 3 mm, a short arc (1 rad), uniform scatter ±δ."""
    rng = np.random.default_rng(seed)
    for _ in range(trials):
        th = rng.uniform(0, 1.0, n)
        yield np.c_[1 + 3 * np.cos(th), 2 + 3 * np.sin(th)] + rng.uniform(-delta, delta, (n, 2))


@pytest.mark.parametrize("delta", [0.05, 0.01])
def test_kasa_is_biased_on_short_arcs_lm_kasa_matches_taubin(delta):
    err = {"kasa": [], "taubin": [], "lm": []}
    for xy in short_arc(delta):
        err["kasa"].append(kasa(xy).radius - 3)
        err["taubin"].append(taubin(xy).radius - 3)
        err["lm"].append(lm_kasa(xy).radius - 3)
    bias = {k: abs(np.mean(v)) for k, v in err.items()}
    spread = {k: np.std(v) for k, v in err.items()}
    # Kasa shrinks the radius (Fig 23); LM(Kasa) is comparable with Taubin and nearly unbiased
    assert np.mean(err["kasa"]) < 0 and bias["kasa"] > 3 * bias["lm"]
    assert bias["lm"] < 0.2 * spread["lm"] + 1e-3
    assert abs(bias["lm"] - bias["taubin"]) < 0.25 * spread["taubin"]


def test_exact_circle_is_recovered_by_all_fits():
    th = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    xy = np.c_[1 + 3 * np.cos(th), 2 + 3 * np.sin(th)]
    for fit in (kasa(xy), taubin(xy), lm_kasa(xy), lm_circle(xy, [0, 0], 1.0)):
        assert np.allclose(fit.center, [1, 2], atol=1e-9) and abs(fit.radius - 3) < 1e-9 and fit.rms < 1e-9


def test_degenerate_circles_raise():
    with pytest.raises(VoxInspectError):
        kasa(np.c_[np.arange(10.0), np.arange(10.0)])
    with pytest.raises(VoxInspectError):
        taubin(np.zeros((2, 2)))


def cylinder_points(rng, n=3000, radius=1.0, arc=2.5, sigma=0.004):
    th = rng.uniform(0, arc, n)
    z = rng.uniform(0, 3, n)
    radial = np.c_[np.cos(th), np.sin(th), np.zeros(n)]
    return np.c_[radius * np.cos(th), radius * np.sin(th), z] + rng.normal(0, sigma, n)[:, None] * radial


rotations = st.tuples(st.floats(-np.pi, np.pi), st.floats(-np.pi / 2, np.pi / 2), st.floats(-np.pi, np.pi))
shifts = st.tuples(*[st.floats(-500, 500)] * 3)


@settings(max_examples=15, deadline=None)
@given(rotations, shifts)
def test_plane_fit_is_invariant_to_rigid_motions(angles, shift):
    rng = np.random.default_rng(1)
    pts = np.c_[rng.uniform(0, 10, 500), rng.uniform(0, 5, 500), rng.normal(0, 0.004, 500)]
    R = Rotation.from_euler("zyx", angles).as_matrix()
    a, b = fit_plane(pts), fit_plane(pts @ R.T + shift)
    assert abs(abs(float((R @ a.normal) @ b.normal)) - 1) < 1e-10
    assert abs(a.rms - b.rms) < 1e-10


@settings(max_examples=10, deadline=None)
@given(rotations, shifts)
def test_cylinder_fit_is_invariant_to_rigid_motions(angles, shift):
    rng = np.random.default_rng(2)
    pts = cylinder_points(rng)
    R = Rotation.from_euler("zyx", angles).as_matrix()
    moved = pts @ R.T + shift
    a = fit_cylinder(pts, [0.02, 0, 1], [0.01, 0, 0], 1.05)
    b = fit_cylinder(moved, R @ [0.02, 0, 1], R @ [0.01, 0, 0] + shift, 1.05)
    assert abs(a.radius - b.radius) < 1e-7
    assert abs(abs(float((R @ a.axis) @ b.axis)) - 1) < 1e-10
    assert abs(a.radius - 1.0) < 0.001


@settings(max_examples=10, deadline=None)
@given(rotations)
def test_circle_fits_are_invariant_to_plane_rotations(angles):
    R = Rotation.from_euler("z", angles[0]).as_matrix()[:2, :2]
    for xy in short_arc(0.01, trials=1):
        for fit in (kasa, taubin, lm_kasa):
            assert abs(fit(xy).radius - fit(xy @ R.T + [5, -3]).radius) < 1e-8


def test_cylinder_fit_reaches_the_scipy_least_squares_minimum():
    """The lean Levenberg–Marquardt of fit_cylinder lands on the same minimum as scipy's MINPACK fit of the
    same geometric residuals, from a poor start (3° axis tilt, 0.2 mm centre offset, radius +30 %)."""
    from scipy.optimize import least_squares

    from freecad_voxinspect.primitives.cylinder import axis_distances

    rng = np.random.default_rng(7)
    pts = cylinder_points(rng)
    ours = fit_cylinder(pts, [0.05, 0, 1], [0.2, 0, 0], 1.3)

    def residuals(x):
        axis = np.array([x[0], x[1], 1.0]) / np.linalg.norm([x[0], x[1], 1.0])
        return axis_distances(pts, np.array([x[2], x[3], 0.0]), axis) - x[4]

    ref = least_squares(residuals, [0.05, 0, 0.2, 0, 1.3], method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    ref_axis = np.array([ref.x[0], ref.x[1], 1.0]) / np.linalg.norm([ref.x[0], ref.x[1], 1.0])
    assert float(ours.residuals @ ours.residuals) <= float(ref.fun @ ref.fun) * (1 + 1e-12)
    assert abs(ours.radius - ref.x[4]) < 1e-6  # 1 nm: both sit on the same flat minimum
    assert abs(abs(float(ours.axis @ ref_axis)) - 1) < 1e-10
    assert float(axis_distances(ours.center[None], np.array([ref.x[2], ref.x[3], 0.0]), ref_axis)[0]) < 1e-6
