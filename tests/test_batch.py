"""Batch comparison of the cavities of a mould, end to end with the real inspect pipeline.

The 8-cavity set: virtual scans of the latching lever (σ = 4 µm, random pose per cavity, ~4·10^4 points), each
cavity deformed in CAD coordinates with a known defect — a shrinkage scale, a warped top face, an undersized
pin, an oversized hole — so the rejected characteristics of every cavity are known; plus a broken scan.
``make_cavity_set`` is reused by bench/batch.py.
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

from freecad_voxinspect.pipeline.batch import cavity_seed, resolve_scans, run_batch
from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.report.plots import COLOURS

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = REPO / "tests" / "artifacts" / "batch"
MACRO = REPO / "resources" / "macros" / "VoxInspect_CavityCompare.FCMacro"

#: the protocol: id, characteristic, features, nominal, lower, upper (deviations; zone for flatness)
PLAN = [
    ("L", "distance", "Face1;Face6", 40.0, -0.05, 0.05),
    ("W", "distance", "Face2;Face4", 16.0, -0.05, 0.05),
    ("T", "distance", "Face3;Face5", 2.0, -0.03, 0.03),
    ("D1", "diameter", "Face7", 2.0, -0.02, 0.02),
    ("D2", "diameter", "Face8", 2.0, -0.02, 0.02),
    ("H", "diameter", "Face9", 3.0, -0.04, 0.04),
    ("F", "flatness", "Face3", 0.0, None, 0.05),
]
#: defects per cavity, applied in CAD coordinates: ("scale", s) about the bbox centre; ("warp", face, a):
#: + a·cos(2πx/length) along the face normal (zero mean, flatness 2a); ("diameter", face, Δ): radial Δ/2
DEFECTS = {
    "cavity_1": [],
    "cavity_2": [("scale", 0.996)],                   # L −0.16, W −0.064 out; T, D, H still in
    "cavity_3": [("warp", "Face3", 0.06)],            # flatness ≈ 0.12 > 0.05
    "cavity_4": [("diameter", "Face7", -0.05)],       # pin D1 Ø1.95
    "cavity_5": [("diameter", "Face9", +0.08)],       # hole Ø3.08
    "cavity_6": [("diameter", "Face8", -0.045), ("diameter", "Face9", +0.07)],
    "cavity_7": [],
    "cavity_8": [("scale", 0.998)],                   # L −0.08 out, W −0.032 in
}
TRUTH = {"cavity_1": set(), "cavity_2": {"L", "W"}, "cavity_3": {"F"}, "cavity_4": {"D1"}, "cavity_5": {"H"},
         "cavity_6": {"D2", "H"}, "cavity_7": set(), "cavity_8": {"L"}}


def deform(points_cad: np.ndarray, face_of: np.ndarray, nominal, defects) -> np.ndarray:
    """Apply ``defects`` to CAD-frame points whose true face index (0-based, −1 outlier) is ``face_of``."""
    p = points_cad.copy()
    names = nominal.face_names
    for d in defects:
        if d[0] == "scale":
            c = nominal.bbox.mean(axis=0)
            p = c + (p - c) * d[1]
        elif d[0] == "warp":
            k = names.index(d[1])
            m = face_of == k
            n = np.asarray(nominal.faces[k].params["normal"], dtype=float)
            x0, x1 = nominal.bbox[0, 0], nominal.bbox[1, 0]
            p[m] += np.outer(d[2] * np.cos(2 * math.pi * (p[m, 0] - x0) / (x1 - x0)), n)
        elif d[0] == "diameter":
            k = names.index(d[1])
            m = face_of == k
            a = np.asarray(nominal.faces[k].params["axis"], dtype=float)
            c = np.asarray(nominal.faces[k].params["center"], dtype=float)
            v = p[m] - c
            axial = np.outer(v @ a, a)
            radial = v - axial
            r = np.linalg.norm(radial, axis=1)
            p[m] = c + axial + radial * ((r + d[2] / 2.0) / r)[:, None]
        else:
            raise ValueError(d)
    return p


def write_plan(path: Path) -> Path:
    """The protocol CSV (header id,characteristic,features,nominal,lower,upper,datum)."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "characteristic", "features", "nominal", "lower", "upper", "datum"])
        for cid, kind, feats, nom, lo, hi in PLAN:
            w.writerow([cid, kind, feats, nom, "" if lo is None else lo, hi, ""])
    return path


