"""The plan data model: validation, absolute limits, plan.json format and round trip, face checks."""

from __future__ import annotations

import json
import math

import pytest

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.plan.model import (
    CHARACTERISTICS,
    Characteristic,
    Datum,
    DatumTarget,
    Plan,
    absolute_limits,
    normalise_characteristic,
    parse_datum_ref,
    validate_against_faces,
)

ISSUE_CHAR_KEYS = {"id", "characteristic", "features", "nominal", "lower", "upper", "datums", "modifiers", "basic",
                   "label"}


def _plan():
    return Plan(source="csv", units="mm", characteristics=(
        Characteristic("C1", "distance", ("Face3", "Face5"), 20.0, -0.05, 0.05, datums=("A",)),
        Characteristic("C2", "diameter", ("Face7",), 8.0, 0.004, 0.012, modifiers=("fit=G6",)),
        Characteristic("C3", "flatness", ("Face3",), 0.0, None, 0.02),
        Characteristic("C4", "position", ("Face7",), 0.0, None, 0.1, datums=("A", "B(M)", "C-D"),
                       modifiers=("M", "diameter_zone"), label="Position.1"),
        Characteristic("C5", "angle", ("Face1", "Face2"), 90.0, -0.5, 0.5),
        Characteristic("C6", "distance", ("Face1", "Face4"), 12.5, None, None, basic=True)),
        datums=(Datum("A", ("Face3",)), Datum("B", ("Face1", "Face2"),
                                              targets=(DatumTarget("B1", "point", ("Face1",), (1.0, 2.0, 3.0)),))),
        part="bracket")


def test_every_characteristic_name_is_accepted_and_aliases_fold():
    assert len(CHARACTERISTICS) == 18
    for name in CHARACTERISTICS:
        geometric = name not in ("distance", "diameter", "radius", "angle")
        c = Characteristic("x", name, ("Face1",), 0.0 if geometric else 5.0, None if geometric else -0.1, 0.1)
        assert c.characteristic == name
    assert normalise_characteristic("Linear Distance") == "distance"
    assert normalise_characteristic("linear") == "distance"
    assert normalise_characteristic("size") == "distance"
    assert normalise_characteristic("Circularity") == "roundness"
    assert normalise_characteristic("ProfileOfSurface") == "surface_profile"
    assert normalise_characteristic("circular runout") == "circular_runout"
    assert Characteristic("x", "Spherical Diameter", "Face1", 4.0, -0.1, 0.1).characteristic == "diameter"


def test_fields_are_normalised_to_tuples_and_floats():
    c = Characteristic(7, "Distance", ["Face1", "Face2"], "10", "-0.1", 0.1, datums="A", modifiers=["M"])
    assert c.id == "7" and c.features == ("Face1", "Face2") and c.datums == ("A",) and c.modifiers == ("M",)
    assert c.nominal == 10.0 and c.lower == -0.1 and isinstance(c.upper, float)


@pytest.mark.parametrize("kwargs, field, words", [
    (dict(characteristic="flatness", nominal=0.0, lower=None, upper=-0.01), "upper", "negative zone width"),
    (dict(characteristic="flatness", nominal=0.0, lower=None, upper=None), "upper", "zone width"),
    (dict(characteristic="flatness", nominal=0.0, lower=-0.01, upper=0.02), "lower", "no lower deviation"),
    (dict(characteristic="position", nominal=3.0, lower=None, upper=0.02), "nominal", "nominal"),
    (dict(characteristic="distance", nominal=10.0, lower=0.2, upper=0.1), "lower", "above upper"),
    (dict(characteristic="diameter", nominal=-2.0, lower=-0.1, upper=0.1), "nominal", "positive"),
    (dict(characteristic="wobble", nominal=1.0, lower=None, upper=0.1), "characteristic", "unknown characteristic"),
    (dict(characteristic="distance", nominal="ten", lower=None, upper=0.1), "nominal", "not a number"),
])
def test_invalid_characteristics_are_clear_errors(kwargs, field, words):
    with pytest.raises(InputError) as err:
        Characteristic(id="X1", features=("Face1",), **kwargs)
    assert err.value.field == field
    assert words in str(err.value)


def test_unknown_characteristic_lists_the_known_names():
    with pytest.raises(InputError, match="surface_profile"):
        Characteristic("X", "wobble", ("Face1",), 0.0, None, 0.1)


def test_a_characteristic_needs_a_face():
    with pytest.raises(InputError, match="no feature"):
        Characteristic("X", "flatness", (), 0.0, None, 0.1)


def test_absolute_limits():
    p = _plan()
    assert absolute_limits(p.characteristic("C1")) == pytest.approx((19.95, 20.05))
    assert absolute_limits(p.characteristic("C2")) == pytest.approx((8.004, 8.012))
    assert absolute_limits(p.characteristic("C3")) == (0.0, 0.02)
    assert absolute_limits(p.characteristic("C5")) == pytest.approx((89.5, 90.5))
    assert absolute_limits(p.characteristic("C6")) == (-math.inf, math.inf)  # basic: no limits
    lo, hi = absolute_limits(Characteristic("r", "radius", ("Face2",), 0.2, None, 0.0, modifiers=("max",)))
    assert lo == -math.inf and hi == pytest.approx(0.2)


