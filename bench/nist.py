"""Benchmark of the inspection of real PMI (not a test): every NIST AP242 part with semantic PMI, file → results.json.
Target (issue 11): ≤ 30 s per part on this machine for a ~3·10^6-point scan.

Parts: every ``*_ap242-*.stp`` of ``../shared/data/nist-pmi/NIST_CTC_STEP_PMI/`` whose PMI ``read_ap242`` reads as
semantic (files with graphical PMI only, such as ``ftc_08 …-tg``, are listed as skipped with the reader's message).
Scans: a virtual scan of the PERFECT part (σ = 4 µm along the normal, 0.15 % outliers, random rigid pose, seed 7),
the spacing found from a small calibration scan (N ∝ 1/spacing²) so that the cloud holds ~``--size`` points; cached
in ``bench/out/clouds/<file>_<size>.ply`` with a manifest (regenerated when the recipe changes). Each part is
inspected in a fresh process exactly as ``voxinspect inspect --cad PART.stp --scan scan.ply`` (no ``--plan``: the
file's own PMI) does — ``inspect_files`` + writing results.json — so wall time, CPU and peak RSS are that
inspection's. Reported per part: the stage times of ``results["timings"]``, file → results.json (in-process), the
whole process, CPU, peak RSS; the counts of characteristics measured / not measured / accepted / rejected /
undecided / info, how many verdicts are *right* for a perfect part (accept, or info for a basic / reference /
limitless value) and the largest |value − true| of a size (diameter, radius, distance; every instance) in µm,
true being the CAD model's own size where it is a cylinder radius or a plane-to-plane distance, else the PMI nominal (some NIST PMI
nominals are rounded away from the model): the part is perfect, so any reject is a wrong verdict and the size error
is the measurement error.
Table on stdout and as markdown in bench/out/nist.md (raw figures, per-characteristic verdicts, in nist.json).

    nice -n 5 .venv/bin/python bench/nist.py [--size 3e6] [--parts ctc_01,ftc_06] [--timeout 1800] [--regenerate]
"""

from __future__ import annotations

import common  # first: it takes bench/ off sys.path (bench/inspect.py shadows the stdlib)

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve()
RUNS = common.OUT / "nist_runs"
NIST = common.REPO.parent / "shared" / "data" / "nist-pmi" / "NIST_CTC_STEP_PMI"
STAGES = ("screen", "segment", "nominal_samples", "align", "match", "measure", "total")
SIZES = ("diameter", "radius", "distance")
TARGET_S = 30.0  # per part, file → results.json
GENERATOR = "nist virtual_scan v1"  # bump when the cloud recipe changes


def part_files(names: str = "") -> list:
    """The AP242 files of the NIST set (optionally only those whose name contains one of ``names``)."""
    files = sorted(NIST.glob("*_ap242-*.stp"))
    wanted = [w.strip() for w in names.split(",") if w.strip()]
    return [f for f in files if not wanted or any(w in f.name for w in wanted)]


def size_label(n: int) -> str:
    """2000000 → ``2e6``, 2500000 → ``2.5e6`` (file names)."""
    e = int(math.floor(math.log10(n)))
    return f"{n / 10 ** e:g}e{e}"


# ---------------------------------------------------------------------------------------------- workers

