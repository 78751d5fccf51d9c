"""Laser passes: coverage of the sample parts (planned and virtually scanned), the greedy stop rule, the
second/third-orientation targets, collision freedom checked independently, strokes and the time estimate."""

from __future__ import annotations

import numpy as np
import pytest

from freecad_voxinspect.common.progress import Cancelled
from freecad_voxinspect.scanplan import CMM, LineScanner, plan_scan, predict_scan
from freecad_voxinspect.scanplan.passes import MIN_OVERLAP, STOP_GAIN, _Obstacles
from freecad_voxinspect.scanplan.machine import Table
from freecad_voxinspect.scanplan.orientations import MIN_STABILITY

SAMPLE_PARTS = ["gauge_block", "latching_lever", "din_rail_clip", "flange", "thin_box"]


@pytest.fixture(scope="module")
def plans(part_nominal):
    cache = {}

    def get(name, cavities=1, **kw):
        key = (name, cavities, tuple(sorted(kw.items())))
        if key not in cache:
            cache[key] = plan_scan(part_nominal(name), cavities, samples=5000, **kw)
        return cache[key]

    return get


@pytest.mark.parametrize("name", SAMPLE_PARTS)
def test_coverage_of_sample_parts_planned_and_virtually_scanned(part_nominal, plans, name):
    plan = plans(name)
    assert plan.visible > 0.95
    assert plan.coverage >= 0.95 * plan.visible
    assert all(o.selected and o.stability >= MIN_STABILITY for o in plan.selected)
    per_face = plan.face_coverage(part_nominal(name))
    assert list(per_face) == part_nominal(name).face_names and all(0.0 <= v <= 1.0 for v in per_face.values())
    points, coverage = predict_scan(part_nominal(name), plan, seed=1)
    assert coverage >= 0.95 * plan.visible
    # the predicted cloud lies on the nominal surface (noise σ = 4 µm) and fills its bounding box
    bbox = part_nominal(name).bbox
    assert np.all(points >= bbox[0] - 0.05) and np.all(points <= bbox[1] + 0.05)
    assert np.ptp(points, axis=0) == pytest.approx(bbox[1] - bbox[0], abs=0.5)


def test_every_pass_adds_at_least_the_stop_gain(plans):
    plan = plans("din_rail_clip")
    assert all(p.gain >= STOP_GAIN for p in plan.passes)
    # replay in selection order: orientations 1 and 2 only count area no earlier pass had acquired
    acquired = np.zeros(len(plan.surface.points), bool)
    replayed = sorted(plan.passes, key=lambda p: p.step)
    assert [p.step for p in replayed] == list(range(1, len(plan.passes) + 1))
    for p in replayed:
        if p.orientation != plan.order[2]:
            new = plan.surface.fraction(p.acquired & ~acquired)
            # the planner sums the weights in float32 (a BLAS matrix product; its summation order differs between
            # BLAS builds): agreement to float32 accuracy, i.e. relative 1e-4, not the float64 replay's 1e-12
            assert new == pytest.approx(p.gain, rel=1e-4, abs=1e-6)
        acquired |= p.acquired


def test_second_orientation_targets_what_the_first_missed(plans):
    plan = plans("gauge_block")
    first = np.zeros(len(plan.surface.points), bool)
    for p in plan.passes:
        if p.orientation == plan.order[0]:
            first |= p.acquired
    second = [p for p in plan.passes if p.orientation == plan.order[1]]
    assert second
    for p in second:
        assert plan.surface.fraction(p.acquired & ~first) > STOP_GAIN
    # the block's bottom (hidden in pose 1) is what pose 2 acquires
    assert plan.surface.fraction(~first) > 0.3


def test_third_orientation_overlaps_both_earlier_ones_for_the_merge(plans):
    plan = plans("gauge_block")
    masks = []
    for rank in plan.order:
        m = np.zeros(len(plan.surface.points), bool)
        for p in plan.passes:
            if p.orientation == rank:
                m |= p.acquired
        masks.append(m)
    assert plan.surface.fraction(masks[0] & masks[1]) < MIN_OVERLAP  # 1 and 2 barely overlap (top vs bottom)
    assert plan.surface.fraction(masks[2] & masks[0]) >= MIN_OVERLAP
    assert plan.surface.fraction(masks[2] & masks[1]) >= MIN_OVERLAP


