"""Shared helpers of the benchmarks: cached virtual-scan clouds, measured subprocess runs, IoU scoring, tables.

Clouds are virtual scans (σ = 4 µm, 0.15 % outliers, random pose) of the builtin parts, generated once into
``bench/out/clouds/`` (git-ignored) as ``<part>_<size>.ply`` (binary double PLY, what users feed the CLI) +
``<part>_<size>_face.npy`` (true face per point, -1 = outlier) + a JSON manifest; a cloud is regenerated only
when its manifest (part, target size, spacing rule, noise, seed) changes. The spacing that gives a target size
is found from a small calibration scan (N ∝ 1/spacing²). Every measured tool runs in its own process, reaped
with ``os.wait4`` so wall time and peak RSS (``ru_maxrss``) are that process's alone; a timeout kills it.
"""

from __future__ import annotations

import sys
from pathlib import Path

# Run as a script, a benchmark has bench/ as sys.path[0], where bench/inspect.py (the name issue 4 gives it) would
# shadow the standard library's ``inspect`` for everything imported later. Every script imports this module
# first, before anything that imports ``inspect``; it takes bench/ off the path.
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != Path(__file__).resolve().parent]

import json
import math
import os
import platform
import resource
import signal
import subprocess
import time
from dataclasses import dataclass, field

import numpy as np

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
OUT = HERE / "out"
CLOUDS = OUT / "clouds"
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

SIGMA = 0.004          # scanner noise along the normal, mm (the tests' σ)
OUTLIERS = 0.0015      # outlier fraction
SEED = 7               # seed of the benchmark scans
GENERATOR = "virtual_scan v1"  # bump when the cloud recipe changes
PARTS = ("flange", "latching_lever")


def parse_sizes(text: str) -> list:
    """``"1e5,1e6"`` → ``[100000, 1000000]``."""
    sizes = []
    for word in text.split(","):
        word = word.strip()
        if word:
            n = int(float(word))
            if n < 1000:
                raise SystemExit(f"size {word!r} is too small (≥ 1000 points)")
            sizes.append(n)
    return sizes


def size_label(n: int) -> str:
    """100000 → ``1e5`` (file names and tables)."""
    e = int(round(math.log10(n)))
    return f"1e{e}" if 10 ** e == n else str(n)


def load_average() -> str:
    """``"load 1.23 / 2.00 / 1.80 (1/5/15 min), 2 cores"``."""
    a, b, c = os.getloadavg()
    return f"load {a:.2f} / {b:.2f} / {c:.2f} (1/5/15 min), {os.cpu_count()} cores"


