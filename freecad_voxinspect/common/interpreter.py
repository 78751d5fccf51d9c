"""The Python interpreter for child processes (batch workers, the guarded CAD reader): inside FreeCAD
``sys.executable`` is FreeCAD itself, so a real ``python`` is looked for — the repository's ``.venv`` first.

Here in ``common/`` (it was ``pipeline.batch.python_executable``) so that ``common.cadguard`` need not import the
pipeline: that import closed a cycle cadguard → batch → inspection → plan → cadguard.
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

from freecad_voxinspect.common.errors import VoxInspectError

#: the repository's virtual environment (``make setup``)
VENV_PYTHON = Path(__file__).resolve().parents[2] / ".venv" / "bin" / "python"


def python_executable() -> str:
    """A Python interpreter for worker processes (inside FreeCAD ``sys.executable`` is FreeCAD itself)."""
    exe = sys.executable or ""
    if os.path.basename(exe).lower().startswith("python"):
        return exe
    for cand in (str(VENV_PYTHON), shutil.which(f"python{sys.version_info.major}.{sys.version_info.minor}"),
                 shutil.which("python3")):
        if cand and os.path.exists(cand):
            return cand
    raise VoxInspectError("no Python interpreter found for the worker processes; use workers=0")