def gen_worker(argv: list) -> int:
    """``--gen CAD TARGET PLY MANIFEST``: calibrate the spacing, scan the perfect part, write the PLY + manifest.
    Exit 3 (with the reader's message in the manifest) when the file has no semantic PMI."""
    cad, target, ply, mfile = Path(argv[0]), int(argv[1]), Path(argv[2]), Path(argv[3])
    from freecad_voxinspect.cloud.io import write_cloud
    from freecad_voxinspect.cloud.virtualscan import virtual_scan
    from freecad_voxinspect.common.errors import VoxInspectError
    from freecad_voxinspect.plan.ap242 import read_ap242
    from freecad_voxinspect.workbench.app.shapes import load_nominal

    want = json.loads(mfile.read_text())
    try:
        plan = read_ap242(cad)
    except VoxInspectError as exc:
        mfile.write_text(json.dumps(dict(want, skipped=str(exc)), indent=1))
        return 3
    nominal = load_nominal(cad)
    area = sum(f.area for f in nominal.faces)
    s0 = math.sqrt(area / 30_000)
    n0 = len(virtual_scan(nominal, spacing=s0, sigma=common.SIGMA, outlier_fraction=common.OUTLIERS,
                          seed=common.SEED))
    spacing = round(s0 * math.sqrt(n0 / target), 6)
    t0 = time.perf_counter()
    scan = virtual_scan(nominal, spacing=spacing, sigma=common.SIGMA, outlier_fraction=common.OUTLIERS,
                        seed=common.SEED)
    write_cloud(ply, scan.points)
    mfile.write_text(json.dumps(dict(want, spacing=spacing, points=int(len(scan)), faces=len(nominal.faces),
                                     characteristics=len(plan.characteristics), transform=scan.transform.tolist(),
                                     generated_s=round(time.perf_counter() - t0, 2)), indent=1))
    return 0


def inspect_worker(argv: list) -> int:
    """``--worker CAD SCAN RESULTS.json INFO.json``: inspect_files with the CAD's own PMI, write results.json."""
    cad, scan, out, info_path = argv[:4]
    t0 = time.perf_counter()
    from freecad_voxinspect.pipeline.inspection import inspect_files

    t_import = time.perf_counter() - t0
    t1 = time.perf_counter()
    result = inspect_files(cad, scan, None, seed=0)
    t_inspect_files = time.perf_counter() - t1
    t2 = time.perf_counter()
    Path(out).write_text(json.dumps(result, indent=1, default=float))
    t_write = time.perf_counter() - t2
    Path(info_path).write_text(json.dumps({"import_s": t_import, "inspect_files_s": t_inspect_files,
                                           "write_s": t_write, "file_to_results_s": t_inspect_files + t_write,
                                           "cad_sizes": cad_sizes(cad, result)}, indent=1))
    return 0


def cad_sizes(cad, result: dict) -> dict:
    """``{"ID|FaceA,FaceB": value}``: the CAD model's own size of every measured size instance (after the timed part).
    Some NIST PMI nominals are rounded away from the model (FTC-06 D10: PMI 14.224, model 14.2875 = .5625 in), so the
    measurement error is taken against the model: a diameter / radius of cylinders of one radius, a distance between
    two parallel planes; other instances are left out (their error is taken against the PMI nominal)."""
    from freecad_voxinspect.workbench.app.shapes import load_nominal

    nominal = load_nominal(cad)
    out = {}
    for e in result["characteristics"]:
        if e["characteristic"] not in SIZES:
            continue
        for inst in e.get("instances") or [e]:
            faces = [nominal.face(f) for f in inst.get("features") or ()]
            if not faces or inst.get("value") is None:
                continue
            value = None
            if all(f.kind == "cylinder" for f in faces):
                radii = {round(float(f.params["radius"]), 9) for f in faces}
                if len(radii) == 1:
                    r = radii.pop()
                    value = 2 * r if e["characteristic"] == "diameter" else r
            elif e["characteristic"] == "distance" and len(faces) == 2 and all(f.kind == "plane" for f in faces):
                n1, n2 = (np.asarray(f.params["normal"], float) for f in faces)
                if abs(abs(n1 @ n2) - 1) < 1e-9:
                    value = abs((np.asarray(faces[1].params["point"], float)
                                 - np.asarray(faces[0].params["point"], float)) @ n1)
            if value is not None:
                out[f"{e['id']}|{','.join(inst['features'])}"] = float(value)
    return out


# ---------------------------------------------------------------------------------------------- driver

