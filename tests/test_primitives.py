"""Contract tests of the fitting kernels (freecad_voxinspect/primitives): every model recovers its parameters
on exact and on σ = 4 µm samples in a random pose, and degenerate input gives a failed-fit value, never an
exception."""

from __future__ import annotations

import numpy as np
import pytest

from freecad_voxinspect.primitives import KINDS, PrimitiveFit, fit_primitive

SIGMA = 0.004


def _pose(seed):
    rng = np.random.default_rng(seed)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    return q, rng.normal(0, 30, 3)


def sample(kind, seed=0, sigma=0.0, n=6000, variant=0):
    """(points, true parameters in the world frame, normals) of a surface of ``kind`` in a random pose."""
    rng = np.random.default_rng(100 + seed)
    if kind == "plane":
        local = np.column_stack([rng.uniform(0, 10, n), rng.uniform(0, 6, n), np.zeros(n)])
        normal = np.tile([0, 0, 1.0], (n, 1))
        true = {"normal": np.array([0, 0, 1.0])}
    elif kind == "cylinder":
        t, z = rng.uniform(0, np.pi, n), rng.uniform(0, 6, n)
        normal = np.column_stack([np.cos(t), np.sin(t), np.zeros(n)])
        local = 2.0 * normal + np.column_stack([np.zeros((n, 2)), z])
        true = {"radius": 2.0, "axis": np.array([0, 0, 1.0])}
    elif kind == "cone":
        alpha = np.radians([0.5, 30.0][variant])   # a draft-angle boss, a countersink
        h, t = rng.uniform(2, 7, n), rng.uniform(0, 2 * np.pi, n)
        r = 1.0 + h * np.tan(alpha)
        radial = np.column_stack([np.cos(t), np.sin(t), np.zeros(n)])
        local = r[:, None] * radial + np.column_stack([np.zeros((n, 2)), h])
        normal = radial * np.cos(alpha) - np.array([0, 0, 1.0]) * np.sin(alpha)
        true = {"half_angle": alpha, "axis": np.array([0, 0, 1.0]), "apex": np.array([0, 0, -1 / np.tan(alpha)])}
    elif kind == "sphere":
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        if variant == 1:
            d[:, 2] = np.abs(d[:, 2])            # a hemisphere (a ball end)
        local, normal = 5.0 * d, d
        true = {"radius": 5.0, "centre": np.zeros(3)}
    elif kind == "torus":
        u = rng.uniform(0, 2 * np.pi if variant == 0 else np.pi / 2, n)
        v = rng.uniform(0, 2 * np.pi if variant == 0 else np.pi / 2, n)   # variant 1: a quarter tube
        big, small = 6.0, 0.5
        radial = np.column_stack([np.cos(u), np.sin(u), np.zeros(n)])
        normal = radial * np.cos(v)[:, None] + np.array([0, 0, 1.0]) * np.sin(v)[:, None]
        local = big * radial + small * normal
        true = {"major_radius": big, "minor_radius": small, "axis": np.array([0, 0, 1.0]), "centre": np.zeros(3)}
    q, shift = _pose(seed)
    points = local @ q.T + shift + rng.normal(0, sigma, n)[:, None] * (normal @ q.T) if sigma else local @ q.T + shift
    world = {}
    for k, v in true.items():
        if k in ("normal", "axis"):
            world[k] = q @ v
        elif k in ("centre", "apex"):
            world[k] = q @ v + shift
        else:
            world[k] = v
    return points, world, normal @ q.T


CASES = [("plane", 0), ("cylinder", 0), ("cone", 0), ("cone", 1), ("sphere", 0), ("sphere", 1), ("torus", 0),
         ("torus", 1)]


def _check(fit: PrimitiveFit, true: dict, exact: bool):
    tol_len = 1e-6 if exact else 0.005          # radii (and apex/centre positions of closed surfaces)
    tol_deg = 1e-6 if exact else 0.01
    p = fit.params
    for k in ("radius", "major_radius", "minor_radius"):
        if k in true:
            assert abs(p[k] - true[k]) <= tol_len, (k, p[k], true[k])
    for k in ("normal", "axis"):
        if k in true:
            ang = np.degrees(np.arccos(min(1.0, abs(float(p[k] @ true[k])))))
            assert ang <= (1e-5 if exact else 0.05), (k, ang)
    if "half_angle" in true:
        assert abs(np.degrees(p["half_angle"] - true["half_angle"])) <= tol_deg
        assert float(p["axis"] @ true["axis"]) > 0, "the axis points from the apex into the opening"
        if true["half_angle"] > np.radians(5):
            assert np.linalg.norm(p["apex"] - true["apex"]) <= (1e-6 if exact else 0.01)
    if "centre" in true:
        assert np.linalg.norm(p["centre"] - true["centre"]) <= tol_len


