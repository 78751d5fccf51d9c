"""Benchmark of the voxel segmentation against its peers, measured in the same run (not a test).

Clouds: virtual scans of the flange and the latching lever at 10^5, 10^6 and 10^7 points (σ = 4 µm, 0.15 %
outliers, random pose; cached in bench/out/clouds). Per cloud, each method runs in a fresh process so its wall
time and peak RSS are its own (file in → per-point labels out):

1. voxinspect ``segment(points, seed=0)`` after ``read_cloud``; core time = ``Segmentation.timings["total"]``.
2. CloudCompare's RANSAC shape detection (Debian's ``cloudcompare``, plugin qRANSAC_SD)::

       QT_QPA_PLATFORM=offscreen CloudCompare -SILENT -NO_TIMESTAMP -C_EXPORT_FMT PLY -AUTO_SAVE OFF -O scan.ply
           -RANSAC EPSILON_ABSOLUTE <3σ> BITMAP_EPSILON_ABSOLUTE <3×spacing> SUPPORT_POINTS 200
           ENABLE_PRIMITIVE PLANE CYLINDER OUT_CLOUD_DIR dir

   ``-NO_TIMESTAMP`` (else CloudCompare waits ~0.5 s per saved shape to make unique time-stamped names) and
   ``-C_EXPORT_FMT PLY`` (readable output) change no parameter of the detection. CloudCompare writes one cloud
   per detected shape; its points are mapped back to the input by nearest neighbour (cKDTree; CloudCompare
   stores float32, so the distance is ≤ ~1e-5 mm instead of 0) to get per-point labels (untimed). Core time =
   CloudCompare's own "Processed finished in" of this run minus that of a load-only run (``-O scan.ply``).
   CloudCompare's RANSAC has no seed: its result varies between runs.
3. Open3D plane RANSAC + DBSCAN (a common peer pipeline): repeatedly ``segment_plane`` (distance 3σ, 3-point
   samples, 1000 iterations, ``o3d.utility.random.seed``) on the points not yet taken; the plane's inliers are
   split by DBSCAN (eps 3×spacing, 10 points) into connected pieces, each piece ≥ the minimum support
   (max(200, 0.1 % of N)) becomes a cluster; a plane with no such piece is set aside (its points go to the last
   step) and the search goes on; at most 30 planes. The points left (cylinders, small faces) are DBSCAN'd into
   connected clusters. Core time = the pipeline after ``read_cloud``.

Score: per true face with ≥ 100 points the IoU of its best-matching cluster; mean (and min) IoU over those faces.
Table on stdout and as markdown in bench/out/segment.md (raw figures in bench/out/segment.json).

Real-world clouds (``--real fit4cad,desicos``, read by bench/segment_data.py from ``../shared/data``, cached as
PLY in bench/out/clouds/real): the Fit4CAD test clouds (CAD-sampled, no noise, scored over *every* ground-truth
primitive, points on several primitives left out) and the DESICOS real shell scans (one face: the shell; the
voxinspect row adds the largest cluster's share and radius). Their scale is not the scanner's, so CloudCompare
gets its own default relative tolerance, EPSILON_ABSOLUTE = 0.005 × the largest bounding-box side (the
qRANSAC_SD dialog's default), BITMAP_EPSILON_ABSOLUTE 3 × the median nearest-neighbour spacing, SUPPORT_POINTS
50 (Fit4CAD) / 200 (DESICOS) and all five primitives enabled (plane, sphere, cylinder, cone, torus); Open3D uses
that epsilon as its 3σ.

    nice -n 5 .venv/bin/python bench/segment.py [--sizes 1e5,1e6,1e7] [--parts flange,latching_lever]
                                                [--real fit4cad,desicos] [--skip-peers] [--timeout 900]
                                                [--regenerate]
"""

from __future__ import annotations

import common  # first: it takes bench/ off sys.path (this folder's inspect.py shadows the stdlib)