def cloud(cad: Path, target: int, regenerate: bool, timeout: float) -> dict:
    """The manifest of the cached scan of ``cad`` (generated in a measured worker when missing or stale)."""
    stem = f"{cad.stem}_{size_label(target)}"  # NIST names start with nist_
    ply, mfile = common.CLOUDS / f"{stem}.ply", common.CLOUDS / f"{stem}.json"
    want = {"cad": cad.name, "target": int(target), "sigma": common.SIGMA, "outliers": common.OUTLIERS,
            "seed": common.SEED, "generator": GENERATOR}
    if not regenerate and mfile.is_file():
        meta = json.loads(mfile.read_text())
        if {k: meta.get(k) for k in want} == want and ("skipped" in meta or ply.is_file()):
            return dict(meta, ply=str(ply))
    common.CLOUDS.mkdir(parents=True, exist_ok=True)
    mfile.write_text(json.dumps(want, indent=1))
    print(f"generating {stem} …", flush=True)
    run = common.run_measured([sys.executable, str(SCRIPT), "--gen", cad, target, ply, mfile], timeout,
                              RUNS / f"gen_{stem}")
    meta = json.loads(mfile.read_text())
    if run.returncode == 3 and "skipped" in meta:
        return dict(meta, ply=str(ply))
    if not run.ok or "points" not in meta:
        mfile.unlink(missing_ok=True)
        return dict(want, failed=f"scan generation: {run.failure()}", ply=str(ply))
    print(f"  {meta['points']:,} points (spacing {meta['spacing']} mm) in {meta['generated_s']} s", flush=True)
    return dict(meta, ply=str(ply))


def counts(res: dict, plan_info: dict, cad: dict | None = None) -> dict:
    """Verdict counts, how many are right for a perfect part, and the worst size error (µm, with its id) against the
    CAD model's own size where ``cad`` (:func:`cad_sizes`) has it, else against the PMI nominal."""
    cad = cad or {}
    chars = res["characteristics"]
    c = {v: 0 for v in ("accept", "reject", "undecided", "not measured", "info")}
    for e in chars:
        c[e["verdict"]] = c.get(e["verdict"], 0) + 1
    right = sum(1 for e in chars if e["verdict"] == ("info" if plan_info.get(e["id"]) else "accept"))
    worst, worst_id = 0.0, ""
    for e in chars:
        if e["characteristic"] not in SIZES:
            continue
        for inst in e.get("instances") or [e]:
            if inst.get("value") is None:
                continue
            true = cad.get(f"{e['id']}|{','.join(inst.get('features') or e.get('features') or ())}", e["nominal"])
            if abs(inst["value"] - true) * 1000 > worst:
                worst, worst_id = abs(inst["value"] - true) * 1000, e["id"]
    return {"characteristics": len(chars), "measured": len(chars) - c["not measured"], "not_measured": c["not measured"],
            "accept": c["accept"], "reject": c["reject"], "undecided": c["undecided"], "info": c["info"],
            "right": right, "max_size_error_um": worst, "max_size_error_id": worst_id,
            "rejected": [e["id"] for e in chars if e["verdict"] == "reject"],
            "not_measured_ids": [e["id"] for e in chars if e["verdict"] == "not measured"]}