def make_cavity_set(out: Path, cavities=None, spacing: float = 0.2, seed: int = 0, only_missing: bool = False) -> dict:
    """Write latching_lever.step, plan.csv and one deformed virtual scan per cavity (cavity_N.ply) into ``out``;
    the k-th cavity gets pose seed ``1000·seed + k`` and, if its name is not in DEFECTS, pattern ``k mod 8``."""
    from freecad_voxinspect.cloud.io import write_cloud
    from freecad_voxinspect.workbench.app.parts import build_part, save_step
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    out.mkdir(parents=True, exist_ok=True)
    shape, _ = build_part("latching_lever")
    cad = save_step(shape, out / "latching_lever.step")
    nominal = nominal_from_shape(shape, name="latching_lever")
    plan = write_plan(out / "plan.csv")
    scans = {}
    names = list(DEFECTS) if cavities is None else list(cavities)
    for i, cavity in enumerate(names):
        defects = DEFECTS[cavity if cavity in DEFECTS else f"cavity_{i % 8 + 1}"]
        if only_missing and (out / f"{cavity}.ply").is_file():
            scans[cavity] = out / f"{cavity}.ply"
            continue
        scan = virtual_scan(nominal, spacing=spacing, sigma=0.004, outlier_fraction=0.0015, misalign=True,
                            seed=seed * 1000 + i + 1)
        R, t = scan.transform[:3, :3], scan.transform[:3, 3]
        cad_pts = deform((scan.points - t) @ R, scan.face, nominal, defects)
        scans[cavity] = write_cloud(out / f"{cavity}.ply", cad_pts @ R.T + t)
    return {"cad": cad, "plan": plan, "scans": scans, "dir": out}


@pytest.fixture(scope="module")
def cavity_set(tmp_path_factory):
    data = make_cavity_set(tmp_path_factory.mktemp("cavities"))
    broken = data["dir"] / "cavity_9.ply"
    broken.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 1000\nproperty double x\nend_header\n"
                       b"\x00\x01\x02")  # truncated: a clear read error, not a crash
    data["broken"] = broken
    return data


@pytest.fixture(scope="module")
def batch2(cavity_set, tmp_path_factory):
    """The 8 cavities + the broken scan, 2 worker processes."""
    d = cavity_set["dir"]
    return run_batch(d / "latching_lever.step", d / "plan.csv", str(d / "cavity_*.ply"),
                     tmp_path_factory.mktemp("out2"), workers=2, mould="M-204", note="T0", date="2024-05-02T09:00:00")


def test_rejected_set_of_every_cavity_equals_the_truth(batch2):
    s = batch2.summary
    assert s.cavities == tuple(f"cavity_{i}" for i in range(1, 10))
    for cavity, truth in TRUTH.items():
        assert s.rejected(cavity) == truth, (cavity, [(m.characteristic, m.value, m.verdict)
                                                      for m in s.measurements if m.cavity == cavity])
        assert not [m for m in s.measurements if m.cavity == cavity and m.verdict in ("undecided", "not measured")]
    assert s.characteristic("D1").worst_cavity == "cavity_4"
    assert s.characteristic("H").worst_cavity == "cavity_5"
    assert s.characteristic("F").worst_cavity == "cavity_3"
    assert s.characteristic("L").direction == "-"  # shrinkage: the die must grow
    assert s.worst_cavity == "cavity_2"  # two rejects, 0.16 mm on L


def test_the_broken_scan_is_reported_and_the_batch_goes_on(batch2, cavity_set):
    assert batch2.failed == ("cavity_9",)
    err = batch2.summary.errors["cavity_9"]
    assert "cavity_9.ply" in err
    assert batch2.summary.ranking[-1] == "cavity_9"
    assert all(m.verdict == "not measured" for m in batch2.summary.measurements if m.cavity == "cavity_9")
    assert "cavity_9" in batch2.files["report_html"].read_text(encoding="utf-8")


