"""Ⓜ/Ⓛ (ISO 2692 / ASME Y14.5-2018): bonus tolerance from the actual mating size of a hole and a pin, at MMC and
LMC, a bonus that turns a reject into an accept (synthetic points through measure_characteristic + decide, and end to
end through inspect() on a virtual scan of a moulded lever whose hole is oversize and off position), no bonus without
a size tolerance, for a feature beyond MMC or a partial arc, datum shift of a datum bore at MMB — σ = 4 µm."""

import doctest

import numpy as np
import pytest

from freecad_voxinspect.measure.decide import decide
from freecad_voxinspect.measure import FacePoints, measure_characteristic
from freecad_voxinspect.measure import bonus as bonus_module
from freecad_voxinspect.measure.bonus import condition_of, material_condition, zone_limit
from freecad_voxinspect.plan.model import Characteristic, Datum, Plan

SIGMA = 0.004


def plane(name, rng, center, e1, e2, l1, l2, n):
    center, e1, e2 = (np.asarray(x, float) for x in (center, e1, e2))
    normal = np.cross(e1, e2)
    a, b = rng.uniform(-l1 / 2, l1 / 2, n), rng.uniform(-l2 / 2, l2 / 2, n)
    pts = center + np.outer(a, e1) + np.outer(b, e2) + rng.normal(0, SIGMA, (n, 3))
    return FacePoints(name, "plane", {"normal": normal, "point": center, "offset": float(normal @ center)}, pts)


def cylinder(name, rng, nominal_center, actual_center, d_nominal, d_actual, n=5000, length=5.0, convex=False,
             arc_deg=360.0):
    th = rng.uniform(0, np.radians(arc_deg), n)
    z = rng.uniform(-length / 2, length / 2, n)
    r = d_actual / 2
    pts = np.asarray(actual_center, float) + np.column_stack([r * np.cos(th), r * np.sin(th), z])
    pts += rng.normal(0, SIGMA, (n, 3))
    return FacePoints(name, "cylinder", {"axis": np.array([0, 0, 1.0]), "center": np.asarray(nominal_center, float),
                                         "radius": d_nominal / 2, "convex": convex}, pts)


def block(rng, n=3000):
    return {"A": plane("Face1", rng, [15, 10, 0], [1, 0, 0], [0, -1, 0], 30, 20, n),
            "B": plane("Face2", rng, [0, 10, 2.5], [0, 0, 1], [0, 1, 0], 5, 20, n),
            "C": plane("Face3", rng, [15, 0, 2.5], [1, 0, 0], [0, 0, 1], 30, 5, n)}


def material(cond="M", tol=0.04, size=(3.0, 3.05), datums=None):
    return {"condition": cond, "tolerance": tol, "size": size, "datums": datums or {}}


def test_doctests():
    assert doctest.testmod(bonus_module).failed == 0


def test_modifier_spellings():
    assert condition_of(["M"]) == "M" and condition_of(("mmc",)) == "M" and condition_of(["Ⓜ"]) == "M"
    assert condition_of(["L"]) == "L" and condition_of(["LMC", "free_state"]) == "L"
    assert condition_of(["diameter_zone"]) is None and condition_of(()) is None


@pytest.mark.parametrize("seed", [1, 2])
def test_hole_bonus_turns_a_reject_into_an_accept(seed):
    # Ø3.04 hole (limits 3.00–3.05, MMC 3.00) 30 µm off its true position: position Ø0.060 against Ø0.04 Ⓜ
    rng = np.random.default_rng(seed)
    dat = block(rng)
    h = cylinder("Face9", rng, [10, 6, 2.5], [10.030, 6.0, 2.5], 3.0, 3.04)
    rfs = measure_characteristic("position", [h], dat, None)
    assert abs(rfs.value - 0.060) < 0.003
    assert decide(rfs.value, rfs.uncertainty, None, 0.04) == "reject"
    m = measure_characteristic("position", [h], dat, None, material=material())
    assert m.value == rfs.value
    assert abs(m.methods["mating_size"] - 3.04) < 0.003 and m.methods["mating_method"] == "max_inscribed"
    assert abs(m.methods["bonus"] - 0.04) < 0.003
    assert m.methods["zone_applied"] == pytest.approx(0.04 + m.methods["bonus"])
    assert m.uncertainty > rfs.uncertainty  # the mating size's uncertainty enters the decision
    assert decide(m.value, m.uncertainty, None, zone_limit(m, 0.04)) == "accept"
    # a tighter tolerance with the same bonus still rejects: the bonus is not a blanket pass
    tight = measure_characteristic("position", [h], dat, None, material=material(tol=0.0))
    assert decide(tight.value, tight.uncertainty, None, zone_limit(tight, 0.0)) == "reject"