def measure(cad: Path, meta: dict, timeout: float, started: str) -> dict:
    rec = {"part": cad.stem, "target": meta["target"], "run": started, "load": common.load_average()}
    if "skipped" in meta or "failed" in meta:
        return dict(rec, ok=False, skipped=meta.get("skipped"), failure=meta.get("failed", ""))
    rec.update(points=meta["points"], spacing=meta["spacing"], faces=meta.get("faces"))
    stem = f"inspect_{Path(meta['ply']).stem}"
    out, info_json = RUNS / f"{stem}_results.json", RUNS / f"{stem}_info.json"
    for p in (out, info_json):
        p.unlink(missing_ok=True)
    run = common.run_measured([sys.executable, str(SCRIPT), "--worker", cad, meta["ply"], out, info_json], timeout,
                              RUNS / stem)
    rec.update(ok=run.ok, failure=run.failure(), process_wall_s=run.wall, cpu_s=run.cpu, peak_rss_mb=run.peak_rss_mb)
    if not run.ok or not out.is_file():
        return rec
    from freecad_voxinspect.plan.ap242 import read_ap242

    plan_info = {ch.id: ch.informational for ch in read_ap242(cad).characteristics}
    info = json.loads(info_json.read_text())
    res = json.loads(out.read_text())
    t = res.get("timings", {})
    rec.update(info, stages={k: t.get(k) for k in STAGES}, read_files_s=info["inspect_files_s"] - t.get("total", 0),
               results=str(out), alignment_rms=(res.get("alignment") or {}).get("rms"),
               warnings=res.get("warnings", []), **counts(res, plan_info, info.get("cad_sizes")))
    rec["verdicts"] = {e["id"]: {"characteristic": e["characteristic"], "value": e["value"], "verdict": e["verdict"],
                                 "reason": e.get("reason", "")} for e in res["characteristics"]}
    return rec


HEADERS = ["part", "points", "chars", "measured", "not meas.", "accept", "reject", "undec.", "info", "right",
           "max size err µm", "segment", "align", "match", "measure", "inspect total", "file → results.json",
           "process wall", "CPU", "peak RSS MB"]


def rows_of(records: list) -> list:
    rows = []
    for r in records:
        name = r["part"].replace("nist_", "").replace("_asme1", "")
        if not r.get("ok"):
            why = ("skipped: " + (r.get("skipped") or "")[:60]) if r.get("skipped") else "failed: " + r["failure"][:60]
            rows.append([name, f"{r['points']:,}" if r.get("points") else "—", why] + ["—"] * (len(HEADERS) - 3))
            continue
        s = r["stages"]
        rows.append([name, f"{r['points']:,}", r["characteristics"], r["measured"], r["not_measured"], r["accept"],
                     r["reject"], r["undecided"], r["info"], f"{r['right']}/{r['characteristics']}",
                     f"{r['max_size_error_um']:.1f} ({r['max_size_error_id']})"]
                    + [common.fmt_s(s.get(k)) for k in ("segment", "align", "match", "measure", "total")]
                    + [common.fmt_s(r["file_to_results_s"]), common.fmt_s(r["process_wall_s"]), common.fmt_s(r["cpu_s"]),
                       common.fmt_mb(r["peak_rss_mb"])])
    return rows


def target_lines(records: list) -> list:
    out = []
    for r in records:
        if r.get("ok"):
            met = r["file_to_results_s"] <= TARGET_S
            out.append(f"{r['part']}, {r['points']:,} points: file → results.json {r['file_to_results_s']:.1f} s "
                       f"(target ≤ {TARGET_S:g} s) — {'met' if met else 'NOT met'}; {r['right']}/{r['characteristics']} "
                       f"verdicts right for the perfect part"
                       + (f"; rejected {', '.join(r['rejected'])}" if r["rejected"] else "")
                       + (f"; not measured {', '.join(r['not_measured_ids'])}" if r["not_measured_ids"] else ""))
    return out