def test_outputs_in_dir_exactly_as_the_issue_says(batch2):
    from freecad_voxinspect.report.qif_results import validate_qif

    out = batch2.out_dir
    assert {p.name for p in out.iterdir()} == {"summary.csv", "results", "report.html", "report.pdf", "results.qif",
                                               "voxinspect.sqlite"}
    assert sorted(p.name for p in (out / "results").iterdir()) == [f"cavity_{i}.json" for i in range(1, 9)]
    with (out / "summary.csv").open(newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["cavity", "characteristic", "value", "lower_limit", "upper_limit", "verdict", "uncertainty",
                       "reason"]
    assert len(rows) == 1 + 9 * len(PLAN)
    d1 = next(r for r in rows if r[:2] == ["cavity_4", "D1"])
    assert (float(d1[3]), float(d1[4])) == pytest.approx((1.98, 2.02)) and d1[5] == "reject"
    assert float(d1[2]) == pytest.approx(1.95, abs=0.005) and 0 < float(d1[6]) < 0.02
    res = json.loads((out / "results" / "cavity_4.json").read_text())
    assert {"part", "scan", "points", "alignment", "clusters", "characteristics", "timings"} <= set(res)
    assert [c["id"] for c in res["characteristics"]] == [p[0] for p in PLAN]
    assert validate_qif(out / "results.qif") == []  # the package's own XSD copy
    import sqlite3

    with sqlite3.connect(out / "voxinspect.sqlite") as con:
        assert con.execute("SELECT COUNT(*) FROM history WHERE part = 'latching_lever' AND mould = 'M-204'"
                           ).fetchone()[0] == 9 * len(PLAN)


def test_summary_statistics_recomputed_from_the_results_files(batch2):
    out = batch2.out_dir
    results = {p.stem: json.loads(p.read_text()) for p in (out / "results").glob("*.json")}
    for cid, kind, _feats, nom, lo, hi in PLAN:
        rows = {cav: next(c for c in r["characteristics"] if c["id"] == cid) for cav, r in results.items()}
        vals = np.array([rows[c]["value"] for c in sorted(rows)])
        ch = batch2.summary.characteristic(cid)
        s = vals.std(ddof=1)
        assert ch.n == 8
        assert ch.mean == pytest.approx(vals.mean(), abs=1e-12)
        assert ch.std == pytest.approx(s, rel=1e-9)
        assert ch.range == pytest.approx(vals.max() - vals.min(), abs=1e-12)
        if kind == "flatness":
            assert ch.cp is None and ch.cpk == pytest.approx((hi - vals.mean()) / (3 * s))
        else:
            lo_a, hi_a = nom + lo, nom + hi
            assert ch.cp == pytest.approx((hi_a - lo_a) / (6 * s))
            assert ch.cpk == pytest.approx(min(hi_a - vals.mean(), vals.mean() - lo_a) / (3 * s))
        assert set(ch.rejected) == {c for c, r in rows.items() if r["verdict"] == "reject"}
        assert set(ch.accepted) == {c for c, r in rows.items() if r["verdict"] == "accept"}


def _numbers(obj, path=""):
    """{json path: value} of every number in a results dict (timings left out)."""
    out = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            if "timings" not in k:
                out.update(_numbers(v, f"{path}/{k}"))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out.update(_numbers(v, f"{path}/{i}"))
    else:
        out[path] = obj
    return out


def test_workers_1_and_2_and_a_dask_cluster_give_identical_results(batch2, cavity_set, tmp_path):
    """Cavities re-run with 1 worker and on a Dask LocalCluster give the same summary rows (byte for byte) and
    the same results (every number within 1e-9: the inspection itself varies at 1e-12 from run to run)."""
    import distributed

    d = cavity_set["dir"]
    names = ("cavity_4",)
    one = run_batch(d / "latching_lever.step", d / "plan.csv", [cavity_set["scans"][c] for c in names],
                    tmp_path / "w1", workers=1, date="2024-05-02T09:00:00")
    with (batch2.out_dir / "summary.csv").open() as fh:
        lines2 = fh.read().splitlines()
    expected = [lines2[0]] + [line for line in lines2[1:] if line.split(",")[0] in names]
    assert (one.out_dir / "summary.csv").read_text().splitlines() == expected
    for cav in names:
        a = _numbers(json.loads((one.out_dir / "results" / f"{cav}.json").read_text()))
        b = _numbers(json.loads((batch2.out_dir / "results" / f"{cav}.json").read_text()))
        assert a.keys() == b.keys()
        for k in a:
            if isinstance(a[k], float) and isinstance(b[k], float):
                assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-9), (cav, k)
            else:
                assert a[k] == b[k], (cav, k)
    # the same tasks on a Dask cluster (distributed's Executor): same values and verdicts, the broken scan reported
    with distributed.LocalCluster(n_workers=1, processes=False, threads_per_worker=1, dashboard_address=None) as lc:
        dask = run_batch(d / "latching_lever.step", d / "plan.csv", [cavity_set["scans"]["cavity_5"],
                                                                      cavity_set["broken"]],
                         tmp_path / "dask", scheduler=lc.scheduler_address, date="2024-05-02T09:00:00")
    assert dask.failed == ("cavity_9",) and "cavity_9.ply" in dask.summary.errors["cavity_9"]
    rows2 = {(m.cavity, m.characteristic): (m.value, m.verdict) for m in batch2.summary.measurements}
    rowsd = {(m.cavity, m.characteristic): (m.value, m.verdict) for m in dask.summary.measurements
             if m.cavity == "cavity_5"}
    assert len(rowsd) == len(PLAN)
    for k, (value, verdict) in rowsd.items():
        assert verdict == rows2[k][1] and value == pytest.approx(rows2[k][0], abs=1e-9)


