"""The tabular protocol: CSV and XLSX read/write, round trips, and errors naming the row and column."""

from __future__ import annotations

import pytest

from freecad_voxinspect.errors import InputError
from freecad_voxinspect.plan.model import Characteristic, Datum, Plan
from freecad_voxinspect.plan.protocol import HEADER, read_csv, read_protocol, read_xlsx, write_csv, write_xlsx

GOOD = """id,characteristic,features,nominal,lower,upper,datum
1,distance,Face3;Face5,20,-0.05,0.05,A
2,diameter,Face7,8,0.004,0.012,
3,flatness,Face3,0,,0.02,
4,perpendicularity,Face7,,,0.05,Face3
5,angle,Face1;Face2,90,-0.5,0.5,
6,position,Face7,0,,0.1,A|B(M)|C
A,datum,Face3,,,,
"""


def _write(tmp_path, text: str, name: str = "protocol.csv"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_read_csv(tmp_path):
    plan = read_csv(_write(tmp_path, GOOD))
    assert plan.source == "csv" and plan.units == "mm"
    assert [c.id for c in plan.characteristics] == ["1", "2", "3", "4", "5", "6"]
    c1 = plan.characteristic("1")
    assert (c1.characteristic, c1.features, c1.nominal, c1.lower, c1.upper, c1.datums) == \
        ("distance", ("Face3", "Face5"), 20.0, -0.05, 0.05, ("A",))
    c3 = plan.characteristic("3")
    assert (c3.nominal, c3.lower, c3.upper) == (0.0, None, 0.02)
    assert plan.characteristic("4").nominal == 0.0 and plan.characteristic("4").datums == ("Face3",)
    assert plan.characteristic("6").datums == ("A", "B(M)", "C")
    assert plan.datums == (Datum("A", ("Face3",)),)


def test_csv_round_trip_is_stable(tmp_path):
    plan = read_csv(_write(tmp_path, GOOD))
    out = write_csv(plan, tmp_path / "out.csv")
    again = read_csv(out)
    assert again == plan
    assert out.read_text().splitlines()[0] == ",".join(HEADER)
    assert write_csv(again, tmp_path / "out2.csv").read_text() == out.read_text()


def test_xlsx_round_trip(tmp_path):
    plan = read_csv(_write(tmp_path, GOOD))
    x = write_xlsx(plan, tmp_path / "protocol.xlsx")
    back = read_xlsx(x)
    assert back.source == "xlsx"
    assert back.characteristics == plan.characteristics and back.datums == plan.datums
    assert read_protocol(x) == back


def test_xlsx_written_by_hand_with_numbers_and_blank_rows(tmp_path):
    import openpyxl

    wb = openpyxl.Workbook()
    ws = wb.active
    ws.append(list(HEADER))
    ws.append(["D1", "Diameter", "Face2", 12, -0.1, 0.1, None])
    ws.append([None] * 7)
    ws.append(["F1", "Flatness", "Face4", 0, None, 0.03, None])
    ws.append(["P1", "position", "Face2", None, None, -0.2, "A"])
    path = tmp_path / "hand.xlsx"
    wb.save(str(path))
    with pytest.raises(InputError) as err:
        read_xlsx(path)
    assert "row 5" in str(err.value) and "column 'upper'" in str(err.value)
    assert "negative zone width" in str(err.value) and err.value.line == 5 and err.value.field == "upper"
    ws.delete_rows(5)
    wb.save(str(path))
    plan = read_xlsx(path)
    assert [(c.id, c.characteristic, c.nominal) for c in plan.characteristics] == \
        [("D1", "diameter", 12.0), ("F1", "flatness", 0.0)]


def test_plan_with_modifiers_round_trips_its_core_fields(tmp_path):
    plan = Plan("AP242", "mm", (
        Characteristic("T1", "position", ("Face1", "Face2"), 0.0, None, 0.8, datums=("D", "E(M)-F(M)-G(M)"),
                       modifiers=("diameter_zone",), label="Position.10"),
        Characteristic("D1", "diameter", ("Face9",), 3.5, 0.004, 0.012, modifiers=("fit=G6",))),
        (Datum("D", ("Face4", "Face5")),))
    back = read_csv(write_csv(plan, tmp_path / "p.csv"))
    for a, b in zip(plan.characteristics, back.characteristics):
        assert (a.id, a.characteristic, a.features, a.nominal, a.lower, a.upper, a.datums) == \
            (b.id, b.characteristic, b.features, b.nominal, b.lower, b.upper, b.datums)
    assert back.datums == plan.datums


def test_optional_columns_are_read(tmp_path):
    text = "id,characteristic,features,nominal,lower,upper,datum,label,modifiers,basic\n" \
           "1,distance,Face1;Face2,5,,,,Ref,reference,yes\n"
    c = read_csv(_write(tmp_path, text)).characteristic("1")
    assert (c.label, c.modifiers, c.basic) == ("Ref", ("reference",), True)


def test_comments_blank_lines_and_decimal_commas(tmp_path):
    text = 'id,characteristic,features,nominal,lower,upper,datum\n# a comment row\n\n' \
           '1,diameter,Face2,"8,5","-0,1","0,1",\n\n2,flatness,Face1,,,"0,02",\n'
    plan = read_csv(_write(tmp_path, text))
    assert [(c.nominal, c.lower, c.upper) for c in plan.characteristics] == [(8.5, -0.1, 0.1), (0.0, None, 0.02)]


@pytest.mark.parametrize("row, column, words", [
    ("1,flatness,Face1,0,,-0.1,", "upper", "negative zone width -0.1"),
    ("1,wobble,Face1,0,,0.1,", "characteristic", "unknown characteristic 'wobble'"),
    ("1,diameter,Face9,8,-0.1,0.1,", "features", "unknown face Face9 (valid: Face1…Face6)"),
    ("1,diameter,Fac3,8,-0.1,0.1,", "features", "'Fac3' is not a face name"),
    ("1,diameter,,8,-0.1,0.1,", "features", "no face given"),
    ("1,diameter,Face2,eight,-0.1,0.1,", "nominal", "not a number: 'eight'"),
    ("1,diameter,Face2,,-0.1,0.1,", "nominal", "needs a nominal"),
    ("1,flatness,Face2,0,-0.01,0.02,", "lower", "leave lower empty"),
    ("1,flatness,Face2,0,,,", "upper", "zone width (upper) is missing"),
    ("1,position,Face2,4,,0.1,", "nominal", "nominal must be 0"),
    ("1,distance,Face1;Face2,10,0.2,0.1,", "lower", "above upper"),
    ("1,parallelism,Face1,0,,0.1,Face8", "datum", "unknown face Face8"),
    (",flatness,Face1,0,,0.1,", "id", "empty id"),
])
def test_bad_rows_name_row_and_column(tmp_path, row, column, words):
    text = "id,characteristic,features,nominal,lower,upper,datum\n2,flatness,Face1,0,,0.01,\n" + row + "\n"
    with pytest.raises(InputError) as err:
        read_csv(_write(tmp_path, text), face_names=6)
    msg = str(err.value)
    assert f"row 3, column '{column}'" in msg and words in msg and "protocol.csv" in msg
    assert err.value.line == 3 and err.value.field == column


def test_duplicate_id(tmp_path):
    text = "id,characteristic,features,nominal,lower,upper,datum\n1,flatness,Face1,0,,0.1,\n1,flatness,Face2,0,,0.1,\n"
    with pytest.raises(InputError, match=r"row 3, column 'id': duplicate id '1' \(first used in row 2\)"):
        read_csv(_write(tmp_path, text))


def test_missing_column(tmp_path):
    text = "id,characteristic,features,nominal,lower,datum\n1,flatness,Face1,0,,\n"
    with pytest.raises(InputError) as err:
        read_csv(_write(tmp_path, text))
    assert "missing column upper" in str(err.value) and "row 1" in str(err.value)


def test_semicolon_separated_header(tmp_path):
    with pytest.raises(InputError, match="use commas"):
        read_csv(_write(tmp_path, "id;characteristic;features;nominal;lower;upper;datum\n"))


def test_unknown_faces_checked_against_names_list(tmp_path):
    with pytest.raises(InputError, match="valid: Face1…Face4"):
        read_csv(_write(tmp_path, GOOD), face_names=["Face1", "Face2", "Face3", "Face4"])


def test_unreadable_inputs(tmp_path):
    with pytest.raises(InputError, match="cannot read"):
        read_csv(tmp_path / "none.csv")
    with pytest.raises(InputError, match="empty protocol"):
        read_csv(_write(tmp_path, "\n\n"))
    fake = _write(tmp_path, "not a workbook", "fake.xlsx")
    with pytest.raises(InputError, match="not a readable XLSX"):
        read_xlsx(fake)
    with pytest.raises(InputError, match="unknown protocol format"):
        read_protocol(_write(tmp_path, GOOD, "p.ods"))
