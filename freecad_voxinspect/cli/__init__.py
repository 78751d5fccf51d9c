"""The ``voxinspect`` command line: one subcommand per stage, each in ``freecad_voxinspect/cli/``.

Every subcommand module exposes ``configure(parser)`` and ``run(args) -> int``; user errors
(:class:`VoxInspectError`) are printed as one line on stderr with exit code 2, never as a traceback.
The CLI is an entry layer: before a command runs, :func:`register_readers` loads the FreeCAD shell's CAD readers
(``workbench.app``, which imports FreeCAD only when a file is read), so ``--cad`` takes STEP, FCStd, BREP,
IGES and ``builtin:`` parts as well as the core's ``.npz`` nominals.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from typing import Sequence

from freecad_voxinspect import __version__
from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.common.options import OneLineParser

SUBCOMMANDS = {
    "segment": "Segment a scan into planes and cylinders (voxel method).",
    "pmi": "Read the inspection plan (AP242 PMI, FCStd plan or a protocol) from a CAD file.",
    "inspect": "Align a scan to the CAD, measure every characteristic and decide.",
    "plan": "Plan the scan: stable orientations, laser passes, multi-cavity layout, DME program.",
    "batch": "Inspect all cavities of a mould and write the comparison report.",
    "history": "Print the trend of characteristics across campaigns from the history database.",
    "scan": "Scan a CAD part virtually (sampling, occlusion, noise) and write the cloud.",
    "send": "Send an I++ DME program to the machine (serial or socket://host:port), resumable pass by pass.",
}


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available subcommand."""
    parser = OneLineParser(prog="voxinspect", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"voxinspect {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="log details on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, help_text in SUBCOMMANDS.items():
        try:
            module = importlib.import_module(f"freecad_voxinspect.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"freecad_voxinspect.cli.{name}":
                raise
            continue
        p = sub.add_parser(name, help=help_text, description=help_text)
        module.configure(p)
        p.set_defaults(_run=module.run)
    return parser


def register_readers() -> None:
    """Register the FreeCAD shell's CAD readers with the core (see :mod:`freecad_voxinspect.nominal.readers`)."""
    from freecad_voxinspect.workbench.app import register_readers as register_shell_readers

    register_shell_readers()  # idempotent (also done when the package is imported)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit code."""
    register_readers()
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a bad option (one line on stderr, see OneLineParser), --help or --version
        return 0 if exc.code is None else exc.code if isinstance(exc.code, int) else 2
    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING,
                        format="voxinspect: %(message)s", stream=sys.stderr)
    if not getattr(args, "_run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args._run(args) or 0)
    except VoxInspectError as exc:
        print(f"voxinspect {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"voxinspect {args.command}: interrupted", file=sys.stderr)
        return 130
