"""``voxinspect inspect --cad CAD --scan SCAN [--plan P] --out results.json [--csv results.csv]``."""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from freecad_voxinspect.common import options
from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.common.outputs import atomic_write, check_outputs, csv_text, write_text
from freecad_voxinspect.common.progress import cli_progress
from freecad_voxinspect.common.vocabulary import ALIGN_MODES, INSTRUMENT_U

CSV_COLUMNS = ("id", "characteristic", "features", "nominal", "lower", "upper", "value", "uncertainty", "verdict",
               "reason", "points_used")


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cad", required=True,
                   help="nominal part: STEP (AP242 PMI used when no --plan), FCStd or a .npz nominal")
    p.add_argument("--scan", required=True, help="point cloud (PLY, PCD, XYZ/ASC/PTS, E57) in any pose")
    p.add_argument("--plan", help="protocol CSV/XLSX or plan.json (default: the CAD's PMI / inspection plan)")
    p.add_argument("--out", required=True, help="results.json to write")
    p.add_argument("--csv", help="also write the characteristics as CSV")
    p.add_argument("--seed", type=options.seed, default=0, help="seed of every random sampling")
    p.add_argument("--scan-units", choices=("auto", "mm", "m", "in"), default="auto",
                   help="units of the scan (mm, m, in); auto detects a scan in metres and converts it (reported)")
    p.add_argument("--instrument-u", type=options.finite_float(0, 10), default=INSTRUMENT_U,
                   help=f"instrument uncertainty term in mm (default {INSTRUMENT_U:g}, the thesis' laser)")
    p.add_argument("--edge-margin", type=options.finite_float(0, 100), default=0.15,
                   help="points closer to a face edge are ignored (mm)")
    p.add_argument("--align", choices=ALIGN_MODES, default="datums",
                   help="frame of the datum-referenced characteristics: datums (default; each in its own datum "
                        "reference frame fitted to the scan) or bestfit (the best-fit alignment of the whole scan)")
    p.add_argument("--quiet", action="store_true", help="no progress bar or summary")


CSV_TEXT = ("id", "characteristic", "features", "verdict", "reason")


def write_csv(path: str | Path, result: dict) -> None:
    """One row per characteristic, the columns of CSV_COLUMNS; text cells protected against formula injection
    (numbers stay numbers); written atomically."""
    with atomic_write(path, "w", newline="", field="--csv") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for c in result["characteristics"]:
            row = dict(c, features=";".join(c["features"]))
            w.writerow([csv_text(row.get(k)) if k in CSV_TEXT else "" if row.get(k) is None else row.get(k)
                        for k in CSV_COLUMNS])


def run(args: argparse.Namespace) -> int:
    from freecad_voxinspect.pipeline.inspection import inspect_files

    for path in (args.cad, args.scan) + ((args.plan,) if args.plan else ()):
        if not Path(path).exists():
            raise InputError("no such file", path)
    outs = check_outputs([("--out", args.out), ("--csv", args.csv)], inputs=[args.cad, args.scan, args.plan])
    with cli_progress("inspect", enabled=not args.quiet) as progress:
        result = inspect_files(args.cad, args.scan, args.plan, seed=args.seed, progress=progress,
                               scan_units=args.scan_units, instrument=args.instrument_u,
                               edge_margin=args.edge_margin, align=args.align)
    write_text(outs["--out"], json.dumps(result, indent=1, default=float), field="--out")
    if "--csv" in outs:
        write_csv(outs["--csv"], result)
    for w in result.get("warnings", []):
        print(f"voxinspect inspect: warning: {w}", file=sys.stderr)
    if not args.quiet:
        counts = {}
        for c in result["characteristics"]:
            counts[c["verdict"]] = counts.get(c["verdict"], 0) + 1
            val = "—" if c["value"] is None else f"{c['value']:.4f}"
            print(f"{c['id']:>8} {c['characteristic']:16} {val:>10}  {c['verdict']}"
                  + (f"  ({c['reason']})" if c["reason"] else ""))
        print(", ".join(f"{v}: {n}" for v, n in sorted(counts.items())) or "no characteristic")
    return 0