import argparse
import json
import os
import re
import shutil
import sys
import time
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve()
RUNS = common.OUT / "segment_runs"
CC_SUPPORT = 200
O3D_MAX_PLANES = 30
O3D_ITERATIONS = 1000
O3D_MIN_POINTS = 10  # DBSCAN core-point neighbourhood
TARGETS = {10 ** 6: (1.5, None), 10 ** 7: (15.0, 3072.0)}  # points → (segment s, peak RSS MB) from issue 2


# ---------------------------------------------------------------------------------------------- workers

def open3d_segment(points: np.ndarray, spacing: float, sigma: float, seed: int = 0) -> np.ndarray:
    """The Open3D peer pipeline of the module docstring; per-point labels (-1 = unassigned)."""
    import open3d as o3d

    o3d.utility.random.seed(seed)
    n = len(points)
    labels = np.full(n, -1, dtype=np.int32)
    support = max(CC_SUPPORT, int(0.001 * n))
    eps = 3.0 * spacing
    pool = np.arange(n)               # points still searched for planes
    set_aside = []                    # inliers of planes that gave no connected piece large enough
    next_id = 0
    for _ in range(O3D_MAX_PLANES):
        if len(pool) < support:
            break
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[pool]))
        _, inliers = pc.segment_plane(distance_threshold=3.0 * sigma, ransac_n=3, num_iterations=O3D_ITERATIONS)
        inliers = np.asarray(inliers, dtype=np.int64)
        if len(inliers) < support:
            break
        pieces = np.asarray(pc.select_by_index(inliers).cluster_dbscan(eps=eps, min_points=O3D_MIN_POINTS))
        taken = np.zeros(len(pool), dtype=bool)
        sizes = np.bincount(pieces[pieces >= 0]) if (pieces >= 0).any() else np.zeros(0, np.int64)
        for c in np.flatnonzero(sizes >= support):
            idx = inliers[pieces == c]
            labels[pool[idx]] = next_id
            next_id += 1
            taken[idx] = True
        if not taken.any():
            set_aside.append(pool[inliers])
            taken[inliers] = True
        pool = pool[~taken]
    rest = np.concatenate([pool] + set_aside) if set_aside else pool
    rest = rest[labels[rest] < 0]
    if len(rest) >= O3D_MIN_POINTS:
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[rest]))
        pieces = np.asarray(pc.cluster_dbscan(eps=eps, min_points=O3D_MIN_POINTS))
        if (pieces >= 0).any():
            sizes = np.bincount(pieces[pieces >= 0])
            for c in np.flatnonzero(sizes >= support):
                labels[rest[pieces == c]] = next_id
                next_id += 1
    return labels


def worker(argv: list) -> int:
    """``--worker voxinspect|open3d PLY LABELS.npy OUT.json [SPACING SIGMA SEED]``: read, segment, save labels."""
    tool, ply, labels_path, json_path = argv[:4]
    from freecad_voxinspect.cloud.io import read_cloud

    t0 = time.perf_counter()
    points = read_cloud(ply)
    t_read = time.perf_counter() - t0
    info = {"tool": tool, "points": int(len(points)), "read_s": t_read}
    t1 = time.perf_counter()
    if tool == "voxinspect":
        from freecad_voxinspect.segment.pipeline import segment

        seg = segment(points, seed=0)
        labels = seg.labels
        info["core_s"] = float(seg.timings["total"])
        info["stages"] = {k: round(float(v), 4) for k, v in seg.timings.items()}
        info["voxels"] = [int(k) for k in seg.grid.shape]
        info["clusters"] = len(seg.clusters)
        if seg.clusters:
            big = max(seg.clusters, key=lambda c: len(c.points))
            info["largest"] = {"type": big.type, "share": len(big.points) / max(len(points), 1),
                               "radius": None if big.radius is None else float(big.radius)}
    elif tool == "open3d":
        spacing, sigma, seed = float(argv[4]), float(argv[5]), int(argv[6])
        labels = open3d_segment(points, spacing, sigma, seed)
        info["core_s"] = time.perf_counter() - t1
    else:
        raise SystemExit(f"unknown worker tool {tool}")
    info["read_and_segment_s"] = time.perf_counter() - t0
    np.save(labels_path, np.asarray(labels, dtype=np.int32))
    Path(json_path).write_text(json.dumps(info, indent=1))
    return 0


