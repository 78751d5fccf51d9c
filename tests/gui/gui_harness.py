"""The pytest side of the GUI tests: run a flow script in the real FreeCAD GUI under Xvfb and read what it saw.

The workbench is installed into a scratch HOME (``freecad_voxinspect.install --home``); the job (JSON, its path in
$VOXINSPECT_GUI_JOB) tells the script where to write its record and images; FreeCAD's output is kept beside the
images. The FreeCAD side of the same protocol is flow.py.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from conftest import xvfb_run

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]


def run_flow(script: str, tmp: Path, artifacts: Path, timeout: int, **job) -> dict:
    """Run ``tests/gui/<script>`` in FreeCAD with ``job`` (plus result, artifacts, script, tmp); returns its record
    with the exit code as ``_rc``."""
    home = tmp / "home"
    subprocess.run([sys.executable, "-m", "freecad_voxinspect.install", "--home", str(home)], check=True,
                   cwd=REPO, capture_output=True)
    if artifacts.exists():
        shutil.rmtree(artifacts)
    artifacts.mkdir(parents=True)
    job = {"result": str(tmp / "result.json"), "artifacts": str(artifacts), "script": str(HERE / script),
           "tmp": str(tmp), **job}
    (tmp / "job.json").write_text(json.dumps(job))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "QT_QPA_PLATFORM")}
    env.update(HOME=str(home), QTWEBENGINE_DISABLE_SANDBOX="1", VOXINSPECT_GUI_JOB=str(tmp / "job.json"))
    proc = subprocess.run(["timeout", str(timeout), *xvfb_run(), "freecad",
                           job["script"]], env=env, cwd=tmp, capture_output=True, text=True, timeout=timeout + 20)
    (artifacts / "freecad_stdout.txt").write_text(proc.stdout + "\n--- stderr ---\n" + proc.stderr)
    assert Path(job["result"]).exists(), f"the GUI script wrote nothing (rc {proc.returncode}): {proc.stderr[-2000:]}"
    out = json.loads(Path(job["result"]).read_text())
    out["_rc"] = proc.returncode
    return out
