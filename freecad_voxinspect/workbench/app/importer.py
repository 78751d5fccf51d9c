"""Scan import into a ``Points::Feature`` (FreeCAD's open/insert hooks for PLY/PCD/XYZ/ASC/PTS/E57, see Init.py).

Display and computation are separate: FreeCAD draws at most ``MAX_DISPLAY`` points (a seeded random subset).
Where the full cloud lives is a user setting (``preferences.scan_storage()``):

* ``"link"`` (default): the document keeps the display copy and the scan file's path (``SourceFile``); the full
  cloud is read from that file when Segment or Inspect need it (cached per file, size and modification time).
  Saved documents stay small (a 2·10^6-point scan no longer adds 48 MB of float64 to the FCStd). If the file
  has gone, the display copy is used and the Report view says so.
* ``"full"``: the full cloud (float64, mm) is also kept in the document as an included ``.npy`` file
  (``FullCloud``), so the FCStd is self-contained. Clouds without a file (predicted scans) are always kept so.

The units check is the core's (:mod:`freecad_voxinspect.cloud.units`, the one the inspection uses): it compares the
cloud's extent with the part's (or, without a part, with what a moulded part can be) and tells mm, metres and
inches apart.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np

import FreeCAD

from freecad_voxinspect.cloud import units as _units
from freecad_voxinspect.cloud.io import read_cloud
from freecad_voxinspect.cloud.units import UnitsCheck  # noqa: F401  (re-exported: the check's result)
from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.workbench.app import transaction

MAX_DISPLAY = 1_000_000
SCAN_TYPE = "Scan"


def check_units(points: np.ndarray, part_size=None) -> UnitsCheck:
    """Guess the cloud's units against the part (its box extents, its box diagonal, or None): the core's one units
    check, :func:`freecad_voxinspect.cloud.units.check_units` (mm, m and inch)."""
    return _units.check_units(points, part_size)


def display_subset(n: int, limit: int = MAX_DISPLAY, seed: int = 0) -> np.ndarray:
    """Sorted indices of the points to draw: all when ``n <= limit``, else a seeded random ``limit`` of them."""
    if n <= limit:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, size=limit, replace=False))


def import_scan(doc, path, *, factor: float = 1.0, max_display: int = MAX_DISPLAY, name: str | None = None,
                points: np.ndarray | None = None):
    """Read ``path`` (or take ``points``), scale by ``factor`` to mm, add a Points feature; returns it."""
    path = Path(path)
    pts = read_cloud(path) if points is None else np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise InputError("no points to import", path)
    pts = pts * float(factor)
    shown = display_subset(len(pts), max_display)
    from freecad_voxinspect.workbench.app.preferences import scan_storage

    keep_full = scan_storage() == "full"
    with transaction(doc, f"VoxInspect: import scan {path.name}"):
        obj = add_cloud_object(doc, name or "Scan", path.stem, pts, shown, keep_full=keep_full, props=(
            ("App::PropertyString", "VoxInspectType", SCAN_TYPE, "kind of VoxInspect object"),
            ("App::PropertyString", "SourceFile", str(path.resolve()), "the scan file"),
            ("App::PropertyInteger", "PointCount", len(pts), "points in the full cloud"),
            ("App::PropertyInteger", "DisplayedPoints", len(shown), "points drawn (decimated above the limit)"),
            ("App::PropertyFloat", "ScaleToMm", float(factor), "factor applied to the file's coordinates"),
        ))
        if not keep_full:
            _remember(obj, pts)
        doc.recompute()
    return obj


def add_cloud_object(doc, name: str, label: str, points: np.ndarray, shown: np.ndarray, props,
                     keep_full: bool = True) -> object:
    """A Points feature drawing ``points[shown]``, with read-only VoxInspect properties ``props`` ((kind, name,
    value, description), …) and, with ``keep_full``, the full cloud kept in the document (``FullCloud``, a
    float64 .npy) so :func:`scan_points` returns every point after a save and reload. Call inside a
    transaction."""
    import Points

    obj = doc.addObject("Points::Feature", name)
    obj.Label = label
    kernel = Points.Points()
    kernel.addPoints([tuple(p) for p in points[shown].tolist()])
    obj.Points = kernel
    for kind, prop, value, description in props:
        obj.addProperty(kind, prop, "VoxInspect", description)
        setattr(obj, prop, value)
        obj.setEditorMode(prop, 1)
    if not keep_full:
        return obj
    obj.addProperty("App::PropertyFileIncluded", "FullCloud", "VoxInspect", "full cloud (float64 .npy, mm)")
    fd, tmp = tempfile.mkstemp(suffix=".npy", prefix="voxinspect_cloud_")
    os.close(fd)
    try:
        np.save(tmp, points)
        obj.FullCloud = tmp
    finally:
        os.unlink(tmp)
    return obj


_LINKED: dict = {}  # (file, size, mtime, scale) → the full cloud in mm, for scans stored as a link


def _file_key(path: str, scale: float):
    try:
        st = os.stat(path)
    except OSError:
        return None
    return (os.path.realpath(path), st.st_size, st.st_mtime_ns, float(scale))


def _remember(obj, points: np.ndarray) -> None:
    key = _file_key(getattr(obj, "SourceFile", ""), getattr(obj, "ScaleToMm", 1.0))
    if key is not None:
        _LINKED.clear()  # one full cloud kept in memory: a session imports scans one after the other
        _LINKED[key] = points


def scan_points(obj) -> np.ndarray:
    """The full cloud (mm) of a scan imported by :func:`import_scan`: the copy in the document, else the linked
    scan file, else (file gone) the display copy, with a warning in the Report view."""
    if getattr(obj, "FullCloud", ""):
        return np.load(obj.FullCloud)
    source = getattr(obj, "SourceFile", "")
    if source:
        key = _file_key(source, getattr(obj, "ScaleToMm", 1.0))
        if key is not None:
            if key not in _LINKED:
                _LINKED.clear()
                _LINKED[key] = read_cloud(Path(source)) * float(getattr(obj, "ScaleToMm", 1.0))
            return _LINKED[key]
        FreeCAD.Console.PrintWarning(f"VoxInspect: {obj.Label}: the scan file {source} is not there any more; "
                                     f"using the {obj.Points.CountPoints} points drawn in the document\n")
    if hasattr(obj, "Points"):
        return np.array([(p.x, p.y, p.z) for p in obj.Points.Points], dtype=np.float64)
    raise InputError(f"{getattr(obj, 'Label', obj)} is not a scan")


def is_scan(obj) -> bool:
    """True for a scan imported by VoxInspect."""
    return getattr(obj, "VoxInspectType", None) == SCAN_TYPE


def open(filename: str):  # noqa: A001 (FreeCAD's importer hook)
    """FreeCAD hook: a new document holding the scan."""
    doc = FreeCAD.newDocument(Path(filename).stem.replace(" ", "_") or "Scan")
    return import_scan(doc, filename)


def insert(filename: str, docname: str):
    """FreeCAD hook: the scan into the document ``docname``."""
    try:
        doc = FreeCAD.getDocument(docname)
    except NameError:
        doc = FreeCAD.newDocument(docname)
    return import_scan(doc, filename)
