"""``voxinspect plan``: plan the scan of a CAD part — stable orientations, laser passes, the layout of one sample
per cavity on the table — and write ``plan.json`` (plus, on request, the I++ DME program, a text summary and
the predicted cloud of the virtual scanner along the plan). The readable summary goes to stdout.
"""

from __future__ import annotations

import argparse
import re
import sys

from freecad_voxinspect.common import options
from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.common.outputs import atomic_path, check_outputs, write_text


def _table(text: str) -> tuple:
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*[xX×*]\s*([0-9]*\.?[0-9]+)\s*", text)
    if not m or float(m.group(1)) <= 0 or float(m.group(2)) <= 0:
        raise InputError(f"table must be WIDTHxDEPTH in mm, e.g. 500x360 (got {text!r})", field="--table")
    return float(m.group(1)), float(m.group(2))


def _ranks(text: str | None) -> tuple | None:
    if text is None:
        return None
    try:
        ranks = tuple(int(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise InputError(f"orientations must be ranks like 1,2,4 (got {text!r})", field="--orientations") from None
    if not ranks:
        raise InputError("give at least one orientation rank", field="--orientations")
    return ranks


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cad", required=True, help="STEP/STP, BREP, IGES or FCStd file, or builtin:PART")
    parser.add_argument("--cavities", type=options.positive_int(10000), required=True,
                        help="number of samples (one per mould cavity)")
    parser.add_argument("--table", default="500x360", help="table size WIDTHxDEPTH in mm (default 500x360)")
    parser.add_argument("--out", required=True, help="plan JSON to write")
    parser.add_argument("--program", default=None, help="also write the I++ DME program (e.g. plan.dme)")
    parser.add_argument("--summary", default=None, help="also write the text summary to this file")
    parser.add_argument("--predict", default=None,
                        help="also write the cloud predicted by the virtual scanner along the plan (.ply/.pcd/.xyz)")
    parser.add_argument("--orientations", default=None, help="ranks to scan, in order (default: best 3), e.g. 1,2,4")
    parser.add_argument("--count", type=options.positive_int(100), default=3,
                        help="number of orientations to select (default 3)")
    parser.add_argument("--samples", type=options.int_range(100, 10_000_000), default=8000,
                        help="surface samples used for planning")
    parser.add_argument("--seed", type=options.seed, default=0, help="random seed (same seed, same plan)")
    parser.add_argument("--object", default=None, help="FCStd object name or label")
    parser.add_argument("--quiet", action="store_true", help="no progress bar, no summary on stdout")


def run(args: argparse.Namespace) -> int:
    from freecad_voxinspect.nominal.readers import load_nominal
    from freecad_voxinspect.common.progress import cli_progress
    from freecad_voxinspect.scanplan.plan import plan_scan, predict_scan
    from freecad_voxinspect.scanplan.program import dme_program, plan_summary, write_plan_json, write_program

    table = _table(args.table)
    ranks = _ranks(args.orientations)
    cad_input = None if str(args.cad).startswith("builtin:") else args.cad
    outs = check_outputs([("--out", args.out), ("--program", args.program), ("--summary", args.summary),
                          ("--predict", args.predict)], inputs=[cad_input])
    nominal = load_nominal(args.cad, object_name=args.object)
    with cli_progress("plan", enabled=not args.quiet) as progress:
        plan = plan_scan(nominal, args.cavities, table, orientations=ranks, count=args.count,
                         samples=args.samples, seed=args.seed, progress=progress)
    with atomic_path(outs["--out"], "--out") as tmp:
        write_plan_json(plan, tmp)
    if "--program" in outs:
        with atomic_path(outs["--program"], "--program") as tmp:
            write_program(dme_program(plan), tmp)
    text = plan_summary(plan)
    if "--summary" in outs:
        write_text(outs["--summary"], text, field="--summary")
    if "--predict" in outs:
        from freecad_voxinspect.cloud.io import write_cloud

        points, coverage = predict_scan(nominal, plan, seed=args.seed)
        with atomic_path(outs["--predict"], "--predict") as tmp:
            write_cloud(tmp, points)
        text += f"Predicted cloud: {len(points)} points, {coverage:.1%} of the surface -> {args.predict}\n"
    if not args.quiet:
        sys.stdout.write(text)
    return 0
