"""``voxinspect batch`` and ``voxinspect history`` as a user runs them: real processes, real files."""

from __future__ import annotations

import csv
import importlib.util
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)

REPO = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("vx_batch_cases", REPO / "tests" / "test_batch.py")
cases = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(cases)


def voxinspect(*args, env=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "freecad_voxinspect", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, cwd=REPO, env=dict(os.environ, **(env or {})))


@pytest.fixture(scope="module")
def lever_set(tmp_path_factory):
    data = cases.make_cavity_set(tmp_path_factory.mktemp("cli"), cavities=["cavity_4", "cavity_5"])
    (data["dir"] / "cavity_9.ply").write_text("not a point cloud\n")
    return data


def test_batch_then_history_across_two_campaigns(lever_set, tmp_path):
    d = lever_set["dir"]
    db = tmp_path / "db" / "moulds.sqlite"
    common = ["batch", "--cad", d / "latching_lever.step", "--plan", d / "plan.csv", "--scans", f"{d}/cavity_*.ply",
              "--workers", "2", "--db", db, "--mould", "M-204"]
    first = voxinspect(*common, "--out", tmp_path / "t0", "--note", "T0 first shots", "--date", "2024-04-02")
    assert first.returncode == 0, first.stderr[-3000:]
    assert "2/3 cavities inspected, 7 characteristics; cavities with rejects: cavity_4, cavity_5" in first.stdout
    assert "cavity cavity_9 failed" in first.stderr and "cavity_9.ply" in first.stderr
    # stderr is a pipe here: one line per stage (no bar, no carriage returns), to the end
    assert "\r" not in first.stderr and "voxinspect batch: finished in" in first.stderr
    out = tmp_path / "t0"
    assert {p.name for p in out.iterdir()} == {"summary.csv", "results", "report.html", "report.pdf", "results.qif"}
    assert db.is_file()  # --db: the history lives elsewhere
    with (out / "summary.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 3 * 7
    rejected = {(r["cavity"], r["characteristic"]) for r in rows if r["verdict"] == "reject"}
    assert rejected == {("cavity_4", "D1"), ("cavity_5", "H")}

    # T1: only the broken scan came back from the toolmaker — nothing inspected (exit 1), still recorded
    second = voxinspect(*common[:6], d / "cavity_9.ply", *common[7:], "--out", tmp_path / "t1",
                        "--note", "T1 after correction", "--date", "2024-05-02", "--no-progress")
    assert second.returncode == 1, second.stderr[-3000:]
    assert "%|" not in second.stderr and "finished in" not in second.stderr  # no progress
    hist = voxinspect("history", "--db", db, "--part", "latching_lever")
    assert hist.returncode == 0, hist.stderr
    text = hist.stdout
    assert "2 campaign(s)" in text and "T0 first shots" in text and "T1 after correction" in text
    lines = text.splitlines()
    d1 = lines.index(next(line for line in lines if line.startswith("characteristic D1 (diameter)")))
    cav4 = next(line for line in lines[d1:] if line.strip().startswith("cavity_4"))
    values = re.findall(r"(\d+\.\d{4}) ✗", cav4)
    assert len(values) == 1 and abs(float(values[0]) - 1.95) < 0.005
    cav9 = next(line for line in lines[d1:] if line.strip().startswith("cavity_9"))
    assert cav9.count("n/m") == 2  # not measured in both campaigns
    only = voxinspect("history", "--db", db, "--part", "latching_lever", "--characteristic", "H",
                      "--cavity", "cavity_5")
    assert only.returncode == 0 and "characteristic H" in only.stdout and "cavity_4" not in only.stdout


def test_user_errors_are_one_line_with_exit_2(lever_set, tmp_path):
    d = lever_set["dir"]
    r = voxinspect("batch", "--cad", tmp_path / "missing.step", "--scans", d / "cavity_1.ply", "--out", tmp_path / "o")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().splitlines()[-1].startswith("voxinspect batch: error:") and "missing.step" in r.stderr
    r = voxinspect("batch", "--cad", d / "latching_lever.step", "--scans", f"{d}/nothing_*.ply",
                   "--out", tmp_path / "o")
    assert r.returncode == 2 and "no scan file matches" in r.stderr and "Traceback" not in r.stderr
    r = voxinspect("batch", "--scans", d / "cavity_1.ply", "--out", tmp_path / "o")
    assert r.returncode == 2 and "--cad" in r.stderr
    r = voxinspect("batch", "--cad", d / "latching_lever.step", "--plan", d / "plan.csv", "--scans", d / "cavity_4.ply",
                   "--out", tmp_path / "o", "--scheduler", "tcp://127.0.0.1:9", "--no-progress",
                   env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"})
    assert r.returncode == 2 and "cannot reach the Dask scheduler tcp://127.0.0.1:9" in r.stderr
    bad_plan = tmp_path / "bad_plan.csv"
    bad_plan.write_text("id,characteristic,features,nominal,lower,upper,datum\nX,diameter,Face99,2,-0.02,0.02,\n")
    r = voxinspect("batch", "--cad", d / "latching_lever.step", "--plan", bad_plan, "--scans", d / "cavity_4.ply",
                   "--out", tmp_path / "o2", "--no-progress")
    assert r.returncode == 2 and "Face99" in r.stderr and "bad_plan.csv" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "o2").exists()  # refused before inspecting anything
    r = voxinspect("history", "--db", tmp_path / "none.sqlite", "--part", "x")
    assert r.returncode == 2 and "no such history database" in r.stderr


def test_every_scan_broken_gives_exit_1_and_still_a_report(lever_set, tmp_path):
    d = lever_set["dir"]
    r = voxinspect("batch", "--cad", d / "latching_lever.step", "--plan", d / "plan.csv", "--scans", d / "cavity_9.ply",
                   "--out", tmp_path / "o", "--no-progress")
    assert r.returncode == 1, r.stderr[-2000:]
    assert "0/1 cavities inspected" in r.stdout and "cavity cavity_9 failed" in r.stderr
    with (tmp_path / "o" / "summary.csv").open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(row["characteristic"], row["verdict"]) for row in rows] == [(p[0], "not measured") for p in cases.PLAN]
    assert (tmp_path / "o" / "report.pdf").stat().st_size > 1000


