"""``voxinspect batch``: inspect all cavities of a mould and write the comparison report.

Exit code 0 when at least one cavity was inspected and every output was written (failed cavities are
listed on stderr and in the report), 1 when none could be inspected or an output could not be written (it
is then absent, never half-written), 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import sys

from freecad_voxinspect.common import options
from freecad_voxinspect.common.progress import cli_progress
from freecad_voxinspect.common.vocabulary import ALIGN_MODES


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--cad", required=True, help="the part's CAD file (STEP or FCStd)")
    parser.add_argument("--plan", help="inspection plan (protocol CSV/XLSX or plan.json); default: the CAD's PMI")
    parser.add_argument("--scans", required=True, nargs="+", metavar="SCAN",
                        help="scan files or a quoted glob like 'dir/cavity_*.ply'; cavity name = file stem")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--workers", type=options.int_range(0, 256), default=1, metavar="N",
                        help="parallel worker processes (default 1; 0 = in this process)")
    parser.add_argument("--scheduler", metavar="tcp://HOST:PORT", help="run on this Dask distributed scheduler")
    parser.add_argument("--db", metavar="FILE", help="history database (default DIR/voxinspect.sqlite)")
    parser.add_argument("--mould", default="", metavar="NAME", help="mould (die) name stored with the campaign")
    parser.add_argument("--note", default="", metavar="TEXT", help="operator note stored with the campaign")
    parser.add_argument("--date", metavar="ISO",
                        help="campaign date (default now), e.g. 2024-05-02 or 2024-05-02T10:00")
    parser.add_argument("--align", choices=ALIGN_MODES, default=ALIGN_MODES[0],
                        help="frame of the datum-referenced characteristics of every cavity, as in voxinspect "
                             "inspect: datums (default; each in its own datum reference frame fitted to the scan) "
                             "or bestfit (the best-fit alignment of the whole scan)")
    parser.add_argument("--seed", type=options.seed, default=0, help="base seed of the per-cavity seeds (default 0)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")


def run(args: argparse.Namespace) -> int:
    from freecad_voxinspect.pipeline.batch import run_batch
    from freecad_voxinspect.pipeline.history import parse_date

    parse_date(args.date, field="--date")
    scans = args.scans[0] if len(args.scans) == 1 else args.scans
    with cli_progress("batch", enabled=not args.no_progress) as progress:
        result = run_batch(args.cad, args.plan, scans, args.out, workers=args.workers, scheduler=args.scheduler,
                           progress=progress, seed=args.seed, db=args.db, mould=args.mould, note=args.note,
                           date=args.date, align=args.align)
    s = result.summary
    for cavity, error in s.errors.items():
        print(f"voxinspect batch: cavity {cavity} failed: {error}", file=sys.stderr)
    n_ok = len(s.cavities) - len(s.errors)
    rejected = [c.cavity for c in s.cavity_stats if c.rejected]
    print(f"{n_ok}/{len(s.cavities)} cavities inspected, {len(s.characteristics)} characteristics; "
          f"cavities with rejects: {', '.join(rejected) or 'none'}; undecided: {len(s.further_decision)}; "
          f"worst cavity: {s.worst_cavity or '–'}; alignment: {result.align}; {result.seconds:.1f} s")
    for name, error in result.output_errors.items():
        print(f"voxinspect batch: error: {name} not written: {error}", file=sys.stderr)
    if result.duplicate:
        print(f"outputs in {result.out_dir} (identical to campaign {result.campaign} already in "
              f"{result.files['db']}: not recorded again)")
    else:
        print(f"outputs in {result.out_dir} (campaign {result.campaign} in {result.files['db']})")
    return 0 if n_ok and not result.output_errors else 1