def test_plan_json_has_exactly_the_issue_format():
    d = json.loads(_plan().to_json())
    assert {"source", "units", "characteristics", "datums"} <= set(d)
    assert d["source"] == "csv" and d["units"] == "mm"
    for c in d["characteristics"]:
        assert set(c) == ISSUE_CHAR_KEYS
        assert isinstance(c["features"], list) and isinstance(c["datums"], list)
    c3 = d["characteristics"][2]
    assert c3 == {"id": "C3", "characteristic": "flatness", "features": ["Face3"], "nominal": 0.0, "lower": None,
                  "upper": 0.02, "datums": [], "modifiers": [], "basic": False, "label": ""}
    assert d["datums"][0] == {"label": "A", "features": ["Face3"]}
    assert d["datums"][1]["targets"][0] == {"name": "B1", "kind": "point", "features": ["Face1"],
                                            "point": [1.0, 2.0, 3.0]}


def test_plan_json_round_trip(tmp_path):
    plan = _plan()
    assert Plan.from_json(plan.to_json()) == plan
    path = tmp_path / "plan.json"
    plan.write(path)
    assert Plan.read(path) == plan
    minimal = {"source": "csv", "units": "mm", "datums": [],
               "characteristics": [{"id": "1", "characteristic": "diameter", "features": ["Face2"], "nominal": 5,
                                    "lower": -0.1, "upper": 0.1}]}
    p = Plan.from_json(json.dumps(minimal))
    assert p.characteristics[0].datums == () and p.characteristics[0].basic is False


def test_bad_plan_json_is_a_clear_error(tmp_path):
    with pytest.raises(InputError, match="not valid JSON"):
        Plan.from_json("{oops")
    with pytest.raises(InputError, match="characteristics"):
        Plan.from_json("{}")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"characteristics": [{"id": "1", "characteristic": "flatness", "features": ["Face1"],
                                                    "upper": -1}]}))
    with pytest.raises(InputError) as err:
        Plan.read(bad)
    assert "bad.json" in str(err.value) and "negative zone width" in str(err.value)
    with pytest.raises(InputError, match="units"):
        Plan("csv", "inch", (), ())


def test_duplicate_ids_are_refused():
    c = Characteristic("1", "flatness", ("Face1",), 0.0, None, 0.1)
    with pytest.raises(InputError, match="duplicate"):
        Plan("csv", "mm", (c, c), ())


def test_validate_against_faces_lists_the_valid_range():
    plan = _plan()
    assert validate_against_faces(plan, [f"Face{i}" for i in range(1, 8)]) is plan
    assert validate_against_faces(plan, 7) is plan
    with pytest.raises(InputError) as err:
        validate_against_faces(plan, 6)
    assert "Face7" in str(err.value) and "Face1…Face6" in str(err.value)
    bad_datum = Plan("csv", "mm", (), (Datum("A", ("Face9",)),))
    with pytest.raises(InputError, match="datum A .*Face9.*Face1…Face4"):
        validate_against_faces(bad_datum, 4)
    face_datum = Plan("csv", "mm", (Characteristic("1", "parallelism", ("Face1",), 0.0, None, 0.1,
                                                   datums=("Face12",)),), ())
    with pytest.raises(InputError, match="Face12"):
        validate_against_faces(face_datum, 10)


def test_datum_lookup_and_face_list():
    plan = _plan()
    assert plan.datum("B").features == ("Face1", "Face2")
    with pytest.raises(KeyError, match="A, B"):
        plan.datum("Z")
    assert plan.faces() == ["Face1", "Face2", "Face3", "Face4", "Face5", "Face7"]


def test_parse_datum_ref():
    assert parse_datum_ref("A") == [("A", ())]
    assert parse_datum_ref("B(M)") == [("B", ("M",))]
    assert parse_datum_ref("E(M)-F(M)-G") == [("E", ("M",)), ("F", ("M",)), ("G", ())]
    assert parse_datum_ref("A(free_state,M)") == [("A", ("free_state", "M"))]


def test_sides_round_trip_and_old_plan_json_without_them():
    c = Characteristic("D1", "distance", ("Face1", "Face2", "Face9"), 75.0, None, None, basic=True,
                       sides=(("Face1", "Face2"), ("Face9",)))
    d = c.to_dict()
    assert d["sides"] == [["Face1", "Face2"], ["Face9"]]
    back = Characteristic.from_dict(json.loads(json.dumps(d)))
    assert back == c and back.sides == (("Face1", "Face2"), ("Face9",))
    old = {k: v for k, v in d.items() if k != "sides"}  # a plan.json written before sides existed
    assert Characteristic.from_dict(old).sides == ()
    assert "sides" not in Characteristic("x", "distance", ("Face1", "Face2"), 5.0, -0.1, 0.1).to_dict()
    with pytest.raises(InputError, match="side face Face7 is not one of its features"):
        Characteristic("x", "distance", ("Face1", "Face2"), 5.0, -0.1, 0.1, sides=(("Face1",), ("Face7",)))
    with pytest.raises(InputError, match="sides"):
        Characteristic.from_dict({**d, "sides": ["Face1", "Face9"]})


def test_informational_characteristics():
    assert Characteristic("b", "distance", ("Face1", "Face2"), 75.0, None, None, basic=True).informational
    assert Characteristic("d", "diameter", ("Face3",), 12.0, None, None).informational  # no limits at all
    assert Characteristic("r", "distance", ("Face1", "Face2"), 5.0, -0.1, 0.1, modifiers=("reference",)).informational
    assert not Characteristic("t", "distance", ("Face1", "Face2"), 5.0, -0.1, 0.1).informational
    assert not Characteristic("m", "radius", ("Face3",), 0.2, None, 0.0, modifiers=("max",)).informational
    assert not Characteristic("f", "flatness", ("Face1",), 0.0, None, 0.02).informational