def test_the_pdf_report_shows_the_matrix_and_the_plots(batch2):
    import matplotlib.image as mpimg

    png_dir = ARTIFACTS
    png_dir.mkdir(parents=True, exist_ok=True)
    for old in png_dir.glob("report-*.png"):
        old.unlink()
    subprocess.run(["pdftoppm", "-png", "-r", "60", str(batch2.files["report_pdf"]), str(png_dir / "report")],
                   check=True, timeout=60)
    pages = sorted(png_dir.glob("report-*.png"))
    assert len(pages) == 5 + 1 + 1 + 2 + 2  # text, matrix, heat map, 7 bar charts on 2 pages, 2 histogram pages
    matrix = mpimg.imread(pages[5])
    red = np.all(np.abs(matrix[..., :3] * 255 - [214, 39, 40]) <= 12, axis=-1).sum()
    green = np.all(np.abs(matrix[..., :3] * 255 - [46, 158, 68]) <= 12, axis=-1).sum()
    grey = np.all(np.abs(matrix[..., :3] * 255 - [158, 158, 158]) <= 12, axis=-1).sum()
    assert COLOURS["reject"] == "#d62728" and COLOURS["accept"] == "#2e9e44"
    # 9 red cells of 63, 47 green, 7 grey (the broken cavity): the areas follow the counts
    assert red > 0 and green > 0 and grey > 0
    assert 3.0 < green / red < 8.0 and 0.5 < grey / red < 1.2


