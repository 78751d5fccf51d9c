"""AP242 semantic PMI → plan, on the NIST files in tests/data/nist-pmi and, when ../shared is beside the
repository, on the rest of the NIST set in ../shared/data/nist-pmi (those cases skip, saying so, without it).

Per AP242 file: each geometric-tolerance type is read as often as its entity occurs in the STEP text
(grepped independently, complex instances included); every ± / limits-and-fits dimension has its values;
every item names existing faces; OCCT's own XCAF reading agrees on faces where it has them. Spot checks
against NIST's definitions spreadsheet / drawings and the independent QIF translations; units; signs;
files without semantic PMI and bad files give clear errors; OCP's face order equals FreeCAD's.
"""

from __future__ import annotations

import collections
import re
from pathlib import Path

import pytest

from freecad_voxinspect.common.errors import InputError, VoxInspectError
from freecad_voxinspect.plan.ap242 import TOLERANCE_TYPES, read_ap242, read_ap242_detailed
from freecad_voxinspect.plan.model import validate_against_faces

from conftest import NIST, QIF_SAMPLES, shared_path

SHARED_NIST = "nist-pmi/NIST_CTC_STEP_PMI"  # under ../shared/data
SHARED_FTC_DEFS = "nist-pmi/NIST_MBE_PMI_FTC_Definitions_Dec_2016"
QIF_MODELS = QIF_SAMPLES / "NISTmodels"

#: in the repository: the AP242 files the spot checks read, and one file of each kind without semantic PMI
SEMANTIC_HERE = sorted(p.name for p in NIST.glob("*_ap242-e*.stp") if not p.name.endswith("-tg.stp"))
NO_PMI_HERE = sorted(p.name for p in NIST.glob("*.stp") if p.name not in SEMANTIC_HERE)
#: the rest of the NIST set, only in ../shared (listed: without ../shared these cases skip, saying why)
SEMANTIC_SHARED = ["nist_ctc_02_asme1_ap242-e1.stp", "nist_ctc_02_asme1_ap242-e2.stp", "nist_ctc_03_asme1_ap242-e2.stp"]
FTC_DEFS_SHARED = ["nist_ftc_06_asme1_rd.stp", "nist_ftc_07_asme1_rd.stp", "nist_ftc_08_asme1_rc.stp",
                   "nist_ftc_09_asme1_rd.stp", "nist_ftc_10_asme1_rb.stp", "nist_ftc_11_asme1_rb.stp"]
NO_PMI_CTC_SHARED = ["nist_ctc_01_asme1_ap203.stp", "nist_ctc_02_asme1_ap203.stp", "nist_ctc_02_asme1_rc.stp",
                     "nist_ctc_03_asme1_ap203.stp", "nist_ctc_03_asme1_rc.stp", "nist_ctc_04_asme1_ap203.stp",
                     "nist_ctc_04_asme1_rd.stp", "nist_ctc_05_asme1_rd.stp", "nist_ftc_06_asme1_rd.stp",
                     "nist_ftc_07_asme1_rd.stp", "nist_ftc_08_asme1_rc.stp", "nist_ftc_09_asme1_rd.stp",
                     "nist_ftc_10_asme1_rb.stp"]
NO_PMI_SHARED = NO_PMI_CTC_SHARED + [f"../NIST_MBE_PMI_FTC_Definitions_Dec_2016/{n}" for n in FTC_DEFS_SHARED]
SEMANTIC = SEMANTIC_HERE + SEMANTIC_SHARED
NO_PMI = NO_PMI_HERE + NO_PMI_SHARED

_cache: dict = {}


def nist(name: str) -> Path:
    """A NIST file: the repository's copy, else ``../shared/data/nist-pmi/NIST_CTC_STEP_PMI/<name>`` (skips without
    ../shared, fails in CI)."""
    return NIST / name if (NIST / name).is_file() else shared_path(f"{SHARED_NIST}/{name}")


