"""``voxinspect history``: print the trend of every characteristic and cavity across campaigns."""

from __future__ import annotations

import argparse


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--db", required=True, metavar="FILE", help="history database (voxinspect.sqlite)")
    parser.add_argument("--part", required=True, metavar="NAME", help="part name as stored by `voxinspect batch`")
    parser.add_argument("--mould", metavar="NAME", help="only this mould")
    parser.add_argument("--characteristic", metavar="ID", help="only this characteristic id")
    parser.add_argument("--cavity", metavar="NAME", help="only this cavity")


def run(args: argparse.Namespace) -> int:
    from freecad_voxinspect.pipeline.history import format_trend, history_trend

    rows = history_trend(args.db, args.part, mould=args.mould, characteristic=args.characteristic,
                         cavity=args.cavity)
    print(format_trend(rows))
    return 0
