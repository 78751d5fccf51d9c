"""Segmentation time on the hard cases of issue 12 (not a test), and a label-identity check for speed work.

Cases: the latching lever scanned at spacing 0.12 (seed 31, σ 4 µm, 0.15 % outliers, misaligned) with 9× as
many points uniform in its bounding box (~10^6 points: tests/test_inspect.py's 90 %-noise cloud); the same scan
without the added noise; the clean lever at 10^6 points (bench/segment.py's cached cloud); the 10 Fit4CAD and the
4 DESICOS clouds (bench/segment_data.py, ``../shared/data``). Per case: wall and CPU seconds (``process_time``:
every thread) of ``segment(points, seed=0)`` and its slowest stages.

    nice -n 5 .venv/bin/python bench/segment_hard.py [--save DIR | --compare DIR] [case ...]

``--save DIR`` writes every case's labels to DIR/<case>.npy; ``--compare DIR`` checks them bit for bit against
a saved run (save on the code before a change, compare after: a speed-up must not change any label on the
clean clouds; the noisy cloud's labels are allowed to change and only reported).
"""

from __future__ import annotations

import common  # first: it takes bench/ off sys.path (this folder's inspect.py shadows the stdlib)

import argparse
import importlib.util
import time
from pathlib import Path

import numpy as np

FIT4CAD = ["PC13", "PC15", "PC20", "PC3", "PC30", "PC33", "PC4", "PC6", "PC7", "PC8"]
DESICOS = ["rtu_2014_r15_msi.xyz", "rtu_2014_r16_msi.xyz", "rtu_2014_r15_LASER_msi.txt",
           "rtu_2014_SST_1_LASER_msi.txt"]
NOISY = "lever012_noise90"   # the only case whose labels may change


def _data():
    spec = importlib.util.spec_from_file_location("segment_data", common.HERE / "segment_data.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def cases():
    """(name, loader) of every case, cheapest first."""
    def lever012():
        from freecad_voxinspect.cloud.virtualscan import virtual_scan
        from freecad_voxinspect.nominal.npz import load_nominal

        nominal = load_nominal(common.REPO / "tests" / "data" / "nominals" / "latching_lever.npz")
        return virtual_scan(nominal, spacing=0.12, seed=31, sigma=0.004, outlier_fraction=0.0015,
                            misalign=True).points

    def noisy():
        p = lever012()
        rng = np.random.default_rng(0)
        return np.vstack([p, rng.uniform(p.min(axis=0), p.max(axis=0), (9 * len(p), 3))])

    def lever1e6():
        from freecad_voxinspect.cloud.io import read_cloud

        return read_cloud(common.cloud("latching_lever", 10 ** 6).ply)

    out = [(n, lambda n=n: _data().load_fit4cad(n)[0]) for n in FIT4CAD]
    out += [("desicos_" + n.split(".")[0], lambda n=n: _data().load_desicos(n)[0]) for n in DESICOS]
    return out + [("lever012", lever012), (NOISY, noisy), ("lever1e6", lever1e6)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group()
    mode.add_argument("--save", type=Path)
    mode.add_argument("--compare", type=Path)
    ap.add_argument("case", nargs="*")
    args = ap.parse_args(argv)
    from freecad_voxinspect.segment.pipeline import segment

    if args.save:
        args.save.mkdir(parents=True, exist_ok=True)
    differ = []
    for name, load in cases():
        if args.case and name not in args.case:
            continue
        points = load()
        c0, t0 = time.process_time(), time.perf_counter()
        seg = segment(points, seed=0)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        slow = sorted(((v, k) for k, v in seg.timings.items() if k != "total"), reverse=True)[:3]
        line = (f"{name:34s} {len(points):8d} pts  wall {wall:6.2f} s  cpu {cpu:6.2f} s  {len(seg.clusters):3d} "
                f"clusters  " + ", ".join(f"{k} {v:.2f}" for v, k in slow))
        labels = np.asarray(seg.labels)
        if args.save:
            np.save(args.save / f"{name}.npy", labels)
        elif args.compare:
            ref = np.load(args.compare / f"{name}.npy")
            same = ref.shape == labels.shape and np.array_equal(ref, labels)
            line += "  identical" if same else "  CHANGED"
            if not same and name != NOISY:
                differ.append(name)
        print(line, flush=True)
    if args.compare:
        print("labels bit-identical on every clean cloud" if not differ else f"labels changed: {differ}")
    return 1 if differ else 0


if __name__ == "__main__":
    raise SystemExit(main())