def reading(name: str):
    if name not in _cache:
        _cache[name] = read_ap242_detailed(nist(name), keep_geometry=True)
    return _cache[name]


def step_text(name: str) -> str:
    text = nist(name).read_text(encoding="latin-1")
    return text[text.index("DATA;"):]


def chars(name: str, kind: str) -> list:
    return [c for c in reading(name).plan.characteristics if c.characteristic == kind]


def test_the_data_set_is_complete():
    assert len(SEMANTIC_HERE) == 7 and len(SEMANTIC) == 10
    assert "nist_ftc_08_asme1_ap242-e1-tg.stp" in NO_PMI_HERE and len(NO_PMI_HERE) == 4 and len(NO_PMI) >= 20


def test_the_shared_set_is_the_listed_one():
    """../shared holds the repository's files (byte for byte) and exactly the listed others: none left out."""
    ctc, defs = shared_path(SHARED_NIST), shared_path(SHARED_FTC_DEFS)
    assert sorted(p.name for p in ctc.glob("*.stp")) == sorted(SEMANTIC + NO_PMI_HERE + NO_PMI_CTC_SHARED)
    assert sorted(p.name for p in defs.glob("*.stp")) == FTC_DEFS_SHARED
    for name in SEMANTIC_HERE + NO_PMI_HERE:
        assert (NIST / name).read_bytes() == (ctc / name).read_bytes(), name
    models = shared_path("qif-community/NISTmodels")
    for path in QIF_MODELS.glob("*.qif"):
        assert path.read_bytes() == (models / path.name).read_bytes(), path.name


@pytest.mark.parametrize("name", SEMANTIC)
def test_tolerance_counts_equal_the_step_entities(name):
    text = step_text(name)
    got = collections.Counter(c.characteristic for c in reading(name).plan.characteristics if c.is_geometric)
    expected = collections.Counter()
    for entity, ours in TOLERANCE_TYPES.items():
        expected[ours] += len(re.findall(rf"\b{entity}\s*\(", text))
    assert +expected == got, name
    assert sum(got.values()) > 0


@pytest.mark.parametrize("name", SEMANTIC)
def test_every_toleranced_dimension_has_its_values(name):
    text = step_text(name)
    r = reading(name)
    by_entity = {eid: r.plan.characteristic(cid) for cid, eid in r.entities.items()}
    pmts = re.findall(r"#\d+\s*=\s*PLUS_MINUS_TOLERANCE\s*\(\s*#(\d+)\s*,\s*#(\d+)\s*\)", text)
    assert len(pmts) == len(re.findall(r"\bPLUS_MINUS_TOLERANCE\s*\(", text)) > 0
    for rng, dim in pmts:
        ch = by_entity.get(int(dim))
        assert ch is not None, f"{name}: dimension #{dim} missing"
        assert ch.lower is not None and ch.upper is not None and ch.lower <= ch.upper, ch
        is_fit = re.search(rf"#{rng}\s*=\s*LIMITS_AND_FITS\s*\(", text) is not None
        assert any(m.startswith("fit=") for m in ch.modifiers) == is_fit


@pytest.mark.parametrize("name", SEMANTIC)
def test_every_item_has_existing_faces(name):
    r = reading(name)
    validate_against_faces(r.plan, r.n_faces)
    assert all(c.features for c in r.plan.characteristics)
    assert r.plan.datums and all(d.features for d in r.plan.datums)
    assert r.plan.source == "AP242" and r.plan.units == "mm"


@pytest.mark.parametrize("name", SEMANTIC)
def test_faces_agree_with_occt_xcaf_where_it_has_them(name):
    r = reading(name)
    free = [c for c in r.plan.characteristics if c.is_geometric]
    agree = 0
    for kind, value, label, faces in r.xcaf_list:
        if not faces:
            continue
        cands = [c for c in free if c.characteristic == kind and abs(c.upper - value) < 1e-6
                 and (not label or c.label == label)]
        match = next((c for c in cands if set(c.features) == {f"Face{i}" for i in faces}), None)
        assert match is not None, (name, kind, value, label, sorted(faces))
        free.remove(match)
        agree += 1
    assert agree >= 4


