"""The tabular protocol: CSV and XLSX read/write, round trips, and errors naming the row and column."""

from __future__ import annotations

import pytest

from freecad_voxinspect.common.errors import InputError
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


# ----------------------------------------------------- issue 16: formulas, locales, blank headers, empty protocols
def _xlsx(path, rows, helpers=None):
    """An XLSX protocol written by a script (openpyxl stores formulas without their value)."""
    import openpyxl

    wb = openpyxl.Workbook()
    ws = wb.active
    ws.title = "protocol"
    ws.append(list(HEADER))
    for r in rows:
        ws.append(list(r))
    for ref, value in (helpers or {}).items():
        ws[ref] = value
    wb.save(str(path))
    return path


PIN_TYPED = "id,characteristic,features,nominal,lower,upper,datum\nPIN1,diameter,Face7,2,-0.02,0.02,\n"


@pytest.mark.parametrize("lower, upper, helpers", [
    ("=-0.02", "=0.02", {}),
    ("=-(0.01*2)", "=0.04/2", {}),
    ("=-H2/1000", "=H2/1000", {"H2": 20}),
    ("=-$I$2", "=I2", {"I2": "=H2*0.001", "H2": 20}),  # a reference to another formula without a stored value
    ("=(((-0.02)))", "=+0.05-0.03", {}),
])
def test_xlsx_formula_limits_without_stored_values_are_evaluated(tmp_path, lower, upper, helpers):
    """The limit was read as empty (no upper limit) and a Ø1.970 pin was accepted; now = the typed protocol."""
    x = read_xlsx(_xlsx(tmp_path / "f.xlsx", [("PIN1", "diameter", "Face7", "=1+1", lower, upper, None)], helpers))
    typed = read_csv(_write(tmp_path, PIN_TYPED))
    (a,), (b,) = x.characteristics, typed.characteristics
    assert (a.id, a.characteristic, a.features, a.nominal) == (b.id, b.characteristic, b.features, b.nominal)
    assert a.lower == pytest.approx(b.lower, abs=1e-15) and a.upper == pytest.approx(b.upper, abs=1e-15)


