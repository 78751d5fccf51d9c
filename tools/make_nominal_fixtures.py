"""Write the builtin parts' nominals as ``.npz`` (``tests/data/nominals/``): the core tests read them without FreeCAD.

``python tools/make_nominal_fixtures.py [--out tests/data/nominals] [--check]`` builds every part of
``workbench/app/parts.py`` with FreeCAD, converts it (``nominal_from_shape``, deflection 0.02 — the tests'
default) and saves it with :func:`freecad_voxinspect.nominal.npz.save_nominal`. ``--check`` writes nothing and
fails if a committed fixture differs from what FreeCAD gives now (run it after changing a part or the conversion).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DEFLECTION = 0.02


def same(a, b) -> bool:
    """Two nominals with identical numbers (every array and parameter)."""
    if (a.name, len(a.faces), a.volume) != (b.name, len(b.faces), b.volume):
        return False
    if not (np.array_equal(a.bbox, b.bbox) and np.array_equal(a.center_of_mass, b.center_of_mass)):
        return False
    for fa, fb in zip(a.faces, b.faces):
        if (fa.name, fa.kind, fa.area, fa.neighbours) != (fb.name, fb.kind, fb.area, fb.neighbours):
            return False
        if set(fa.params) != set(fb.params) or any(not np.array_equal(fa.params[k], fb.params[k]) for k in fa.params):
            return False
        for name in ("bbox", "vertices", "triangles", "triangle_normals"):
            if not np.array_equal(getattr(fa, name), getattr(fb, name)):
                return False
    return True


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(REPO / "tests" / "data" / "nominals"))
    parser.add_argument("--check", action="store_true", help="compare with the committed files, write nothing")
    args = parser.parse_args(argv)
    from freecad_voxinspect.nominal.npz import load_nominal, save_nominal
    from freecad_voxinspect.workbench.app.parts import PARTS, build_part
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape

    out = Path(args.out)
    bad = 0
    for name in PARTS:
        nominal = nominal_from_shape(build_part(name)[0], name=name, deflection=DEFLECTION)
        path = out / f"{name}.npz"
        if args.check:
            ok = path.is_file() and same(load_nominal(path), nominal)
            bad += not ok
            print(f"{path.name}: {'same' if ok else 'DIFFERS'}")
            continue
        save_nominal(nominal, path)
        assert same(load_nominal(path), nominal), name
        print(f"{path.relative_to(REPO) if path.is_relative_to(REPO) else path}: {len(nominal.faces)} faces, "
              f"{sum(len(f.triangles) for f in nominal.faces)} triangles, {path.stat().st_size / 1e3:.0f} kB")
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
