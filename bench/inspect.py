"""Benchmark of the full inspection, file → results.json (not a test). Target (issue 4): 10^6 points ≤ 5 s.

The latching lever (STEP) and a protocol CSV (pin and hole diameters, thickness, flatness of the top, position of
the pins and the hole relative to A|B|C) are written to bench/out/clouds/; the scans are the cached virtual scans
of bench/common.py at 10^5, 10^6 and 10^7 points (σ = 4 µm, 0.15 % outliers, random pose). Each scan is
inspected in a fresh process (``inspect_files`` + writing results.json exactly as ``voxinspect inspect`` does),
so peak RSS is that inspection's. Reported per scan: the stage times of ``results["timings"]`` (segment,
nominal samples, align, match, measure, total), reading the files (CAD + plan + scan = ``inspect_files`` minus
``inspect``), writing the JSON, file → results.json (in-process), the whole process (interpreter start-up and
imports included), peak RSS, and the verdicts with the largest deviation of a measured size from the true
(= nominal) value. Table on stdout and as markdown in bench/out/inspect.md (raw figures in inspect.json).

    nice -n 5 .venv/bin/python bench/inspect.py [--sizes 1e5,1e6,1e7] [--timeout 1800] [--regenerate]
"""

from __future__ import annotations

import common  # first: it takes bench/ off sys.path (this folder's inspect.py shadows the stdlib)

import argparse
import csv
import json
import sys
import time
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve()
RUNS = common.OUT / "inspect_runs"
PART = "latching_lever"
STAGES = ("segment", "nominal_samples", "align", "match", "measure", "total")
TARGET = {10 ** 6: 5.0}  # points → seconds, file → results.json


def lever_plan_rows(nominal) -> list:
    """Protocol rows for the lever, faces found by geometry: datums A (bottom), B (x = 0), C (y = 0); pin and
    hole diameters, thickness, flatness of the top, position of each pin and of the hole."""
    planes = [f for f in nominal.faces if f.kind == "plane"]
    cyls = [f for f in nominal.faces if f.kind == "cylinder"]

    def plane(normal):
        return max((f for f in planes if np.dot(f.params["normal"], normal) > 0.999), key=lambda f: f.area).name

    pins = sorted((f for f in cyls if f.params["convex"]), key=lambda f: f.params["center"][0])
    holes = [f for f in cyls if not f.params["convex"]]
    top, bottom = plane([0, 0, 1]), plane([0, 0, -1])
    rows = [("A", "datum", bottom, "", "", ""), ("B", "datum", plane([-1, 0, 0]), "", "", ""),
            ("C", "datum", plane([0, -1, 0]), "", "", "")]
    for k, f in enumerate(pins, 1):
        rows.append((f"PIN{k}", "diameter", f.name, round(2 * f.params["radius"], 6), -0.02, 0.02, ""))
    for k, f in enumerate(holes, 1):
        rows.append((f"HOLE{k}", "diameter", f.name, round(2 * f.params["radius"], 6), -0.04, 0.04, ""))
    rows.append(("T", "distance", f"{top};{bottom}", 2.0, -0.03, 0.03, ""))
    rows.append(("FLAT", "flatness", top, 0.0, "", 0.05, ""))
    for k, f in enumerate(pins, 1):
        rows.append((f"POS_PIN{k}", "position", f.name, 0.0, "", 0.05, "A|B|C"))
    for k, f in enumerate(holes, 1):
        rows.append((f"POS_HOLE{k}", "position", f.name, 0.0, "", 0.05, "A|B|C"))
    return [r if len(r) == 7 else r + ("",) for r in rows]


