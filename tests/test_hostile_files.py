"""Hostile outputs, names and faults: every result file is checked before the work, written whole or not at
all, never replaces an input, never carries a live formula; a batch survives odd ids, a locked or foreign
history database, a full disk and the death of its parent process.

The hostile files are made here (tmp_path); the scans are small virtual scans of the latching lever
(spacing 0.3 mm, ~10^4 points), inspected for real. Table-style tests grow with every bad output found later.
"""

from __future__ import annotations

import csv
import hashlib
import importlib.util
import json
import os
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
import zipfile
from pathlib import Path

import pytest

from freecad_voxinspect import cli
from freecad_voxinspect.pipeline.batch import run_batch
from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.common.outputs import (
    OutputError,
    atomic_write,
    check_output,
    csv_text,
    display_text,
    write_text,
    xml_text,
)

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("vx_batch_cases_hostile", REPO / "tests" / "test_batch.py")
cases = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cases)

SPACING = 0.3


def sha(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def voxinspect(*args, timeout=120, **kw) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "freecad_voxinspect", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=REPO, **kw)


def one_line_error(err: str, command: str) -> str:
    """The single error line of a refused command (no traceback, nothing else on stderr)."""
    lines = [line for line in err.strip().splitlines() if line.strip()]
    assert "Traceback" not in err, err
    assert len(lines) == 1, err
    assert lines[0].startswith(f"voxinspect {command}: error:"), err
    return lines[0]


#: fixtures of this module that need FreeCAD (conftest marks the tests using them ``freecad``)
FREECAD_FIXTURES = ("lever",)


@pytest.fixture(scope="module")
def lever(tmp_path_factory):
    """The lever STEP, the 7-characteristic protocol and two cavities (cavity_4 has the Ø1.95 pin)."""
    return cases.make_cavity_set(tmp_path_factory.mktemp("hostile"), cavities=["cavity_1", "cavity_4"],
                                 spacing=SPACING)


def plan_with_id(lever, tmp_path: Path, old: str, new: str) -> Path:
    """The protocol with characteristic ``old`` renamed ``new`` (written with the csv module: any text)."""
    with Path(lever["plan"]).open(newline="") as fh:
        rows = list(csv.reader(fh))
    for r in rows[1:]:
        if r[0] == old:
            r[0] = new
    path = tmp_path / "hostile_plan.csv"
    with path.open("w", newline="", encoding="utf-8") as fh:
        csv.writer(fh).writerows(rows)
    return path


# ---- 10, 12: every command refuses an output that is an input, a folder, a device or under a file ----