def test_align_flag_reaches_every_cavity_and_the_summary(lever_set, tmp_path):
    """``--align bestfit`` in 2 worker processes: every cavity's results say it, so does the summary line and the
    report; an unknown value is one line on stderr, exit 2, nothing written."""
    import json

    d = lever_set["dir"]
    r = voxinspect("batch", "--cad", d / "latching_lever.step", "--plan", d / "plan.csv", "--scans",
                   f"{d}/cavity_[45].ply", "--out", tmp_path / "bf", "--workers", "2", "--align", "bestfit",
                   "--no-progress")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "2/2 cavities inspected" in r.stdout and "alignment: bestfit;" in r.stdout
    for cavity in ("cavity_4", "cavity_5"):
        doc = json.loads((tmp_path / "bf" / "results" / f"{cavity}.json").read_text())
        assert doc["alignment"]["method"] == "bestfit"
    assert "alignment:       bestfit" in (tmp_path / "bf" / "report.html").read_text(encoding="utf-8")
    with (tmp_path / "bf" / "summary.csv").open(newline="") as fh:
        rejected = {(row["cavity"], row["characteristic"]) for row in csv.DictReader(fh) if row["verdict"] == "reject"}
    assert rejected == {("cavity_4", "D1"), ("cavity_5", "H")}  # no datums in this plan: the same verdicts

    r = voxinspect("batch", "--cad", d / "latching_lever.step", "--plan", d / "plan.csv", "--scans",
                   d / "cavity_4.ply", "--out", tmp_path / "bad", "--align", "sideways", "--no-progress")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "--align" in lines[0] and "sideways" in lines[0], r.stderr
    assert not (tmp_path / "bad").exists()
