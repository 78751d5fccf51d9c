"""The workbench's app half: document objects, make functions and the public ``api``, all usable headless
(``freecadcmd``). With ``workbench.gui`` the only code that imports FreeCAD; this half never imports Qt or gui.

``import_freecad()`` makes Debian's FreeCAD modules importable from the venv's Python.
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
