"""CLI progress: a tqdm bar when stderr is a terminal, one line per stage when it is a log or a pipe
(``voxinspect inspect 2> log`` stays readable: no carriage returns)."""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from freecad_voxinspect.cloud.io import write_cloud
from freecad_voxinspect.common.progress import StageLines, cli_progress

LINE = re.compile(r"^voxinspect segment: (?P<stage>[a-z ,]+) done in \d+\.\d s$")
#: segment's stages, in the order it reports them (freecad_voxinspect/segment/pipeline.py)
SEGMENT_STAGES = ["voxel structure", "local plane fits", "threshold", "plane clustering", "cylinders", "refinement",
                  "second pass", "cones, spheres, tori"]


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


def run_stages(calls, description="inspect"):
    """Feed (seconds spent before the call, fraction, stage) to StageLines; the lines it wrote."""
    out, clock = io.StringIO(), Clock()
    lines = StageLines(description, out, clock=clock)
    for dt, fraction, stage in calls:
        clock.t += dt
        lines(fraction, stage)
    lines.finish()
    return out.getvalue().splitlines()


def test_one_line_per_stage_with_its_time():
    # what inspect reports: a heading, segment's sub-stages (one repeated), segment's own "done", the rest
    got = run_stages([(0, 0.0, "segment"), (0, 0.0, "voxel structure"), (0.25, 0.1, "voxel structure"),
                      (0.25, 0.2, "local plane fits"), (0.5, 0.45, "done"), (0, 0.45, "sample nominal"),
                      (0.001, 0.6, "match"), (1.5, 0.85, "measure"), (0.375, 1.0, "done"), (0, 1.0, "done")])
    assert got == ["voxinspect inspect: voxel structure done in 0.5 s",
                   "voxinspect inspect: local plane fits done in 0.5 s",
                   "voxinspect inspect: match done in 1.5 s",
                   "voxinspect inspect: measure done in 0.4 s",
                   "voxinspect inspect: finished in 2.9 s"]  # the 0 s heading and the 1 ms stage: no line


def test_running_counts_are_one_stage_and_end_marks_are_written_as_they_come():
    # the serial batch: per-cavity sub-stages, segment's "done" inside a cavity, one line per finished cavity
    got = run_stages([(0, 0.0, "inspecting 2 cavities"), (0, 0.0, "cavity_1: voxel structure"),
                      (1.0, 0.2, "cavity_1: done"), (0, 0.2, "cavity_1: measure"), (0.5, 0.45, "cavity_1 done (1/2)"),
                      (0, 0.45, "cavity_2: voxel structure"), (0.25, 0.9, "cavity_2 failed (2/2)"),
                      (0, 0.9, "visibility of pose 1/200"), (0.5, 0.95, "visibility of pose 200/200"),
                      (0.5, 1.0, "1/2 cavities inspected")], description="batch")
    assert got == ["voxinspect batch: cavity_1: voxel structure done in 1.0 s",
                   "voxinspect batch: cavity_1: measure done in 0.5 s",
                   "voxinspect batch: cavity_1 done (1/2)",
                   "voxinspect batch: cavity_2: voxel structure done in 0.2 s",
                   "voxinspect batch: cavity_2 failed (2/2)",
                   "voxinspect batch: visibility of pose done in 1.0 s",
                   "voxinspect batch: finished in 2.8 s"]


def test_an_end_mark_of_another_item_leaves_the_open_stage_running():
    # the process-pool batch: no sub-stages, the heading runs until every cavity is back
    got = run_stages([(0, 0.0, "inspecting 2 cavities"), (2.0, 0.45, "cavity_2 done (1/2)"),
                      (1.0, 0.9, "cavity_1 done (2/2)"), (0, 0.9, "summary"), (0.5, 1.0, "2/2 cavities inspected")],
                     description="batch")
    assert got == ["voxinspect batch: cavity_2 done (1/2)", "voxinspect batch: cavity_1 done (2/2)",
                   "voxinspect batch: inspecting 2 cavities done in 3.0 s",
                   "voxinspect batch: summary done in 0.5 s", "voxinspect batch: finished in 3.5 s"]


def test_cli_progress_on_a_log_and_on_error():
    log = io.StringIO()
    with cli_progress("segment", stream=log) as progress:
        progress(0.0, "voxel structure")
    assert "\r" not in log.getvalue() and log.getvalue().splitlines()[-1].startswith("voxinspect segment: finished in")
    log = io.StringIO()
    with pytest.raises(RuntimeError), cli_progress("segment", stream=log) as progress:
        progress(0.0, "voxel structure")
        raise RuntimeError("bad scan")
    assert log.getvalue() == ""  # nothing after an error: the command's own error line is the last word
    log = io.StringIO()
    with cli_progress("segment", enabled=False, stream=log) as progress:
        progress(0.5, "voxel structure")
    assert log.getvalue() == ""


@pytest.fixture(scope="module")
def scan_file(tmp_path_factory):
    """A 40×16×2 plate with a Ø6 boss: four planes of points and a cylinder, σ 4 µm (about 30k points)."""
    rng = np.random.default_rng(0)
    pts = []
    for z in (0.0, 2.0):
        xy = rng.uniform((0, 0), (40, 16), (12000, 2))
        pts.append(np.c_[xy, np.full(len(xy), z)])
    for y in (0.0, 16.0):
        xz = rng.uniform((0, 0), (40, 2), (1500, 2))
        pts.append(np.c_[xz[:, 0], np.full(len(xz), y), xz[:, 1]])
    a, h = rng.uniform(0, 2 * np.pi, 3000), rng.uniform(2, 8, 3000)
    pts.append(np.c_[20 + 3 * np.cos(a), 8 + 3 * np.sin(a), h])
    cloud = np.vstack(pts) + rng.normal(0, 0.004, (sum(map(len, pts)), 3))
    return write_cloud(tmp_path_factory.mktemp("progress") / "plate.ply", cloud)


def segment_cmd(scan_file, tmp_path):
    return [sys.executable, "-m", "freecad_voxinspect", "segment", str(scan_file), "--out", str(tmp_path / "s.json")]


def test_stderr_to_a_pipe_gives_one_line_per_stage(scan_file, tmp_path):
    proc = subprocess.run(segment_cmd(scan_file, tmp_path), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stderr.splitlines()
    assert "\r" not in proc.stderr and "%|" not in proc.stderr
    assert re.fullmatch(r"voxinspect segment: finished in \d+\.\d s", lines[-1])
    assert all(LINE.match(line) for line in lines[:-1]), proc.stderr  # every other line is a stage line
    stages = [LINE.match(line).group("stage") for line in lines[:-1]]
    assert len(stages) >= 3 and len(set(stages)) == len(stages), proc.stderr  # one line per stage, none repeated
    assert stages == [s for s in SEGMENT_STAGES if s in stages], proc.stderr  # in the order the stages run


def test_stderr_on_a_terminal_keeps_the_bar(scan_file, tmp_path):
    import fcntl
    import struct
    import termios

    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))  # a terminal has a size
    try:
        proc = subprocess.run(segment_cmd(scan_file, tmp_path), stdout=subprocess.DEVNULL, stderr=slave, timeout=300)
        os.close(slave)
        slave = None
        chunks = []
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO: the terminal's other end is closed and drained
                break
            if not chunk:
                break
            chunks.append(chunk)
    finally:
        if slave is not None:
            os.close(slave)
        os.close(master)
    text = b"".join(chunks).decode("utf-8", "replace")
    assert proc.returncode == 0, text
    assert "\r" in text and "segment: 100%|" in text and "finished in" not in text, text
