"""Benchmark: plan the scan of a ~500-face part for 8 cavities (target ≤ 30 s; the thesis' GUI took 35 min on
the Cover). The part is a 100 × 64 × 4 mm plate with a 16 × 10 grid alternating stepped pins (4 faces each)
and countersunk through holes (2 faces each): 486 faces.

Run: ``.venv/bin/python bench/plan.py [--cavities 8] [--samples 8000]``
"""

from __future__ import annotations

import common  # noqa: F401 (first: it takes bench/ off sys.path and puts the repository on it)

import argparse
import sys
import time

from freecad_voxinspect.workbench.app import import_freecad


def pin_plate(cols: int = 16, rows: int = 10, pitch: float = 6.0, thick: float = 4.0):
    """The benchmark solid: plate + stepped pins + countersunk holes (a clean single solid)."""
    FreeCAD = import_freecad()
    import Part

    V = FreeCAD.Vector
    lx, ly = cols * pitch + 4.0, rows * pitch + 4.0
    plate = Part.makeBox(lx, ly, thick)
    pins, holes = [], []
    for i in range(cols):
        for j in range(rows):
            x, y = 2.0 + pitch / 2 + i * pitch, 2.0 + pitch / 2 + j * pitch
            if (i + j) % 2 == 0:
                pins.append(Part.makeCylinder(1.5, 2.0, V(x, y, thick)))
                pins.append(Part.makeCylinder(0.8, 2.0, V(x, y, thick + 2.0)))
            else:
                holes.append(Part.makeCylinder(1.0, thick + 2.0, V(x, y, -1.0)))
                holes.append(Part.makeCone(1.0, 2.2, 1.2, V(x, y, thick - 1.2)))
    shape = plate.fuse(pins).cut(holes).removeSplitter()
    return shape.Solids[0]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cavities", type=int, default=8)
    ap.add_argument("--samples", type=int, default=8000)
    args = ap.parse_args(argv)

    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape
    from freecad_voxinspect.scanplan import plan_scan, predict_scan
    from freecad_voxinspect.scanplan.program import dme_program

    t = time.perf_counter()
    shape = pin_plate()
    nominal = nominal_from_shape(shape, name="pin_plate")
    t_build = time.perf_counter() - t
    tris = sum(len(f.triangles) for f in nominal.faces)
    t = time.perf_counter()
    plan = plan_scan(nominal, args.cavities, samples=args.samples)
    program = dme_program(plan)
    t_plan = time.perf_counter() - t
    t = time.perf_counter()
    _pts, predicted = predict_scan(nominal, plan)
    t_pred = time.perf_counter() - t
    n_sweeps = sum(len(p.sweeps) for p in plan.passes)
    print(f"part: {len(nominal.faces)} faces, {tris} triangles (built + tessellated in {t_build:.1f} s)")
    print(f"plan: {args.cavities} cavities, orientations {plan.order} of {len(plan.orientations)}, "
          f"{len(plan.passes)} passes / {n_sweeps} sweeps, {len(program.commands)} DME commands")
    print(f"coverage {plan.coverage:.1%} (visible {plan.visible:.1%}, {plan.coverage_of_visible:.1%} of it), "
          f"predicted {predicted:.1%}, estimated acquisition {plan.time_s / 60:.1f} min")
    print(f"planning time: {t_plan:.1f} s (target ≤ 30 s) {'OK' if t_plan <= 30 else 'TOO SLOW'}; "
          f"virtual scan {t_pred:.1f} s")
    return 0 if t_plan <= 30 else 1


if __name__ == "__main__":
    sys.exit(main())