def machine_line() -> str:
    """One line naming the machine and the time of the run (for the markdown)."""
    return (f"{platform.node()}, {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"{time.strftime('%Y-%m-%d %H:%M')}, {load_average()}")


# ---------------------------------------------------------------------------------------------- clouds

_NOMINALS: dict = {}
_SHAPES: dict = {}


def part_shape(part: str):
    """The builtin FreeCAD solid of ``part`` (cached)."""
    if part not in _SHAPES:
        from freecad_voxinspect.workbench.app.parts import build_part

        _SHAPES[part] = build_part(part)[0]
    return _SHAPES[part]


def part_nominal(part: str):
    """The ``Nominal`` of a builtin part (cached)."""
    if part not in _NOMINALS:
        from freecad_voxinspect.workbench.app.shapes import nominal_from_shape

        _NOMINALS[part] = nominal_from_shape(part_shape(part), name=part)
    return _NOMINALS[part]


def part_step(part: str) -> Path:
    """The part as STEP in bench/out/clouds (written once)."""
    from freecad_voxinspect.workbench.app.parts import save_step

    path = CLOUDS / f"{part}.step"
    if not path.is_file():
        save_step(part_shape(part), path)
    return path


@dataclass(frozen=True)
class Cloud:
    """A cached benchmark cloud: the PLY, the true-face labels and its manifest (spacing, points, …)."""

    part: str
    target: int
    ply: Path
    face_npy: Path
    meta: dict

    @property
    def points(self) -> int:
        return int(self.meta["points"])

    @property
    def spacing(self) -> float:
        return float(self.meta["spacing"])

    def face(self) -> np.ndarray:
        return np.load(self.face_npy)


def _calibration(part: str) -> tuple:
    """(spacing, points) of a small scan: N·spacing² is ~constant for a part."""
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    nominal = part_nominal(part)
    area = sum(f.area for f in nominal.faces)
    s0 = math.sqrt(area / 30_000)  # ~30 000 samples before occlusion
    scan = virtual_scan(nominal, spacing=s0, sigma=SIGMA, outlier_fraction=OUTLIERS, seed=SEED)
    return s0, len(scan)


def cloud(part: str, target: int, regenerate: bool = False, log=print) -> Cloud:
    """The cached virtual scan of ``part`` with ~``target`` points (generated when missing or stale)."""
    stem = f"{part}_{size_label(target)}"
    ply, face_npy, mfile = CLOUDS / f"{stem}.ply", CLOUDS / f"{stem}_face.npy", CLOUDS / f"{stem}.json"
    want = {"part": part, "target": int(target), "sigma": SIGMA, "outliers": OUTLIERS, "seed": SEED,
            "generator": GENERATOR}
    if not regenerate and mfile.is_file() and ply.is_file() and face_npy.is_file():
        meta = json.loads(mfile.read_text())
        if {k: meta.get(k) for k in want} == want:
            return Cloud(part, target, ply, face_npy, meta)
    from freecad_voxinspect.cloud.io import write_cloud
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    CLOUDS.mkdir(parents=True, exist_ok=True)
    s0, n0 = _calibration(part)
    spacing = round(s0 * math.sqrt(n0 / target), 6)
    log(f"generating {stem}: spacing {spacing} mm (≈{target:.0e} points) …")
    t0 = time.perf_counter()
    scan = virtual_scan(part_nominal(part), spacing=spacing, sigma=SIGMA, outlier_fraction=OUTLIERS, seed=SEED)
    write_cloud(ply, scan.points)
    np.save(face_npy, scan.face.astype(np.int32))
    meta = dict(want, spacing=spacing, points=int(len(scan)), transform=scan.transform.tolist(),
                faces=len(part_nominal(part).faces), generated_s=round(time.perf_counter() - t0, 2))
    mfile.write_text(json.dumps(meta, indent=1))
    log(f"  {len(scan)} points in {meta['generated_s']} s → {ply}")
    del scan
    return Cloud(part, target, ply, face_npy, meta)


# ---------------------------------------------------------------------------------------------- runs

@dataclass
class Run:
    """One measured process: exit code, wall time (s), peak RSS (MB), whether it was killed by the timeout, and
    its CPU time (user + system, s: on a shared machine less sensitive to the load than wall time)."""

    cmd: list
    returncode: int
    wall: float
    peak_rss_mb: float
    timed_out: bool
    cpu: float = 0.0
    stdout: str = ""
    stderr: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.returncode == 0 and not self.timed_out

    def failure(self) -> str:
        """A one-line reason when the run did not succeed ('' if it did)."""
        if self.timed_out:
            return f"timeout after {self.wall:.3g} s"
        if self.returncode != 0:
            tail = (self.stderr.strip().splitlines() or ["?"])[-1]
            return f"exit {self.returncode}: {tail[:160]}"
        return ""


def run_measured(cmd: list, timeout: float, log_prefix: Path, env: dict | None = None, cwd: Path | None = None,
                 mem_limit_gb: float | None = None) -> Run:
    """Run ``cmd``, reap it with ``os.wait4`` (its own rusage), kill its process group after ``timeout`` s.

    stdout/stderr go to ``<log_prefix>.out``/``.err`` (no pipes: a chatty tool cannot block); ``mem_limit_gb``
    caps the address space (RLIMIT_AS) so a runaway peer cannot take the shared machine's memory.
    """
    log_prefix.parent.mkdir(parents=True, exist_ok=True)
    out_path, err_path = Path(f"{log_prefix}.out"), Path(f"{log_prefix}.err")

    def limits():
        os.setsid()
        if mem_limit_gb:
            cap = int(mem_limit_gb * 2 ** 30)
            resource.setrlimit(resource.RLIMIT_AS, (cap, cap))

    with open(out_path, "wb") as fo, open(err_path, "wb") as fe:
        t0 = time.perf_counter()
        proc = subprocess.Popen([str(c) for c in cmd], stdout=fo, stderr=fe, stdin=subprocess.DEVNULL,
                                env=env, cwd=cwd, preexec_fn=limits)
        timed_out, status, usage = False, 0, None
        while True:
            pid, status, usage = os.wait4(proc.pid, os.WNOHANG)
            if pid == proc.pid:
                break
            if time.perf_counter() - t0 > timeout:
                timed_out = True
                try:
                    os.killpg(proc.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                _, status, usage = os.wait4(proc.pid, 0)
                break
            time.sleep(0.01)
        wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)  # reaped by wait4: tell Popen
    return Run([str(c) for c in cmd], proc.returncode, wall, usage.ru_maxrss / 1024.0, timed_out,
               usage.ru_utime + usage.ru_stime, out_path.read_text(errors="replace"),
               err_path.read_text(errors="replace"))


def worker_command(script: Path, *args) -> list:
    """``python script --worker args…`` with the interpreter running this benchmark."""
    return [sys.executable, str(script), "--worker", *[str(a) for a in args]]


# ---------------------------------------------------------------------------------------------- scoring

@dataclass(frozen=True)
class IoUScore:
    """Per true face with ≥ ``min_points`` points the best cluster IoU; their mean, minimum, and how many ≥ 0.95."""

    mean: float
    min: float
    faces: int
    found: int
    clusters: int
    unassigned: float
    per_face: dict


def iou_score(face: np.ndarray, labels: np.ndarray, min_points: int = 100) -> IoUScore:
    """Score ``labels`` (cluster per point, -1 = none) against ``face`` (true face, -1 = outlier)."""
    face = np.asarray(face, dtype=np.int64)
    labels = np.asarray(labels, dtype=np.int64)
    if face.shape != labels.shape:
        raise ValueError(f"{len(labels)} labels for {len(face)} points")
    nf = int(face.max()) + 1 if len(face) else 0
    nc = int(labels.max()) + 1 if len(labels) else 0
    face_size = np.bincount(face[face >= 0], minlength=nf)
    cluster_size = np.bincount(labels[labels >= 0], minlength=nc)
    both = (face >= 0) & (labels >= 0)
    inter = np.bincount(face[both] * max(nc, 1) + labels[both], minlength=nf * max(nc, 1)).reshape(nf, max(nc, 1))
    per_face = {}
    for f in np.flatnonzero(face_size >= min_points):
        if nc == 0:
            per_face[int(f)] = 0.0
            continue
        union = face_size[f] + cluster_size - inter[f, :nc]
        per_face[int(f)] = float(np.max(inter[f, :nc] / np.maximum(union, 1)))
    vals = np.array(list(per_face.values())) if per_face else np.zeros(1)
    return IoUScore(float(vals.mean()), float(vals.min()), len(per_face), int(np.count_nonzero(vals >= 0.95)),
                    int(np.count_nonzero(cluster_size)), float(np.mean(labels < 0)), per_face)


# ---------------------------------------------------------------------------------------------- output

def merge_records(previous: Path, records: list) -> list:
    """This run's records plus those of ``previous`` (an earlier run's JSON) for clouds not measured now,
    ordered by size then part (``--merge``: measure 10^7 later without losing the 10^5/10^6 rows)."""
    old = json.loads(previous.read_text()) if previous.is_file() else []
    now = {(r["part"], r["target"]) for r in records}
    out = [r for r in old if (r.get("part"), r.get("target")) not in now] + list(records)
    return sorted(out, key=lambda r: (r["target"], r["part"]))


def runs_line(records: list) -> str:
    """The distinct run descriptions (machine, time, load at the start) of ``records``."""
    runs = list(dict.fromkeys(r.get("run", "?") for r in records))
    return "; ".join(runs)


def markdown_table(headers: list, rows: list) -> str:
    """A GitHub markdown table (numbers already formatted as text)."""
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def text_table(headers: list, rows: list) -> str:
    """The same table aligned for the terminal."""
    cols = [headers] + [[str(c) for c in r] for r in rows]
    width = [max(len(r[i]) for r in cols) for i in range(len(headers))]
    fmt = lambda r: "  ".join(str(c).rjust(w) if i else str(c).ljust(w) for i, (c, w) in enumerate(zip(r, width)))
    return "\n".join([fmt(headers), fmt(["-" * w for w in width])] + [fmt(r) for r in cols[1:]])


def ratio_text(value: float | None, reference: float | None) -> str:
    """``"11.7× slower"`` / ``"2.0× faster"`` of ``value`` against ``reference`` (both seconds)."""
    if value is None or reference is None or reference <= 0 or value <= 0:
        return "—"
    r = value / reference
    return f"{r:.1f}× slower" if r >= 1 else f"{1 / r:.1f}× faster"


def fmt_s(x: float | None) -> str:
    if x is None:
        return "—"
    return f"{x:.2f}" if x < 10 else f"{x:.1f}"


def fmt_mb(x: float | None) -> str:
    return "—" if x is None else f"{x:,.0f}"