def _cases(lever, tmp: Path) -> list:
    d = lever["dir"]
    step, plan, scan = d / "latching_lever.step", d / "plan.csv", d / "cavity_1.ply"
    folder = tmp / "a_folder"
    folder.mkdir(exist_ok=True)
    a_file = tmp / "a_file.txt"
    a_file.write_text("a file, not a folder\n")
    batch_dir = tmp / "batch_out"
    (batch_dir / "summary.csv").mkdir(parents=True, exist_ok=True)  # a folder where summary.csv goes
    batch = ["batch", "--cad", step, "--plan", plan, "--scans", scan, "--no-progress"]
    full = "/dev/full"
    return [
        # (case, argv, text expected in the error line, the path the line must name)
        ("segment over its scan", ["segment", scan, "--out", scan, "--quiet"], "is an input", scan),
        ("segment labels = out", ["segment", scan, "--out", tmp / "s.npy", "--labels-out", tmp / "s.npy", "--quiet"],
         "two output options", tmp / "s.npy"),
        ("segment into a folder", ["segment", scan, "--out", folder, "--quiet"], "is a folder", folder),
        ("segment to /dev/full", ["segment", scan, "--out", full, "--quiet"], "not a regular file", full),
        ("segment under a file", ["segment", scan, "--out", a_file / "s.json", "--quiet"], "not a folder", a_file),
        ("inspect over its plan", ["inspect", "--cad", step, "--scan", scan, "--plan", plan, "--out", plan, "--quiet"],
         "is an input", plan),
        ("inspect csv over its scan", ["inspect", "--cad", step, "--scan", scan, "--plan", plan, "--out",
                                       tmp / "r.json", "--csv", scan, "--quiet"], "is an input", scan),
        ("inspect out = csv", ["inspect", "--cad", step, "--scan", scan, "--out", tmp / "r.json", "--csv",
                               tmp / "r.json", "--quiet"], "two output options", tmp / "r.json"),
        ("inspect to /dev/full", ["inspect", "--cad", step, "--scan", scan, "--out", full, "--quiet"],
         "not a regular file", full),
        ("pmi over its CAD", ["pmi", step, "--out", step, "-q"], "is an input", step),
        ("pmi protocol over its plan", ["pmi", step, "--plan", plan, "--csv", plan, "-q"], "is an input", plan),
        ("pmi qif into a folder", ["pmi", step, "--qif", folder, "-q"], "is a folder", folder),
        ("plan over its CAD", ["plan", "--cad", step, "--cavities", "1", "--out", step, "--quiet"], "is an input", step),
        ("plan program to /dev/full", ["plan", "--cad", step, "--cavities", "1", "--out", tmp / "p.json",
                                       "--program", full, "--quiet"], "not a regular file", full),
        ("scan over its CAD", ["scan", step, "--out", step], "is an input", step),
        ("scan STEP copy over its CAD", ["scan", step, "--out", tmp / "c.ply", "--step-out", step], "is an input",
         step),
        ("scan to /dev/full", ["scan", "builtin:gauge_block", "--out", full], "not a regular file", full),
        ("batch into /dev/full", [*batch, "--out", full], "is a file", full),
        ("batch summary.csv is a folder", [*batch, "--out", batch_dir], "is a folder", batch_dir / "summary.csv"),
        ("batch db over its scan", [*batch, "--out", tmp / "bo", "--db", scan], "is an input", scan),
        ("batch db is /dev/full", [*batch, "--out", tmp / "bo2", "--db", full], "not a regular file", full),
        ("batch db is a folder", [*batch, "--out", tmp / "bo3", "--db", folder], "is a folder", folder),
    ]


def test_refused_outputs_table(lever, tmp_path, capsys):
    """Each bad output: exit 2, one line naming the file, refused before the work, every input unchanged."""
    d = lever["dir"]
    before = {p: sha(p) for p in d.iterdir() if p.is_file()}
    for name, argv, expected, named in _cases(lever, tmp_path):
        t0 = time.monotonic()
        rc = cli.main([str(a) for a in argv])
        err = capsys.readouterr().err
        assert rc == 2, (name, err)
        line = one_line_error(err, argv[0])
        assert expected in line and str(named) in line, (name, line)
        assert time.monotonic() - t0 < 30, name
    assert {p: sha(p) for p in d.iterdir() if p.is_file()} == before
    assert Path("/dev/full").is_char_device()  # still the device, never replaced by a file
    assert not any((tmp_path / n).exists() for n in ("bo", "bo2", "bo3", "r.json", "s.npy", "p.json", "c.ply"))
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary files left


def test_segment_out_equal_to_scan_keeps_the_scan_in_a_real_process(lever, tmp_path):
    """The reported case: ``voxinspect segment scan.ply --out scan.ply`` replaced the scan with JSON."""
    scan = tmp_path / "scan.ply"
    scan.write_bytes(Path(lever["scans"]["cavity_1"]).read_bytes())
    digest = sha(scan)
    r = voxinspect("segment", scan, "--out", scan, "--quiet")
    assert r.returncode == 2
    line = one_line_error(r.stderr, "segment")
    assert str(scan) in line and "refusing to overwrite" in line
    assert sha(scan) == digest
    # a hard link or a different spelling of the same file is the same file
    link = tmp_path / "link.ply"
    os.link(scan, link)
    r = voxinspect("segment", scan, "--out", tmp_path / "." / "link.ply", "--quiet")
    assert r.returncode == 2 and "is an input" in r.stderr and sha(scan) == digest


# ---- 13: atomic writes ----

def test_atomic_write_leaves_the_old_file_or_the_new_one_never_a_part(tmp_path):
    target = tmp_path / "summary.csv"
    target.write_text("old,complete\n")
    with pytest.raises(RuntimeError):
        with atomic_write(target, "w") as fh:
            fh.write("new,half")
            raise RuntimeError("killed mid-write")
    assert target.read_text() == "old,complete\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.csv"]  # the temporary file is gone
    write_text(target, "new,complete\n")
    assert target.read_text() == "new,complete\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.csv"]
    with pytest.raises(OutputError, match="is a folder"):
        check_output(tmp_path, field="--out")


