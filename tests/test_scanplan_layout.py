"""Multi-cavity layout: every sample inside the table, no overlaps, gaps against shadowing (checked by ray
casting every selected pass), yaw turned when needed, clear errors when the samples do not fit."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.scanplan import plan_scan
from freecad_voxinspect.scanplan.layout import (
    layout_cavities,
    max_cavities,
    placement_transform,
    positions_of,
    shadow_gap,
    shadowed_fraction,
)
from freecad_voxinspect.scanplan.machine import CMM, Table
from freecad_voxinspect.scanplan.orientations import candidate_orientations, planning_surface


@pytest.fixture(scope="module")
def clip_plan(part_nominal):
    return plan_scan(part_nominal("din_rail_clip"), 8, samples=3000)


def _overlap(a, b) -> bool:
    return a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3]


def test_eight_cavities_inside_the_table_without_overlap(clip_plan):
    plan, table = clip_plan, clip_plan.table
    assert len(plan.layout) == 8 * len(plan.order)
    for rank in plan.order:
        mine = [p for p in plan.layout if p.orientation == rank]
        assert sorted(p.cavity for p in mine) == list(range(1, 9))
        o = plan.orientation(rank)
        gap = shadow_gap(o.height, plan.cmm, table)
        for p in mine:
            x0, y0, x1, y1 = p.footprint
            assert x0 >= table.edge_margin - 1e-9 and y0 >= table.edge_margin - 1e-9
            assert x1 <= table.size[0] - table.edge_margin + 1e-9 and y1 <= table.size[1] - table.edge_margin + 1e-9
            assert (x1 - x0, y1 - y0) == pytest.approx(o.footprint)
            assert p.position == pytest.approx(((x0 + x1) / 2, (y0 + y1) / 2))
        for a, b in itertools.combinations(mine, 2):
            grown = (a.footprint[0] - gap + 1e-6, a.footprint[1] - gap + 1e-6,
                     a.footprint[2] + gap - 1e-6, a.footprint[3] + gap - 1e-6)
            assert not _overlap(grown, b.footprint)


def test_placed_parts_lie_in_their_footprints(part_nominal, clip_plan):
    verts = part_nominal("din_rail_clip").mesh()[0]
    for p in clip_plan.layout:
        m = placement_transform(clip_plan.orientation(p.orientation), p)
        q = verts @ m[:3, :3].T + m[:3, 3]
        assert q[:, 2].min() == pytest.approx(0.0, abs=1e-9)
        assert q[:, 0].min() == pytest.approx(p.footprint[0], abs=1e-6)
        assert q[:, 1].max() == pytest.approx(p.footprint[3], abs=1e-6)


def test_no_sample_shadows_another_in_any_selected_pass(clip_plan):
    plan = clip_plan
    for rank in plan.order:
        o = plan.orientation(rank)
        beams = np.unique(np.round([p.direction for p in plan.passes if p.orientation == rank], 9), axis=0)
        assert len(beams) >= 1
        assert shadowed_fraction(plan.surface, o, positions_of(plan.layout, rank), beams) == 0.0


def test_shadow_check_detects_a_layout_that_is_too_tight(clip_plan):
    plan = clip_plan
    rank = plan.order[0]
    o = plan.orientation(rank)
    # two samples 2 mm apart along x, scanned with the head tilted 60° toward +x: the left one shadows
    pos = np.array([[100.0, 100.0], [100.0 + o.footprint[0] + 2.0, 100.0]])
    beam = np.array([[np.sin(np.radians(60)), 0.0, -np.cos(np.radians(60))]])
    assert shadowed_fraction(plan.surface, o, pos, beam) > 0.0


def test_long_parts_are_turned_to_fit_a_narrow_table(part_nominal):
    nom = part_nominal("gauge_block")  # 25 x 10 footprint lying flat
    surface = planning_surface(nom, 2000)
    flat = [o for o in candidate_orientations(nom, surface) if o.height == pytest.approx(2.0)][:1]
    table = Table(size=(60.0, 300.0))
    placed, placements = layout_cavities(flat, 4, table)
    o = placed[0]
    assert o.footprint == pytest.approx((10.0, 25.0))  # turned by 90° about z
    turn = o.rotation @ flat[0].rotation.T
    assert turn[2, 2] == pytest.approx(1.0) and abs(turn[0, 0]) < 1e-9 and abs(turn[1, 0]) == pytest.approx(1.0)
    for p in placements:
        assert p.footprint[2] <= 60.0 - table.edge_margin + 1e-9


def test_too_many_cavities_is_a_clear_error(part_nominal):
    nom = part_nominal("flange")
    surface = planning_surface(nom, 2000)
    ranked = candidate_orientations(nom, surface)
    k = max_cavities(ranked[0], Table(), CMM())
    assert k >= 1
    layout_cavities(ranked[:1], k)  # k fit
    with pytest.raises(InputError, match=rf"cavities.*at most {k} fit"):
        layout_cavities(ranked[:1], k + 1)
    with pytest.raises(InputError, match="cavities"):
        layout_cavities(ranked[:1], 0)
    with pytest.raises(InputError, match="cavities"):
        plan_scan(nom, 8)