@pytest.mark.parametrize("kind,variant", CASES)
@pytest.mark.parametrize("normals", [False, True], ids=["own normals", "given normals"])
def test_exact_samples_give_the_exact_surface(kind, variant, normals):
    points, true, nrm = sample(kind, seed=variant, variant=variant)
    fit = fit_primitive(kind, points, normals=nrm if normals else None)
    assert fit.ok, fit.reason
    assert fit.rms < 1e-7
    _check(fit, true, exact=True)
    assert np.allclose(fit.residuals(points), 0.0, atol=1e-6)


@pytest.mark.parametrize("kind,variant", CASES)
def test_noisy_samples_recover_the_parameters(kind, variant):
    points, true, _ = sample(kind, seed=10 + variant, sigma=SIGMA, variant=variant)
    fit = fit_primitive(kind, points)
    assert fit.ok, fit.reason
    assert 0.9 * SIGMA < fit.rms < 1.1 * SIGMA
    _check(fit, true, exact=False)


def test_json_parameters_are_the_contract():
    points, true, _ = sample("cone", variant=1)
    doc = fit_primitive("cone", points).to_json()
    assert {"apex", "axis", "half_angle"} <= set(doc) and abs(doc["half_angle"] - 30.0) < 1e-6
    assert {"centre", "radius"} <= set(fit_primitive("sphere", sample("sphere")[0]).to_json())
    assert {"centre", "axis", "major_radius", "minor_radius"} <= set(fit_primitive("torus", sample("torus")[0]).to_json())


def _degenerate():
    rng = np.random.default_rng(5)
    line = np.outer(rng.uniform(0, 5, 50), [1.0, 2.0, 3.0])
    return {"too few": rng.normal(size=(2, 3)), "all equal": np.ones((40, 3)), "collinear": line,
            "non-finite": np.vstack([rng.normal(size=(40, 3)), [[np.nan, 0, 0]]])}


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("case", sorted(_degenerate()))
def test_degenerate_input_is_a_failed_fit_value(kind, case):
    fit = fit_primitive(kind, _degenerate()[case])
    assert isinstance(fit, PrimitiveFit) and not fit.ok and fit.reason
    assert np.isinf(fit.rms) and np.all(np.isnan(fit.residuals(np.zeros((2, 3)))))


@pytest.mark.parametrize("kind,source", [("sphere", "plane"), ("cone", "cylinder"), ("cone", "plane"),
                                         ("torus", "plane"), ("cylinder", "plane")])
def test_the_wrong_surface_is_a_failed_fit_or_a_poor_one(kind, source):
    """A cone on a cylinder (half-angle 0), a sphere on a plane …: failed, or (numerically) a surface that is
    flagged by its own parameters — never an exception."""
    points, _, _ = sample(source)
    fit = fit_primitive(kind, points)
    assert not fit.ok, (fit.params, fit.rms)
    assert fit.reason


def test_docstring_examples_run():
    import doctest

    from freecad_voxinspect import primitives
    from freecad_voxinspect.primitives import circle, cone, cylinder, lm, plane, revolution, sphere, torus

    for mod in (primitives, circle, cone, cylinder, lm, plane, revolution, sphere, torus):
        result = doctest.testmod(mod, optionflags=doctest.NORMALIZE_WHITESPACE)
        assert result.attempted > 0 and result.failed == 0, mod.__name__


# ---------------------------------------------------------------------------------------------------------------
# Contract of every kernel (#14: one kernel per surface type, used by segmentation and measurement alike)

def _moved(points, seed):
    q, shift = _pose(1000 + seed)
    return points @ q.T + shift, q, shift


@pytest.mark.parametrize("kind", KINDS)
def test_kernel_interface(kind):
    """Every kernel module offers fit(points, normals=None, guess=None) -> PrimitiveFit and residuals(params,
    points), and the PrimitiveFit's residuals are the module's."""
    from freecad_voxinspect.primitives import kernel

    mod = kernel(kind)
    points, _, _ = sample(kind, seed=3, sigma=SIGMA, n=3000)
    fit = mod.fit(points)
    assert isinstance(fit, PrimitiveFit) and fit.ok and fit.kind == kind and fit.n == len(points)
    assert np.array_equal(fit.residuals(points), mod.residuals(fit.params, points))
    assert fit.rms == pytest.approx(float(np.sqrt(np.mean(fit.residuals(points) ** 2))), rel=1e-9)