def test_sigkill_during_a_write_never_leaves_a_partial_summary(tmp_path):
    """A writer killed with SIGKILL in the middle of summary.csv: the file is the old one, whole."""
    target = tmp_path / "summary.csv"
    target.write_text("cavity,characteristic\nold,complete\n")
    script = textwrap.dedent(f"""
        import sys, time
        from freecad_voxinspect.common.outputs import atomic_write
        with atomic_write({str(target)!r}, "w") as fh:
            for i in range(137):
                fh.write(f"cavity_{{i}},row\\n")
            fh.flush()
            print("half written", flush=True)
            time.sleep(60)
    """)
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert proc.stdout.readline().strip() == "half written"
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert target.read_text() == "cavity,characteristic\nold,complete\n"
    # the orphaned temporary file is hidden and not named like the result
    assert [p.name for p in tmp_path.iterdir() if not p.name.startswith(".")] == ["summary.csv"]


def test_a_full_disk_during_the_report_leaves_no_partial_pdf_and_the_rest_is_written(lever, tmp_path):
    """The batch under a 60 KB file-size limit (the disk 'fills' while writing report.pdf/html): no partial
    report survives — not even the complete one of an older run — the small outputs and the history are
    written, the failure is one line per output and the exit code 1."""
    d = lever["dir"]
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.pdf").write_bytes(b"%PDF-1.4 an older, complete report\n%%EOF\n")
    (out / "report.html").write_text("<html>an older report</html>")
    limit = 60_000

    def small_disk():
        import resource

        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails with EFBIG
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    r = voxinspect("batch", "--cad", d / "latching_lever.step", "--plan", d / "plan.csv", "--scans",
                   d / "cavity_4.ply", "--out", out, "--workers", "0", "--no-progress", "--date", "2024-05-02",
                   preexec_fn=small_disk, timeout=180)
    assert r.returncode == 1, r.stderr[-3000:]
    assert "Traceback" not in r.stderr
    failed = [line for line in r.stderr.splitlines() if "not written" in line]
    assert failed and all(line.startswith("voxinspect batch: error: ") for line in failed), r.stderr
    assert "report.pdf/report.html not written" in r.stderr and "File too large" in r.stderr
    assert not (out / "report.pdf").exists() and not (out / "report.html").exists()
    assert [p.name for p in out.iterdir() if p.name.startswith(".")] == []
    with (out / "summary.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {(r_["characteristic"], r_["verdict"]) for r_ in rows if r_["verdict"] == "reject"} == {("D1", "reject")}
    for name in ("results.qif", "voxinspect.sqlite", "results/cavity_4.json"):
        assert (out / name).stat().st_size <= limit
    json.loads((out / "results" / "cavity_4.json").read_text())  # whole
    with sqlite3.connect(out / "voxinspect.sqlite") as con:
        assert con.execute("SELECT COUNT(*) FROM campaign").fetchone()[0] == 1


# ---- 11: formula injection ----

@pytest.mark.parametrize("text, cell", [
    ("=HYPERLINK(\"http://x\",\"y\")", "'=HYPERLINK(\"http://x\",\"y\")"), ("+1+2", "'+1+2"), ("-2+3", "'-2+3"),
    ("@SUM(A1)", "'@SUM(A1)"), ("\t=1", "'\t=1".replace("\t", " ")), ("\r=1", "' =1"), ("D1", "D1"),
    ("", ""), ("1,5", "1,5")])
def test_csv_text_cells_never_start_a_formula(text, cell):
    assert csv_text(text) == cell


def test_formula_ids_are_inert_in_summary_results_csv_and_xlsx(lever, tmp_path):
    from freecad_voxinspect.cli.inspect import write_csv

    d = lever["dir"]
    plan = plan_with_id(lever, tmp_path, "D1", "=1+2")
    scan = tmp_path / "@cavity.ply"  # the cavity name is the file stem
    scan.write_bytes(Path(lever["scans"]["cavity_4"]).read_bytes())
    res = run_batch(d / "latching_lever.step", plan, [scan], tmp_path / "out", workers=0, date="2024-05-02")
    assert res.failed == () and res.summary.rejected("@cavity") == {"=1+2"}  # the ids work as ids
    with (tmp_path / "out" / "summary.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    body = rows[1:]
    assert {r[0] for r in body} == {"'@cavity"}
    d1 = next(r for r in body if r[1] == "'=1+2")
    assert d1[5] == "reject" and float(d1[2]) == pytest.approx(1.95, abs=0.005)  # numbers stay numbers
    assert all(not c.startswith(("=", "+", "@")) for r in body for c in (r[0], r[1], r[5], r[7]))
    # results.csv of `voxinspect inspect`, from the real results of this cavity
    results = json.loads((tmp_path / "out" / "results" / "@cavity.json").read_text())
    write_csv(tmp_path / "results.csv", results)
    with (tmp_path / "results.csv").open(newline="") as fh:
        table = list(csv.DictReader(fh))
    row = next(r for r in table if r["id"] == "'=1+2")
    assert float(row["nominal"]) == 2.0 and float(row["lower"]) == -0.02  # a negative number is not prefixed
    # the XLSX protocol export: text cells, no formula
    assert cli.main(["pmi", str(d / "latching_lever.step"), "--plan", str(plan), "--csv", str(tmp_path / "plan.xlsx"),
                     "-q"]) == 0
    import openpyxl

    ws = openpyxl.load_workbook(tmp_path / "plan.xlsx").active
    cell = next(c for row_ in ws.iter_rows() for c in row_ if c.value == "=1+2")
    assert cell.data_type == "s" and cell.quotePrefix
    assert ws.cell(row=cell.row, column=4).data_type == "n"  # the nominal is still a number
    sheet = zipfile.ZipFile(tmp_path / "plan.xlsx").read("xl/worksheets/sheet1.xml").decode()
    assert "<f>" not in sheet and "1+2" in sheet


# ---- 9: odd ids ----

def test_a_5000_character_id_gives_a_whole_report(lever, tmp_path):
    from freecad_voxinspect.report.qif_results import validate_qif

    d = lever["dir"]
    long_id = "X" * 5000
    res = run_batch(d / "latching_lever.step", plan_with_id(lever, tmp_path, "D1", long_id), [lever["scans"]["cavity_4"]],
                    tmp_path / "out", workers=0, date="2024-05-02")
    assert res.output_errors == {} and res.summary.rejected("cavity_4") == {long_id}
    pdf = res.files["report_pdf"].read_bytes()
    assert pdf.startswith(b"%PDF-") and pdf.rstrip().endswith(b"%%EOF")
    pages = subprocess.run(["pdfinfo", str(res.files["report_pdf"])], capture_output=True, text=True, timeout=60)
    assert pages.returncode == 0 and "Pages:" in pages.stdout
    assert long_id in res.files["report_html"].read_text(encoding="utf-8")  # the page carries the whole id
    assert validate_qif(res.files["results_qif"]) == []  # the package's own QIF 3.0 schemas
    assert long_id in res.files["results_qif"].read_text(encoding="utf-8")
    assert display_text(long_id, 48) == "X" * 47 + "…"


@pytest.mark.parametrize("where, make, field", [
    ("plan id with NUL", lambda lever, tmp: ("plan", plan_with_id(lever, tmp, "D1", "D\x001")), "field 'id'"),
    ("plan id with ESC", lambda lever, tmp: ("plan", plan_with_id(lever, tmp, "H", "H\x1b[31m")), "field 'id'"),
    ("cavity name with a newline", lambda lever, tmp: ("scan", _copy(lever, tmp, "cav\nity.ply")), "field 'scans'"),
    ("cavity name with a tab", lambda lever, tmp: ("scan", _copy(lever, tmp, "cav\tity.ply")), "field 'scans'"),
])
def test_control_characters_in_names_are_refused_before_any_inspection(lever, tmp_path, where, make, field):
    d = lever["dir"]
    kind, path = make(lever, tmp_path)
    plan = path if kind == "plan" else d / "plan.csv"
    scans = [path] if kind == "scan" else [lever["scans"]["cavity_1"]]
    seen = []
    with pytest.raises(InputError) as exc:
        run_batch(d / "latching_lever.step", plan, scans, tmp_path / "out", workers=0,
                  progress=lambda f, stage: seen.append(stage))
    text = str(exc.value)
    assert field in text and "control characters" in text
    assert (str(path) if kind == "plan" else "cav") in text
    assert not any("inspecting" in s for s in seen) and not (tmp_path / "out").exists()


def _copy(lever, tmp: Path, name: str) -> Path:
    p = tmp / name
    p.write_bytes(Path(lever["scans"]["cavity_1"]).read_bytes())
    return p


def test_nul_and_control_characters_from_results_are_valid_xml_and_html(tmp_path):
    """Text that reaches the writers anyway (an error message, a note, a worker's id) is sanitised the same way
    in QIF, HTML and the PDF: U+FFFD for what XML 1.0 forbids."""
    from freecad_voxinspect.report import CavityOutcome, ReportMeta, summarize, write_report
    from freecad_voxinspect.report.qif_results import validate_qif, write_results_qif

    spec = importlib.util.spec_from_file_location("vx_report_cases", REPO / "tests" / "test_report.py")
    rep = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(rep)
    good = rep.results_dict("cavity_1", {"1": 40.0, "2": 2.0, "3": 3.01, "4": 0.01, "5": 90.0})
    for c in good["characteristics"]:
        c["reason"] = "bell\x07 and NUL\x00"
    outs = [CavityOutcome("cavity_1", "c1.ply", good),
            CavityOutcome("cavity_2", "c2.ply", None, "cannot read c2.ply: byte \x00 at offset 3\x1b[0m")]
    s = summarize(outs, part="lever\x00", characteristics=rep.PLAN)
    path = write_results_qif(s, tmp_path / "results.qif", note="note\x0bwith VT", mould="M\x01")
    assert validate_qif(path) == []
    text = path.read_text(encoding="utf-8")
    assert "\x00" not in text and "byte \ufffd at offset 3\ufffd[0m" in text
    files = write_report(s, tmp_path, ReportMeta(note="note\x00"))
    html_text = files["html"].read_text(encoding="utf-8")
    assert "\x00" not in html_text and "\x07" not in html_text
    assert files["pdf"].read_bytes().startswith(b"%PDF-")
    assert xml_text("a\x00b\tc\nd") == "a\ufffdb\tc\nd"


# ---- 9: kill -9 of the batch parent ----

SLOW_MODULE = '''
import os, time
from pathlib import Path

def inspect(cad, scan, plan=None, *, seed=0, progress=None):
    Path(os.environ["VX_MARKS"], f"worker-{os.getpid()}").write_text(str(os.getppid()))
    time.sleep(120)
    raise RuntimeError("not reached")
'''

DRIVER = '''
import sys
from freecad_voxinspect.pipeline.batch import run_batch

if __name__ == "__main__":
    run_batch(sys.argv[1], sys.argv[2], sys.argv[3:5], sys.argv[5], workers=2, inspect_fn="vx_slow:inspect")
'''


def _running(pid: int) -> bool:
    """The process exists and is not a zombie (Linux /proc)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")


def test_kill_9_of_the_batch_parent_ends_its_workers(lever, tmp_path):
    d = lever["dir"]
    (tmp_path / "vx_slow.py").write_text(SLOW_MODULE)
    (tmp_path / "driver.py").write_text(DRIVER)
    marks = tmp_path / "marks"
    marks.mkdir()
    env = dict(os.environ, VX_MARKS=str(marks), PYTHONPATH=os.pathsep.join([str(tmp_path), str(REPO)]))
    proc = subprocess.Popen([sys.executable, str(tmp_path / "driver.py"), str(d / "latching_lever.step"),
                             str(d / "plan.csv"), str(lever["scans"]["cavity_1"]), str(lever["scans"]["cavity_4"]),
                             str(tmp_path / "out")], env=env, cwd=tmp_path, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    workers = []
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and len(list(marks.iterdir())) < 2 and proc.poll() is None:
            time.sleep(0.2)
        assert proc.poll() is None, proc.stderr.read().decode()[-3000:]
        workers = [int(p.name.split("-")[1]) for p in marks.iterdir()]
        assert len(workers) == 2 and all(int((marks / f"worker-{w}").read_text()) == proc.pid for w in workers)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 15
        alive = workers
        while alive and time.monotonic() < deadline:
            alive = [w for w in workers if _running(w)]
            time.sleep(0.2)
        assert alive == [], f"workers {alive} still running after the batch process was killed"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        for w in workers:  # only the processes this test started
            if _running(w):
                os.kill(w, signal.SIGKILL)


# ---- 14: a reused --out, a rerun; 16: --db and --date checked before the work, reason of a failed cavity ----

def test_a_reused_out_holds_only_this_runs_results_and_a_rerun_is_recorded_once(lever, tmp_path, capsys):
    d = lever["dir"]
    step, plan = d / "latching_lever.step", d / "plan.csv"
    out = tmp_path / "out"
    first = run_batch(step, plan, [lever["scans"]["cavity_1"]], out, workers=0, date="2024-05-02")
    assert sorted(p.name for p in (out / "results").iterdir()) == ["cavity_1.json"]
    (out / "results" / "operator notes.txt").write_text("not a result: kept")
    broken = tmp_path / "cavity_9.ply"
    broken.write_text("not a point cloud\n")
    argv = [str(a) for a in ["batch", "--cad", step, "--plan", plan, "--scans", lever["scans"]["cavity_4"], broken,
                             "--out", out, "--workers", "0", "--date", "2024-06-01", "--no-progress"]]
    assert cli.main(argv) == 0
    second = capsys.readouterr()
    assert f"(campaign {first.campaign + 1} in" in second.out, second.err
    # cavity_1 was not given this time: its result of the first run is gone; the failed cavity has none
    assert sorted(p.name for p in (out / "results").iterdir()) == ["cavity_4.json", "operator notes.txt"]
    with (out / "summary.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["cavity"] for r in rows} == {"cavity_4", "cavity_9"}
    failed = [r for r in rows if r["cavity"] == "cavity_9"]
    assert failed and all(r["verdict"] == "not measured" and "cavity_9.ply" in r["reason"] for r in failed)
    assert all(r["reason"] == "" for r in rows if r["cavity"] == "cavity_4" and r["verdict"] in ("accept", "reject"))
    summary_before = (out / "summary.csv").read_bytes()
    assert cli.main(argv) == 0
    rerun = capsys.readouterr()
    assert f"identical to campaign {first.campaign + 1} already in" in rerun.out, rerun.err
    assert "not recorded again" in rerun.out
    assert (out / "summary.csv").read_bytes() == summary_before
    with sqlite3.connect(out / "voxinspect.sqlite") as con:
        assert con.execute("SELECT COUNT(*) FROM campaign").fetchone()[0] == 2
        assert con.execute("SELECT COUNT(*) FROM measurement").fetchone()[0] == 7 + 2 * 7


@pytest.mark.parametrize("case", ["junk db", "foreign db", "locked db", "junk date"])
def test_db_and_date_are_checked_before_any_cavity_is_inspected(lever, tmp_path, case, capsys, monkeypatch):
    from freecad_voxinspect.pipeline import history

    d = lever["dir"]
    db = tmp_path / "history.sqlite"
    extra, expected, locker = ["--db", db], "", None
    if case == "junk db":
        db.write_bytes(b"this is not sqlite at all" * 100)
        expected = "not an SQLite database"
    elif case == "foreign db":
        with sqlite3.connect(db) as con:
            con.execute("CREATE TABLE stuff (a)")
        expected = "not a voxinspect history"
    elif case == "locked db":
        history.check_db(db)
        monkeypatch.setattr(history, "LOCK_TIMEOUT", 0.5)
        locker = subprocess.Popen([sys.executable, "-c", "import sqlite3, sys, time\n"
                                   "con = sqlite3.connect(sys.argv[1], isolation_level=None)\n"
                                   "con.execute('BEGIN EXCLUSIVE'); print('locked', flush=True); time.sleep(60)",
                                   str(db)], stdout=subprocess.PIPE, text=True)
        assert locker.stdout.readline().strip() == "locked"
        expected = "locked by another process"
    else:
        extra, expected = ["--date", "last tuesday"], "not an ISO 8601 date"
    digest = sha(db) if db.exists() else None
    try:
        rc = cli.main([str(a) for a in ["batch", "--cad", d / "latching_lever.step", "--plan", d / "plan.csv",
                                        "--scans", lever["scans"]["cavity_1"], "--out", tmp_path / "out",
                                        "--no-progress", *extra]])
    finally:
        if locker is not None:
            locker.kill()
            locker.wait(timeout=10)
    err = capsys.readouterr().err
    assert rc == 2
    line = one_line_error(err, "batch")
    assert expected in line and (str(db) in line or case == "junk date")
    assert not (tmp_path / "out").exists()  # nothing inspected, nothing written
    assert (sha(db) if db.exists() else None) == digest
