"""``--align datums|bestfit`` (#11): the frame datum-referenced characteristics are evaluated in.

A datum face of the lever (B, its 16 × 2 mm end face) is moulded 60 µm proud. Evaluated in its own datum
reference frame (datums), the pin's position follows B and is off by 2 × 60 µm; evaluated in the best-fit
alignment of the whole scan (bestfit), the end face is a small share of the scan: the pose leans towards it by
part of the shift only, and so does the pin. Characteristics without datums do not depend on the mode; the results say which mode was used.
"""

import json

import numpy as np
import pytest

from freecad_voxinspect.cli import main
from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.common.vocabulary import ALIGN_MODES
from freecad_voxinspect.pipeline.inspection import inspect, on_nominal_surface
from freecad_voxinspect.measure.result import FacePoints
from freecad_voxinspect.plan.model import Characteristic, Datum, Plan

SHIFT = 0.06  # mm, datum face B proud of the CAD


def lever_plan() -> Plan:
    chars = [Characteristic(id="POS", characteristic="position", features=("Face8",), nominal=0.0, lower=None,
                            upper=0.05, datums=("A", "B", "C")),
             Characteristic(id="FL", characteristic="flatness", features=("Face3",), nominal=0.0, lower=None,
                            upper=0.02),
             Characteristic(id="PIN", characteristic="diameter", features=("Face7",), nominal=2.0, lower=-0.02,
                            upper=0.02)]
    return Plan("csv", "mm", chars, [Datum("A", ("Face3",)), Datum("B", ("Face1",)), Datum("C", ("Face2",))])


@pytest.fixture(scope="module")
def shifted(part_nominal, part_scan):
    """(nominal, perfect scan points, scan points with datum face B 60 µm proud)."""
    scan = part_scan("latching_lever", spacing=0.05, seed=22)
    on_b = scan.face == 0  # Face1 (0-based), datum B, outward normal -x
    assert on_b.sum() > 300
    pts = scan.points.copy()
    pts[on_b] += SHIFT * (scan.transform[:3, :3] @ np.array([-1.0, 0.0, 0.0]))
    return part_nominal("latching_lever"), scan.points, pts


@pytest.fixture(scope="module")
def results(shifted):
    nominal, _, pts = shifted
    return {mode: inspect(nominal, pts, lever_plan(), seed=0, align=mode) for mode in ALIGN_MODES}


def by_id(result):
    return {c["id"]: c for c in result["characteristics"]}


def test_datums_mode_follows_the_proud_datum_face(results):
    res = by_id(results["datums"])
    assert results["datums"]["alignment"]["method"] == "datums"
    assert results["datums"]["alignment"]["pose"] == "bestfit"
    assert res["POS"]["methods"]["alignment"] == "datums"
    assert 2 * SHIFT - 0.015 <= res["POS"]["value"] <= 2 * SHIFT + 0.015
    assert res["POS"]["verdict"] == "reject"


def test_bestfit_mode_moves_the_pin_only_by_the_lean_of_the_best_fit(results):
    res = by_id(results["bestfit"])
    assert results["bestfit"]["alignment"]["method"] == "bestfit"
    assert res["POS"]["methods"]["alignment"] == "bestfit"
    # the best fit itself leans towards the proud face (x is held only by the two end faces and the pins): the
    # pin moves by that lean, not by the full shift of B
    datums = by_id(results["datums"])["POS"]["value"]
    assert res["POS"]["value"] <= 0.6 * datums
    assert res["POS"]["verdict"] in ("accept", "undecided")


def test_characteristics_without_datums_do_not_depend_on_the_mode(results):
    d, b = by_id(results["datums"]), by_id(results["bestfit"])
    for cid in ("FL", "PIN"):
        assert d[cid]["value"] == b[cid]["value"] and d[cid]["verdict"] == b[cid]["verdict"] == "accept"
        assert "alignment" not in d[cid]["methods"]


def test_on_a_perfect_scan_both_modes_agree(shifted):
    nominal, perfect, _ = shifted
    d = by_id(inspect(nominal, perfect, lever_plan(), seed=0, align="datums"))
    b = by_id(inspect(nominal, perfect, lever_plan(), seed=0, align="bestfit"))
    assert d["POS"]["verdict"] == b["POS"]["verdict"] == "accept"
    assert abs(d["POS"]["value"] - b["POS"]["value"]) <= 0.01


def test_datum_points_on_the_nominal_surface():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(200, 3))
    plane = on_nominal_surface(FacePoints("A", "plane", {"normal": np.array([0, 0, 2.0]),
                                                          "point": np.array([0, 0, 1.0])}, pts))
    assert np.allclose(plane.points[:, 2], 1.0) and np.allclose(plane.points[:, :2], pts[:, :2])
    cyl = on_nominal_surface(FacePoints("B", "cylinder", {"axis": np.array([0, 0, 1.0]), "center": np.zeros(3),
                                                           "radius": 3.0}, pts))
    assert np.allclose(np.linalg.norm(cyl.points[:, :2], axis=1), 3.0) and np.allclose(cyl.points[:, 2], pts[:, 2])


def test_an_unknown_mode_is_refused(shifted):
    nominal, perfect, _ = shifted
    with pytest.raises(InputError, match="unknown alignment 'icp'"):
        inspect(nominal, perfect[:1000], lever_plan(), align="icp")


def test_cli_align_flag(tmp_path, shifted, capsys):
    from freecad_voxinspect.cloud.io import write_cloud

    _, _, pts = shifted
    cad, scan, plan, out = (tmp_path / n for n in ("lever.npz", "scan.ply", "plan.json", "r.json"))
    from freecad_voxinspect.nominal.npz import save_nominal

    save_nominal(shifted[0], cad)
    write_cloud(scan, pts)
    lever_plan().write(plan)
    assert main(["inspect", "--cad", str(cad), "--scan", str(scan), "--plan", str(plan), "--out", str(out),
                 "--align", "bestfit", "--quiet"]) == 0
    res = json.loads(out.read_text())
    assert res["alignment"]["method"] == "bestfit"
    assert by_id(res)["POS"]["verdict"] == "accept"
    assert main(["inspect", "--cad", str(cad), "--scan", str(scan), "--plan", str(plan), "--out", str(out),
                 "--align", "sideways", "--quiet"]) == 2
    assert "--align" in capsys.readouterr().err
