"""Resting poses from the convex hull: coplanar facets merged, stability margin, visibility by ray casting,
ranking, default and user selection, unstable shapes refused."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from freecad_voxinspect.common.errors import InputError, VoxInspectError
from freecad_voxinspect.scanplan.orientations import (
    MIN_STABILITY,
    candidate_orientations,
    planning_surface,
    resting_poses,
    select_orientations,
)

SAMPLE_PARTS = ["gauge_block", "latching_lever", "din_rail_clip", "flange", "thin_box"]


def _ranked(nominal, seed=0):
    surface = planning_surface(nominal, 4000, seed)
    return surface, candidate_orientations(nominal, surface)


def test_box_poses_are_its_six_faces_with_exact_margins(part_nominal):
    nom = part_nominal("gauge_block")  # 10 x 25 x 2
    poses = resting_poses(nom, min_stability=0.05)
    assert len(poses) == 6  # 12 hull triangles merged into 6 facets
    # margin / COM height: flat 5/1, on the 25 x 2 side 1/5, on the 10 x 2 end 1/12.5
    stab = sorted(round(p["stability"], 6) for p in poses)
    assert stab == [0.08, 0.08, 0.2, 0.2, 5.0, 5.0]
    assert sorted(round(p["support_area"], 6) for p in poses) == [20.0, 20.0, 50.0, 50.0, 250.0, 250.0]
    assert sorted(round(p["height"], 6) for p in poses) == [2.0, 2.0, 10.0, 10.0, 25.0, 25.0]


def test_box_end_pose_below_the_margin_is_dropped(part_nominal):
    nom = part_nominal("gauge_block")
    heights = sorted(round(p["height"], 3) for p in resting_poses(nom, min_stability=MIN_STABILITY))
    # standing on the 10 x 2 end (height 25) has margin 1/12.5 = 0.08 < 0.1: not a candidate
    assert heights == [2.0, 2.0, 10.0, 10.0]
    assert len(resting_poses(nom, min_stability=0.05)) == 6


def test_pose_rotation_puts_the_support_on_the_table(part_nominal):
    nom = part_nominal("din_rail_clip")
    _surface, ranked = _ranked(nom)
    verts = nom.mesh()[0]
    com = np.asarray(nom.center_of_mass)
    for o in ranked:
        r = o.rotation
        assert np.allclose(r @ r.T, np.eye(3), atol=1e-9) and np.linalg.det(r) == pytest.approx(1.0)
        posed = o.to_table(verts)
        assert posed[:, 2].min() == pytest.approx(0.0, abs=1e-9)
        lo, hi = posed.min(axis=0), posed.max(axis=0)
        assert (lo[:2] + hi[:2]) / 2 == pytest.approx([0.0, 0.0], abs=1e-9)
        assert hi[0] - lo[0] >= hi[1] - lo[1] - 1e-9  # long side along x
        assert (o.footprint[0], o.footprint[1], o.height) == pytest.approx((hi[0] - lo[0], hi[1] - lo[1], hi[2]))
        # independent stability check: COM projects inside the contact polygon with the reported margin
        contact = posed[posed[:, 2] < 1e-6, :2]
        hull = ConvexHull(contact)
        c = o.to_table(com[None])[0]
        margin = np.min(-(hull.equations[:, :2] @ c[:2] + hull.equations[:, 2]))
        assert margin / c[2] == pytest.approx(o.stability, rel=1e-6)


@pytest.mark.parametrize("name", SAMPLE_PARTS)
def test_selected_poses_of_sample_parts_are_stable_and_ranked(part_nominal, name):
    surface, ranked = _ranked(part_nominal(name))
    assert 1 <= len(ranked) <= 7
    assert [o.rank for o in ranked] == list(range(1, len(ranked) + 1))
    scores = [o.score for o in ranked]
    assert scores == sorted(scores, reverse=True)
    marked, order = select_orientations(ranked, surface)
    assert len(order) == min(3, len(ranked)) and order[0] == 1
    assert [o.rank for o in marked if o.selected] == sorted(order)
    for o in marked:
        assert o.stability >= MIN_STABILITY
        assert 0.0 < o.visibility <= 1.0 and 0.0 < o.handling <= 1.0


def test_visibility_of_a_flat_box_is_its_area_minus_the_bottom(part_nominal):
    nom = part_nominal("gauge_block")
    _surface, ranked = _ranked(nom)
    flat = [o for o in ranked if o.height == pytest.approx(2.0)]
    total = 2 * (10 * 25 + 10 * 2 + 25 * 2)
    for o in flat:
        assert o.visibility == pytest.approx((total - 250) / total, abs=0.02)


def _nominal(shape, name):
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape

    return nominal_from_shape(shape, name=name, deflection=0.02)


def _part_module():
    from freecad_voxinspect.workbench.app import import_freecad

    FreeCAD = import_freecad()
    import Part

    return FreeCAD, Part


@pytest.mark.freecad
def test_self_occlusion_hides_the_inside_of_a_deep_hole():
    FreeCAD, Part = _part_module()
    block = Part.makeBox(20, 20, 12).cut(Part.makeCylinder(1.0, 10.0, FreeCAD.Vector(10, 10, 2))).removeSplitter()
    nom = _nominal(block, "blind_hole")
    surface, ranked = _ranked(nom)
    flat = next(o for o in ranked if np.allclose(o.rotation[2], [0, 0, 1]))  # hole opening up
    wall = next(i for i, f in enumerate(nom.faces) if f.kind == "cylinder")
    top = next(i for i, f in enumerate(nom.faces) if f.kind == "plane" and f.bbox[0, 2] == pytest.approx(12.0))
    seen_wall = flat.visible[surface.face == wall].mean()
    # a Ø2 x 10 hole: from ≤ 60° tilt a beam reaches only the top ~1.2 mm of the far wall
    assert 0.0 < seen_wall < 0.3
    assert flat.visible[surface.face == top].mean() > 0.99


def test_flange_rests_on_its_faces_never_on_the_rim(part_nominal):
    _surface, ranked = _ranked(part_nominal("flange"))
    assert len(ranked) == 2
    assert sorted(round(o.height, 6) for o in ranked) == [25.0, 25.0]


def test_default_selection_complements_the_first_pose(part_nominal):
    nom = part_nominal("gauge_block")
    surface, ranked = _ranked(nom)
    marked, order = select_orientations(ranked, surface)
    first, second = (next(o for o in marked if o.rank == r) for r in order[:2])
    # the second pose shows the face the first one rests on: together they see everything
    assert surface.fraction(first.visible | second.visible) > 0.99


def test_user_selection_and_bad_ranks(part_nominal):
    surface, ranked = _ranked(part_nominal("thin_box"))
    marked, order = select_orientations(ranked, surface, ranks=(3, 1))
    assert order == (3, 1)
    assert {o.rank for o in marked if o.selected} == {1, 3}
    with pytest.raises(InputError, match="orientations"):
        select_orientations(ranked, surface, ranks=(1, 99))
    with pytest.raises(InputError):
        select_orientations(ranked, surface, ranks=(2, 2))


def test_same_seed_same_ranking(part_nominal):
    nom = part_nominal("latching_lever")
    a = _ranked(nom, seed=3)[1]
    b = _ranked(nom, seed=3)[1]
    assert [(o.rank, o.score) for o in a] == [(o.rank, o.score) for o in b]
    assert all(np.array_equal(x.rotation, y.rotation) for x, y in zip(a, b))


@pytest.mark.freecad
def test_a_sphere_has_no_stable_pose():
    _FreeCAD, Part = _part_module()
    nom = _nominal(Part.makeSphere(10.0), "ball")
    with pytest.raises(VoxInspectError, match="no stable resting pose"):
        resting_poses(nom)