# ---------------------------------------------------------------------------------------------- measurements

def _result(name: str, run: common.Run, core: float | None, score: common.IoUScore | None, **extra) -> dict:
    return {"method": name, "ok": run.ok and score is not None, "failure": run.failure(), "core_s": core,
            "wall_s": run.wall, "cpu_s": run.cpu, "peak_rss_mb": run.peak_rss_mb,
            "iou_mean": None if score is None else score.mean, "iou_min": None if score is None else score.min,
            "faces": None if score is None else score.faces, "found": None if score is None else score.found,
            "clusters": None if score is None else score.clusters,
            "unassigned": None if score is None else score.unassigned,
            "per_face_iou": None if score is None else score.per_face, "load": common.load_average(), **extra}


def _score(cl: common.Cloud, face: np.ndarray, labels: np.ndarray) -> common.IoUScore:
    """IoU score of ``labels``; real clouds leave out points of several true faces (face -2)."""
    keep = face != -2
    return common.iou_score(face[keep], labels[keep], min_points=int(cl.meta.get("min_points", 100)))


def measure_worker(tool: str, cl: common.Cloud, face: np.ndarray, timeout: float, mem_gb: float | None) -> dict:
    stem = f"{tool}_{cl.ply.stem}"
    labels, info_json = RUNS / f"{stem}_labels.npy", RUNS / f"{stem}.json"
    for p in (labels, info_json):
        p.unlink(missing_ok=True)
    extra = (cl.spacing, cl.meta.get("sigma", common.SIGMA), 0) if tool == "open3d" else ()
    run = common.run_measured(common.worker_command(SCRIPT, tool, cl.ply, labels, info_json, *extra), timeout,
                              RUNS / stem, mem_limit_gb=mem_gb)
    if not run.ok or not labels.is_file():
        return _result(tool, run, None, None)
    info = json.loads(info_json.read_text())
    return _result(tool, run, info["core_s"], _score(cl, face, np.load(labels)),
                   read_and_segment_s=info["read_and_segment_s"], read_s=info["read_s"],
                   stages=info.get("stages"), voxels=info.get("voxels"), largest=info.get("largest"))


_PROCESSED = re.compile(r"Processed finished in\s+([0-9.]+)\s*s")


def cloudcompare_command(ply: Path, out_dir: Path, spacing: float, epsilon: float = 3 * common.SIGMA,
                         support: int = CC_SUPPORT, primitives: tuple = ("PLANE", "CYLINDER")) -> list:
    """The CloudCompare RANSAC command line of the module docstring."""
    return ["CloudCompare", "-SILENT", "-NO_TIMESTAMP", "-C_EXPORT_FMT", "PLY", "-AUTO_SAVE", "OFF", "-O", ply,
            "-RANSAC", "EPSILON_ABSOLUTE", f"{epsilon:.6g}", "BITMAP_EPSILON_ABSOLUTE", f"{3 * spacing:.6g}",
            "SUPPORT_POINTS", str(support), "ENABLE_PRIMITIVE", *primitives, "OUT_CLOUD_DIR", out_dir]


def cloudcompare_labels(points: np.ndarray, out_dir: Path) -> tuple:
    """Per-point labels from CloudCompare's per-shape clouds (nearest input point); (labels, max distance, shapes)."""
    from scipy.spatial import cKDTree

    from freecad_voxinspect.cloud.io import read_cloud

    labels = np.full(len(points), -1, dtype=np.int32)
    files = sorted(out_dir.glob("*.ply"))
    if not files:
        return labels, 0.0, []
    tree = cKDTree(points)
    worst, kinds = 0.0, []
    for i, f in enumerate(files):
        shape_points = read_cloud(f, check=False)
        d, idx = tree.query(shape_points, workers=2)
        worst = max(worst, float(d.max()) if len(d) else 0.0)
        labels[idx] = i
        kinds.append(next((k.lower() for k in ("CYLINDER", "PLANE", "SPHERE", "CONE", "TORUS") if k in f.name), f.name))
    return labels, worst, kinds


