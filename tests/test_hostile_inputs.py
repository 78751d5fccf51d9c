"""Hostile but fair inputs, as a user meets them: every bad file or option gives exit code 2 and ONE line on stderr
naming the file or field — no traceback, no hang, no crash, no output file.

``CASES`` is the table of issue 16 and grows with every bad input found later: a row is (name, how to make the
file(s), the command line, the expected exit code, words the one-line message must hold). Files are made by the
test itself in a fresh folder; ``{d}`` in the command line is that folder, ``{good}`` the folder of the valid
lever STEP / scan / protocol shared by all rows. Every command runs as a real process (a crash of a CAD reader
must not take the test runner with it), bounded in time.
"""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)

REPO = Path(__file__).resolve().parents[1]
CASE_TIMEOUT = 30  # s per case (the CAD reader's own bound is set lower below)
NIST_CTC_01 = REPO.parent / "shared" / "data" / "nist-pmi" / "NIST_CTC_STEP_PMI" / "nist_ctc_01_asme1_ap242-e1.stp"


# ----------------------------------------------------------------------------------------- file makers
def _ply(path: Path, fmt: str, declared: int, points: np.ndarray, props: str | None = None, tail: bytes = b"",
         extra_elements: str = "") -> None:
    props = props if props is not None else "property float x\nproperty float y\nproperty float z\n"
    head = f"ply\nformat {fmt} 1.0\nelement vertex {declared}\n{props}{extra_elements}end_header\n".encode()
    if fmt == "ascii":
        body = "".join(" ".join(f"{v:.5f}" for v in p) + "\n" for p in points).encode()
    else:
        body = points.astype("<f4").tobytes()
    path.write_bytes(head + body + tail)


CLOUD = np.random.default_rng(0).normal(size=(300, 3)) * [10, 5, 2]


def bad_property(d: Path, good: Path):
    _ply(d / "bad.ply", "ascii", 300, CLOUD, props="property float x\nproperty float y\nproperty\n")


def short_header_ascii(d: Path, good: Path):
    _ply(d / "bad.ply", "ascii", 250, CLOUD)


def short_header_binary(d: Path, good: Path):
    _ply(d / "bad.ply", "binary_little_endian", 250, CLOUD)


def decimal_comma_mixed(d: Path, good: Path):
    (d / "bad.xyz").write_text("".join(f"{x:.3f},{y:.3f} {z:.3f}".replace(".", ",", 1) + "\n" for x, y, z in CLOUD))


def bad_e57(d: Path, good: Path):
    (d / "bad.e57").write_bytes(b"ASTM-E57 but not really" * 200)


def blob(d: Path, good: Path):
    from freecad_voxinspect.cloud.io import write_cloud

    rng = np.random.default_rng(1)
    write_cloud(d / "blob.ply", 5.0 + rng.integers(0, 2, size=(2000, 3)) * 1e-9)


def _protocol(d: Path, rows: str, name: str = "p.csv"):
    (d / name).write_text("id,characteristic,features,nominal,lower,upper,datum\n" + rows, encoding="utf-8")


def thousands_comma(d: Path, good: Path):
    _protocol(d, 'PIN1,diameter,Face7,"1,980",-0.02,0.02,\n')


def header_only(d: Path, good: Path):
    _protocol(d, "")


def xlsx_formula_sum(d: Path, good: Path):
    import openpyxl

    wb = openpyxl.Workbook()
    ws = wb.active
    ws.title = "protocol"
    ws.append(["id", "characteristic", "features", "nominal", "lower", "upper", "datum"])
    ws.append(["PIN1", "diameter", "Face7", 2, -0.02, "=SUM(H2:H3)", None])
    wb.save(str(d / "p.xlsx"))


def xlsx_blank_header(d: Path, good: Path):
    import openpyxl

    wb = openpyxl.Workbook()
    ws = wb.active
    ws.append(["id", "characteristic", "features", "nominal", "lower", None, "datum"])
    ws.append(["PIN1", "diameter", "Face7", 2, -0.02, 0.02, None])
    wb.save(str(d / "p.xlsx"))


def _lever_text(good: Path) -> str:
    return (good / "lever.step").read_text()


def dangling(d: Path, good: Path):
    text = _lever_text(good)
    head, sep, rest = text.partition("ADVANCED_FACE('',(")
    (d / "bad.step").write_text(head + sep + "#999999" + rest[rest.index(")"):])