def test_pin_bonus_at_mmc_and_hole_bonus_at_lmc():
    rng = np.random.default_rng(3)
    dat = block(rng)
    pin = cylinder("Face7", rng, [10, 6, 2.5], [10.01, 6.0, 2.5], 2.0, 1.97, convex=True)
    m = measure_characteristic("position", [pin], dat, None, material=material("M", 0.02, (1.95, 2.00)))
    assert m.methods["mating_method"] == "min_circumscribed" and m.methods["mmc_size"] == 2.0
    assert abs(m.methods["bonus"] - 0.03) < 0.003  # MMC 2.00 − actual mating 1.97
    hole = cylinder("Face9", rng, [10, 6, 2.5], [10.01, 6.0, 2.5], 3.0, 3.01)
    m = measure_characteristic("position", [hole], dat, None, material=material("L", 0.02, (3.0, 3.05)))
    assert m.methods["mating_method"] == "min_circumscribed" and m.methods["lmc_size"] == 3.05
    assert abs(m.methods["bonus"] - 0.04) < 0.003  # LMC 3.05 − actual minimum material size 3.01


def test_no_bonus_beyond_mmc_or_without_a_size_tolerance():
    rng = np.random.default_rng(4)
    dat = block(rng)
    small = cylinder("Face9", rng, [10, 6, 2.5], [10.0, 6.0, 2.5], 3.0, 2.99)  # below MMC: no bonus, not |−0.01|
    m = measure_characteristic("position", [small], dat, None, material=material())
    assert m.methods["bonus"] == 0.0 and m.methods["zone_applied"] == 0.04
    big = cylinder("Face9", rng, [10, 6, 2.5], [10.0, 6.0, 2.5], 3.0, 3.09)  # beyond LMC: at most the size tolerance
    m = measure_characteristic("position", [big], dat, None, material=material())
    assert m.methods["bonus"] == pytest.approx(0.05)
    h = cylinder("Face9", rng, [10, 6, 2.5], [10.0, 6.0, 2.5], 3.0, 3.04)
    m = measure_characteristic("position", [h], dat, None, material=material(size=None))
    assert m.methods["bonus"] is None and m.methods["zone_applied"] == 0.04 and "no size tolerance" in \
        m.methods["bonus_note"]
    arc = cylinder("Face9", rng, [10, 6, 2.5], [10.0, 6.0, 2.5], 3.0, 3.04, arc_deg=180)
    m = measure_characteristic("position", [arc], dat, None, material=material())
    assert m.value is not None and m.methods["bonus"] is None and "undefined" in m.methods["bonus_note"]
    top = plane("Face6", rng, [15, 10, 5], [1, 0, 0], [0, 1, 0], 30, 20, 2000)
    m = measure_characteristic("position", [top], dat, None, material=material())
    assert m.methods["bonus"] is None and m.methods["zone_applied"] == 0.04 and "not a feature of size" in \
        m.methods["bonus_note"]
    m = measure_characteristic("flatness", [top], {}, None, material=material())
    assert "do not apply" in m.methods["bonus_note"] and m.methods["bonus"] is None
    # a measurement without a value stays without one (no bonus keys invented)
    m = measure_characteristic("position", [h], {}, None, material=material())
    assert m.value is None and "bonus" not in m.methods


def test_datum_shift_of_a_datum_bore_at_mmb():
    rng = np.random.default_rng(5)
    a = plane("Face1", rng, [15, 10, 0], [1, 0, 0], [0, -1, 0], 30, 20, 3000)
    bore = cylinder("Face5", rng, [5, 10, 2.5], [5, 10, 2.5], 5.0, 5.02)
    h = cylinder("Face9", rng, [20, 10, 2.5], [20.0, 10, 2.5], 3.0, 3.0)
    spec = material("M", 0.05, (3.0, 3.05), datums={"B": {"condition": "M", "size": (5.0, 5.05)}})
    m = measure_characteristic("position", [h], {"A": a, "B": bore}, None, material=spec)
    assert abs(m.methods["datum_shift"]["B"] - 0.02) < 0.003
    assert m.methods["datum_shift_applied"] is False
    assert abs(m.methods["bonus"]) < 0.003


def test_material_condition_read_from_the_plan():
    chars = [Characteristic("D", "diameter", ("Face9",), 3.0, 0.0, 0.05),
             Characteristic("DB", "radius", ("Face5",), 2.5, 0.0, 0.025),
             Characteristic("P", "position", ("Face9",), 0.0, None, 0.04, datums=("A", "B(M)"), modifiers=("M",)),
             Characteristic("R", "position", ("Face9",), 0.0, None, 0.04, datums=("A",))]
    plan = Plan("json", "mm", chars, [Datum("A", ("Face1",)), Datum("B", ("Face5",))])
    mc = material_condition(plan.characteristic("P"), plan)
    assert mc["condition"] == "M" and mc["tolerance"] == 0.04 and mc["size"] == (3.0, 3.05)
    assert mc["datums"] == {"B": {"condition": "M", "size": (5.0, 5.05)}}
    assert material_condition(plan.characteristic("R"), plan) is None