def measure_cloudcompare(cl: common.Cloud, face: np.ndarray, timeout: float, mem_gb: float | None) -> dict:
    stem = f"cloudcompare_{cl.ply.stem}"
    out_dir = RUNS / stem
    shutil.rmtree(out_dir, ignore_errors=True)
    out_dir.mkdir(parents=True)
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    if shutil.which("CloudCompare") is None:
        run = common.Run(["CloudCompare"], 127, 0.0, 0.0, False, stderr="CloudCompare not installed "
                         "(apt-get install cloudcompare)")
        return _result("cloudcompare", run, None, None)
    base = common.run_measured(["CloudCompare", "-SILENT", "-AUTO_SAVE", "OFF", "-O", cl.ply], timeout,
                               RUNS / f"{stem}_load", env=env, mem_limit_gb=mem_gb)
    real = {} if "cc_epsilon" not in cl.meta else {
        "epsilon": cl.meta["cc_epsilon"], "support": cl.meta["cc_support"], "primitives": REAL_PRIMITIVES}
    run = common.run_measured(cloudcompare_command(cl.ply, out_dir, cl.spacing, **real), timeout, RUNS / stem,
                              env=env, mem_limit_gb=mem_gb)
    if not run.ok:
        return _result("cloudcompare", run, None, None)
    m, mb = _PROCESSED.search(run.stdout), _PROCESSED.search(base.stdout)
    processed = float(m.group(1)) if m else None
    load = float(mb.group(1)) if mb and base.ok else None
    core = processed - load if processed is not None and load is not None else processed
    from freecad_voxinspect.cloud.io import read_cloud

    labels, worst, kinds = cloudcompare_labels(read_cloud(cl.ply), out_dir)
    np.save(RUNS / f"{stem}_labels.npy", labels)
    return _result("cloudcompare", run, core, _score(cl, face, labels), processed_s=processed,
                   load_only_s=load, load_only_wall_s=base.wall, shapes=kinds, map_max_distance=worst)


# ---------------------------------------------------------------------------------------------- real clouds

REAL_PRIMITIVES = ("PLANE", "SPHERE", "CYLINDER", "CONE", "TORUS")
REAL = common.CLOUDS / "real"


