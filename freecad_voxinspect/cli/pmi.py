"""``voxinspect pmi CAD [--plan protocol.csv] [--out plan.json] [--csv plan.csv] [--qif plan.qif]``.

Reads the inspection plan of a part — the AP242 semantic PMI of a STEP, the "Inspection plan" group of
an FCStd, or a protocol (CSV/XLSX/plan.json) checked against the CAD's faces — prints a short table
and writes it as plan.json, a protocol (CSV, or XLSX by suffix) and/or QIF 3.0.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from freecad_voxinspect.common.outputs import atomic_path, check_outputs
from freecad_voxinspect.plan.model import Plan, absolute_limits


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("cad", metavar="CAD", help="the part: STEP (AP242 PMI) or FCStd (inspection plan group)")
    parser.add_argument("--plan", metavar="PROTOCOL", help="a protocol .csv/.xlsx (or plan.json) to validate "
                        "against the CAD's faces instead of the PMI in the CAD")
    parser.add_argument("--out", metavar="PLAN.json", help="write the plan as plan.json")
    parser.add_argument("--csv", metavar="PLAN.csv", help="write the plan as a protocol (.csv, or .xlsx)")
    parser.add_argument("--qif", metavar="PLAN.qif", help="write the plan as QIF 3.0")
    parser.add_argument("--quiet", "-q", action="store_true", help="no table on stdout")


def _fmt(v) -> str:
    return "" if v is None else f"{v:.6g}"


def summary_lines(plan: Plan, max_rows: int = 60) -> list:
    """The short table printed by the command."""
    n_geo = sum(1 for c in plan.characteristics if c.is_geometric)
    n_dim = len(plan.characteristics) - n_geo
    head = (f"{len(plan.characteristics)} characteristics ({n_dim} dimensions, {n_geo} geometric tolerances), "
            f"{len(plan.datums)} datums; source {plan.source}" + (f", part {plan.part}" if plan.part else ""))
    lines = [head, f"{'id':<6} {'characteristic':<17} {'nominal':>9} {'lower':>9} {'upper':>9}  "
             f"{'limits':<21} {'datums':<12} faces"]
    for c in plan.characteristics[:max_rows]:
        lo, hi = absolute_limits(c)
        limits = "basic" if c.basic else f"[{lo:.6g}, {hi:.6g}]"
        faces = ";".join(c.features[:4]) + (f";…(+{len(c.features) - 4})" if len(c.features) > 4 else "")
        lines.append(f"{c.id:<6} {c.characteristic:<17} {_fmt(c.nominal):>9} {_fmt(c.lower):>9} {_fmt(c.upper):>9}  "
                     f"{limits:<21} {'|'.join(c.datums):<12} {faces}")
    if len(plan.characteristics) > max_rows:
        lines.append(f"… {len(plan.characteristics) - max_rows} more")
    for d in plan.datums:
        extra = f" targets {', '.join(t.name for t in d.targets)}" if d.targets else ""
        lines.append(f"datum {d.label}: {';'.join(d.features)}{extra}")
    return lines


def run(args: argparse.Namespace) -> int:
    from freecad_voxinspect.plan.load import load_plan

    outs = check_outputs([("--out", args.out), ("--csv", args.csv), ("--qif", args.qif)],
                         inputs=[args.cad, args.plan])
    plan = load_plan(args.cad, args.plan)
    if "--out" in outs:
        with atomic_path(outs["--out"], "--out") as tmp:
            plan.write(tmp)
    if "--csv" in outs:
        from freecad_voxinspect.plan.protocol import write_protocol

        with atomic_path(outs["--csv"], "--csv") as tmp:
            write_protocol(plan, tmp)
    if "--qif" in outs:
        from freecad_voxinspect.plan.qif import write_qif

        with atomic_path(outs["--qif"], "--qif") as tmp:
            write_qif(plan, tmp)
    if not args.quiet:
        print("\n".join(summary_lines(plan)))
        for label, path in (("plan.json", args.out), ("protocol", args.csv), ("QIF", args.qif)):
            if path:
                print(f"wrote {label}: {Path(path)}")
    sys.stdout.flush()
    return 0
