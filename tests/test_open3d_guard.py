"""The FreeCAD 1.x / Python 3.13 `isinstance(x, Sized)` failure: PySide2's shiboken renames the standard library's
functions (ABCMeta's methods become 'typing'), so typing refuses the ABC machinery's protocol checks once narwhals
(open3d's plotting stack) is loaded. Checked in a fresh process with PySide, narwhals and matplotlib, as in the GUI."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytestmark = pytest.mark.freecad  # the child process imports FreeCAD and PySide

CODE = """
import sys
from collections.abc import Sized
from freecad_voxinspect.workbench.app import import_freecad
import_freecad()
from freecad_voxinspect.workbench.app import drawing, open3d_guard
drawing._qtcore()  # PySide's QtCore as FreeCAD has it (shiboken's renaming happens here) + the repair
try:
    import narwhals  # noqa: F401  (its protocols subclass Sized)
except ImportError:
    pass
import abc
assert abc.ABCMeta.__subclasscheck__.__module__ == "abc", abc.ABCMeta.__subclasscheck__.__module__
assert isinstance([1], Sized) and not isinstance(object(), Sized)
import matplotlib
matplotlib.use("Agg")
from matplotlib.figure import Figure
fig = Figure()
ax = fig.add_subplot()
ax.plot([1, 2], [3, 4], marker="o")
fig.tight_layout()
print("ok", "narwhals" in sys.modules)
"""


def test_sized_checks_work_with_pyside_and_narwhals_loaded():
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.split()[0] == "ok"


def test_open3d_loads_without_its_plotting_stack():
    code = ("import sys; from freecad_voxinspect.workbench.app import open3d_guard; open3d_guard.install(); "
            "import open3d; print(sorted({m.split('.')[0] for m in sys.modules} & {'dash', 'plotly', 'narwhals'}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.strip() == "[]"
