"""Keep open3d's optional plotting stack out of the FreeCAD GUI process.

``import open3d`` also imports ``open3d.visualization.draw_plotly``, which imports Dash, Plotly and narwhals
(about a second). Inside the FreeCAD 1.x GUI, narwhals' protocols then make every ``isinstance(x, Sized)``
raise "Instance and class checks can only be used with @runtime_checkable protocols" (matplotlib's
``tight_layout`` and marker code use it: the segment panel's histogram and the scan-plan layout image fail).
(The cause is PySide2's shiboken renaming the standard library's functions on Python 3.13, see
:func:`repair_module_names`, which undoes it.) VoxInspect never uses that viewer: :func:`install` registers a
stand-in for the module before open3d is imported, so open3d loads without it. Where a lighter path than open3d exists (the deviation map's closest
points, nearest-neighbour queries), the GUI code does not import open3d at all.
"""

from __future__ import annotations

import sys
import types
from collections import abc

PLOTLY_MODULE = "open3d.visualization.draw_plotly"


def _unavailable(*args, **kwargs):
    raise ImportError("open3d's Plotly viewer is not loaded inside FreeCAD (freecad_voxinspect.workbench.app.open3d_guard)")


def install() -> bool:
    """Register the stand-in unless open3d (or its plotly viewer) is already imported; True if registered."""
    if "open3d" in sys.modules or PLOTLY_MODULE in sys.modules:
        return False
    stub = types.ModuleType(PLOTLY_MODULE, "stand-in for open3d's Plotly viewer (not used by VoxInspect)")
    stub.get_plotly_fig = stub.draw_plotly = stub.draw_plotly_server = _unavailable
    sys.modules[PLOTLY_MODULE] = stub
    return True


def repair_module_names() -> int:
    """Undo what PySide2's shiboken does to the standard library on import (its signature loader sets
    ``__module__ = "typing"`` on everything in typing's namespace, ABCMeta's methods included): Python 3.13's
    typing asks the calling frame's module (``sys._getframemodulename``) whether a protocol check comes from
    ``abc`` or ``functools`` and refuses it otherwise — so ``isinstance(x, Sized)`` raises once a non-runtime
    protocol subclasses ``Sized`` (narwhals, loaded by open3d's plotting stack). Each function gets back the
    name of the module it was defined in (its globals' ``__name__``). Returns how many were repaired."""
    import functools
    import typing

    fixed = 0
    owners = [abc, functools, typing, __import__("abc")]
    for owner in owners:
        for obj in list(vars(owner).values()):
            members = [obj]
            if isinstance(obj, type):
                members += list(vars(obj).values())
            for fn in members:
                if isinstance(fn, (staticmethod, classmethod)):
                    fn = fn.__func__
                if isinstance(fn, types.FunctionType):
                    real = fn.__globals__.get("__name__")
                    if real and fn.__module__ != real:
                        fn.__module__ = real
                        fixed += 1
    return fixed
