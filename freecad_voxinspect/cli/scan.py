"""``voxinspect scan``: scan a CAD part (STEP/FCStd/BREP or a builtin case-study part) virtually, write the cloud.

The true face of every point (0-based into the part's faces, ``FaceN`` = index + 1, -1 = outlier) can be
written beside it, so the cloud can serve as ground truth for segmentation and inspection.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from freecad_voxinspect.common import options
from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.common.outputs import atomic_path, atomic_write, check_outputs

BUILTIN = "builtin:"
NPZ = ".npz"


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("cad", metavar="CAD_OR_PARTNAME",
                        help="STEP/STP, FCStd or BREP file, a .npz nominal, or a builtin part: builtin:latching_lever "
                             "(gauge_block, latching_lever, din_rail_clip, flange, thin_box)")
    parser.add_argument("--out", required=True, help="output cloud (.ply, .pcd, .xyz)")
    parser.add_argument("--spacing", type=options.finite_float(0, 100, min_inclusive=False), default=0.05,
                        help="mean point spacing on the surface, mm")
    parser.add_argument("--sigma", type=options.finite_float(0, 10), default=0.004,
                        help="noise std along the normal, mm")
    parser.add_argument("--outliers", type=options.finite_float(0, 1, max_inclusive=False), default=0.0015,
                        help="outlier fraction (0.0015 = 0.15 %%)")
    parser.add_argument("--max-incidence", type=options.finite_float(0, 90, min_inclusive=False), default=70.0,
                        help="max laser incidence angle, degrees")
    parser.add_argument("--seed", type=options.seed, default=0, help="random seed (same seed, same cloud)")
    parser.add_argument("--no-misalign", action="store_true", help="keep the cloud in CAD coordinates")
    parser.add_argument("--object", default=None, help="FCStd object name or label (default: largest visible solid)")
    parser.add_argument("--truth-out", default=None, help="write the true face per point (int32 .npy, -1 = outlier)")
    parser.add_argument("--step-out", default=None, help="also write the part as STEP (handy for builtin parts)")


def _shape(spec: str, object_name):
    from freecad_voxinspect.workbench.app.parts import PARTS, build_part
    from freecad_voxinspect.workbench.app.shapes import load_shape

    if spec.startswith(BUILTIN):
        name = spec[len(BUILTIN):]
        return build_part(name)[0], name
    if not Path(spec).exists() and spec in PARTS:
        return build_part(spec)[0], spec
    return load_shape(spec, object_name=object_name), Path(spec).stem


def run(args: argparse.Namespace) -> int:
    from freecad_voxinspect.cloud.io import write_cloud
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    cad_input = args.cad if not args.cad.startswith(BUILTIN) and Path(args.cad).exists() else None
    outs = check_outputs([("--out", args.out), ("--truth-out", args.truth_out), ("--step-out", args.step_out)],
                         inputs=[cad_input])
    if Path(args.cad).suffix.lower() == NPZ:  # a nominal saved by the core: no CAD shape, no FreeCAD
        if args.step_out:
            raise InputError("--step-out needs a CAD shape; a .npz nominal has none", field="step-out")
        from freecad_voxinspect.nominal.readers import load_nominal

        shape, nominal = None, load_nominal(args.cad)
        name = Path(args.cad).stem
    else:
        from freecad_voxinspect.workbench.app.shapes import nominal_from_shape

        shape, name = _shape(args.cad, args.object)
        nominal = nominal_from_shape(shape, name=name)
    scan = virtual_scan(nominal, spacing=args.spacing, max_incidence_deg=args.max_incidence, sigma=args.sigma,
                        outlier_fraction=args.outliers, misalign=not args.no_misalign, seed=args.seed)
    if len(scan) == 0:
        raise InputError("the virtual scan saw no point (spacing too large?)", field="spacing")
    out = outs["--out"]
    with atomic_path(out, "--out") as tmp:
        write_cloud(tmp, scan.points)
    if "--truth-out" in outs:
        with atomic_write(outs["--truth-out"], "wb", field="--truth-out") as fh:  # np.save(str) appends .npy
            np.save(fh, scan.face.astype(np.int32))
    if "--step-out" in outs:
        from freecad_voxinspect.workbench.app.parts import save_step

        with atomic_path(outs["--step-out"], "--step-out") as tmp:
            save_step(shape, tmp)
    counts = np.bincount(scan.face + 1, minlength=len(nominal.faces) + 1)
    summary = {"part": name, "out": str(out), "points": int(len(scan)), "outliers": int(counts[0]),
               "faces": {f.name: int(c) for f, c in zip(nominal.faces, counts[1:])},
               "transform": np.round(scan.transform, 9).tolist()}
    json.dump(summary, sys.stdout)
    sys.stdout.write("\n")
    return 0