def _capsule_clearance(plan, rank, nominal, segments):
    """Smallest distance between the scanner body's axis and any tessellation vertex of any placed part, and
    the lowest point of the body, over TCP positions every 0.5 mm along ``segments`` (independent of the
    planner's parallelogram distance and of its obstacle samples)."""
    o = plan.orientation(rank)
    verts = np.unique(np.round(o.to_table(nominal.mesh()[0]), 6), axis=0)
    parts = np.vstack([verts + [*pl.position, 0.0] for pl in plan.layout if pl.orientation == rank])
    sc = plan.scanner
    worst, lowest = np.inf, np.inf
    for (a, b), d in segments:
        n = max(2, int(np.linalg.norm(b - a) / 0.5) + 1)
        tcp = np.linspace(a, b, n)
        p0 = tcp - d * (sc.stand_off + sc.body_radius)
        p1 = tcp - d * sc.body_length
        lowest = min(lowest, float(np.minimum(p0[:, 2], p1[:, 2]).min()) - sc.body_radius)
        reach = sc.body_radius + 10.0
        lo = np.minimum(p0.min(axis=0), p1.min(axis=0)) - reach
        hi = np.maximum(p0.max(axis=0), p1.max(axis=0)) + reach
        near = parts[np.all((parts >= lo) & (parts <= hi), axis=1)]
        if not len(near):
            continue
        ab = p1[0] - p0[0]
        rel = near[None, :, :] - p0[:, None, :]  # (positions, points, 3)
        t = np.clip(rel @ ab / (ab @ ab), 0, 1)
        dist = np.linalg.norm(rel - t[..., None] * ab, axis=2)
        worst = min(worst, float(dist.min()))
    return worst, lowest


@pytest.mark.parametrize("scanner", [LineScanner(), LineScanner(stand_off=25.0, body_radius=20.0)],
                         ids=["LC15Dx", "short-stand-off"])
def test_no_pass_collides_with_the_table_or_another_part(part_nominal, scanner):
    nominal = part_nominal("din_rail_clip")
    plan = plan_scan(nominal, 4, samples=3000, scanner=scanner)
    for rank in plan.order:
        segs = []
        for p in (q for q in plan.passes if q.orientation == rank):
            for s0, s1 in p.sweeps:
                top0, top1 = np.array([*s0[:2], plan.z_safe[rank]]), np.array([*s1[:2], plan.z_safe[rank]])
                segs += [((top0, s0), p.direction), ((s0, s1), p.direction), ((s1, top1), p.direction)]
        worst, lowest = _capsule_clearance(plan, rank, nominal, segs)
        assert worst > scanner.body_radius
        assert lowest > 0.0
    assert plan.coverage >= 0.9 * plan.visible


def test_collision_model_sees_the_table_and_parts():
    sc, cmm = LineScanner(), CMM()
    obst = _Obstacles(np.array([[0.0, 0.0, 5.0]]), sc, cmm, Table())
    down = np.array([0.0, 0.0, -1.0])
    # TCP 60 mm below the window: window at z = 0 → the body touches the table
    assert obst.collides(np.array([200.0, 0, -60.0]), np.array([210.0, 0, -60.0]), down)
    # TCP 10 mm above the part point, window at 70 mm: clear
    assert not obst.collides(np.array([0.0, 0, 15.0]), np.array([5.0, 0, 15.0]), down)
    # window 3 mm above the part point: the body passes within radius + clearance of it, above the table
    assert obst.collides(np.array([-20.0, 0, -52.0]), np.array([20.0, 0, -52.0]), down)
    far = _Obstacles(np.array([[100.0, 0.0, 5.0]]), sc, cmm, Table())
    assert not far.collides(np.array([-20.0, 0, -52.0]), np.array([20.0, 0, -52.0]), down)


def test_passes_stay_inside_the_strokes_and_time_adds_up(plans):
    plan = plans("latching_lever", 4)
    origin, strokes = np.array(plan.table.origin), np.array(plan.cmm.strokes)
    sweep_time = 0.0
    for p in plan.passes:
        for s0, s1 in p.sweeps:
            for q in (s0, s1):
                assert np.all(q + origin >= 0) and np.all(q + origin <= strokes)
            sweep_time += np.linalg.norm(s1 - s0) / plan.scanner.sweep_speed
            assert np.dot(s1 - s0, p.sweep) > 0 and abs(np.dot(p.sweep, p.direction)) < 1e-9
    assert plan.time_s > sweep_time > 0
    one = plans("latching_lever", 1)
    assert plan.time_s > one.time_s


def test_plan_is_deterministic_and_cancellable(part_nominal):
    nom = part_nominal("thin_box")
    a = plan_scan(nom, 2, samples=2000, seed=5)
    b = plan_scan(nom, 2, samples=2000, seed=5)
    assert a.coverage == b.coverage and a.time_s == b.time_s and len(a.passes) == len(b.passes)
    assert all(np.array_equal(p.start, q.start) for p, q in zip(a.passes, b.passes))
    stages = []

    def stop_at_passes(fraction, stage):
        stages.append((fraction, stage))
        if "passes" in stage:
            raise Cancelled("stopped by the user")

    with pytest.raises(Cancelled):
        plan_scan(nom, 2, samples=2000, progress=stop_at_passes)
    fractions = [f for f, _s in stages]
    assert fractions == sorted(fractions) and any("visibility" in s for _f, s in stages)