def write_plan(path: Path) -> Path:
    """The protocol CSV (header id,characteristic,features,nominal,lower,upper,datum)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["id", "characteristic", "features", "nominal", "lower", "upper", "datum"])
        w.writerows(lever_plan_rows(common.part_nominal(PART)))
    return path


def worker(argv: list) -> int:
    """``--worker CAD SCAN PLAN RESULTS.json INFO.json``: inspect_files, then write results.json as the CLI does."""
    cad, scan, plan, out, info_path = argv[:5]
    t0 = time.perf_counter()
    from freecad_voxinspect.pipeline.inspection import inspect_files

    t_import = time.perf_counter() - t0
    t1 = time.perf_counter()
    result = inspect_files(cad, scan, plan, seed=0)
    t_inspect_files = time.perf_counter() - t1
    t2 = time.perf_counter()
    Path(out).write_text(json.dumps(result, indent=1, default=float))
    t_write = time.perf_counter() - t2
    info = {"import_s": t_import, "inspect_files_s": t_inspect_files, "write_s": t_write,
            "file_to_results_s": t_inspect_files + t_write}
    Path(info_path).write_text(json.dumps(info, indent=1))
    return 0


def measure(cl: common.Cloud, cad: Path, plan: Path, timeout: float, started: str = "") -> dict:
    stem = f"inspect_{cl.ply.stem}"
    out, info_json = RUNS / f"{stem}_results.json", RUNS / f"{stem}_info.json"
    for p in (out, info_json):
        p.unlink(missing_ok=True)
    run = common.run_measured(common.worker_command(SCRIPT, cad, cl.ply, plan, out, info_json), timeout, RUNS / stem)
    rec = {"part": PART, "target": cl.target, "points": cl.points, "spacing": cl.spacing, "run": started, "ok": run.ok,
           "failure": run.failure(), "process_wall_s": run.wall, "cpu_s": run.cpu, "peak_rss_mb": run.peak_rss_mb,
           "load": common.load_average()}
    if not run.ok or not out.is_file():
        return rec
    info = json.loads(info_json.read_text())
    res = json.loads(out.read_text())
    t = res.get("timings", {})
    rec.update(info, stages={k: t.get(k) for k in STAGES}, read_files_s=info["inspect_files_s"] - t.get("total", 0),
               segment_stages=res.get("segmentation", {}).get("timings"), results=str(out))
    verdicts, worst = {}, 0.0
    for c in res["characteristics"]:
        verdicts[c["verdict"]] = verdicts.get(c["verdict"], 0) + 1
        if c["characteristic"] in ("diameter", "distance") and c["value"] is not None:
            worst = max(worst, abs(c["value"] - c["nominal"]))
    rec["verdicts"] = verdicts
    rec["max_size_error_um"] = 1000 * worst
    rec["characteristics"] = {c["id"]: {"value": c["value"], "verdict": c["verdict"]} for c in res["characteristics"]}
    return rec


HEADERS = ["points", "segment", "nominal samples", "align", "match", "measure", "inspect total", "read files",
           "write json", "file → results.json", "process wall", "CPU", "peak RSS MB", "verdicts", "max size err µm", "runs"]


def rows_of(records: list) -> list:
    rows = []
    for r in records:
        if not r["ok"]:
            rows.append([f"{r['points']:,}"] + ["—"] * 9 + [common.fmt_s(r["process_wall_s"]), common.fmt_s(r["cpu_s"]),
                        common.fmt_mb(r["peak_rss_mb"]), "failed: " + r["failure"][:50], "—",
                        len(r.get("repeats") or [1])])
            continue
        s = r["stages"]
        v = ", ".join(f"{n} {k}" for k, n in sorted(r["verdicts"].items()))
        rows.append([f"{r['points']:,}"] + [common.fmt_s(s.get(k)) for k in STAGES]
                    + [common.fmt_s(r["read_files_s"]), common.fmt_s(r["write_s"]), common.fmt_s(r["file_to_results_s"]),
                       common.fmt_s(r["process_wall_s"]), common.fmt_s(r["cpu_s"]), common.fmt_mb(r["peak_rss_mb"]), v,
                       f"{r['max_size_error_um']:.1f}", len(r.get("repeats") or [1])])
    return rows


def target_lines(records: list) -> list:
    out = []
    for r in records:
        if r["ok"] and r["target"] in TARGET:
            lim = TARGET[r["target"]]
            out.append(f"{r['points']:,} points: file → results.json {r['file_to_results_s']:.2f} s in-process, "
                       f"{r['process_wall_s']:.2f} s as a whole process (target ≤ {lim:g} s) — "
                       + ("met" if r["file_to_results_s"] <= lim else "NOT met")
                       + ("" if r["process_wall_s"] <= lim else " (whole process over the target)"))
    return out


def write_report(records: list, started: str, merge: bool = False) -> str:
    if merge:
        records = common.merge_records(common.OUT / "inspect.json", records)
    rows = rows_of(records)
    md = ["# Inspection benchmark (bench/inspect.py)", "",
          f"Run: {common.runs_line(records)}; at the end: {common.load_average()}. Latching lever (STEP), "
          f"{len(lever_plan_rows(common.part_nominal(PART))) - 3} characteristics from a protocol CSV, "
          "one fresh process per scan. Times in seconds.", "",
          common.markdown_table(HEADERS, rows), "",
          "*segment … total*: `results.json` `timings`. *read files*: CAD + plan + scan (`inspect_files` minus "
          "`inspect`). *file → results.json*: `inspect_files` + writing the JSON, in-process. *process wall*: the "
          "whole `python` process (start-up and imports of FreeCAD/Open3D included). *peak RSS*: `ru_maxrss` of "
          "that process, *CPU* its user + system time. *max size err*: largest |value − nominal| of the diameters and the thickness (the "
          "virtual part is perfect, so this is the measurement error). *runs*: inspections of that scan, the "
          "fastest (file → results.json) shown.", "",
          "## Target (issue 4)", ""] + [f"- {line}" for line in target_lines(records)]
    text = "\n".join(md) + "\n"
    (common.OUT / "inspect.md").write_text(text)
    (common.OUT / "inspect.json").write_text(json.dumps(records, indent=1, default=float))
    return common.text_table(HEADERS, rows)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--worker":
        return worker(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1e5,1e6,1e7", help="scan sizes, e.g. 1e5,1e6")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per inspection")
    ap.add_argument("--regenerate", action="store_true", help="regenerate the cached clouds")
    ap.add_argument("--repeat", type=int, default=1, help="runs per scan; the fastest is kept")
    ap.add_argument("--merge", action="store_true",
                    help="keep the rows of the previous inspect.json for sizes not measured in this run")
    args = ap.parse_args(argv)
    RUNS.mkdir(parents=True, exist_ok=True)
    started = common.machine_line()
    print(started, flush=True)
    cad = common.part_step(PART)
    plan = write_plan(common.CLOUDS / f"{PART}_plan.csv")
    records = []
    for size in common.parse_sizes(args.sizes):
        cl = common.cloud(PART, size, regenerate=args.regenerate)
        print(f"\n{PART}, {cl.points:,} points — {common.load_average()}", flush=True)
        runs = [measure(cl, cad, plan, args.timeout, started) for _ in range(max(1, args.repeat))]
        good = [r for r in runs if r["ok"]]
        rec = min(good, key=lambda r: r["file_to_results_s"]) if good else runs[-1]
        rec["repeats"] = [r.get("file_to_results_s") for r in runs]
        records.append(rec)
        if rec["ok"]:
            s = rec["stages"]
            print("  " + ", ".join(f"{k} {common.fmt_s(s.get(k))}" for k in STAGES)
                  + f"; file → results.json {rec['file_to_results_s']:.2f} s, process {rec['process_wall_s']:.2f} s, "
                  f"RSS {rec['peak_rss_mb']:,.0f} MB, {rec['verdicts']}", flush=True)
        else:
            print(f"  FAILED: {rec['failure']}", flush=True)
        write_report(records, started, args.merge)
    table = write_report(records, started, args.merge)
    if args.merge:
        records = common.merge_records(common.OUT / "inspect.json", records)
    print("\n" + table)
    print("\n" + "\n".join(target_lines(records)))
    print(f"\nmarkdown: {common.OUT / 'inspect.md'}   ({common.load_average()})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