@pytest.mark.parametrize("name", NO_PMI)
def test_files_without_semantic_pmi_say_so(name):
    path = nist(name)
    with pytest.raises(VoxInspectError) as err:
        read_ap242(path)
    assert str(err.value) == f"no semantic PMI in {path} (only graphical presentation / geometry)"
    assert not isinstance(err.value, InputError)


def test_message_uses_the_path_as_given(monkeypatch):
    monkeypatch.chdir(NIST)
    with pytest.raises(VoxInspectError) as err:
        read_ap242("nist_ftc_11_asme1_rb.stp")
    assert str(err.value) == "no semantic PMI in nist_ftc_11_asme1_rb.stp (only graphical presentation / geometry)"


def test_signs_of_asymmetric_tolerances_ctc01():
    d = {(c.nominal, c.lower, c.upper) for c in chars("nist_ctc_01_asme1_ap242-e1.stp", "diameter")}
    # 35 +0/-0.2 and 35 +0.2/-0 are different holes; 20 +0.05/-0.1 and 20 +0.1/-0.05 likewise
    assert {(35.0, -0.2, 0.0), (35.0, 0.0, 0.2), (20.0, -0.1, 0.05), (20.0, -0.05, 0.1)} <= d
    assert (35.0, -0.2, 0.2) in d  # the 34.8–35.2 limit dimensions, as deviations


def test_sign_comes_from_the_file_not_occt(tmp_path):
    """OCCT returns |lower|: a tolerance lying wholly above nominal (+0.1/+0.3) must stay positive."""
    text = (NIST / "nist_ctc_01_asme1_ap242-e1.stp").read_text(encoding="latin-1")
    text = re.sub(r"(#72=\(.*?LENGTH_MEASURE\()-0\.2(\))", r"\g<1>0.1\2", text, count=1, flags=re.S)
    text = re.sub(r"(#71=\(.*?LENGTH_MEASURE\()0\.(\))", r"\g<1>0.3\2", text, count=1, flags=re.S)
    path = tmp_path / "shifted.stp"
    path.write_text(text, encoding="latin-1")
    faces = {c.features: c for c in read_ap242(path).characteristics if c.characteristic == "diameter"}
    shifted = faces[("Face91", "Face90")]
    assert (shifted.nominal, shifted.lower, shifted.upper) == (35.0, 0.1, 0.3)


def test_inch_file_is_converted_to_mm():
    r = reading("nist_ctc_05_asme1_ap242-e1.stp")
    assert r.length_unit == "inch"
    dia = chars("nist_ctc_05_asme1_ap242-e1.stp", "diameter")
    assert [(c.nominal, c.lower, c.upper) for c in dia] == [(254.0, -0.0254, 0.0254)]
    runout = sorted(c.upper for c in chars("nist_ctc_05_asme1_ap242-e1.stp", "circular_runout"))
    assert runout == [0.635, 0.635, 0.889]
    basic = [c for c in r.plan.characteristics if c.basic]
    assert sorted(c.nominal for c in basic) == [31.75, 31.75, 50.8, 50.8]
    assert all(c.lower is None and c.upper is None for c in basic)
    assert {c.datums for c in chars("nist_ctc_05_asme1_ap242-e1.stp", "circular_runout")} == {("A-B",)}
    c_datum = r.plan.datum("C")
    assert c_datum.targets[0].name == "C1" and c_datum.targets[0].kind == "rectangle"
    assert c_datum.targets[0].size == (31.75, 50.8) and c_datum.features == c_datum.targets[0].features


