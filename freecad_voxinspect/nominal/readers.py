"""Which code reads a CAD file: a registry of readers by file suffix, so the core never imports the FreeCAD shell.

Design (issue #14: the core must not import ``freecad_voxinspect.workbench``, not even at call time):

* three kinds of reader, each keyed by the lower-case file suffix (``".step"``) or the ``"builtin:"`` prefix:
  ``nominal`` — ``fn(path, object_name=None, deflection=0.02) -> Nominal``; ``faces`` — ``fn(path) -> int``, the
  number of faces ``Face1…FaceN`` as FreeCAD numbers them; ``plan`` — ``fn(path) -> Plan``, a plan that the CAD
  file itself holds (the FCStd "Inspection plan" group);
* the core registers what it reads itself: ``.npz`` nominals (:mod:`.npz`, a Nominal saved with numpy).
  STEP AP242 PMI and STEP/BREP face counts are read with OCP by :mod:`freecad_voxinspect.plan.load` directly;
* the FreeCAD shell registers its readers (STEP/STP, BREP/BRP, IGES/IGS, FCStd, ``builtin:NAME``, the FCStd's
  plan group) when its package ``freecad_voxinspect.workbench.app`` is imported — any use of the shell (the
  workbench, ``api``, the batch macro) — and the CLI makes sure it is, so every command reads what it read before;
* a plain Python caller of the core (``inspect_files`` from a script, ``bench/``, a Dask worker) has not
  imported the shell: on the first miss the registry calls the registration functions that installed
  distributions declare under the entry-point group :data:`PLUGIN_GROUP` (this package declares the shell's;
  without FreeCAD its readers raise the one-line error) — the packaging metadata names the shell, not the core;
* worker processes (``pipeline.batch``) start empty: :func:`providers` names the modules that registered readers
  in this process and :func:`load_providers` imports them in the worker — data handed over, not a dependency;
* no reader for a file: one line :class:`InputError` naming the file and what to install or import.
"""

from __future__ import annotations

import importlib
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional

from freecad_voxinspect.common.errors import InputError

log = logging.getLogger(__name__)

KINDS = ("nominal", "faces", "plan")
#: entry-point group of reader registration functions (``pyproject.toml``: the FreeCAD shell's)
PLUGIN_GROUP = "freecad_voxinspect.readers"
BUILTIN_PREFIX = "builtin:"
#: the CAD formats the FreeCAD shell reads (for the message when it is not loaded)
CAD_SUFFIXES = (".step", ".stp", ".brep", ".brp", ".iges", ".igs", ".fcstd")
SUPPORTED_TEXT = ".step/.stp, .FCStd, .brep/.brp, .iges/.igs or a .npz nominal"


@dataclass(frozen=True)
class Reader:
    fn: Callable
    provider: str  # the module that registered it (imported again in worker processes)


_REGISTRY: dict = {kind: {} for kind in KINDS}


def register(kind: str, keys, fn: Callable, provider: Optional[str] = None) -> None:
    """Register ``fn`` as the ``kind`` reader of every suffix (or ``"builtin:"``) in ``keys``; a later registration
    of the same key replaces the earlier one. ``provider``: the module to import in a worker (default
    ``fn.__module__``)."""
    if kind not in KINDS:
        raise ValueError(f"unknown reader kind {kind!r} (one of {KINDS})")
    for key in ((keys,) if isinstance(keys, str) else keys):
        _REGISTRY[kind][key.lower()] = Reader(fn, provider or fn.__module__)


def key_of(path) -> str:
    """The registry key of a CAD spec: ``"builtin:"`` or its lower-case suffix."""
    spec = str(path)
    return BUILTIN_PREFIX if spec.startswith(BUILTIN_PREFIX) else Path(spec).suffix.lower()


_plugins = {"loaded": False, "enabled": True}


def load_plugins() -> None:
    """Call, once per process, every registration function declared under :data:`PLUGIN_GROUP`."""
    if _plugins["loaded"] or not _plugins["enabled"]:
        return
    _plugins["loaded"] = True
    try:
        from importlib.metadata import entry_points
    except ImportError:  # pragma: no cover (Python < 3.8)
        return
    try:
        eps = entry_points(group=PLUGIN_GROUP)
    except TypeError:  # Python 3.9: a dict by group
        eps = entry_points().get(PLUGIN_GROUP, ())
    for ep in eps:
        try:
            ep.load()()
        except Exception as exc:  # a broken plugin must not break the core: its files are then "missing"
            log.debug("reader plugin %s failed: %s", ep.name, exc)


def find(kind: str, path) -> Optional[Callable]:
    """The registered ``kind`` reader for ``path`` (plugins loaded on the first miss), or None."""
    key = key_of(path)
    reader = _REGISTRY[kind].get(key)
    if reader is None and not _plugins["loaded"]:
        load_plugins()
        reader = _REGISTRY[kind].get(key)
    return reader.fn if reader is not None else None


def providers() -> tuple:
    """The modules that registered readers in this process (sorted), for :func:`load_providers` in a worker."""
    return tuple(sorted({r.provider for table in _REGISTRY.values() for r in table.values()
                         if r.provider != __name__}))


def load_providers(names) -> None:
    """Import the modules ``names`` (from :func:`providers` of the parent process); they register themselves."""
    for name in names or ():
        importlib.import_module(name)


def missing(path, what: str = "CAD file") -> InputError:
    """The one-line error for a file no registered reader takes."""
    key = key_of(path)
    if key == BUILTIN_PREFIX or key in CAD_SUFFIXES:
        shown = "builtin parts" if key == BUILTIN_PREFIX else f"'{Path(str(path)).suffix}' files"
        return InputError(f"reading {shown} needs FreeCAD, whose readers are not loaded in this process (install "
                          "FreeCAD: apt-get install freecad, then `make setup`; in Python: import "
                          "freecad_voxinspect.workbench.app), or give a .npz nominal", path=path)
    return InputError(f"unsupported {what} format '{Path(str(path)).suffix}' (use {SUPPORTED_TEXT})", path=path)


def _check_file(path) -> None:
    spec = str(path)
    if spec.startswith(BUILTIN_PREFIX):
        return
    p = Path(spec)
    if not p.exists():
        raise InputError("file not found", path=p)
    if not p.is_file() or not os.access(p, os.R_OK):
        raise InputError("not a readable file", path=p)


def load_nominal(path, object_name: Optional[str] = None, deflection: float = 0.02):
    """The :class:`~freecad_voxinspect.nominal.faces.Nominal` of a CAD file (any registered format; ``.npz``
    always); ``object_name`` / ``deflection`` are for the CAD readers (an ``.npz`` is already tessellated)."""
    _check_file(path)
    fn = find("nominal", path)
    if fn is None:
        raise missing(path)
    return fn(path, object_name=object_name, deflection=deflection)


def face_count(path) -> int:
    """Number of faces (``Face1…FaceN``) of a CAD file read by a registered ``faces`` reader."""
    _check_file(path)
    fn = find("faces", path)
    if fn is None:
        raise missing(path)
    return fn(path)


# ----------------------------------------------------------------------------------- the core's own readers
def _npz_nominal(path, object_name=None, deflection=0.02):
    from freecad_voxinspect.nominal.npz import load_nominal as _load

    return _load(path)


def _npz_faces(path) -> int:
    from freecad_voxinspect.nominal.npz import face_count as _count

    return _count(path)


register("nominal", ".npz", _npz_nominal, provider=__name__)
register("faces", ".npz", _npz_faces, provider=__name__)