def _segment_data():
    """bench/segment_data.py, loaded by path (see its docstring)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("segment_data", SCRIPT.parent / "segment_data.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def real_clouds(sets: list) -> list:
    """The Fit4CAD / DESICOS clouds as cached PLY + face labels (``common.Cloud``; part = the cloud's name)."""
    from scipy.spatial import cKDTree

    from freecad_voxinspect.cloud.io import write_cloud

    data = _segment_data()
    if not data.available():
        print(f"real clouds skipped: {data.DATA} not found", flush=True)
        return []
    items = []
    if "fit4cad" in sets:
        items += [(name, "fit4cad") for name in data.FIT4CAD_CLOUDS]
    if "desicos" in sets:
        items += [(name, "desicos") for name in data.DESICOS_CLOUDS]
    REAL.mkdir(parents=True, exist_ok=True)
    out = []
    for name, kind in items:
        stem = Path(name).stem
        ply, face_npy = REAL / f"{stem}.ply", REAL / f"{stem}_face.npy"
        if kind == "fit4cad":
            points, face, _ = data.load_fit4cad(name)
            meta = {"min_points": 1, "cc_support": 50}
        else:
            points, radius = data.load_desicos(name)
            face = np.zeros(len(points), dtype=np.int32)
            meta = {"min_points": 100, "cc_support": 200, "reference_radius": radius}
        write_cloud(ply, points)
        np.save(face_npy, face)
        spacing = float(np.median(cKDTree(points).query(points, k=2)[0][:, 1]))
        eps = 0.005 * float(np.max(points.max(axis=0) - points.min(axis=0)))
        meta.update(points=len(points), spacing=spacing, cc_epsilon=eps, sigma=eps / 3, set=kind)
        out.append(common.Cloud(stem, len(points), ply, face_npy, meta))
    return out


# ---------------------------------------------------------------------------------------------- report

NAMES = {"voxinspect": "voxinspect", "cloudcompare": "CloudCompare RANSAC", "open3d": "Open3D RANSAC+DBSCAN"}
HEADERS = ["part", "points", "method", "segment s", "vs voxinspect", "wall s", "vs voxinspect", "CPU s",
           "peak RSS MB", "mean IoU", "min IoU", "faces IoU≥0.95", "clusters", "runs"]
STAGE_NAMES = ("voxelize", "local_fits", "threshold", "plane_clustering", "plane_points", "cylinders", "refine",
               "second_pass", "clusters", "total")


def table_rows(records: list) -> list:
    rows = []
    for rec in records:
        ref = next((r for r in rec["results"] if r["method"] == "voxinspect" and r["ok"]), None)
        for r in rec["results"]:
            name = NAMES[r["method"]]
            if not r["ok"]:
                rows.append([rec["part"], f"{rec['points']:,}", name, "failed", "—", common.fmt_s(r["wall_s"]), "—",
                             common.fmt_s(r.get("cpu_s")), common.fmt_mb(r["peak_rss_mb"]), "—", "—", "—",
                             r["failure"][:60], len(r.get("repeats") or [1])])
                continue
            own = r["method"] == "voxinspect"
            rows.append([rec["part"], f"{rec['points']:,}", name, common.fmt_s(r["core_s"]),
                         "" if own else common.ratio_text(r["core_s"], ref and ref["core_s"]),
                         common.fmt_s(r["wall_s"]), "" if own else common.ratio_text(r["wall_s"], ref and ref["wall_s"]),
                         common.fmt_s(r.get("cpu_s")), common.fmt_mb(r["peak_rss_mb"]), f"{r['iou_mean']:.3f}", f"{r['iou_min']:.3f}",
                         f"{r['found']}/{r['faces']}", r["clusters"], len(r.get("repeats") or [1])])
    return rows


def summary_lines(records: list) -> list:
    """One sentence per cloud: "voxinspect 1.2 s, CloudCompare 14.0 s (11.7× slower), IoU 0.99 vs 0.83"."""
    lines = []
    for rec in records:
        res = {r["method"]: r for r in rec["results"]}
        v = res.get("voxinspect")
        if not v or not v["ok"]:
            lines.append(f"{rec['part']} {rec['points']:,} points: voxinspect failed ({v and v['failure']})")
            continue
        parts = [f"voxinspect {common.fmt_s(v['core_s'])} s"]
        ious = [f"{v['iou_mean']:.3f}"]
        for key in ("cloudcompare", "open3d"):
            r = res.get(key)
            if r is None:
                continue
            if r["ok"]:
                parts.append(f"{NAMES[key]} {common.fmt_s(r['core_s'])} s ({common.ratio_text(r['core_s'], v['core_s'])})")
                ious.append(f"{r['iou_mean']:.3f}")
            else:
                parts.append(f"{NAMES[key]} failed ({r['failure']})")
        lines.append(f"{rec['part']}, {rec['points']:,} points: " + ", ".join(parts) + ", mean IoU "
                     + " vs ".join(ious))
    return lines


def target_lines(records: list) -> list:
    """Issue 2's targets checked on the clouds of this run."""
    out = []
    for rec in records:
        size = rec["target"]
        v = next((r for r in rec["results"] if r["method"] == "voxinspect"), None)
        if v is None or not v["ok"]:
            continue
        if size in TARGETS:
            t_max, rss_max = TARGETS[size]
            ok = v["core_s"] <= t_max and (rss_max is None or v["peak_rss_mb"] <= rss_max)
            out.append(f"{rec['part']} {rec['points']:,}: segment {v['core_s']:.2f} s (target ≤ {t_max:g} s; "
                       f"CPU of the whole process {v['cpu_s']:.2f} s)"
                       + (f", peak RSS {v['peak_rss_mb']:,.0f} MB (target ≤ {rss_max:,.0f} MB)" if rss_max else "")
                       + (" — met" if ok else " — NOT met"))
        for r in rec["results"]:
            if r["method"] != "voxinspect" and r["ok"]:
                faster = v["core_s"] < r["core_s"] and v["wall_s"] < r["wall_s"]
                better = v["iou_mean"] > r["iou_mean"]
                out.append(f"{rec['part']} {rec['points']:,} vs {NAMES[r['method']]}: "
                           f"{'faster' if faster else 'NOT faster'} (segment and wall), "
                           f"{'higher' if better else 'NOT higher'} mean IoU")
    return out


def stage_rows(records: list) -> list:
    """voxinspect's own stage times (``Segmentation.timings``) per cloud."""
    rows = []
    for rec in records:
        v = next((r for r in rec["results"] if r["method"] == "voxinspect" and r["ok"]), None)
        if v and v.get("stages"):
            rows.append([rec["part"], f"{rec['points']:,}", "x".join(str(k) for k in v.get("voxels") or [])]
                        + [common.fmt_s(v["stages"].get(k)) for k in STAGE_NAMES])
    return rows


def write_report(records: list, started: str, args) -> str:
    if args.merge:
        records = common.merge_records(common.OUT / "segment.json", records)
    rows = table_rows(records)
    md = ["# Segmentation benchmark (bench/segment.py)", "",
          f"Run: {common.runs_line(records)}; at the end: {common.load_average()}. Every method in a fresh process "
          "(file → per-point labels), measured in the same run.", "",
          common.markdown_table(HEADERS, rows), "",
          "*segment s*: voxinspect `Segmentation.timings['total']`; CloudCompare its own processing time minus "
          "that of a load-only run; Open3D the pipeline after reading the file. *wall s*: the whole process "
          "(start-up, reading the PLY, segmenting, writing labels or shape clouds). *peak RSS*: `ru_maxrss` of "
          "that process (`os.wait4`); *CPU s*: its user + system time (less sensitive to the machine's load). "
          "*IoU*: per true face with ≥ 100 points the best-matching cluster's IoU."
          + " *runs*: how many runs of that method on that cloud; the fastest (segment s) is shown.", "",
          "## voxinspect stages (s)", "",
          common.markdown_table(["part", "points", "voxels"] + list(STAGE_NAMES), stage_rows(records)), "",
          "## Summary", ""] + [f"- {line}" for line in summary_lines(records)] + [
          "", "## Targets (issue 2)", ""] + [f"- {line}" for line in target_lines(records)] + [
          "", "## Methods", "",
          f"- clouds: virtual scans, σ = {common.SIGMA * 1000:g} µm along the normal, {common.OUTLIERS:.2%} outliers, "
          "random rigid pose, seed " + str(common.SEED) + "; point spacing chosen per part to hit each size.",
          "- CloudCompare " + _cc_version() + ": `" + " ".join(
              str(c) for c in cloudcompare_command(Path("scan.ply"), Path("dir"), 0.0)).replace(
              "BITMAP_EPSILON_ABSOLUTE 0", "BITMAP_EPSILON_ABSOLUTE <3×spacing>") + "` with `QT_QPA_PLATFORM=offscreen`"
          " (no seed: results vary run to run); shape clouds mapped back to the input points by nearest "
          f"neighbour, largest distance {_max_map_distance(records):.1e} mm (float32 rounding).",
          f"- Open3D RANSAC+DBSCAN: iterative `segment_plane` (3σ, {O3D_ITERATIONS} iterations, ≤ {O3D_MAX_PLANES} planes), "
          "DBSCAN (eps 3×spacing) of each plane's inliers into connected pieces ≥ max(200, 0.1 % N) points, "
          "then DBSCAN of the rest.", f"- timeout per peer and cloud {args.timeout:g} s."]
    text = "\n".join(md) + "\n"
    (common.OUT / "segment.md").write_text(text)
    (common.OUT / "segment.json").write_text(json.dumps(records, indent=1, default=float))
    return common.text_table(HEADERS, rows)


def _max_map_distance(records: list) -> float:
    return max([r.get("map_max_distance") or 0.0 for rec in records for r in rec["results"]] + [0.0])


def _cc_version() -> str:
    import subprocess

    try:
        out = subprocess.run(["dpkg-query", "-W", "-f", "${Version}", "cloudcompare"], capture_output=True,
                             text=True, timeout=10).stdout.strip()
        return out or "?"
    except (OSError, subprocess.SubprocessError):
        return "?"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "--worker":
        return worker(argv[1:])
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="1e5,1e6,1e7", help="cloud sizes, e.g. 1e5,1e6")
    ap.add_argument("--parts", default=",".join(common.PARTS), help="builtin parts, comma-separated")
    ap.add_argument("--real", default="", help="real-world clouds too: fit4cad,desicos (from ../shared/data)")
    ap.add_argument("--skip-peers", action="store_true", help="measure voxinspect only")
    ap.add_argument("--peers", default="cloudcompare,open3d", help="peers to measure (cloudcompare, open3d)")
    ap.add_argument("--timeout", type=float, default=900.0, help="seconds per peer and cloud (default 15 min)")
    ap.add_argument("--peer-mem-gb", type=float, default=12.0, help="address-space cap of a peer process")
    ap.add_argument("--regenerate", action="store_true", help="regenerate the cached clouds")
    ap.add_argument("--repeat", type=int, default=1, help="runs per method and cloud; the fastest is kept")
    ap.add_argument("--merge", action="store_true",
                    help="keep the rows of the previous segment.json for clouds not measured in this run")
    args = ap.parse_args(argv)
    sizes = common.parse_sizes(args.sizes)
    parts = [p.strip() for p in args.parts.split(",") if p.strip()]
    peers = [] if args.skip_peers else [p.strip() for p in args.peers.split(",") if p.strip()]
    RUNS.mkdir(parents=True, exist_ok=True)
    started = common.machine_line()
    print(started, flush=True)
    records = []
    synthetic = [(part, size) for size in sizes for part in parts]
    real = real_clouds([w.strip() for w in args.real.split(",") if w.strip()])
    for item in synthetic + real:
        if isinstance(item, common.Cloud):
            cl, part, size = item, item.part, item.target
        else:
            part, size = item
            cl = common.cloud(part, size, regenerate=args.regenerate)
        face = cl.face()
        rec = {"part": part, "target": size, "points": cl.points, "spacing": cl.spacing, "run": started,
               "results": []}
        records.append(rec)
        print(f"\n{part}, {cl.points:,} points (spacing {cl.spacing} mm) — {common.load_average()}", flush=True)
        steps = [("voxinspect", lambda: measure_worker("voxinspect", cl, face, 4 * args.timeout, None))]
        if "cloudcompare" in peers:
            steps.append(("cloudcompare", lambda: measure_cloudcompare(cl, face, args.timeout, args.peer_mem_gb)))
        if "open3d" in peers:
            steps.append(("open3d", lambda: measure_worker("open3d", cl, face, args.timeout, args.peer_mem_gb)))
        for name, step in steps:
            runs = [step() for _ in range(max(1, args.repeat))]
            good = [x for x in runs if x["ok"]]
            r = min(good, key=lambda x: x["core_s"]) if good else runs[-1]
            r["repeats"] = [{"core_s": x["core_s"], "wall_s": x["wall_s"], "iou_mean": x["iou_mean"]} for x in runs]
            rec["results"].append(r)
            if r["ok"]:
                print(f"  {NAMES[name]:22} segment {common.fmt_s(r['core_s']):>6} s  wall {common.fmt_s(r['wall_s']):>6} s"
                      f"  RSS {common.fmt_mb(r['peak_rss_mb']):>7} MB  mean IoU {r['iou_mean']:.3f}"
                      f"  (min {r['iou_min']:.3f}, {r['found']}/{r['faces']} ≥ 0.95)"
                      + (f"  largest {r['largest']['type']} {r['largest']['share']:.1%} r={r['largest']['radius']}"
                         if r.get("largest") and "reference_radius" in cl.meta else ""), flush=True)
            else:
                print(f"  {NAMES[name]:22} FAILED: {r['failure']}", flush=True)
        write_report(records, started, args)  # partial results survive an interrupted run
        del face
    table = write_report(records, started, args)
    if args.merge:
        records = common.merge_records(common.OUT / "segment.json", records)
    print("\n" + table)
    print("\n" + "\n".join(summary_lines(records)))
    print("\n" + "\n".join(target_lines(records)))
    print(f"\nmarkdown: {common.OUT / 'segment.md'}   ({common.load_average()})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
