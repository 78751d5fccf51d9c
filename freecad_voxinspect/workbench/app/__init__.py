"""The workbench's app half: document objects, make functions and the public ``api``, all usable headless
(``freecadcmd``). With ``workbench.gui`` the only code that imports FreeCAD; this half never imports Qt or gui.

``import_freecad()`` makes Debian's FreeCAD modules importable from the venv's Python. Importing this package
registers the shell's CAD readers with the core (:func:`register_readers`; the core never imports the shell).
"""

from __future__ import annotations

import os
import sys
from contextlib import contextmanager

FREECAD_LIB_DIRS = ("/usr/lib/freecad-python3/lib", "/usr/lib/freecad/lib", "/usr/share/freecad/lib")


def import_freecad():
    """Import and return the ``FreeCAD`` module, adding Debian's library folder to ``sys.path`` if needed."""
    try:
        import FreeCAD  # noqa: F401
    except ImportError:
        for d in (os.environ.get("FREECAD_LIB", ""),) + FREECAD_LIB_DIRS:
            if d and os.path.isdir(d) and d not in sys.path:
                sys.path.append(d)
        try:
            import FreeCAD  # noqa: F401
        except ImportError as exc:
            from freecad_voxinspect.common.errors import VoxInspectError

            raise VoxInspectError("FreeCAD is not importable (apt-get install freecad; run `make setup`)") from exc
    import FreeCAD

    return FreeCAD


@contextmanager
def transaction(doc, title: str):
    """One undoable step: everything done inside is committed as ``title``, or rolled back if anything raises,
    so the user's document is never left half-modified."""
    doc.openTransaction(title)
    try:
        yield
    except BaseException:
        doc.abortTransaction()
        raise
    doc.commitTransaction()


class Stateless:
    """Base of every proxy and view provider that keeps no Python state in the FCStd (FreeCAD 0.20 pickles
    with ``__getstate__``, 1.x with ``dumps``): the objects' properties hold everything."""

    def __getstate__(self):
        return None

    def __setstate__(self, state):
        return None

    def dumps(self):
        return None

    def loads(self, state):
        return None


# --------------------------------------------------- the shell's CAD readers, registered with the core on import
CAD_KEYS = (".step", ".stp", ".brep", ".brp", ".iges", ".igs", ".fcstd", "builtin:")


def _shapes(path):
    """The ``shapes`` module, once FreeCAD is known to import (else a one-line InputError naming ``path``)."""
    from freecad_voxinspect.common.errors import InputError, VoxInspectError

    try:
        import_freecad()
    except VoxInspectError as exc:
        raise InputError(f"{exc}, or give a .npz nominal", path=path) from None
    from freecad_voxinspect.workbench.app import shapes  # at call time: FreeCAD is loaded only to read a file

    return shapes


def register_readers() -> None:
    """Register STEP/BREP/IGES/FCStd/``builtin:`` readers (``shapes``) with :mod:`freecad_voxinspect.nominal.readers`
    and FreeCAD's child reads with :mod:`freecad_voxinspect.common.cadguard`; idempotent. Also the entry point
    ``freecad_voxinspect.readers`` (``pyproject.toml``) the core calls in a process that never imported the shell."""
    from freecad_voxinspect.common import cadguard
    from freecad_voxinspect.nominal import readers

    readers.register("nominal", CAD_KEYS, lambda path, object_name=None, deflection=0.02: _shapes(path).load_nominal(
        path, object_name=object_name, deflection=deflection), provider=__name__)
    readers.register("faces", CAD_KEYS, lambda path: _shapes(path)._face_count(path), provider=__name__)
    readers.register("plan", (".fcstd",), lambda path: _shapes(path)._fcstd_plan(path), provider=__name__)
    for reader in cadguard.SHELL_READERS:
        cadguard.register_reader(reader, lambda name, path: _shapes(path)._child_read(name, path),
                                 preload=lambda: _shapes(None)._part(), provider=__name__)


register_readers()
