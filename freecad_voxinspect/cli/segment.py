"""``voxinspect segment SCAN --out segments.json [--labels-out labels.npy]``: the voxel segmentation, headless."""

from __future__ import annotations

import argparse
import json

import numpy as np

from freecad_voxinspect.common import options
from freecad_voxinspect.cloud.io import read_cloud
from freecad_voxinspect.common.outputs import atomic_write, check_outputs, write_text
from freecad_voxinspect.common.progress import cli_progress


def configure(p: argparse.ArgumentParser) -> None:
    p.add_argument("scan", help="point cloud file (PLY, PCD, XYZ/ASC/PTS, E57), mm")
    p.add_argument("--voxels", type=options.voxels, default="auto",
                   help="'auto' or KXxKYxKZ powers of two, e.g. 32x16x8")
    p.add_argument("--l2", type=options.finite_float(0, 1, min_inclusive=False, max_inclusive=False), default=0.01,
                   help="L2 orientation norm ε for plane clustering")
    p.add_argument("--bins", type=options.int_range(2, 10000), default=20,
                   help="first-guess bin count of the variance threshold")
    p.add_argument("--seed", type=options.seed, default=0, help="seed of the random sampling (MLESAC)")
    p.add_argument("--out", required=True, help="segments.json to write")
    p.add_argument("--labels-out", help="labels.npy to write: int32 cluster id per input point, -1 unassigned")
    p.add_argument("--quiet", action="store_true", help="no progress bar or table")


def format_table(seg) -> str:
    """A readable cluster table."""
    rows = [f"{'id':>3} {'type':8} {'points':>8} {'rms µm':>7}  parameters"]
    for c in seg.clusters:
        if c.type == "plane":
            par = f"n=({c.normal[0]:+.4f},{c.normal[1]:+.4f},{c.normal[2]:+.4f}) d={c.offset:.4f}"
        elif c.type == "cylinder":
            par = f"R={c.radius:.4f} axis=({c.axis[0]:+.4f},{c.axis[1]:+.4f},{c.axis[2]:+.4f})"
        else:  # cone, sphere, torus: their segments.json parameters; freeform: none
            par = " ".join(f"{k}={v:.4f}" for k, v in (c.params or {}).items() if isinstance(v, float))
        rows.append(f"{c.id:>3} {c.type:8} {len(c.points):>8} {c.rms * 1000:7.2f}  {par}")
    return "\n".join(rows)


def _outputs(args) -> dict:
    """The output paths, checked before the work (never the scan itself, a folder or a device)."""
    labels = args.labels_out
    if labels and not str(labels).endswith(".npy"):
        labels = f"{labels}.npy"  # as np.save(name) always did
    return check_outputs([("--out", args.out), ("--labels-out", labels)], inputs=[args.scan])


def run(args: argparse.Namespace) -> int:
    from freecad_voxinspect.segment.pipeline import segment

    outs = _outputs(args)
    points = read_cloud(args.scan)
    with cli_progress("segment", enabled=not args.quiet) as progress:
        seg = segment(points, voxels=args.voxels, l2=args.l2, bins=args.bins, seed=args.seed, progress=progress)
    doc = seg.to_json()
    doc["scan"] = str(args.scan)
    write_text(outs["--out"], json.dumps(doc, indent=1), field="--out")
    if "--labels-out" in outs:
        with atomic_write(outs["--labels-out"], "wb", field="--labels-out") as fh:
            np.save(fh, seg.labels.astype(np.int32))
    if not args.quiet:
        print(format_table(seg))
        print(f"{len(seg.clusters)} clusters, {doc['unassigned']} of {seg.n_points} points unassigned, "
              f"grid {'x'.join(map(str, seg.grid.shape))}, {seg.timings['total']:.2f} s")
    return 0