@pytest.mark.freecad
def test_end_to_end_bonus_accepts_an_oversize_hole_off_position(part_nominal):
    """A lever moulded with its Ø3 hole Ø3.04 and 30 µm off in x, in a random pose: position Ø0.04 to A|B|C
    rejects it RFS, accepts it at Ⓜ (Ø3.00–3.05 hole: bonus 0.04) — through inspect() on the virtual scan."""
    from freecad_voxinspect.workbench.app import import_freecad
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape
    from freecad_voxinspect.pipeline.inspection import inspect
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    FreeCAD = import_freecad()
    import Part

    shape = Part.makeBox(40.0, 16.0, 2.0)
    for x in (8.0, 16.0):
        shape = shape.fuse(Part.makeCylinder(1.0, 3.0, FreeCAD.Vector(x, 8.0, 2.0)))
    shape = shape.cut(Part.makeCylinder(3.04 / 2, 4.0, FreeCAD.Vector(32.03, 8.0, -1.0))).removeSplitter()
    lever = part_nominal("latching_lever")
    scan = virtual_scan(nominal_from_shape(shape, "made"), spacing=0.05, sigma=0.004, outlier_fraction=0.0015,
                        seed=31)
    hole = [f.name for f in lever.faces if f.kind == "cylinder" and abs(f.params["radius"] - 1.5) < 1e-6]
    assert len(hole) == 1
    common = {"characteristic": "position", "features": [hole[0]], "nominal": 0.0, "lower": None, "upper": 0.04,
              "datums": ["A", "B", "C"]}
    plan = Plan("csv", "mm", [Characteristic(id="HOLE", characteristic="diameter", features=tuple(hole), nominal=3.0,
                                             lower=0.0, upper=0.05),
                              Characteristic(**common, id="POS_RFS"),
                              Characteristic(**common, id="POS_MMC", modifiers=("M",))],
                [Datum("A", ("Face3",)), Datum("B", ("Face1",)), Datum("C", ("Face2",))])
    res = {c["id"]: c for c in inspect(lever, scan.points, plan, seed=0)["characteristics"]}
    assert abs(res["HOLE"]["value"] - 3.04) < 0.003 and res["HOLE"]["verdict"] == "accept"
    assert abs(res["POS_RFS"]["value"] - 0.06) < 0.005, res["POS_RFS"]
    assert res["POS_RFS"]["verdict"] == "reject"
    mm = res["POS_MMC"]
    assert mm["value"] == res["POS_RFS"]["value"]
    assert abs(mm["methods"]["bonus"] - 0.04) < 0.004
    assert mm["methods"]["zone_applied"] == pytest.approx(0.04 + mm["methods"]["bonus"])
    assert mm["verdict"] == "accept", mm


def test_features_evaluated_together_share_the_smallest_bonus():
    rng = np.random.default_rng(6)
    dat = block(rng)
    big = cylinder("Face9", rng, [10, 6, 2.5], [10.0, 6.0, 2.5], 3.0, 3.04)
    small = cylinder("Face10", rng, [20, 6, 2.5], [20.0, 6.0, 2.5], 3.0, 3.01)
    m = measure_characteristic("position", [big, small], dat, None, material=material())
    assert abs(m.methods["bonus"] - 0.01) < 0.003 and set(m.methods["bonus_features"]) == {"Face9", "Face10"}
    half = cylinder("Face11", rng, [20, 6, 2.5], [20.0, 6.0, 2.5], 3.0, 3.04, arc_deg=180)
    m = measure_characteristic("position", [big, half], dat, None, material=material())
    assert m.methods["bonus"] is None and m.methods["zone_applied"] == 0.04


def test_every_new_result_is_json_ready():
    import json

    from test_measure_cone_sphere import ball, cone, disc, shaft
    from test_measure_profile_line import plate
    from test_measure_symmetry import block_datum, tab

    rng = np.random.default_rng(7)
    dat = block(rng, 1000)
    h = cylinder("Face9", rng, [10, 6, 2.5], [10.03, 6.0, 2.5], 3.0, 3.04, n=2000)
    spec = material(datums={"B": {"condition": "M", "size": (5.0, 5.05)}})
    cases = [("symmetry", tab(rng, n=1000), {"A": block_datum(rng, 1000)}, None),
             ("line_profile", [plate(rng, n=2000)], {}, None), ("diameter", [ball(rng, 10.0, n=2000)], {}, 10.0),
             ("angle", [cone(rng, 30.0, n=2000)], {}, 60.0), ("total_runout", [disc(rng, n=2000)], {"A": shaft(rng)}, None),
             ("circular_runout", [cone(rng, 30.0, n=2000)], {"A": shaft(rng)}, None),
             ("position", [h], dat, None), ("symmetry", [h], dat, None),
             ("position", [ball(rng, 6.0, n=2000)], dat, None), ("surface_profile", [cone(rng, 30.0, n=2000)], {}, None)]
    for kind, feats, dats, nominal in cases:
        for ctx in (None, spec):
            m = measure_characteristic(kind, feats, dats, nominal, material=ctx)
            text = json.dumps({"value": m.value, "u": m.uncertainty, "methods": m.methods}, allow_nan=False)
            assert json.loads(text)["value"] == m.value
            assert (m.value is None) == bool(m.reason), (kind, m.reason)