def write_report(records: list, merge: bool = False) -> str:
    if merge:
        old = json.loads((common.OUT / "nist.json").read_text()) if (common.OUT / "nist.json").is_file() else []
        now = {r["part"] for r in records}
        records = sorted([r for r in old if r["part"] not in now] + list(records), key=lambda r: r["part"])
    rows = rows_of(records)
    md = ["# NIST AP242 inspection benchmark (bench/nist.py)", "",
          f"Run: {common.runs_line(records)}; at the end: {common.load_average()}. Virtual scans of the perfect parts "
          "(σ 4 µm, 0.15 % outliers, random pose, seed 7) inspected with each file's own PMI (no --plan), one fresh "
          "process per part. Times in seconds.", "",
          common.markdown_table(HEADERS, rows), "",
          "*measured*: verdict other than `not measured`. *right*: accept, or info for a basic / reference / "
          "limitless value — the part is perfect, so every reject is a wrong verdict. *max size err*: largest "
          "|value − true| of a diameter, radius or distance over all instances (the characteristic in brackets), true "
          "= the CAD model's cylinder radius or plane-to-plane distance where it has one, else the PMI nominal. "
          "*segment … inspect total*: `results.json` `timings`. *file → results.json*: `inspect_files` + writing the "
          "JSON, in-process. *process wall*: the whole `python` process (imports of FreeCAD/Open3D included); *CPU* "
          "its user + system time; *peak RSS* its `ru_maxrss`.", "",
          f"## Target (issue 11): ≤ {TARGET_S:g} s per part", ""] + [f"- {line}" for line in target_lines(records)]
    (common.OUT / "nist.md").write_text("\n".join(md) + "\n")
    (common.OUT / "nist.json").write_text(json.dumps(records, indent=1, default=float))
    return common.text_table(HEADERS, rows)


def rescore() -> int:
    """``--rescore``: the counts of every record of nist.json recomputed from its results.json (same run figures)."""
    from freecad_voxinspect.plan.ap242 import read_ap242

    records = json.loads((common.OUT / "nist.json").read_text())
    for r in records:
        if r.get("ok") and Path(r.get("results", "")).is_file():
            cad = NIST / f"{r['part']}.stp"
            res = json.loads(Path(r["results"]).read_text())
            plan_info = {ch.id: ch.informational for ch in read_ap242(cad).characteristics}
            r.update(counts(res, plan_info, cad_sizes(cad, res)))
    print(write_report(records))
    return 0


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--worker":
        return inspect_worker(argv[1:])
    if argv and argv[0] == "--gen":
        return gen_worker(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="3e6", help="points per scan (default 3e6)")
    ap.add_argument("--parts", default="", help="only files whose name contains one of these, e.g. ctc_01,ftc_06")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per generation / inspection")
    ap.add_argument("--regenerate", action="store_true", help="regenerate the cached clouds")
    ap.add_argument("--merge", action="store_true", help="keep the rows of the previous nist.json for other parts")
    ap.add_argument("--rescore", action="store_true",
                    help="recount the verdicts and size errors of the previous nist.json from its results.json files "
                         "(no inspection)")
    args = ap.parse_args(argv)
    if args.rescore:
        return rescore()
    if not NIST.is_dir():
        raise SystemExit(f"{NIST} not found (../shared/data/nist-pmi beside the repository)")
    (target,) = common.parse_sizes(args.size)
    RUNS.mkdir(parents=True, exist_ok=True)
    started = common.machine_line()
    print(started, flush=True)
    records = []
    for cad in part_files(args.parts):
        meta = cloud(cad, target, args.regenerate, args.timeout)
        print(f"\n{cad.stem} — {common.load_average()}", flush=True)
        rec = measure(cad, meta, args.timeout, started)
        records.append(rec)
        if rec.get("ok"):
            s = rec["stages"]
            print("  " + ", ".join(f"{k} {common.fmt_s(s.get(k))}" for k in STAGES)
                  + f"; file → results.json {rec['file_to_results_s']:.1f} s, RSS {rec['peak_rss_mb']:,.0f} MB; "
                  f"{rec['right']}/{rec['characteristics']} right, rejected {rec['rejected']}, "
                  f"not measured {rec['not_measured_ids']}, max size err {rec['max_size_error_um']:.1f} µm", flush=True)
        else:
            print(f"  {'SKIPPED: ' + rec['skipped'] if rec.get('skipped') else 'FAILED: ' + rec['failure']}", flush=True)
        write_report(records, args.merge)
    table = write_report(records, args.merge)
    print("\n" + table)
    print("\n" + "\n".join(target_lines(records)))
    print(f"\nmarkdown: {common.OUT / 'nist.md'}   ({common.load_average()})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