def test_ftc06_against_nist_definitions():
    """NIST-FTC-PMI-Definitions.xlsx rows for FTC 6 (inch values)."""
    name = "nist_ftc_06_asme1_ap242-e1.stp"
    dia = {(c.nominal, c.lower, c.upper, "spherical" in c.modifiers) for c in chars(name, "diameter")}
    assert (31.75, -0.2032, 0.2032, True) in dia          # 2X SØ1.250 ±.008
    assert (10.541, -0.2032, 0.2032, False) in dia        # 2X Ø.415 ±.008
    assert (14.2748, -0.2032, 0.2032, False) in dia       # 2X Ø.563 ±.008
    assert (7.1374, -0.2032, 0.2032, False) in dia        # 4X Ø.281 ±.008
    rad = [c for c in chars(name, "radius") if c.lower is not None]
    fillets = [c for c in rad if c.nominal == 3.175]
    assert fillets and fillets[0].upper == 0.508 and len(fillets[0].features) >= 24    # 24X R.12 ±.02
    sphere_pos = [c for c in chars(name, "position") if "spherical_zone" in c.modifiers]
    assert [(c.upper, c.datums) for c in sphere_pos] == [(0.635, ("D", "B", "C"))]     # SØ.025 |D|B|C
    mmc = {(c.upper, c.datums) for c in chars(name, "position") if "M" in c.modifiers}
    assert (0.635, ("A", "B", "C")) in mmc and (0.508, ("F",)) in mmc and (0.635, ("C", "A", "B")) in mmc
    assert {t.name for t in reading(name).plan.datum("J").targets} == {"J1", "J2"}


def test_ftc08_against_nist_definitions():
    name = "nist_ftc_08_asme1_ap242-e1.stp"
    par = {(c.upper, c.datums, frozenset(c.modifiers)) for c in chars(name, "parallelism")}
    assert (0.762, ("A",), frozenset({"free_state", "tangent_plane"})) in par    # .03 (F)(T) |A
    assert (0.381, ("D",), frozenset({"tangent_plane"})) in par                   # .015 (T) |D
    prof = {(c.upper, c.datums) for c in chars(name, "surface_profile") if "all_around" in c.modifiers}
    assert (1.016, ("D", "E-F")) in prof and (0.381, ("D", "H(M)-J(M)")) in prof
    pos = {(c.upper, c.datums, frozenset(c.modifiers)) for c in chars(name, "position")}
    assert (0.508, ("A", "B"), frozenset({"M", "free_state", "diameter_zone"})) in pos   # Ø.020 (M)(F) |A|B
    # Ø.213 +.005 -.001 (QIF translation: MaxValue .005, MinValue -.001)
    assert {(c.lower, c.upper) for c in chars(name, "diameter")} >= {(-0.0254, 0.127)}
    ref = [c for c in chars(name, "distance") if "reference" in c.modifiers]
    assert [c.nominal for c in ref] == [27.94]                                          # (□ 1.100)


def test_ftc10_against_nist_definitions():
    name = "nist_ftc_10_asme1_ap242-e2.stp"
    fits = [c for c in chars(name, "diameter") if "fit=G6" in c.modifiers]
    assert [(c.nominal, c.lower, c.upper) for c in fits] == [(3.5, 0.004, 0.012)] * 3   # Ø3.5 G6, 3 places
    assert [(c.upper, c.datums) for c in chars(name, "symmetry")] == [(0.5, ("A", "J"))]
    assert [(c.upper, c.modifiers) for c in chars(name, "straightness")] == [(0.2, ("per_unit=15",))]
    assert [c.upper for c in chars(name, "cylindricity")] == [0.1, 0.1]
    pos = chars(name, "position")
    assert any(c.datums == ("D", "E(M)-F(M)-G(M)") and c.upper == 0.8 for c in pos)
    zero = {(c.upper, c.datums, "M" in c.modifiers, "L" in c.modifiers) for c in pos if c.upper == 0.0}
    assert zero == {(0.0, ("A", "B", "C"), True, False), (0.0, ("H", "K", "L"), False, True)}
    assert sum("projected=3.2" in c.modifiers for c in pos) == 3
    threads = [c for c in chars(name, "diameter") if c.nominal == 3.0]
    assert len(threads) == 3 and all(len(c.features) >= 2 for c in threads)
    assert any("all_over" in c.modifiers for c in chars(name, "surface_profile"))