@pytest.mark.parametrize("kind", KINDS)
def test_fit_is_invariant_to_rigid_motions(kind):
    """The same points in another pose give the same surface: equal residuals point by point (up to the sign of
    an unoriented plane's normal)."""
    points, _, _ = sample(kind, seed=4, sigma=SIGMA, n=3000)
    moved, _, _ = _moved(points, 4)
    a, b = fit_primitive(kind, points), fit_primitive(kind, moved)
    assert a.ok and b.ok
    ra, rb = a.residuals(points), b.residuals(moved)
    if kind == "plane":
        rb = rb * np.sign(ra @ rb)
    assert np.max(np.abs(ra - rb)) < 1e-7
    assert a.rms == pytest.approx(b.rms, rel=1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_fit_is_deterministic(kind):
    points, _, _ = sample(kind, seed=5, sigma=SIGMA, n=3000)
    a, b = fit_primitive(kind, points), fit_primitive(kind, points.copy())
    assert a.to_json() == b.to_json() and a.rms == b.rms


@pytest.mark.parametrize("kind", KINDS)
def test_refit_from_its_own_guess_is_a_fixed_point(kind):
    """A fit started from a previous result's params (what the segmentation's refit on all inliers does) lands on
    the same surface."""
    points, _, _ = sample(kind, seed=6, sigma=SIGMA, n=3000)
    first = fit_primitive(kind, points)
    again = fit_primitive(kind, points, guess=first.params)
    assert again.ok
    assert np.max(np.abs(first.residuals(points) - again.residuals(points))) < 1e-8


@pytest.mark.parametrize("kind", KINDS)
def test_residuals_are_signed_orthogonal_distances(kind):
    """Points moved by δ along the true surface normal (outward for closed surfaces) have residual ±δ (+δ for
    all but the plane, whose normal's sign is the caller's choice)."""
    points, _, normals = sample(kind, seed=7, n=3000)
    fit = fit_primitive(kind, points)
    delta = 0.01
    res = fit.residuals(points + delta * normals)
    if kind == "plane":
        res = np.abs(res)
    assert np.allclose(res, delta, atol=1e-7)


def test_measurement_uses_the_segmentation_kernels():
    """One estimator per surface: measurement's LS plane, cylinder, sphere and cone are the kernels' surfaces
    (to 1e-9 mm), from the nominal as first guess."""
    from freecad_voxinspect.measure.fitting import fit_cylinder_ls, fit_plane_ls
    from freecad_voxinspect.measure.primitive_fits import fit_cone_ls, fit_sphere_ls
    from freecad_voxinspect.primitives.cylinder import fit_cylinder

    pts, true, _ = sample("plane", seed=8, sigma=SIGMA)
    m, k = fit_plane_ls(pts, true["normal"]), fit_primitive("plane", pts, guess={"normal": true["normal"]})
    assert np.allclose(m.normal, k.params["normal"], atol=1e-12) and np.allclose(m.point, k.params["point"])

    pts, true, _ = sample("cylinder", seed=8, sigma=SIGMA)
    centre0 = pts.mean(axis=0)
    m = fit_cylinder_ls(pts, true["axis"], centre0, 2.1)
    k = fit_cylinder(pts, m.axis, m.axis_point, m.radius, max_points=len(pts))
    assert abs(m.radius - k.radius) < 1e-9 and np.linalg.norm(m.axis_point - k.axis_point) < 1e-9

    pts, true, _ = sample("sphere", seed=8, sigma=SIGMA, variant=1)
    m = fit_sphere_ls(pts, true["centre"] + 0.1, 5.2)
    k = fit_primitive("sphere", pts, guess={"centre": m.center, "radius": m.radius})
    assert abs(m.radius - k.params["radius"]) < 1e-9 and np.linalg.norm(m.center - k.params["centre"]) < 1e-9

    pts, true, _ = sample("cone", seed=8, sigma=SIGMA, variant=1)
    m = fit_cone_ls(pts, true["axis"], true["apex"], true["half_angle"] * 1.01)
    k = fit_primitive("cone", pts, guess={"point": m.center, "axis": m.axis, "radius_at_point": m.radius,
                                          "half_angle": m.half_angle})
    assert abs(m.half_angle - k.params["half_angle"]) < 1e-9 and np.linalg.norm(m.apex - k.params["apex"]) < 1e-8


def test_frame_and_mad_are_one_helper_each():
    """The segmentation, measurement and sampling frames are common.arrays.orthonormal_frame; the robust scale
    is common.arrays.mad_scale (callers keep their floors)."""
    from freecad_voxinspect.common.arrays import mad_scale, orthonormal_frame
    from freecad_voxinspect.measure.filtering import robust_sigma
    from freecad_voxinspect.measure.fitting import frame
    from freecad_voxinspect.segment.pipeline import orthonormal_basis

    w = np.array([0.3, -0.5, 0.8])
    e1, e2 = orthonormal_frame(w)
    assert np.allclose(np.array([e1, e2, w / np.linalg.norm(w)]) @ np.array([e1, e2, w / np.linalg.norm(w)]).T,
                       np.eye(3), atol=1e-15)
    assert np.linalg.det(np.array([e1, e2, w / np.linalg.norm(w)])) == pytest.approx(1.0)
    for other in (frame, orthonormal_basis):
        assert all(np.array_equal(a, b) for a, b in zip(other(w), (e1, e2)))
    r = np.random.default_rng(0).normal(0, 2.0, 20001)
    assert mad_scale(r) == pytest.approx(2.0, rel=0.03)
    assert robust_sigma(r) == mad_scale(r) and robust_sigma(np.zeros(10)) == 1e-7