def test_cavity_seeds_and_scan_resolution(tmp_path, cavity_set):
    assert cavity_seed("cavity_1") == cavity_seed("cavity_1") != cavity_seed("cavity_2")
    assert cavity_seed("cavity_1", seed=1) != cavity_seed("cavity_1")
    assert 0 <= cavity_seed("x") < 2 ** 32
    d = cavity_set["dir"]
    scans = resolve_scans([d / "cavity_2.ply", str(d / "cavity_1*.ply")])
    assert [p.stem for p in scans] == ["cavity_1", "cavity_2"]
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    for sub in ("a", "b"):
        (tmp_path / sub / "cavity_1.ply").write_text("x")
    with pytest.raises(InputError, match="same cavity name 'cavity_1'"):
        resolve_scans(str(tmp_path / "*" / "cavity_1.ply"))
    with pytest.raises(InputError, match="no scan file matches"):
        resolve_scans(str(tmp_path / "nothing_*.ply"))
    with pytest.raises(InputError, match="scan file not found"):
        resolve_scans([tmp_path / "missing.ply"])
    with pytest.raises(InputError, match="CAD file not found"):
        run_batch(tmp_path / "none.step", None, [d / "cavity_1.ply"], tmp_path / "o")
    with pytest.raises(InputError, match="workers"):
        run_batch(d / "latching_lever.step", None, [d / "cavity_1.ply"], tmp_path / "o", workers=-1)


def inspect_or_crash(cad, scan, plan=None, *, seed=0, progress=None):
    """The real inspection, except that a scan named crash_*.ply kills its worker process (as a segfault in a
    native library would)."""
    if Path(scan).name.startswith("crash_"):
        os._exit(139)
    from freecad_voxinspect.pipeline.inspection import inspect_files

    return inspect_files(cad, scan, plan, seed=seed)


def test_a_crashing_worker_only_fails_its_own_cavity(cavity_set, tmp_path):
    d = cavity_set["dir"]
    crash = tmp_path / "crash_cavity.ply"
    crash.write_bytes(cavity_set["broken"].read_bytes())
    seen = []
    res = run_batch(d / "latching_lever.step", d / "plan.csv", [crash, cavity_set["broken"]], tmp_path / "out",
                    workers=2, inspect_fn=inspect_or_crash, progress=lambda f, stage: seen.append((f, stage)))
    assert res.failed == ("cavity_9", "crash_cavity")
    assert "crashed the worker process" in res.summary.errors["crash_cavity"]
    assert "cavity_9.ply" in res.summary.errors["cavity_9"]  # rerun in a fresh process: its own read error
    assert seen[-1][0] == 1.0 and [f for f, _ in seen] == sorted(f for f, _ in seen)
    assert any(stage.startswith("crash_cavity failed") for _, stage in seen)


