"""Before/after in the same run: the segmentation and inspection benchmarks on two revisions, interleaved.

    nice -n 5 .venv/bin/python bench/compare.py BASE_REV [--sizes 1e5,1e6] [--repeat 2]

``BASE_REV`` is checked out into a temporary git worktree; the current tree is "after". Each round runs
``bench/segment.py --skip-peers`` and ``bench/inspect.py`` of each tree (its own code, its own bench scripts, this
venv's Python), base first, then head, so both see the same machine load. The clouds are generated once and
shared (same recipe, same seed). Printed and written to ``bench/out/compare.md``: the fastest time of each
figure per tree, the ratio after/before, and whether the results are the same (segmentation IoU per face,
inspection value and verdict per characteristic).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent


def _run(tree: Path, script: str, args: list) -> None:
    env = dict(os.environ, PYTHONPATH=str(tree))
    subprocess.run([sys.executable, str(tree / "bench" / script), *args], cwd=tree, env=env, check=True,
                   stdout=subprocess.DEVNULL)


def _records(tree: Path, name: str) -> list:
    p = tree / "bench" / "out" / f"{name}.json"
    return json.loads(p.read_text()) if p.is_file() else []


def _same(a, b, rel: float = 1e-6) -> bool:
    """Equal results: the same keys and verdicts, numbers within ``rel`` (re-ordered arithmetic) or 1e-9 mm."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k], rel) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y, rel) for x, y in zip(a, b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return abs(a - b) <= max(1e-9, rel * max(abs(a), abs(b)))
    if a != b:
        print(f"  differs: {a!r} vs {b!r}", file=sys.stderr)
    return a == b


def _best(store: dict, key: tuple, value) -> None:
    if value is not None and (key not in store or value < store[key]):
        store[key] = value


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("base", help="git revision of 'before'")
    ap.add_argument("--sizes", default="1e5,1e6")
    ap.add_argument("--repeat", type=int, default=2)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="vox-base-"))
    base = tmp / "tree"
    subprocess.run(["git", "-C", str(REPO), "worktree", "add", "-q", "--detach", str(base), args.base], check=True)
    try:
        shared_clouds = REPO / "bench" / "out" / "clouds"
        shared_clouds.mkdir(parents=True, exist_ok=True)
        (base / "bench" / "out").mkdir(parents=True, exist_ok=True)
        os.symlink(shared_clouds, base / "bench" / "out" / "clouds")
        times, same = {}, {}
        results = {"before": {}, "after": {}}
        for _ in range(args.repeat):
            for label, tree in (("before", base), ("after", REPO)):
                _run(tree, "segment.py", ["--skip-peers", "--sizes", args.sizes])
                _run(tree, "inspect.py", ["--sizes", args.sizes])
                for r in _records(tree, "segment"):
                    for m in r.get("methods", r.get("results", [])) if isinstance(r, dict) else []:
                        if m.get("method") != "voxinspect":
                            continue
                        key = ("segment", r["part"], r["points"])
                        _best(times, key + (label,), m.get("core_s"))
                        results[label][key] = m.get("per_face_iou")
                for r in _records(tree, "inspect"):
                    key = ("inspect", r["part"], r["points"])
                    _best(times, key + (label,), (r.get("stages") or {}).get("total"))
                    results[label][key] = r.get("characteristics")
        rows = ["| step | part | points | before s | after s | after/before | same results |",
                "|---|---|---:|---:|---:|---:|---|"]
        for key in sorted({k[:3] for k in times}):
            b, a = times.get(key + ("before",)), times.get(key + ("after",))
            same[key] = _same(results["before"].get(key), results["after"].get(key))
            ratio = f"{a / b:.2f}" if a and b else "—"
            rows.append(f"| {key[0]} | {key[1]} | {key[2]:,} | {b or float('nan'):.3f} | {a or float('nan'):.3f} | "
                        f"{ratio} | {'yes' if same[key] else 'NO'} |")
        text = f"before = {args.base}, after = working tree; fastest of {args.repeat} interleaved rounds\n\n"
        text += "\n".join(rows) + "\n"
        print(text)
        (REPO / "bench" / "out" / "compare.md").write_text(text)
        return 0 if all(same.values()) else 1
    finally:
        subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(base)], check=False)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    raise SystemExit(main())
