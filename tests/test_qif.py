"""Plan → QIF 3.0: schema-valid against the package's QIF XSDs (validated at run time with lxml), every
characteristic an item naming its faces, deterministic output, and the validator really rejects."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from freecad_voxinspect.nominal.faces import Nominal, NominalFace
from freecad_voxinspect.plan.model import CHARACTERISTICS, Characteristic, Datum, Plan
from freecad_voxinspect.plan.qif import (
    QIF_NS,
    default_xsd_dir,
    plan_document,
    qif_schema,
    read_qif_characteristics,
    validate_qif,
    write_qif,
)

from conftest import NIST, shared_path

XSD = Path(__file__).resolve().parents[1] / "freecad_voxinspect" / "resources" / "qif"  # the package's copy


def every_kind_plan() -> Plan:
    chars = []
    for k, name in enumerate(CHARACTERISTICS, start=1):
        geometric = name not in ("distance", "diameter", "radius", "angle")
        feats = ("Face1", "Face2") if name in ("distance", "angle") else (f"Face{1 + k % 4}",)
        datums = ()
        if name in ("parallelism", "perpendicularity", "angularity", "position", "symmetry", "concentricity",
                    "circular_runout", "total_runout", "surface_profile", "line_profile"):
            datums = ("A", "B(M)", "C-D") if name == "position" else ("A",)
        mods = ("M", "diameter_zone") if name == "position" else ()
        chars.append(Characteristic(f"C{k}", name, feats, 0.0 if geometric else 10.0 + k,
                                    None if geometric else -0.1, 0.05 * k, datums=datums, modifiers=mods))
    chars.append(Characteristic("B1", "distance", ("Face1", "Face3"), 30.0, None, None, basic=True))
    chars.append(Characteristic("M1", "radius", ("Face4",), 0.2, None, 0.0, modifiers=("max",)))
    return Plan("csv", "mm", tuple(chars), (Datum("A", ("Face1",)), Datum("B", ("Face2",))))


def box_nominal() -> Nominal:
    faces = [NominalFace("Face1", "plane", {"normal": np.array([0, 0, -1.0]), "point": np.zeros(3), "offset": 0.0},
                         100.0, np.zeros((2, 3))),
             NominalFace("Face2", "plane", {"normal": np.array([1.0, 0, 0]), "point": np.array([10.0, 0, 0]),
                                            "offset": 10.0}, 100.0, np.zeros((2, 3))),
             NominalFace("Face3", "cylinder", {"axis": np.array([0, 0, 1.0]), "center": np.array([5.0, 5, 0]),
                                               "radius": 2.0, "convex": False}, 30.0, np.zeros((2, 3))),
             NominalFace("Face4", "torus", {}, 3.0, np.zeros((2, 3)))]
    return Nominal("box", tuple(faces))


def test_every_characteristic_kind_is_schema_valid(tmp_path):
    plan = every_kind_plan()
    path = write_qif(plan, tmp_path / "plan.qif")
    assert validate_qif(path, XSD) == []
    items = read_qif_characteristics(path)
    assert [name for name, _, _ in items] == [c.id for c in plan.characteristics]
    assert [feats for _, _, feats in items] == [list(c.features) for c in plan.characteristics]
    stems = {name: stem for name, stem, _ in items}
    assert stems["C1"] == "DistanceBetween" and stems["C7"] == "Circularity" and stems["C18"] == "SurfaceProfile"


def test_typed_features_from_the_nominal_are_valid():
    doc = plan_document(every_kind_plan(), box_nominal())
    assert validate_qif(doc, XSD) == []
    root = doc.getroot()
    q = f"{{{QIF_NS}}}"
    assert len(root.findall(f".//{q}PlaneFeatureNominal")) == 2
    cyl = root.find(f".//{q}CylinderFeatureDefinition")
    assert cyl.findtext(f"{q}InternalExternal") == "INTERNAL" and float(cyl.findtext(f"{q}Diameter")) == 4.0
    assert len(root.findall(f".//{q}OtherSurfaceFeatureNominal")) == 1


def test_tolerances_datums_and_modifiers_are_written():
    root = plan_document(every_kind_plan()).getroot()
    q = f"{{{QIF_NS}}}"
    dia = root.find(f".//{q}DiameterCharacteristicDefinition")
    assert float(dia.findtext(f"{q}Tolerance/{q}MaxValue")) == pytest.approx(0.1)
    assert float(dia.findtext(f"{q}Tolerance/{q}MinValue")) == pytest.approx(-0.1)
    pos = root.find(f".//{q}PositionCharacteristicDefinition")
    assert pos.findtext(f"{q}MaterialCondition") == "MAXIMUM"
    assert pos.find(f"{q}ZoneShape/{q}DiametricalZone") is not None
    frames = root.findall(f".//{q}DatumReferenceFrame")
    assert {f.findtext(f"{q}Name") for f in frames} == {"A", "A|B(M)|C-D"}
    compound = root.find(f".//{q}CompoundDatum")
    assert compound.get("n") == "2"
    labels = [d.findtext(f"{q}DatumLabel") for d in root.iter(f"{q}DatumDefinition")]
    assert labels == ["A", "B", "C", "D"]
    basic = [d for d in root.iter(f"{q}DistanceBetweenCharacteristicDefinition") if d.findtext(f"{q}Name") == "B1"]
    assert basic[0].findtext(f"{q}NonTolerance") == "MEASURED"
    assert int(root.get("idMax")) == max(int(e.get("id")) for e in root.iter() if e.get("id"))


def test_output_is_deterministic(tmp_path):
    a = write_qif(every_kind_plan(), tmp_path / "a.qif").read_bytes()
    b = write_qif(every_kind_plan(), tmp_path / "b.qif").read_bytes()
    assert a == b


def test_ap242_plan_exports_schema_valid():
    from freecad_voxinspect.plan.ap242 import read_ap242

    plan = read_ap242(NIST / "nist_ftc_11_asme1_ap242-e1.stp")
    doc = plan_document(plan, standard=("ASME", "Y14.5", "2009"))
    assert validate_qif(doc, XSD) == []
    assert [n for n, _, _ in read_qif_characteristics(doc)] == [c.id for c in plan.characteristics]


def test_the_validator_rejects_a_broken_document():
    doc = plan_document(every_kind_plan())
    root = doc.getroot()
    q = f"{{{QIF_NS}}}"
    chars = root.find(f"{q}Characteristics")
    chars.remove(chars.find(f"{q}FormalStandardId"))
    assert any("FormalStandardId" in e for e in validate_qif(doc, XSD))
    doc = plan_document(every_kind_plan())
    doc.getroot().find(f".//{q}FlatnessCharacteristicDefinition").append(etree.Element(f"{q}Bogus"))
    assert any("Bogus" in e for e in validate_qif(doc, XSD))


def test_schema_loads_offline_from_the_package_copy(monkeypatch):
    monkeypatch.delenv("VOXINSPECT_QIF_XSD", raising=False)
    assert default_xsd_dir() == XSD and (XSD / "QIFDocument.xsd").is_file()
    schema = qif_schema(XSD)
    assert schema is qif_schema(XSD) and qif_schema() is qif_schema(default_xsd_dir())
    with pytest.raises(Exception, match="QIFDocument.xsd"):
        qif_schema(XSD.parent)


def _closure() -> set:
    """The names of QIFDocument.xsd and every file it includes or imports, transitively."""
    todo, closure = ["QIFDocument.xsd"], set()
    while todo:
        name = todo.pop()
        if name in closure:
            continue
        closure.add(name)
        root = etree.parse(str(XSD / name)).getroot()
        for el in root.iter("{http://www.w3.org/2001/XMLSchema}include", "{http://www.w3.org/2001/XMLSchema}import"):
            todo.append(Path(el.get("schemaLocation")).name)
    return closure


def test_the_package_holds_exactly_the_schemas_import_closure():
    """Every file QIFDocument.xsd needs (the xmldsig import included), no other .xsd, the Boost licence beside."""
    closure = _closure()
    assert {p.name for p in XSD.glob("*.xsd")} == closure and len(closure) == 23
    assert (XSD / "LICENSE.md").read_text().startswith("**[Boost Software License - Version 1.0]")
    assert (XSD / "SOURCE.md").is_file()


def test_the_package_schemas_are_the_shared_copy():
    shared = shared_path("qif-community/xsd")
    for name in sorted(_closure()):
        assert (XSD / name).read_bytes() == (shared / name).read_bytes(), name


def test_an_installed_package_finds_its_schemas(tmp_path):
    """The XSDs are package data: a wheel built from the sources carries them, and the package unpacked from it
    (outside the repository, nothing beside it) validates with its own copy."""
    import shutil
    import subprocess
    import sys
    import zipfile

    repo = Path(__file__).resolve().parents[1]
    src = tmp_path / "src"
    shutil.copytree(repo / "freecad_voxinspect", src / "freecad_voxinspect",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    shutil.copy(repo / "pyproject.toml", src)
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "--no-index",
                    "--disable-pip-version-check", "-w", str(tmp_path / "dist"), str(src)], check=True, timeout=300)
    (wheel,) = (tmp_path / "dist").glob("*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.rsplit("/", 1)[1] for n in names if n.startswith("freecad_voxinspect/resources/qif/")} == (
        _closure() | {"LICENSE.md", "SOURCE.md"})
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = ("import freecad_voxinspect\nfrom freecad_voxinspect.plan.qif import default_xsd_dir, plan_document, "
            "validate_qif\nfrom freecad_voxinspect.plan.model import Characteristic, Plan\n"
            "plan = Plan('csv', 'mm', (Characteristic('F1', 'flatness', ('Face1',), 0.0, None, 0.05),), ())\n"
            "print(freecad_voxinspect.__file__)\nprint(default_xsd_dir())\nprint(validate_qif(plan_document(plan)))\n")
    env = {k: v for k, v in os.environ.items() if k != "VOXINSPECT_QIF_XSD"}
    env["PYTHONPATH"] = str(site)
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env, capture_output=True, text=True,
                         timeout=300)
    assert out.returncode == 0, out.stderr
    module, xsd, errors = out.stdout.splitlines()
    assert Path(module).is_relative_to(site) and Path(xsd) == site / "freecad_voxinspect" / "resources" / "qif"
    assert errors == "[]"
