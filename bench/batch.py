"""Benchmark of the cavity batch: 32 cavities × 10^6 points, target ≤ 2 minutes on a 2-core machine.

The scans (the latching lever of tests/test_batch.py, the 8 defect patterns repeated, random pose, σ = 4 µm)
are generated once into bench/out/batch_scans/ and reused while their parameters do not change. The run goes
through ``run_batch`` exactly as ``voxinspect batch`` does; times per stage (inspection, summary + reports +
QIF + history) and the check of every cavity's rejected set against the truth are printed and written to
bench/out/batch.json.

    .venv/bin/python bench/batch.py [--cavities 32] [--points 1e6] [--workers 2] [--regenerate]
"""

from __future__ import annotations

import common  # noqa: F401 (first: it takes bench/ off sys.path; this folder's inspect.py shadows the stdlib)

import argparse
import importlib.util
import json
import math
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
OUT = HERE / "out"
BASE_POINTS, BASE_SPACING = 38_718, 0.2  # the latching lever's virtual scan size at 0.2 mm spacing


def _cases():
    spec = importlib.util.spec_from_file_location("vx_batch_cases", REPO / "tests" / "test_batch.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def generate(cases, n: int, points: float, regenerate: bool) -> dict:
    """The scan set in bench/out/batch_scans: scans are written once and reused while the spacing is the same."""
    scan_dir = OUT / "batch_scans"
    spacing = round(BASE_SPACING * math.sqrt(BASE_POINTS / points), 5)
    names = [f"cavity_{k:02d}" for k in range(1, n + 1)]
    mfile = scan_dir / "manifest.json"
    same = mfile.is_file() and json.loads(mfile.read_text()).get("spacing") == spacing and not regenerate
    if not same and scan_dir.exists():
        for old in scan_dir.glob("cavity_*.ply"):
            old.unlink()
    missing = [c for c in names if not (scan_dir / f"{c}.ply").is_file()]
    t0 = time.perf_counter()
    if missing or not (scan_dir / "plan.csv").is_file():
        print(f"generating {len(missing)} scans at spacing {spacing} mm into {scan_dir} …", flush=True)
        cases.make_cavity_set(scan_dir, cavities=names, spacing=spacing, only_missing=True)
        scan_dir.mkdir(parents=True, exist_ok=True)
        mfile.write_text(json.dumps({"spacing": spacing, "generator": "tests/test_batch.py:make_cavity_set"}))
    return {"dir": scan_dir, "cad": scan_dir / "latching_lever.step", "plan": scan_dir / "plan.csv",
            "scans": [scan_dir / f"{c}.ply" for c in names], "names": names,
            "generated_s": time.perf_counter() - t0}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cavities", type=int, default=32)
    ap.add_argument("--points", type=float, default=1e6, help="points per scan (approximately)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--regenerate", action="store_true")
    args = ap.parse_args(argv)

    from freecad_voxinspect.pipeline.batch import run_batch

    cases = _cases()
    data = generate(cases, args.cavities, args.points, args.regenerate)
    marks = {}

    def progress(fraction: float, stage: str) -> None:
        if fraction >= 0.9 and "inspected" not in marks:
            marks["inspected"] = time.perf_counter()
        print(f"\r{100 * fraction:5.1f}% {stage:<60}", end="", file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    result = run_batch(data["cad"], data["plan"], data["scans"], OUT / "batch_run",
                       workers=args.workers, progress=progress, db=OUT / "batch_run" / "voxinspect.sqlite",
                       mould="bench", note=f"{args.cavities} cavities")
    total = time.perf_counter() - t0
    print(file=sys.stderr)
    inspect_s = marks.get("inspected", t0 + total) - t0
    s = result.summary
    points = [o.results["points"] for o in result.outcomes if o.ok]
    wrong = {}
    for i, cav in enumerate(data["names"]):
        truth = cases.TRUTH[f"cavity_{i % 8 + 1}"]
        if s.rejected(cav) != truth:
            wrong[cav] = {"rejected": sorted(s.rejected(cav)), "truth": sorted(truth)}
    per_cavity = [o.seconds for o in result.outcomes]
    report = {"cavities": len(result.outcomes), "failed": list(result.failed), "workers": args.workers,
              "points_mean": sum(points) / max(1, len(points)), "total_s": round(total, 2),
              "inspection_s": round(inspect_s, 2), "outputs_s": round(total - inspect_s, 2),
              "per_cavity_s_mean": round(sum(per_cavity) / len(per_cavity), 2),
              "per_cavity_s_max": round(max(per_cavity), 2), "target_s": 120.0, "within_target": total <= 120.0,
              "truth_mismatches": wrong, "generated_s": round(data["generated_s"], 1)}
    (OUT / "batch.json").write_text(json.dumps(report, indent=2))
    print(json.dumps(report, indent=2))
    return 0 if not wrong and not result.failed else 1


if __name__ == "__main__":
    raise SystemExit(main())