def truncated(d: Path, good: Path):
    text = _lever_text(good)
    cut = text[: text.rindex(";", 0, len(text) // 2) + 1]
    (d / "bad.step").write_text(cut + "\nENDSEC;\nEND-ISO-10303-21;\n")


def nested(d: Path, good: Path):
    text = _lever_text(good)
    i = text.index("DATA;") + 5
    (d / "bad.step").write_text(text[:i] + "\n#999999 = CARTESIAN_POINT(''," + "(" * 200_000 + ")" * 200_000
                                + ");" + text[i:])


def pmi_syntax(d: Path, good: Path):
    if not NIST_CTC_01.is_file():
        pytest.skip("the NIST PMI files are not in ../shared/data")
    text = NIST_CTC_01.read_text(encoding="latin-1")
    assert "#58=TOLERANCE_VALUE(#72,#71);" in text
    (d / "bad.stp").write_text(text.replace("#58=TOLERANCE_VALUE(#72,#71);", "#58=TOLERANCE_VALUE(#72,#71 @@);"),
                               encoding="latin-1")


def pmi_semantics(d: Path, good: Path):
    if not NIST_CTC_01.is_file():
        pytest.skip("the NIST PMI files are not in ../shared/data")
    text = NIST_CTC_01.read_text(encoding="latin-1")
    (d / "bad.stp").write_text(text.replace("#58=TOLERANCE_VALUE(#72,#71);", "#58=TOLERANCE_VALUE(#72);"),
                               encoding="latin-1")


def billion_laughs(d: Path, good: Path):
    xml = '<?xml version="1.0" encoding="utf-8"?>\n<!DOCTYPE lolz [\n<!ENTITY lol "lol">\n'
    prev = "lol"
    for i in range(1, 10):
        xml += f'<!ENTITY lol{i} "' + f"&{prev};" * 10 + '">\n'
        prev = f"lol{i}"
    xml += ('<Document SchemaVersion="4" ProgramVersion="0.20" FileVersion="1"><Properties Count="1">'
            '<Property name="Label" type="App::PropertyString"><String value="&lol9;"/></Property></Properties>'
            '<Objects Count="0"></Objects><ObjectData Count="0"></ObjectData></Document>\n')
    with zipfile.ZipFile(d / "bad.FCStd", "w") as z:
        z.writestr("Document.xml", xml)


def nothing(d: Path, good: Path):
    pass


# ------------------------------------------------------------------------------------------------ table
@dataclass(frozen=True)
class Case:
    name: str
    make: Callable[[Path, Path], None]  # (the case's folder, the good files' folder)
    argv: tuple
    code: int
    words: tuple


INSPECT = ("inspect", "--cad", "{good}/lever.step", "--scan", "{good}/scan.ply", "--plan", "{good}/p.csv",
           "--out", "{d}/r.json", "--quiet")
SEGMENT = ("segment", "{good}/scan.ply", "--out", "{d}/s.json", "--quiet")
SCAN = ("scan", "builtin:gauge_block", "--out", "{d}/s.ply")
PLAN = ("plan", "--cad", "builtin:gauge_block", "--cavities", "1", "--out", "{d}/p.json", "--quiet")
BATCH = ("batch", "--cad", "{good}/lever.step", "--plan", "{good}/p.csv", "--scans", "{good}/scan.ply",
         "--out", "{d}/batch", "--no-progress")


def _with(base: tuple, **repl) -> tuple:
    """``base`` with the values of some options replaced (``cad="{d}/bad.step"``) or appended (``extra=(…)``)."""
    argv = list(base)
    for opt, value in repl.items():
        if opt == "extra":
            continue
        flag = "--" + opt.replace("_", "-")
        if flag in argv:
            argv[argv.index(flag) + 1] = value
        else:
            argv[1] = value  # the positional input of segment / scan / pmi
    return tuple(argv) + tuple(repl.get("extra", ()))


CASES = [
    # 5: every numeric option is validated (finite, sign, range) by one rule
    Case("inspect --instrument-u nan", nothing, _with(INSPECT, extra=("--instrument-u", "nan")), 2,
         ("--instrument-u", "finite")),
    Case("inspect --instrument-u -0.001", nothing, _with(INSPECT, extra=("--instrument-u", "-0.001")), 2,
         ("--instrument-u", "≥ 0")),
    Case("inspect --edge-margin -1", nothing, _with(INSPECT, extra=("--edge-margin", "-1")), 2,
         ("--edge-margin", "≥ 0")),
    Case("inspect --seed -1", nothing, _with(INSPECT, extra=("--seed", "-1")), 2, ("--seed",)),
    Case("segment --l2 inf", nothing, _with(SEGMENT, extra=("--l2", "inf")), 2, ("--l2", "finite")),
    Case("segment --l2 1", nothing, _with(SEGMENT, extra=("--l2", "1")), 2, ("--l2", "< 1")),
    Case("segment --bins 1", nothing, _with(SEGMENT, extra=("--bins", "1")), 2, ("--bins", "between 2")),
    Case("segment --voxels 3x3x3", nothing, _with(SEGMENT, extra=("--voxels", "3x3x3")), 2,
         ("--voxels", "powers of two")),
    Case("scan --spacing 0", nothing, _with(SCAN, extra=("--spacing", "0")), 2, ("--spacing", "> 0")),
    Case("scan --spacing nan", nothing, _with(SCAN, extra=("--spacing", "nan")), 2, ("--spacing", "finite")),
    Case("scan --sigma -0.004", nothing, _with(SCAN, extra=("--sigma", "-0.004")), 2, ("--sigma", "≥ 0")),
    Case("scan --outliers 1.5", nothing, _with(SCAN, extra=("--outliers", "1.5")), 2, ("--outliers", "< 1")),
    Case("scan --max-incidence 0", nothing, _with(SCAN, extra=("--max-incidence", "0")), 2,
         ("--max-incidence", "> 0")),
    Case("plan --cavities 0", nothing, _with(PLAN, extra=("--cavities", "0")), 2, ("--cavities", "between 1")),
    Case("plan --samples 10", nothing, _with(PLAN, extra=("--samples", "10")), 2,
         ("--samples", "between 100")),
    Case("plan --count 0", nothing, _with(PLAN, extra=("--count", "0")), 2, ("--count",)),
    Case("batch --workers -1", nothing, _with(BATCH, extra=("--workers", "-1")), 2, ("--workers",)),
    # 10 / 15 / 16: clouds
    Case("PLY property line without a type", bad_property, _with(SEGMENT, scan="{d}/bad.ply"), 2,
         ("bad.ply", "line 6", "property")),
    Case("PLY ascii header declares fewer vertices", short_header_ascii, _with(SEGMENT, scan="{d}/bad.ply"), 2,
         ("bad.ply", "250 vertices", "lying header")),
    Case("PLY binary header declares fewer vertices", short_header_binary, _with(SEGMENT, scan="{d}/bad.ply"), 2,
         ("bad.ply", "250 vertices", "lying header")),
    Case("text cloud mixing decimal commas and comma separators", decimal_comma_mixed,
         _with(SEGMENT, scan="{d}/bad.xyz"), 2, ("bad.xyz", "line 1", "ambiguous")),
    Case("bad E57", bad_e57, _with(SEGMENT, scan="{d}/bad.e57"), 2, ("bad.e57", "unreadable E57")),
    Case("a 1e-9 mm blob of points", blob, _with(SEGMENT, scan="{d}/blob.ply"), 2,
         ("blob.ply", "the cloud spans 1e-09 mm")),
    Case("a 1e-9 mm blob of points (inspect)", blob, _with(INSPECT, scan="{d}/blob.ply"), 2,
         ("blob.ply", "the cloud spans 1e-09 mm")),
    # 2 / 10 / 15 / 16: protocols
    Case("protocol '1,980' (decimal or thousands?)", thousands_comma, ("pmi", "{good}/lever.step", "--plan",
         "{d}/p.csv", "--out", "{d}/plan.json"), 2, ("p.csv", "row 2", "column 'nominal'", "ambiguous", "1,980")),
    Case("header-only protocol", header_only, _with(INSPECT, plan="{d}/p.csv"), 2, ("no characteristics in",
                                                                                    "p.csv")),
    Case("XLSX limit: a formula that is not simple arithmetic", xlsx_formula_sum,
         ("pmi", "{good}/lever.step", "--plan", "{d}/p.xlsx", "--out", "{d}/plan.json"), 2,
         ("p.xlsx", "sheet 'protocol'", "row 2", "column 'upper'", "SUM")),
    Case("XLSX with a blank header cell", xlsx_blank_header,
         ("pmi", "{good}/lever.step", "--plan", "{d}/p.xlsx", "--out", "{d}/plan.json"), 2,
         ("p.xlsx", "missing column upper")),
    # 6 / 7 / 10: CAD files
    *[Case(f"STEP with a dangling reference ({cmd[0]})", dangling, _with(cmd, cad="{d}/bad.step"), 2,
           ("bad.step", "refers to #999999")) for cmd in (INSPECT, BATCH, PLAN)],
    Case("STEP with a dangling reference (scan)", dangling, _with(SCAN, cad="{d}/bad.step"), 2,
         ("bad.step", "refers to #999999")),
    Case("STEP with a dangling reference (pmi)", dangling, ("pmi", "{d}/bad.step", "--plan", "{good}/p.csv"), 2,
         ("bad.step", "refers to #999999")),
    *[Case(f"STEP truncated, END re-added ({cmd[0]})", truncated, _with(cmd, cad="{d}/bad.step"), 2,
           ("bad.step", "truncated")) for cmd in (INSPECT, BATCH, PLAN)],
    Case("STEP truncated, END re-added (scan)", truncated, _with(SCAN, cad="{d}/bad.step"), 2,
         ("bad.step", "truncated")),
    Case("STEP truncated, END re-added (pmi)", truncated, ("pmi", "{d}/bad.step", "--plan", "{good}/p.csv"), 2,
         ("bad.step", "truncated")),
    Case("STEP with 200 000 nested parentheses (scan)", nested, _with(SCAN, cad="{d}/bad.step"), 2,
         ("bad.step", "nested more than 100 deep")),
    Case("STEP with 200 000 nested parentheses (inspect)", nested, _with(INSPECT, cad="{d}/bad.step"), 2,
         ("bad.step", "nested more than 100 deep")),
    Case("STEP with 200 000 nested parentheses (pmi)", nested, ("pmi", "{d}/bad.step", "--plan", "{good}/p.csv"),
         2, ("bad.step", "nested more than 100 deep")),
    Case("STEP syntax error in the PMI (pmi)", pmi_syntax, ("pmi", "{d}/bad.stp", "--out", "{d}/plan.json"), 2,
         ("bad.stp", "syntax error", "#58")),
    Case("STEP PMI entity with a missing argument (pmi)", pmi_semantics,
         ("pmi", "{d}/bad.stp", "--out", "{d}/plan.json"), 2, ("bad.stp", "PMI")),
    Case("FCStd with nested XML entities (pmi)", billion_laughs, ("pmi", "{d}/bad.FCStd", "--out", "{d}/p.json"), 2,
         ("bad.FCStd", "Document.xml", "DOCTYPE")),
    Case("FCStd with nested XML entities (inspect)", billion_laughs, _with(INSPECT, cad="{d}/bad.FCStd"), 2,
         ("bad.FCStd", "Document.xml", "DOCTYPE")),
]


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """A valid lever STEP, a valid (if meaningless) cloud and a valid protocol."""
    from freecad_voxinspect.cloud.io import write_cloud
    from freecad_voxinspect.workbench.app.parts import build_part, save_step

    d = tmp_path_factory.mktemp("good")
    save_step(build_part("latching_lever")[0], d / "lever.step")
    write_cloud(d / "scan.ply", CLOUD)
    _protocol(d, "PIN1,diameter,Face7,2,-0.02,0.02,\n")
    return d


def run_cli(argv, env=None) -> subprocess.CompletedProcess:
    env = dict(os.environ, VOXINSPECT_CAD_TIMEOUT="20", **(env or {}))
    return subprocess.run([sys.executable, "-m", "freecad_voxinspect", *argv], capture_output=True, text=True,
                          timeout=CASE_TIMEOUT, cwd=REPO, env=env)


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_hostile_input_is_one_clear_line(case: Case, good: Path, tmp_path: Path):
    d = tmp_path / "case"
    d.mkdir()
    case.make(d, good)
    before = {p.relative_to(d) for p in d.rglob("*")}
    argv = [a.format(d=d, good=good) for a in case.argv]
    proc = run_cli(argv)
    err = proc.stderr.strip()
    assert proc.returncode == case.code, (proc.returncode, err[-2000:])
    assert "Traceback" not in proc.stderr and len(err.splitlines()) == 1, err[-2000:]
    assert err.startswith(f"voxinspect {argv[0]}: error:"), err
    for word in case.words:
        assert word in err, (word, err)
    assert {p.relative_to(d) for p in d.rglob("*")} == before  # no output file, no output folder


# ------------------------------------------------------------------------------ the pieces behind the table
def test_the_guarded_reader_turns_crashes_exits_and_hangs_into_errors(good, tmp_path, monkeypatch):
    """The child read itself, without the text checks in front of it: FreeCAD's Part.read ends the process on a
    dangling face reference (exit 1), OCCT's reader segfaults on deep nesting, a slow read hits the bound."""
    from freecad_voxinspect.common import cadguard
    from freecad_voxinspect.common.errors import InputError

    dangling(tmp_path, good)
    with pytest.raises(InputError, match=r"bad\.step: the CAD reader died on this file without a result "
                                         r"\(exit code 1\)"):
        cadguard.check_in_child(tmp_path / "bad.step", "freecad")
    nested(tmp_path, good)
    with pytest.raises(InputError, match=r"bad\.step: the CAD reader crashed on this file \(SIGSEGV\)"):
        cadguard.check_in_child(tmp_path / "bad.step", "step")
    monkeypatch.setenv("VOXINSPECT_CAD_SPAWN", "1")  # the same through a fresh interpreter (the GUI's way)
    with pytest.raises(InputError, match=r"crashed on this file \(SIGSEGV\)"):
        cadguard.check_in_child(tmp_path / "bad.step", "freecad")
    monkeypatch.setenv(cadguard.TIMEOUT_ENV, "0.01")
    with pytest.raises(InputError, match=r"lever\.step: reading this CAD file took longer than 0\.01 s"):
        cadguard.check_in_child(good / "lever.step", "freecad")
    monkeypatch.setenv(cadguard.TIMEOUT_ENV, "soon")
    with pytest.raises(InputError, match="VOXINSPECT_CAD_TIMEOUT"):
        cadguard.check_in_child(good / "lever.step", "freecad")
    monkeypatch.delenv(cadguard.TIMEOUT_ENV)
    monkeypatch.delenv("VOXINSPECT_CAD_SPAWN")
    cadguard.check_in_child(good / "lever.step", "freecad")  # a good file passes, and is remembered
    assert any(k.startswith("freecad|") and k.endswith(
        f"|{(good / 'lever.step').stat().st_size}|{(good / 'lever.step').stat().st_mtime_ns}")
        for k in cadguard._verified)


def test_step_text_checks(good, tmp_path):
    from freecad_voxinspect.common.errors import InputError
    from freecad_voxinspect.plan.p21 import MAX_DEPTH, P21File

    assert P21File(good / "lever.step").syntax_problem() is None
    assert P21File(good / "lever.step").dangling_references() == []
    dangling(tmp_path, good)
    bad = P21File(tmp_path / "bad.step")
    assert [r for _, r in bad.dangling_references()] == [999999]
    text = (good / "lever.step").read_text()
    for name, change, words in [
            ("chars", ("#12 = CARTESIAN_POINT('',(0.,0.,0.));", "#12 = CARTESIAN_POINT('',(0.,0.,0.)) @@ );"),
             "#12: character '@'"),
            ("paren", ("#13 = DIRECTION('',(0.,0.,1.));", "#13 = DIRECTION('',(0.,0.,1.)));"), "#13: unbalanced"),
            ("junk", ("#13 = DIRECTION('',(0.,0.,1.));", "#13 = DIRECTION('',(0.,0.,1.)); hello"), "outside")]:
        assert change[0] in text
        (tmp_path / f"{name}.step").write_text(text.replace(change[0], change[1]))
        problem = P21File(tmp_path / f"{name}.step").syntax_problem()
        assert problem is not None and words in problem, problem
    # strings may hold anything
    (tmp_path / "str.step").write_text(text.replace("#12 = CARTESIAN_POINT('',", "#12 = CARTESIAN_POINT('@ #77777 (',"))
    p = P21File(tmp_path / "str.step")
    assert p.syntax_problem() is None and p.dangling_references() == []
    # the lazy parser refuses deep nesting instead of recursing, and names the instance
    deep = "#12 = CARTESIAN_POINT(''," + "(" * (MAX_DEPTH + 5) + ")" * (MAX_DEPTH + 5) + ");"
    (tmp_path / "deep.step").write_text(text.replace("#12 = CARTESIAN_POINT('',(0.,0.,0.));", deep))

    with pytest.raises(InputError, match=r"deep\.step: entity #12: parameters nested more than 100 deep"):
        P21File(tmp_path / "deep.step").parts(12)


def test_real_step_files_pass_the_text_checks():
    """No false alarm on the NIST AP203/AP242 files (strings with '#', complex instances, comments)."""
    from freecad_voxinspect.plan.p21 import P21File

    files = sorted(NIST_CTC_01.parent.glob("*.stp"))[:8]
    if not files:
        pytest.skip("the NIST PMI files are not in ../shared/data")
    for f in files:
        p = P21File(f)
        assert p.syntax_problem() is None and p.dangling_references() == [], f.name


def test_fcstd_checks(tmp_path):
    """A real FCStd passes; entity declarations, a broken Document.xml or a non-zip are refused by name."""
    from freecad_voxinspect.common.cadguard import check_fcstd
    from freecad_voxinspect.common.errors import InputError
    from freecad_voxinspect.workbench.app import import_freecad

    FreeCAD = import_freecad()
    import Part

    doc = FreeCAD.newDocument("hostile_ok")
    try:
        doc.addObject("Part::Feature", "Box").Shape = Part.makeBox(1, 2, 3)
        doc.saveAs(str(tmp_path / "ok.FCStd"))
    finally:
        FreeCAD.closeDocument(doc.Name)
    check_fcstd(tmp_path / "ok.FCStd")
    billion_laughs(tmp_path, tmp_path)
    with pytest.raises(InputError, match=r"bad\.FCStd: Document\.xml declares a DOCTYPE"):
        check_fcstd(tmp_path / "bad.FCStd")
    with zipfile.ZipFile(tmp_path / "broken.FCStd", "w") as z:
        z.writestr("Document.xml", "<Document><Objects></Document>")
    with pytest.raises(InputError, match=r"broken\.FCStd: Document\.xml is not well-formed XML"):
        check_fcstd(tmp_path / "broken.FCStd")
    with zipfile.ZipFile(tmp_path / "ext.FCStd", "w") as z:
        z.writestr("Document.xml", '<?xml version="1.0"?><!DOCTYPE d SYSTEM "http://example.invalid/x.dtd">'
                                   "<Document/>")
    with pytest.raises(InputError, match="DOCTYPE"):
        check_fcstd(tmp_path / "ext.FCStd")


def test_api_refuses_nan_or_negative_instrument_uncertainty(part_nominal):
    """The pipeline entry (used by api.inspect and the batch) applies the CLI's rule: a NaN U would make every
    ± U comparison false and accept anything."""
    from freecad_voxinspect.common.errors import InputError
    from freecad_voxinspect.pipeline.inspection import inspect

    lever = part_nominal("latching_lever")
    for kw, field in [({"instrument": float("nan")}, "instrument"), ({"instrument": -0.001}, "instrument"),
                      ({"edge_margin": -1.0}, "edge_margin"), ({"edge_margin": float("inf")}, "edge_margin"),
                      ({"band": 0.0}, "band")]:
        with pytest.raises(InputError, match=f"field '{field}'"):
            inspect(lever, CLOUD, None, **kw)


def test_option_types():
    import argparse

    from freecad_voxinspect.common import options

    f = options.finite_float(0, 1, max_inclusive=False)
    assert f("0") == 0.0 and f("0.5") == 0.5
    for bad in ("nan", "inf", "-inf", "1", "-0.1", "x", ""):
        with pytest.raises(argparse.ArgumentTypeError):
            f(bad)
    n = options.int_range(0, 10)
    assert n("0") == 0 and n("10") == 10
    for bad in ("-1", "11", "1.5", "1e3", "nan"):
        with pytest.raises(argparse.ArgumentTypeError):
            n(bad)
    assert options.seed("4294967295") == 2 ** 32 - 1
    with pytest.raises(argparse.ArgumentTypeError):
        options.seed("4294967296")
    assert options.check_number(3, "x", min=0) == 3.0
    assert "finite" in options.number_problem(float("nan"))
