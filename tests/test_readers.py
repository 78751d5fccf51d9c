"""CAD readers by suffix (``nominal/readers.py``), ``.npz`` nominals (``nominal/npz.py``), the one plan loader
(``plan/load.py``) and the one scan-units check (``cloud/units.py``) — all without FreeCAD (core tests), plus
one FreeCAD test that the committed ``.npz`` fixtures are what FreeCAD gives today."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

from freecad_voxinspect.cloud import units
from freecad_voxinspect.common import cadguard
from freecad_voxinspect.common.errors import InputError, InspectionError
from freecad_voxinspect.nominal import readers
from freecad_voxinspect.nominal.npz import face_count, load_nominal, save_nominal
from freecad_voxinspect.pipeline.inspection import check_units, inspect, inspect_files
from freecad_voxinspect.plan import load_plan
from freecad_voxinspect.plan.load import PLAN_SOURCES, plan_kind
from freecad_voxinspect.plan.model import Characteristic, Plan

from conftest import NOMINALS, REPO

_spec = importlib.util.spec_from_file_location("vx_make_nominal_fixtures", REPO / "tools" / "make_nominal_fixtures.py")
fixtures_tool = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(fixtures_tool)


def one_line(exc) -> str:
    text = str(exc.value)
    assert "\n" not in text
    return text


# --------------------------------------------------------------------------------------------- npz nominals
def test_npz_round_trip_keeps_every_number(part_nominal, tmp_path):
    nominal = part_nominal("latching_lever")
    path = save_nominal(nominal, tmp_path / "lever.npz")
    back = load_nominal(path)
    assert fixtures_tool.same(back, nominal)
    assert face_count(path) == len(nominal.faces) == 11
    kinds = {f.kind for f in back.faces}
    assert kinds == {"plane", "cylinder"}
    cyl = next(f for f in back.faces if f.kind == "cylinder")
    assert isinstance(cyl.params["convex"], bool) and cyl.params["axis"].dtype == np.float64


def test_every_builtin_part_has_a_fixture():
    names = sorted(p.stem for p in NOMINALS.glob("*.npz"))
    assert names == sorted(["gauge_block", "latching_lever", "din_rail_clip", "flange", "thin_box", "draft_box",
                            "bowed_plate", "pin_matrix", "thin_shell"])
    assert sum(p.stat().st_size for p in NOMINALS.glob("*.npz")) < 3_000_000


@pytest.mark.freecad
def test_committed_fixtures_are_what_freecad_gives_now():
    from freecad_voxinspect.workbench.app import import_freecad
    from freecad_voxinspect.workbench.app.parts import PARTS, build_part
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape

    from conftest import FIXTURE_FREECAD

    version = tuple(import_freecad().Version()[:2])
    if version != FIXTURE_FREECAD:
        pytest.skip(f"the fixtures are FreeCAD {'.'.join(FIXTURE_FREECAD)}'s; this is {'.'.join(version)} "
                    "(its parts' nominals are converted from the solids instead)")

    for name in PARTS:
        fresh = nominal_from_shape(build_part(name)[0], name=name, deflection=fixtures_tool.DEFLECTION)
        assert fixtures_tool.same(load_nominal(NOMINALS / f"{name}.npz"), fresh), \
            f"{name}.npz is stale: run python tools/make_nominal_fixtures.py"


def test_bad_npz_files_are_one_line_errors(tmp_path):
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip at all")
    with pytest.raises(InputError) as e:
        load_nominal(junk)
    assert "junk.npz" in one_line(e)
    other = tmp_path / "other.npz"
    np.savez(other, a=np.zeros(3))
    with pytest.raises(InputError, match="not a voxinspect nominal") as e:
        readers.load_nominal(other)
    assert "other.npz" in one_line(e)
    with pytest.raises(InputError, match="file not found"):
        readers.load_nominal(tmp_path / "missing.npz")


# ------------------------------------------------------------------------------------------- the registry
def test_without_the_shell_a_cad_file_is_a_one_line_error_saying_what_to_install(tmp_path):
    step = tmp_path / "part.step"
    step.write_text("ISO-10303-21;\nEND-ISO-10303-21;\n")
    # a core test: the shell's readers are not registered (or, with FreeCAD blocked, they find no FreeCAD)
    with pytest.raises(InputError) as e:
        readers.load_nominal(step)
    text = one_line(e)
    assert str(step) in text and "FreeCAD" in text and "apt-get install freecad" in text and ".npz" in text
    with pytest.raises(InputError, match="builtin parts needs FreeCAD|FreeCAD is not importable"):
        readers.load_nominal("builtin:gauge_block")
    with pytest.raises(InputError, match="needs FreeCAD|FreeCAD is not importable") as e:
        cadguard.check_in_child(step, "freecad")
    assert str(step) in one_line(e)
    odd = tmp_path / "part.xyz3"
    odd.write_text("x")
    with pytest.raises(InputError, match=r"unsupported CAD file format '\.xyz3'"):
        readers.load_nominal(odd)


def _fake_reader(path, object_name=None, deflection=0.02):
    return "fake"


def test_registration_and_providers(tmp_path):
    f = tmp_path / "x.vxfake"
    f.write_text("x")
    readers.register("nominal", (".VXFAKE",), _fake_reader, provider=__name__)
    try:
        assert readers.load_nominal(f) == "fake"
        assert __name__ in readers.providers()
        readers.load_providers(readers.providers())  # importable again (as a worker does)
    finally:
        readers._REGISTRY["nominal"].pop(".vxfake")
    assert __name__ not in readers.providers()
    with pytest.raises(ValueError):
        readers.register("mesh", ".x", _fake_reader)


# --------------------------------------------------------------------------------------- the plan loader
def test_plan_kind_knows_every_source_and_refuses_the_rest(tmp_path):
    for kind, suffixes in PLAN_SOURCES.items():
        for s in suffixes:
            assert plan_kind(f"p{s}") == kind
            assert plan_kind(f"p{s.upper()}") == kind
    assert set(PLAN_SOURCES["protocol"]) == {".csv", ".txt", ".xlsx", ".xlsm"}
    with pytest.raises(InputError, match="QIF plans are written"):
        plan_kind(tmp_path / "p.qif")
    with pytest.raises(InputError, match="unsupported plan file '.docx'"):
        plan_kind(tmp_path / "p.docx")


def _plan_json(tmp_path, faces, name="plan.json") -> Path:
    plan = Plan(source="json", units="mm", datums=(),
                characteristics=(Characteristic(id="T", characteristic="distance", features=tuple(faces), nominal=10.0,
                                                lower=-0.1, upper=0.1),))
    path = tmp_path / name
    plan.write(path)
    return path


def test_load_plan_checks_faces_against_an_npz_nominal(tmp_path, part_nominal):
    npz = save_nominal(part_nominal("gauge_block"), tmp_path / "block.npz")
    ok = _plan_json(tmp_path, ["Face1", "Face2"])
    assert tuple(load_plan(npz, ok).characteristics[0].features) == ("Face1", "Face2")
    bad = _plan_json(tmp_path, ["Face1", "Face9"], "bad.json")
    with pytest.raises(InputError, match="unknown face Face9"):
        load_plan(npz, bad)
    lenient = load_plan(npz, bad, faces=None)  # inspect_files' way: unknown faces are reported per characteristic
    assert tuple(lenient.characteristics[0].features) == ("Face1", "Face9")
    assert load_plan(None, ok, faces=6).characteristics[0].id == "T"  # a face count the caller knows
    with pytest.raises(InputError, match="unknown face Face9"):
        load_plan(None, bad, faces=[f"Face{i}" for i in range(1, 7)])
    with pytest.raises(InputError, match="no plan given and a '.npz' file holds none"):
        load_plan(npz)
    with pytest.raises(InputError, match="no such plan file"):
        load_plan(npz, tmp_path / "missing.csv")
    fc = tmp_path / "doc.FCStd"
    fc.write_bytes(b"PK")
    with pytest.raises(InputError, match="needs FreeCAD|FreeCAD is not importable"):
        load_plan(fc)


def test_inspect_files_reads_an_npz_nominal_like_the_nominal_itself(tmp_path, part_nominal, part_scan):
    from freecad_voxinspect.cloud.io import write_cloud

    nominal = part_nominal("gauge_block")
    npz = save_nominal(nominal, tmp_path / "gauge_block.npz")
    scan = part_scan("gauge_block", spacing=0.25)
    ply = tmp_path / "scan.ply"
    write_cloud(ply, scan.points)
    chars = (Characteristic(id="FLAT", characteristic="flatness", features=("Face1",), nominal=0.0, lower=None,
                            upper=0.02),)
    plan_path = tmp_path / "plan.json"
    Plan(source="json", units="mm", characteristics=chars, datums=()).write(plan_path)
    from_file = inspect_files(npz, ply, plan_path, seed=0)
    direct = inspect(nominal, scan.points, Plan.read(plan_path), seed=0, scan_name=str(ply), part_name="gauge_block")
    a, b = from_file["characteristics"][0], direct["characteristics"][0]
    assert a["verdict"] == b["verdict"] and a["verdict"] in ("accept", "reject", "undecided")
    assert a["value"] == pytest.approx(b["value"], rel=1e-9, abs=1e-12)
    assert json.dumps(from_file["faces"], sort_keys=True) == json.dumps(direct["faces"], sort_keys=True)


# ------------------------------------------------------------------------------------------------- units
def _cloud(rng, size=(40.0, 16.0, 2.0), n=5000):
    return rng.uniform(0, 1, size=(n, 3)) * np.array(size)


def test_one_units_check_knows_mm_metres_and_inches():
    rng = np.random.default_rng(3)
    pts = _cloud(rng)
    ext = (40.0, 16.0, 2.0)
    diag = float(np.linalg.norm(ext))
    for part in (ext, diag):
        assert units.check_units(pts, part).units == "mm"
        m = units.check_units(pts / 1000.0, part)
        assert (m.units, m.factor) == ("m", 1000.0) and "not mm" in m.message
        i = units.check_units(pts / 25.4, part)
        assert (i.units, i.factor) == ("in", 25.4) and "inches" in i.message
        other = units.check_units(pts / 10.0, part)
        assert other.units is None and other.factor == 1.0 and "does not match" in other.message
    assert units.check_units(pts / 1000.0).units == "m"
    assert units.check_units(pts).units == "mm"
    assert units.check_units(pts[:2], ext).units is None


def test_inspection_units_use_the_same_check(part_nominal):
    rng = np.random.default_rng(4)
    nominal = part_nominal("latching_lever")
    size = nominal.bbox[1] - nominal.bbox[0]
    pts = rng.uniform(0, 1, size=(5000, 3)) * size
    same, note = check_units(pts, nominal)
    assert same is pts and note == ""
    mm, note = check_units(pts / 1000.0, nominal)
    assert np.allclose(mm, pts) and "read as metres" in note
    with pytest.raises(InspectionError, match="it looks like metres"):
        check_units(pts / 1000.0, nominal, "mm")
    with pytest.raises(InspectionError, match="it looks like inches — use --scan-units in"):
        check_units(pts / 25.4, nominal)
    mm, note = check_units(pts / 25.4, nominal, "in")
    assert np.allclose(mm, pts) and "inches" in note
    with pytest.raises(InspectionError, match="does not match the CAD's"):
        check_units(pts / 10.0, nominal)