@pytest.mark.parametrize("formula, words", [
    ("=SUM(H2:H3)", "'SUM(H2:H3)' is not simple arithmetic"),
    ("=Other!H2", "is not simple arithmetic"),
    ("=H2", "refers to the empty cell H2"),
    ("=I2", "refers to I2, which holds text"),
    ("=1/0", "division by zero"),
    ("=0.02+", "incomplete formula"),
    ("=(0.02", "unbalanced parentheses"),
    ("=0.02)", "unexpected ')'"),
    ("=2^2", "is not simple arithmetic"),
    ("=J2", "circular reference"),
    ("=" + "(" * 40 + "0.02" + ")" * 40, "nested too deeply"),
])
def test_xlsx_formulas_that_cannot_be_evaluated_are_refused_naming_sheet_row_column(tmp_path, formula, words):
    path = _xlsx(tmp_path / "f.xlsx", [("PIN1", "diameter", "Face7", 2, -0.02, formula, None)],
                 {"I2": "abc", "J2": "=K2", "K2": "=J2"})
    with pytest.raises(InputError) as err:
        read_xlsx(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: sheet 'protocol', row 2, column 'upper' (cell F2): the formula") and words in msg
    assert err.value.line == 2 and err.value.field == "upper"


def test_xlsx_formula_with_a_stored_value_uses_it(tmp_path):
    """A file saved by a spreadsheet program stores the value: that value counts (no evaluation)."""
    import zipfile

    path = _xlsx(tmp_path / "f.xlsx", [("PIN1", "diameter", "Face7", 2, -0.02, "=SUM(H2:H2)", None)], {"H2": 0.02})
    with zipfile.ZipFile(path) as z:  # add the value <v> a spreadsheet program would have stored
        files = {n: z.read(n) for n in z.namelist()}
    sheet = next(n for n in files if n.startswith("xl/worksheets/sheet"))
    files[sheet] = files[sheet].replace(b"<f>SUM(H2:H2)</f><v></v>", b"<f>SUM(H2:H2)</f><v>0.02</v>").replace(
        b"<f>SUM(H2:H2)</f><v/>", b"<f>SUM(H2:H2)</f><v>0.02</v>")
    if b"<v>0.02</v>" not in files[sheet]:
        files[sheet] = files[sheet].replace(b"<f>SUM(H2:H2)</f>", b"<f>SUM(H2:H2)</f><v>0.02</v>")
    with zipfile.ZipFile(path, "w") as z:
        for n, data in files.items():
            z.writestr(n, data)
    assert read_xlsx(path).characteristics[0].upper == 0.02


def test_xlsx_formula_pin_is_rejected_exactly_like_the_typed_protocol(tmp_path, part_shape):
    """Issue 16.2 end to end: a lever whose pin came out Ø1.970, inspected with the limits as formulas."""
    import json

    from freecad_voxinspect.cli import main
    from freecad_voxinspect.cloud.io import write_cloud
    from freecad_voxinspect.workbench.app.parts import save_step
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    from test_inspect import lever_shape

    cad = save_step(lever_shape(), tmp_path / "lever.step")
    made = nominal_from_shape(lever_shape(pin_d=1.97), "made")
    write_cloud(tmp_path / "scan.ply", virtual_scan(made, spacing=0.05, sigma=0.004, outlier_fraction=0.0015,
                                                    seed=7).points)
    typed = _write(tmp_path, PIN_TYPED)
    formulas = _xlsx(tmp_path / "p.xlsx", [("PIN1", "diameter", "Face7", 2, "=-H2/1000", "=H2/1000", None)],
                     {"H2": 20})
    verdicts = {}
    for plan in (typed, formulas):
        out = tmp_path / f"{plan.suffix[1:]}.json"
        assert main(["inspect", "--cad", str(cad), "--scan", str(tmp_path / "scan.ply"), "--plan", str(plan),
                     "--out", str(out), "--quiet"]) == 0
        (c,) = json.loads(out.read_text())["characteristics"]
        verdicts[plan.suffix] = (c["verdict"], c["lower_limit"], c["upper_limit"], round(c["value"], 4))
    assert verdicts[".xlsx"] == verdicts[".csv"]
    assert verdicts[".xlsx"][0] == "reject" and verdicts[".xlsx"][1:3] == (1.98, 2.02)


@pytest.mark.parametrize("text, value", [("8,5", 8.5), ("-0,1", -0.1), ("0,020", 0.02), ("12,5", 12.5),
                                         ("1,9805", 1.9805), ("1234,567", 1234.567), ("−0,05", -0.05)])
def test_unambiguous_decimal_commas_are_read(tmp_path, text, value):
    p = read_csv(_write(tmp_path, f'id,characteristic,features,nominal,lower,upper,datum\n1,distance,Face1;Face2,'
                                  f'"{text}",,,\n'))
    assert p.characteristics[0].nominal == pytest.approx(value)


@pytest.mark.parametrize("text", ["1,980", "-1,980", "12,500", "999,999"])
def test_a_comma_that_may_separate_thousands_is_refused(tmp_path, text):
    with pytest.raises(InputError) as err:
        read_csv(_write(tmp_path, f'id,characteristic,features,nominal,lower,upper,datum\n1,distance,Face1;Face2,'
                                  f'"{text}",,,\n'))
    assert "row 2, column 'nominal': ambiguous number" in str(err.value) and text in str(err.value)


def test_blank_header_cells(tmp_path):
    """A blank header cell was a traceback; an unnamed extra column is ignored, an unnamed required one missing."""
    import openpyxl

    wb = openpyxl.Workbook()
    ws = wb.active
    ws.append(["id", "characteristic", None, "features", "nominal", "lower", "upper", "datum"])
    ws.append(["PIN1", "diameter", "note", "Face7", 2, -0.02, 0.02, None])
    wb.save(str(tmp_path / "extra.xlsx"))
    assert read_xlsx(tmp_path / "extra.xlsx").characteristics[0].upper == 0.02
    ws.cell(row=1, column=7).value = None
    wb.save(str(tmp_path / "blank.xlsx"))
    with pytest.raises(InputError, match=r"blank\.xlsx: row 1, column 'upper': missing column upper"):
        read_xlsx(tmp_path / "blank.xlsx")


@pytest.mark.parametrize("body, words", [("", "only the header row"), ("# a comment\n\n", "only the header row"),
                                         ("A,datum,Face3,,,,\n", "only 1 datum row")])
def test_a_protocol_without_characteristics_is_refused(tmp_path, body, words):
    path = _write(tmp_path, "id,characteristic,features,nominal,lower,upper,datum\n" + body)
    with pytest.raises(InputError) as err:
        read_csv(path)
    assert str(err.value) == f"no characteristics in {path} ({words})"
    with pytest.raises(InputError, match="no characteristics in"):
        read_xlsx(_xlsx(tmp_path / "h.xlsx", []))


def test_csv_export_quotes_formula_text_and_reads_it_back(tmp_path):
    """#16.11: a protocol CSV written by voxinspect carries no live formula (OWASP prefix on text cells), and
    reading it back gives the same ids."""
    plan = Plan("csv", "mm", (Characteristic("=1+2", "diameter", ("Face7",), 2.0, -0.02, 0.02),
                              Characteristic("@D2", "diameter", ("Face8",), 2.0, -0.02, 0.02)), ())
    path = write_csv(plan, tmp_path / "p.csv")
    text = path.read_text()
    assert "'=1+2" in text and "'@D2" in text and ",-0.02," in text  # numbers stay numbers
    assert not any(line.startswith(("=", "@", "+")) for line in text.splitlines())
    back = read_csv(path)
    assert [c.id for c in back.characteristics] == ["=1+2", "@D2"]
    assert back.characteristics[0].lower == -0.02