def test_ftc11_average_diameter_and_max_radius():
    name = "nist_ftc_11_asme1_ap242-e1.stp"
    assert ("avg" in chars(name, "diameter")[0].modifiers and
            (chars(name, "diameter")[0].nominal, chars(name, "diameter")[0].upper) == (32.0, 0.3))
    rmax = [c for c in chars(name, "radius") if "max" in c.modifiers]
    assert [(c.nominal, c.lower, c.upper) for c in rmax] == [(0.1, None, 0.0)]


QIF_PAIRS = [("nist_ctc_01_asme1_ap242.qif", "nist_ctc_01_asme1_ap242-e1.stp"),
             ("nist_ctc_03_asme1_ap242.qif", "nist_ctc_03_asme1_ap242-e1.stp"),
             ("nist_ctc_05_asme1_ap242.qif", "nist_ctc_05_asme1_ap242-e1.stp"),
             ("nist_ftc_06_asme1_ap242.qif", "nist_ftc_06_asme1_ap242-e1.stp"),
             ("nist_ftc_08_asme1_ap242-1.qif", "nist_ftc_08_asme1_ap242-e1.stp")]
QIF_NAMES = {"Flatness": "flatness", "Perpendicularity": "perpendicularity", "Position": "position",
             "SurfaceProfile": "surface_profile", "Parallelism": "parallelism", "Angularity": "angularity",
             "Circularity": "roundness", "Straightness": "straightness", "Concentricity": "concentricity",
             "CircularRunout": "circular_runout", "TotalRunout": "total_runout", "Cylindricity": "cylindricity",
             "Symmetry": "symmetry", "LineProfile": "line_profile"}


def _qif_expectations(path: Path):
    from lxml import etree

    tree = etree.parse(str(path))
    ns = {"q": tree.getroot().nsmap[None]}

    def mm(el):
        v = float(el.text)
        return round(v * 25.4 if el.get("linearUnit", "").startswith("inch") else v, 4)

    nominal_of = {}
    for el in tree.iter():
        if isinstance(el.tag, str) and el.tag.endswith("DiameterCharacteristicNominal"):
            tv = el.find("q:TargetValue", ns)
            if tv is not None:
                nominal_of[el.findtext("q:CharacteristicDefinitionId", namespaces=ns)] = mm(tv)
    geo, dia = collections.Counter(), collections.Counter()
    for el in tree.iter():
        if not isinstance(el.tag, str):
            continue
        m = re.match(r"\{.*\}(\w+)CharacteristicDefinition$", el.tag)
        if not m:
            continue
        if m.group(1) in QIF_NAMES and el.find("q:ToleranceValue", ns) is not None:
            geo[(QIF_NAMES[m.group(1)], mm(el.find("q:ToleranceValue", ns)))] += 1
        if m.group(1) == "Diameter" and el.find("q:Tolerance/q:MaxValue", ns) is not None:
            hi, lo = mm(el.find("q:Tolerance/q:MaxValue", ns)), mm(el.find("q:Tolerance/q:MinValue", ns))
            if el.findtext("q:Tolerance/q:DefinedAsLimit", namespaces=ns) == "true":
                nom = nominal_of.get(el.get("id"), (hi + lo) / 2)
                hi, lo = round(hi - nom, 4), round(lo - nom, 4)
            dia[(lo, hi)] += 1
    return geo, dia