def test_the_macro_runs_headless_in_freecadcmd(cavity_set, tmp_path):
    from freecad_voxinspect.workbench.app import import_freecad

    d = cavity_set["dir"]
    args = {"cad": str(d / "latching_lever.step"), "plan": str(d / "plan.csv"),
            "scans": [str(d / "cavity_1.ply"), str(d / "cavity_4.ply"), str(cavity_set["broken"])],  # 2 + broken
            "out": str(tmp_path / "macro"), "workers": 2, "mould": "M-204", "note": "macro run",
            "align": "bestfit",
            "date": "2024-05-03T10:00:00"}
    (tmp_path / "args.json").write_text(json.dumps(args))
    env = dict(os.environ, VOXINSPECT_BATCH_JSON=str(tmp_path / "args.json"), HOME=str(tmp_path),
               PYTHONPATH=str(REPO))
    proc = subprocess.run(["freecadcmd", "-c", f"exec(open({str(MACRO)!r}).read())"], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "VoxInspect batch: 2/3 cavities inspected; rejected: cavity_4(1)" in proc.stdout
    assert "alignment: bestfit" in proc.stdout  # the JSON's "align" reached the batch
    assert "cavity cavity_9 failed" in proc.stdout
    out = tmp_path / "macro"
    assert {"summary.csv", "report.pdf", "report.html", "results.qif", "voxinspect.sqlite",
            "latching_lever_cavities.FCStd"} <= {p.name for p in out.iterdir()}
    FreeCAD = import_freecad()
    from freecad_voxinspect.workbench.app import document

    assert json.loads((out / "results" / "cavity_4.json").read_text())["alignment"]["method"] == "bestfit"
    doc = FreeCAD.openDocument(str(out / "latching_lever_cavities.FCStd"))
    try:
        groups = {g.ResultName: g for g in document.result_groups(doc)}
        assert set(groups) == {"cavity_1", "cavity_4"}
        d1 = next(r for r in document.results_of(groups["cavity_4"]) if r.CharacteristicId == "D1")
        assert d1.Verdict == "reject" and d1.Value == pytest.approx(1.95, abs=0.005)
        assert groups["cavity_1"].Worst == "accept"
    finally:
        FreeCAD.closeDocument(doc.Name)


# ------------------------------------------------------------------------------------ --align (#11)

#: datum face B (Face1, the 16 × 2 end face) moulded this much proud in cavity "cavity_b" (as test_align_mode.py)
B_PROUD = 0.06


def datum_plan():
    """POS: position Ø0.05 of pin Face8 to A|B|C (A = Face3, B = Face1, C = Face2); PIN: its diameter."""
    from freecad_voxinspect.plan.model import Characteristic, Datum, Plan

    chars = [Characteristic(id="POS", characteristic="position", features=("Face8",), nominal=0.0, lower=None,
                            upper=0.05, datums=("A", "B", "C")),
             Characteristic(id="PIN", characteristic="diameter", features=("Face7",), nominal=2.0, lower=-0.02,
                            upper=0.02)]
    return Plan("csv", "mm", chars, [Datum("A", ("Face3",)), Datum("B", ("Face1",)), Datum("C", ("Face2",))])


@pytest.fixture(scope="module")
def datum_set(tmp_path_factory):
    """The lever's STEP, the datum plan (plan.json) and two cavities: cavity_a perfect, cavity_b with datum B
    0.06 mm proud (spacing 0.15 mm, σ 4 µm, random poses)."""
    from freecad_voxinspect.cloud.io import write_cloud
    from freecad_voxinspect.cloud.virtualscan import virtual_scan
    from freecad_voxinspect.workbench.app.parts import build_part, save_step
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape

    d = tmp_path_factory.mktemp("datums")
    shape = build_part("latching_lever")[0]
    cad = save_step(shape, d / "latching_lever.step")
    nominal = nominal_from_shape(shape, name="latching_lever")
    datum_plan().write(d / "plan.json")
    for k, cavity in enumerate(("cavity_a", "cavity_b")):
        scan = virtual_scan(nominal, spacing=0.15, sigma=0.004, outlier_fraction=0.0015, misalign=True, seed=40 + k)
        pts = scan.points.copy()
        if cavity == "cavity_b":
            on_b = scan.face == nominal.face_names.index("Face1")
            assert on_b.sum() > 300
            pts[on_b] += B_PROUD * (scan.transform[:3, :3] @ np.array([-1.0, 0.0, 0.0]))  # Face1's normal is −x
        write_cloud(d / f"{cavity}.ply", pts)
    return {"cad": cad, "plan": d / "plan.json", "dir": d}


@pytest.fixture(scope="module")
def by_mode(datum_set, tmp_path_factory):
    """One batch per --align mode: datums in-process, bestfit in 2 worker processes."""
    from freecad_voxinspect.common.vocabulary import ALIGN_MODES

    d = datum_set["dir"]
    return {mode: run_batch(datum_set["cad"], datum_set["plan"], str(d / "cavity_*.ply"),
                            tmp_path_factory.mktemp(f"align_{mode}"), workers=0 if mode == "datums" else 2,
                            date="2024-05-02T09:00:00", align=mode, mould="M-1")
            for mode in ALIGN_MODES}


def test_align_goes_to_every_cavity_and_is_written_in_results_and_summary(by_mode):
    """Every cavity's results.json says the frame it was evaluated in (alignment.method, POS's methods.alignment),
    the BatchResult and the report's header say it too; the proud datum face B rejects POS in its own datum frame
    (value ≈ 2 × 0.06) and not in the best fit of the whole scan, where the pin moves by the lean of the pose only —
    the mode really reached the inspection of each cavity, also in worker processes."""
    for mode, res in by_mode.items():
        assert res.align == mode and res.failed == ()
        for cavity in ("cavity_a", "cavity_b"):
            doc = json.loads((res.out_dir / "results" / f"{cavity}.json").read_text())
            assert doc["alignment"]["method"] == mode and doc["alignment"]["pose"] == "bestfit"
            pos = next(c for c in doc["characteristics"] if c["id"] == "POS")
            assert pos["methods"]["alignment"] == mode
        assert "alignment:       " + mode in res.files["report_html"].read_text(encoding="utf-8")
    pos = {mode: {m.cavity: m for m in res.summary.measurements if m.characteristic == "POS"}
           for mode, res in by_mode.items()}
    assert pos["datums"]["cavity_b"].verdict == "reject"
    assert pos["datums"]["cavity_b"].value == pytest.approx(2 * B_PROUD, abs=0.015)
    assert pos["bestfit"]["cavity_b"].verdict in ("accept", "undecided")
    assert pos["bestfit"]["cavity_b"].value <= 0.6 * pos["datums"]["cavity_b"].value
    for mode in by_mode:
        assert pos[mode]["cavity_a"].verdict == "accept"
        pin = {m.cavity: m for m in by_mode[mode].summary.measurements if m.characteristic == "PIN"}
        assert {c: m.verdict for c, m in pin.items()} == {"cavity_a": "accept", "cavity_b": "accept"}


def test_the_same_scans_in_another_frame_are_another_campaign(datum_set, tmp_path):
    """The history's duplicate check: the same campaign rerun is recognised, the same scans with the other --align
    are a new campaign even when every verdict is the same."""
    args = (datum_set["cad"], datum_set["plan"], datum_set["dir"] / "cavity_a.ply")
    kw = dict(workers=0, date="2024-05-02T09:00:00", db=tmp_path / "h.sqlite")
    first = run_batch(*args, tmp_path / "d1", **kw)
    again = run_batch(*args, tmp_path / "d2", **kw)
    other = run_batch(*args, tmp_path / "b1", align="bestfit", **kw)
    assert {m.verdict for m in first.summary.measurements} == {m.verdict for m in other.summary.measurements} \
        == {"accept"}
    assert again.duplicate and again.campaign == first.campaign
    assert not other.duplicate and other.campaign != first.campaign


def test_an_unknown_align_is_refused_before_any_work(datum_set, tmp_path):
    for bad in ("icp", "", None, "DATUMS"):
        with pytest.raises(InputError, match="unknown alignment"):
            run_batch(datum_set["cad"], datum_set["plan"], datum_set["dir"] / "cavity_a.ply", tmp_path / "o",
                      align=bad)
    assert not (tmp_path / "o").exists()


def inspect_as_datums(cad, scan, plan=None, *, seed=0, progress=None, align="datums"):
    """An inspection function that takes ``align`` but ignores it (always the datum frames)."""
    from freecad_voxinspect.pipeline.inspection import inspect_files

    return inspect_files(cad, scan, plan, seed=seed)


def test_an_inspection_that_cannot_or_does_not_use_the_frame_fails_its_cavity(datum_set, tmp_path):
    """A custom inspection function without ``align`` runs for the default frame (as before) and fails the cavity for
    bestfit; one that takes it but evaluates in another frame fails the cavity: never a datums result reported as a
    bestfit one."""
    scan = datum_set["dir"] / "cavity_a.ply"
    res = run_batch(datum_set["cad"], datum_set["plan"], scan, tmp_path / "no_arg", workers=0,
                    inspect_fn=inspect_or_crash, align="bestfit")
    assert res.failed == ("cavity_a",) and "takes no 'align' argument" in res.summary.errors["cavity_a"]
    res = run_batch(datum_set["cad"], datum_set["plan"], scan, tmp_path / "ignores", workers=0,
                    inspect_fn=inspect_as_datums, align="bestfit")
    assert res.failed == ("cavity_a",)
    assert "'datums' frame, not 'bestfit'" in res.summary.errors["cavity_a"]
    res = run_batch(datum_set["cad"], datum_set["plan"], scan, tmp_path / "default", workers=0,
                    inspect_fn=inspect_or_crash)
    assert res.failed == () and res.align == "datums"