@pytest.mark.parametrize("qif, name", QIF_PAIRS)
def test_independent_qif_translation_is_covered(qif, name):
    """Everything MBDVidia's QIF translation lists is in our plan; our extras are composite lower
    segments, per-area flatness and spherical sizes, which that translation folds away."""
    geo_q, dia_q = _qif_expectations(QIF_MODELS / qif)
    plan = reading(name).plan
    geo = collections.Counter((c.characteristic, round(c.upper, 4)) for c in plan.characteristics if c.is_geometric)
    dia = collections.Counter((round(c.lower, 4), round(c.upper, 4)) for c in plan.characteristics
                              if c.characteristic == "diameter" and c.lower is not None)
    assert not geo_q - geo and not dia_q - dia
    extra = geo - geo_q
    explained = collections.Counter((c.characteristic, round(c.upper, 4)) for c in plan.characteristics
                                    if c.is_geometric and ("composite" in c.modifiers or
                                                           any(m.startswith("per_area") for m in c.modifiers)))
    assert not extra - explained
    spherical = collections.Counter((round(c.lower, 4), round(c.upper, 4)) for c in plan.characteristics
                                    if c.characteristic == "diameter" and "spherical" in c.modifiers)
    assert not (dia - dia_q) - spherical


@pytest.mark.freecad
def test_face_order_agrees_with_freecad():
    """FaceN from OCP's MapShapes of the XCAF root = FreeCAD's Part.read(f).Faces[N-1] (area, centre)."""
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    from freecad_voxinspect.workbench.app import import_freecad

    import_freecad()
    import Part

    for name in ("nist_ctc_01_asme1_ap242-e1.stp", "nist_ctc_05_asme1_ap242-e1.stp", "nist_ftc_11_asme1_ap242-e1.stp"):
        path = NIST / name
        geo = reading(name).geometry
        fc_faces = Part.read(str(path)).Faces
        assert len(fc_faces) == geo.n_faces > 0
        for i, f in enumerate(fc_faces, start=1):
            props = GProp_GProps()
            BRepGProp.SurfaceProperties_s(geo.face_map.FindKey(i), props)
            c = props.CentreOfMass()
            assert props.Mass() == pytest.approx(f.Area, rel=1e-6, abs=1e-9), (name, i)
            com = f.CenterOfMass
            assert (c.X(), c.Y(), c.Z()) == pytest.approx((com.x, com.y, com.z), abs=1e-6), (name, i)


def test_not_a_step_file(tmp_path):
    bad = tmp_path / "notes.stp"
    bad.write_text("this is not a STEP file\n")
    with pytest.raises(InputError, match="not a STEP file"):
        read_ap242(bad)


def test_truncated_step_file(tmp_path):
    data = (NIST / "nist_ctc_01_asme1_ap242-e1.stp").read_bytes()
    cut = tmp_path / "cut.stp"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(InputError) as err:
        read_ap242(cut)
    assert "truncated" in str(err.value) and "cut.stp" in str(err.value)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_ap242(tmp_path / "nothing.stp")


@pytest.mark.parametrize("name", SEMANTIC)
def test_location_dimensions_carry_the_two_sides_the_file_names(name):
    from freecad_voxinspect.plan.model import Plan

    plan = reading(name).plan
    text = step_text(name)
    n_loc = text.count("DIMENSIONAL_LOCATION(") + text.count("DIMENSIONAL_LOCATION_WITH_PATH(")
    located = [c for c in plan.characteristics if c.sides]
    assert len(located) <= n_loc
    for c in located:
        assert c.characteristic in ("distance", "angle")
        assert set(c.sides[0]) | set(c.sides[1]) == set(c.features), c.id
    # plan.json keeps them, and a plan.json without them still reads
    again = Plan.from_json(plan.to_json())
    assert [c.sides for c in again.characteristics] == [c.sides for c in plan.characteristics]


def test_ftc10_sides_of_a_distance_to_four_faces():
    by_id = {c.id: c for c in reading("nist_ftc_10_asme1_ap242-e2.stp").plan.characteristics}
    d8 = by_id["D8"]  # 10 ± 0.2 from one plane to a side made of four faces
    assert (d8.nominal, d8.lower, d8.upper) == (10.0, -0.2, 0.2)
    assert len(d8.sides[0]) == 1 and len(d8.sides[1]) == 4
    d5 = by_id["D5"]
    assert d5.sides == (("Face184",), ("Face186",))
