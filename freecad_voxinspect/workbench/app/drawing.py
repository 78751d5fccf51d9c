"""The annotated TechDraw page(s) of one result group, as a designer hands them on.

An ISO 216 A sheet in landscape (A4 … A0), VoxInspect's own template of that size (ISO 5457 frame, a title block
whose fields have known widths: part, cavity, plan, date, scale, sheet, verdict counts), third-angle projection:
top view above the front view, right view beside it, an isometric view in the free corner. The sheet is chosen
from the part's extent and the number of balloons (:func:`choose_sheet`: the smallest sheet on which the views are
drawn large enough and every balloon finds a free place), or forced (``sheet="A2"``). One standard scale (ISO
5455: 1:1, 1:2, 2:1, 1:5, 5:1, …) for the three orthographic views, the largest at which they fit the view area
with room for the balloons; the isometric view gets its own. A balloon per characteristic — per instance of a
pattern (``instances`` of the results: each its own balloon, value and verdict colour) — on the view that shows
its feature best, with its id, actual value, deviation and nominal + tolerance, coloured by verdict and placed so
that it overlaps no view, caption or other balloon (greedy search around the view). A results table — a
``TechDraw::DrawViewSpreadsheet`` of a ``Spreadsheet::Sheet``, the table TechDraw builds headless on 0.20 and
1.x — with a row per characteristic and its verdict cell coloured; every text at least 2.5 mm high (ISO 3098,
at 1:1 print): rows that do not fit the first sheet continue on further sheets (more TechDraw pages of the same
size, "Sheet 2/2" in their title block) instead of shrinking. Face names appear only in the table's "Feature"
column, as a secondary reference.

The page is built with App-side TechDraw objects (possible headless); colours of balloons are view properties
and exporting to PDF/SVG needs TechDrawGui, so :func:`export_page` requires the GUI. The export is written to
temporary files and moved into place once complete (the sheets of a drawing joined into one PDF with poppler's
``pdfunite``; one SVG per sheet): an error leaves no half-written file. Face positions on a view are projected
like TechDraw projects (its view frame, centred on the shape's bounding box in that frame; the test compares with
the edges TechDraw drew).
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import FreeCAD

from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.plan.model import is_geometric, is_face_name, normalise_characteristic
from freecad_voxinspect.workbench.app import document, labels, preferences, transaction

#: VoxInspect's templates, one per sheet size (fields sized for the texts written into them)
TEMPLATE_DIR = Path(__file__).resolve().parents[3] / "resources" / "templates"
#: the A3 one (the default sheet); FreeCAD's A3 landscape as a fallback
OWN_TEMPLATE = TEMPLATE_DIR / "VoxInspect_A3_Landscape.svg"
#: FreeCAD's A3 landscape title-block template, by its name in FreeCAD 1.x, then 0.20/0.21 (first present wins)
TEMPLATES = ("A3_Landscape_TD.svg", "A3_LandscapeTD.svg")
#: ISO 216 A sizes in landscape, (width, height) mm, smallest first
SHEETS = {"A4": (297.0, 210.0), "A3": (420.0, 297.0), "A2": (594.0, 420.0), "A1": (841.0, 594.0),
          "A0": (1189.0, 841.0)}
#: what ``sheet=`` takes: "auto" (chosen from the part and its balloons) or a size
SHEET_CHOICES = ("auto",) + tuple(SHEETS)
#: results table columns: header, width (mm); each header fits its column at the table's text height
TABLE_COLUMNS = (("No.", 11.0), ("Characteristic", 26.0), ("Nominal", 15.0), ("Tolerance", 24.0), ("Actual", 14.0),
                 ("Deviation", 15.0), ("U (k=2)", 13.0), ("Verdict", 20.0), ("Feature", 20.0))
TABLE_W = sum(w for _, w in TABLE_COLUMNS)
TABLE_GAP = 8.0  # mm between two table blocks side by side on a continuation sheet
TABLE_TITLE_H = 9.0  # mm above a table block for its title
#: ISO 3098: no text smaller than this (mm, at 1:1 print)
MIN_TEXT = 2.5
#: the table's row height (mm): its text (0.46 of a row) just above MIN_TEXT
ROW_H = 5.5
#: a sheet is large enough when the largest orthographic view is drawn at least this long (mm) …
MIN_VIEW_MM = 70.0


@dataclass(frozen=True)
class Sheet:
    """A landscape A sheet and its areas, page rectangles (x0, y0, x1, y1) in mm, TechDraw's page frame (origin
    bottom left, y up): the ISO 5457 frame (20 mm filing margin left, 10 mm elsewhere), the 180 × 36 mm title block
    bottom right, the results table at the right above it, the views left of the table, the notes left of the
    title block; on a continuation sheet the tables take the whole area above the title block. An A4 sheet is
    too narrow for views and table side by side: its first sheet has the views only, the table follows on
    sheet 2."""

    name: str
    width: float
    height: float

    @property
    def frame(self) -> tuple:
        return (20.0, 10.0, self.width - 10.0, self.height - 10.0)

    @property
    def title_block(self) -> tuple:
        return (self.width - 190.0, 10.0, self.width - 10.0, 46.0)

    @property
    def table_on_first(self) -> bool:
        return self.width >= 400.0

    @property
    def table_area(self) -> tuple:
        return (self.width - 12.0 - TABLE_W, 48.0, self.width - 12.0, self.height - 12.0)

    @property
    def view_area(self) -> tuple:
        right = self.width - 16.0 - TABLE_W if self.table_on_first else self.width - 12.0
        return (22.0, 48.0, right, self.height - 12.0)

    @property
    def notes_area(self) -> tuple:
        return (22.0, 12.0, self.width - 192.0, 46.0)

    @property
    def continuation_area(self) -> tuple:
        return (22.0, 48.0, self.width - 12.0, self.height - 12.0)

    @property
    def template(self) -> Path:
        return TEMPLATE_DIR / f"VoxInspect_{self.name}_Landscape.svg"

    def rows_per_block(self, continuation: bool = False) -> int:
        """Table rows (header included) one table block holds (none on an A4's first sheet)."""
        if not (continuation or self.table_on_first):
            return 0
        a = self.continuation_area if continuation else self.table_area
        return int((a[3] - a[1] - TABLE_TITLE_H) / ROW_H + 1e-9)

    def blocks(self, continuation: bool = False) -> int:
        """Table blocks side by side: one on the first sheet, as many as fit on a continuation sheet."""
        if not continuation:
            return 1
        a = self.continuation_area
        return max(1, int((a[2] - a[0] + TABLE_GAP) / (TABLE_W + TABLE_GAP)))


def get_sheet(name: str) -> Sheet:
    """The sheet of that size (``A4`` … ``A0``, any case)."""
    key = str(name).strip().upper()
    if key not in SHEETS:
        raise VoxInspectError(f"sheet {name!r}: choose one of {', '.join(SHEET_CHOICES)}")
    return Sheet(key, *SHEETS[key])


A3 = Sheet("A3", *SHEETS["A3"])
PAGE_W, PAGE_H = A3.width, A3.height
FRAME, TITLE_BLOCK, VIEW_AREA, TABLE_AREA, NOTES_AREA = (A3.frame, A3.title_block, A3.view_area, A3.table_area,
                                                         A3.notes_area)
#: editable text of the own template → (field width mm, font height mm), as drawn in the template
TITLE_FIELDS = {"PartName": (116.0, 5.0), "Cavity": (56.0, 5.0), "Plan": (176.0, 3.5), "CreationDate": (29.0, 3.2),
                "FC-Scale": (21.0, 3.2), "SheetNumber": (13.0, 3.2), "Summary": (84.0, 3.2)}
#: name, view direction, x direction, grid cell (column, row; row 0 is the upper row): third-angle projection
VIEWS = (
    ("Front", (0, -1, 0), (1, 0, 0), (0, 1)),
    ("Right", (1, 0, 0), (0, 1, 0), (1, 1)),
    ("Top", (0, 0, 1), (1, 0, 0), (0, 0)),
    ("Isometric", (1, -1, 1), (1, 1, 0), (1, 0)),
)
#: ISO 5455 scales, largest first
STANDARD_SCALES = (50.0, 20.0, 10.0, 5.0, 2.0, 1.0, 0.5, 0.2, 0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001)
GAP_X, GAP_Y = 26.0, 17.0  # page mm left for balloons around and between the views (three gaps each way)
BALLOON_FONT = MIN_TEXT  # mm
CAPTION_FONT = 3.5
CAPTION_GAP = 4.8  # mm from a view's lower edge to its caption's centre
SHEET_ROW = 30.0  # spreadsheet units per row (TechDraw draws a sheet in these units; the view's scale makes mm)
#: page mm per unit of a symbol's SVG at scale 1: TechDraw draws a symbol's (and a sheet's) SVG units as CSS px
SYMBOL_MM = 25.4 / 96.0
KINK = 2.5  # mm, the horizontal end of a balloon's leader
#: how long to wait for TechDraw to project a view (FreeCAD ≥ 0.21 projects in a worker thread)
GEOMETRY_TIMEOUT_S = 120.0
GUI_NEEDED = ("exporting the drawing needs the FreeCAD GUI (TechDrawGui): run it inside FreeCAD, or headless "
              "as `xvfb-run freecad script.py`")


def _vec(t) -> "FreeCAD.Vector":
    v = FreeCAD.Vector(*[float(c) for c in t])
    return v.normalize() if v.Length else v


def scale_text(scale: float) -> str:
    """``2:1``, ``1:1``, ``1:10``."""
    return f"{scale:g}:1" if scale >= 1 else f"1:{1 / scale:g}"


def _view_extent(shape, direction, xdir) -> tuple:
    d, x = _vec(direction), _vec(xdir)
    y = d.cross(x)
    bb = shape.BoundBox
    corners = [FreeCAD.Vector(a, b, c) for a in (bb.XMin, bb.XMax) for b in (bb.YMin, bb.YMax)
               for c in (bb.ZMin, bb.ZMax)]
    xs, ys = [p.dot(x) for p in corners], [p.dot(y) for p in corners]
    return max(xs) - min(xs), max(ys) - min(ys)


def _iso_extent(shape) -> tuple:
    """Width and height of the isometric view at scale 1 (the shape's vertices projected; the bounding box's
    corners would overestimate it)."""
    x, y, _ = view_frame(VIEWS[3][1], VIEWS[3][2])
    pts = [v.Point for v in shape.Vertexes] or [shape.BoundBox.Center]
    for e in shape.Edges:  # circles and splines bulge beyond their vertices
        try:
            pts.extend(e.discretize(8))
        except Exception:  # noqa: BLE001
            pass
    xs, ys = [p.dot(x) for p in pts], [p.dot(y) for p in pts]
    return max(xs) - min(xs), max(ys) - min(ys)


def _grid_size(shape) -> tuple:
    """Unscaled (column 0 width, column 1 width, row 0 height, row 1 height) of the orthographic views."""
    ext = {name: _view_extent(shape, d, x) for name, d, x, _ in VIEWS[:3]}
    return (max(ext["Front"][0], ext["Top"][0]), ext["Right"][0], ext["Top"][1],
            max(ext["Front"][1], ext["Right"][1]))


def choose_scale(shape, area: tuple = VIEW_AREA) -> float:
    """The largest ISO 5455 scale at which the front, top and right views fit ``area`` with the balloon gaps."""
    c0, c1, r0, r1 = _grid_size(shape)
    w, h = area[2] - area[0], area[3] - area[1]
    for s in STANDARD_SCALES:
        if s * (c0 + c1) + 3 * GAP_X <= w and s * (r0 + r1) + 3 * GAP_Y <= h:
            return s
    return STANDARD_SCALES[-1]


def layout_views(shape, scale: float, area: tuple = VIEW_AREA) -> dict:
    """Page rectangles of the views: name → (centre x, centre y, width, height, scale); the orthographic views
    aligned (front/top share x, front/right share y), the isometric view in the upper right cell at the largest
    standard scale that fits it."""
    c0, c1, r0, r1 = (scale * v for v in _grid_size(shape))
    x0, y0, x1, y1 = area
    # the views kept together (the gap between them at most 1.5 balloon gaps), the group centred in the area
    mx = min((x1 - x0 - c0 - c1) / 3.0, 1.5 * GAP_X)
    my = min((y1 - y0 - r0 - r1) / 3.0, 1.5 * GAP_Y)
    gx, gy = (x1 - x0 - c0 - c1 - mx) / 2.0, (y1 - y0 - r0 - r1 - my) / 2.0
    cols = (x0 + gx + c0 / 2, x0 + gx + mx + c0 + c1 / 2)
    rows = (y1 - gy - r0 / 2, y1 - gy - my - r0 - r1 / 2)
    out = {}
    for name, d, xd, (col, row) in VIEWS[:3]:
        w, h = _view_extent(shape, d, xd)
        out[name] = (cols[col], rows[row], w * scale, h * scale, scale)
    # the isometric view: the free cell right of the top view and above the right view
    ix0, iy0 = x0 + gx + 0.5 * mx + c0, y1 - gy - 0.5 * my - r0
    cw, ch = x1 - ix0 - 4.0, y1 - iy0 - 4.0 - CAPTION_FONT * 2
    iw, ih = _iso_extent(shape)
    iso = next((s for s in STANDARD_SCALES if s * iw <= cw and s * ih <= ch), STANDARD_SCALES[-1])
    out["Isometric"] = (ix0 + (x1 - ix0) / 2, iy0 + CAPTION_FONT * 2 + (y1 - iy0 - CAPTION_FONT * 2) / 2,
                        iw * iso, ih * iso, iso)
    return out


def _best_view(shape, faces: list, load: list | None = None) -> int:
    """Index of the orthographic view showing the first face edge-on (plane) or as a circle (cylinder); among equally
    good views the one with the fewest balloons so far (``load``)."""
    load = load or [0, 0, 0]
    for name in faces:
        idx = int(name[4:]) - 1 if name[4:].isdigit() else -1
        if not 0 <= idx < len(shape.Faces):
            continue
        face = shape.Faces[idx]
        surf = face.Surface
        kind = type(surf).__name__
        if kind == "Plane":
            u, v = surf.parameter(face.CenterOfMass)
            ref = face.normalAt(u, v)
        elif hasattr(surf, "Axis"):
            ref = surf.Axis
        else:
            return 0
        scores = [round(abs(ref.dot(_vec(d))), 3) for _, d, _, _ in VIEWS[:3]]
        if kind != "Plane":  # a cylinder, cone, sphere, torus: where its axis points at the viewer (a circle)
            scores = [1.0 - sc for sc in scores]
        return min(range(3), key=lambda i: (scores[i], load[i], i))
    return 0


def template_path(resource_dir: str | None = None, own: Path | None = OWN_TEMPLATE) -> Path:
    """VoxInspect's template (``own``) if present, else FreeCAD's A3 landscape TechDraw template, looked up in its
    resource folder (the file name changed between 0.20 and 1.0): one of :data:`TEMPLATES`, else any other A3
    landscape template there (title block first)."""
    if own is not None and Path(own).is_file():
        return Path(own)
    base = Path(resource_dir if resource_dir is not None else FreeCAD.getResourceDir()) / "Mod" / "TechDraw" / "Templates"
    for name in TEMPLATES:
        if (base / name).is_file():
            return base / name
    others = sorted(base.rglob("A3*Landscape*.svg"), key=lambda p: ("blank" in p.name.lower(), p.name))
    if others:
        return others[0]
    raise VoxInspectError(f"no A3 landscape TechDraw template in {base} (is FreeCAD's TechDraw installed?)")


_QT_APP = []  # the QCoreApplication made for a headless FreeCAD (kept alive for the process)


def _process_qt_events() -> None:
    """Deliver pending Qt events; headless (freecadcmd, FreeCAD imported as a module) there is no Qt application,
    so one is made once: FreeCAD 1.x hands a finished view projection to the view through the Qt event loop."""
    import locale

    QtCore = _qtcore()
    app = QtCore.QCoreApplication.instance()
    if app is None:
        saved = locale.setlocale(locale.LC_ALL)
        app = QtCore.QCoreApplication(["voxinspect"])
        locale.setlocale(locale.LC_ALL, saved)  # Qt sets the locale from the environment: keep the caller's
        _QT_APP.append(app)
    app.processEvents()


def _qtcore():
    """Qt's QtCore as FreeCAD uses it (:func:`_import_qtcore`); with PySide loaded, narwhals' protocols break
    ``isinstance(x, Sized)`` on Python 3.13 (see :mod:`open3d_guard`): guarded here too, for headless use."""
    from freecad_voxinspect.workbench.app import open3d_guard

    open3d_guard.install()
    QtCore = _import_qtcore()
    open3d_guard.repair_module_names()
    return QtCore


def _import_qtcore():
    """Its PySide shim (on sys.path inside FreeCAD; in FreeCAD's Ext folder when FreeCAD is imported as a
    module), else PySide2, else PySide6."""
    import os
    import sys
    import warnings

    warnings.filterwarnings("ignore", category=DeprecationWarning, module="importlib._bootstrap")  # PySide2 on 3.13
    try:
        from PySide import QtCore

        return QtCore
    except ImportError:
        pass
    for ext in (os.path.join(FreeCAD.getHomePath(), "Ext"), "/usr/share/freecad/Ext", "/usr/lib/freecad/Ext"):
        if os.path.isdir(os.path.join(ext, "PySide")) and ext not in sys.path:
            sys.path.append(ext)
            try:
                from PySide import QtCore

                return QtCore
            except ImportError:
                sys.path.remove(ext)
    try:
        from PySide2 import QtCore
    except ImportError:
        from PySide6 import QtCore
    return QtCore


def _has_geometry(view) -> bool:
    try:
        return len(view.getVisibleEdges()) > 0
    except Exception:  # noqa: BLE001 (TechDraw raises while the view has no geometry object yet)
        return False


def wait_for_geometry(views, timeout: float = GEOMETRY_TIMEOUT_S) -> None:
    """Return once every part view has its projected edges and TechDraw's worker threads are idle.

    FreeCAD 0.20 projects inside ``recompute()``. 1.x runs the hidden-line removal, then the face finding, in
    Qt's global thread pool and installs their results from the Qt event loop: a cosmetic vertex added before
    that crashes (SIGSEGV), and a document closed while a thread still runs aborts FreeCAD."""
    QtCore = _qtcore()
    pool = QtCore.QThreadPool.globalInstance()
    pending = [v for v in views if v.TypeId == "TechDraw::DrawViewPart"]
    deadline = time.monotonic() + timeout
    while True:
        pending = [v for v in pending if not _has_geometry(v)]
        if not pending and pool.activeThreadCount() == 0 and QtCore.QCoreApplication.instance() is None:
            return  # FreeCAD 0.20, headless: projected in recompute(), no event loop involved
        idle = pool.waitForDone(20)
        _process_qt_events()  # delivers the finished projections (which may start the face finding)
        pending = [v for v in pending if not _has_geometry(v)]
        if not pending and idle and pool.activeThreadCount() == 0:
            return
        if time.monotonic() > deadline:
            if pending:
                raise VoxInspectError(f"TechDraw did not project the view(s) {', '.join(v.Label for v in pending)} "
                                      f"within {timeout:.0f} s")
            return  # every view is projected; the pool is busy with something else


def view_frame(direction, xdir) -> tuple:
    """The view's axes in 3D: (x, y, direction), y = direction × x (TechDraw's projection frame)."""
    d, x = _vec(direction), _vec(xdir)
    return x, d.cross(x), d


def view_centre(shape, direction, xdir) -> tuple:
    """The point of the view plane that TechDraw puts at the view's centre: the centre of the shape's bounding
    box in the view's frame."""
    x, y, d = view_frame(direction, xdir)
    m = FreeCAD.Matrix(x.x, x.y, x.z, 0, y.x, y.y, y.z, 0, d.x, d.y, d.z, 0, 0, 0, 0, 1)
    moved = shape.copy()
    moved.transformShape(m)
    c = moved.BoundBox.Center
    return c.x, c.y


def _project(view, point, centre=None) -> tuple:
    """(x, y) of a 3D point on ``view`` in unscaled view coordinates (relative to the view's centre), as TechDraw
    projects it. Computed, not asked from TechDraw: its cosmetic vertices (``makeCosmeticVertex3d``) corrupt the
    heap in FreeCAD 1.0 when added and removed from Python."""
    x, y, _ = view_frame(view.Direction, view.XDirection)
    cx, cy = centre if centre is not None else view_centre(view.Source[0].Shape, view.Direction, view.XDirection)
    p = FreeCAD.Vector(*point) if not isinstance(point, FreeCAD.Vector) else point
    return p.dot(x) - cx, p.dot(y) - cy


def _remove_page(doc, page) -> None:
    """Remove a page with its views, balloons first, the table's spreadsheet and the template last."""
    views = sorted(page.Views, key=lambda v: v.TypeId != "TechDraw::DrawViewBalloon")
    sheets = [v.Source.Name for v in views if v.TypeId == "TechDraw::DrawViewSpreadsheet" and v.Source is not None]
    names = [v.Name for v in views] + [page.Name] + sheets + ([page.Template.Name] if page.Template is not None else [])
    for name in names:
        if doc.getObject(name) is not None:
            doc.removeObject(name)


# --- texts ---------------------------------------------------------------------------------------------------

_NARROW, _WIDE = set("iljtfrI.,:;'|!()[] "), set("mwMWØ@%+\u2212=\u00b1\u2264\u2265\u00d7")


def text_width(text: str, size: float) -> float:
    """Estimated width (mm) of ``text`` in DejaVu Sans at font height ``size`` (errs on the wide side)."""
    em = sum(0.31 if c in _NARROW else 0.86 if c in _WIDE else 0.66 if (c.isupper() or c.isdigit()) else 0.57
             for c in str(text))
    return em * size


def fit_text(text: str, width: float, size: float) -> str:
    """``text`` shortened with "…" until it fits ``width`` mm at font height ``size``."""
    text = str(text)
    if text_width(text, size) <= width:
        return text
    while text and text_width(text + "…", size) > width:
        text = text[:-1]
    return text.rstrip() + "…"


def _ch_of(obj) -> dict:
    """The characteristic dict (inspect format) back from a result object."""
    nan = math.isnan
    return {"id": obj.CharacteristicId, "characteristic": obj.Characteristic, "verdict": obj.Verdict,
            "value": None if nan(obj.Value) else obj.Value, "nominal": obj.Nominal,
            "lower": None if nan(obj.Lower) else obj.Lower, "upper": None if nan(obj.Upper) else obj.Upper}


def _geometric(ch: dict) -> bool:
    return is_geometric(normalise_characteristic(ch.get("characteristic") or ""))


def _decimals(ch: dict) -> int:
    return labels.decimals_for(*labels.absolute_limits(ch))


def _num(x: float, d: int) -> str:
    return labels.short_number(x, d).replace("-", "\u2212")


def nominal_text(ch: dict) -> str:
    """``Ø20``, ``R5``, ``60°``, ``2``; "—" for a geometric tolerance (its nominal is the ideal form)."""
    if _geometric(ch) or ch.get("nominal") is None:
        return "\u2014"
    kind = normalise_characteristic(ch.get("characteristic") or "")
    n = _num(float(ch["nominal"]), _decimals(ch))
    return {"diameter": f"\u00d8{n}", "radius": f"R{n}", "angle": f"{n}\u00b0"}.get(kind, n)


def tolerance_text(ch: dict) -> str:
    """``±0.02``, ``+0.05/−0.1``, ``0/−0.2``; a one-sided dimension as its limit (``≤ 20.05``); a geometric
    tolerance as its zone (``0.75``)."""
    d = _decimals(ch)
    lo, hi = ch.get("lower"), ch.get("upper")
    if _geometric(ch):
        return _num(float(hi), d) if hi is not None and lo in (None, 0.0) else document.limits_text(ch)
    if lo is None or hi is None:
        return document.limits_text(ch).strip("[]")

    def signed(x):
        return "0" if abs(x) < 1e-12 else ("+" if x > 0 else "") + _num(x, d)

    if abs(lo + hi) < 1e-12 and hi > 0:
        return f"\u00b1{_num(hi, d)}"
    return f"{signed(hi)}/{signed(lo)}"


def actual_text(ch: dict) -> str:
    return document.value_text(ch).replace("-", "\u2212")


def deviation_text(ch: dict) -> str:
    """Actual − nominal for a dimension (signed, the actual's decimals); "—" for a geometric tolerance (its actual
    is the deviation) or when not measured."""
    value = ch.get("value")
    if _geometric(ch) or value is None or not math.isfinite(float(value)) or ch.get("nominal") is None:
        return "\u2014"
    d = _decimals(ch)
    dev = round(float(value) - float(ch["nominal"]), d)
    return f"{0.0:.{d}f}" if dev == 0 else f"{dev:+.{d}f}".replace("-", "\u2212")


def balloon_text(ch: dict) -> str:
    """The balloon: ``PIN1 1.970 −0.030 Ø2 ±0.02 ✗`` (id, actual, deviation, nominal + tolerance, verdict mark);
    a geometric tolerance ``FLAT 0.0004 ≤0.01 ✓`` (actual and zone)."""
    mark = document.SYMBOLS.get(ch.get("verdict"), "?")
    if _geometric(ch):
        return f"{ch.get('id')} {actual_text(ch)} \u2264{tolerance_text(ch)} {mark}"
    dev = deviation_text(ch)
    dev = "" if dev == "\u2014" else f" {dev}"
    nom = nominal_text(ch)
    return f"{ch.get('id')} {actual_text(ch)}{dev} {nom} {tolerance_text(ch)} {mark}"


def feature_text(obj) -> str:
    """The faces as a secondary reference: ``Face7``, ``Face111 +5``."""
    names = [str(f) for f in obj.FeatureNames]
    if not names:
        return ""
    return names[0] + (f" +{len(names) - 1}" if len(names) > 1 else "")


def characteristic_text(obj) -> str:
    """``position A|B|C``: the kind in words and its datums (datum letters only: faces are not datum names)."""
    kind = str(obj.Characteristic).replace("_", " ")
    datums = [d for d in obj.Datums if d and not is_face_name(d)]
    return f"{kind} {'|'.join(datums)}" if datums else kind


def plan_text(group) -> str:
    """The plan the group was inspected against, without folders: ``protocol.csv``, ``AP242 PMI of x.stp``."""
    try:
        plan = str(json.loads(group.ResultsJson or "{}").get("plan") or "")
    except ValueError:
        plan = ""
    if not plan:
        return "\u2014"
    head, sep, path = plan.rpartition(" of ")
    if sep and ("/" in path or "\\" in path):
        return f"{head} of {Path(path).name}"
    return Path(plan).name if ("/" in plan or "\\" in plan) else plan


def summary_text(group) -> str:
    """``12 accept · 2 undecided`` (verdicts that occur)."""
    counts = [(v, int(group.Summary.get(v, "0") or 0)) for v in document.VERDICTS]
    return " \u00b7 ".join(f"{n} {v}" for v, n in counts if n) or "no characteristics"


def ink(rgb) -> tuple:
    """A verdict colour dark enough for text on white (light colours, e.g. info's light blue, darkened)."""
    r, g, b = (float(c) for c in rgb[:3])
    lum = 0.2126 * r + 0.7152 * g + 0.0722 * b
    if lum <= 0.65:
        return (r, g, b)
    k = 0.5 / lum
    return (r * k, g * k, b * k)


def tint(rgb, amount: float = 0.35) -> tuple:
    """The colour mixed with white (``amount`` of the colour): a cell background."""
    return tuple(amount * float(c) + (1.0 - amount) for c in rgb[:3])


# --- balloon placement ---------------------------------------------------------------------------------------

def _overlap(a, b, pad: float = 0.0) -> bool:
    return a[0] - pad < b[2] and b[0] - pad < a[2] and a[1] - pad < b[3] and b[1] - pad < a[3]


def _inside(box, area) -> bool:
    return box[0] >= area[0] and box[1] >= area[1] and box[2] <= area[2] and box[3] <= area[3]


def _ccw(a, b, c) -> float:
    return (b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0])


def _segments_cross(p1, p2, q1, q2) -> bool:
    if (max(p1[0], p2[0]) < min(q1[0], q2[0]) or max(q1[0], q2[0]) < min(p1[0], p2[0])
            or max(p1[1], p2[1]) < min(q1[1], q2[1]) or max(q1[1], q2[1]) < min(p1[1], p2[1])):
        return False
    d1, d2 = _ccw(q1, q2, p1), _ccw(q1, q2, p2)
    d3, d4 = _ccw(p1, p2, q1), _ccw(p1, p2, q2)
    return d1 * d2 < 0 and d3 * d4 < 0


def _segment_hits_box(p, q, box) -> bool:
    if max(p[0], q[0]) < box[0] or min(p[0], q[0]) > box[2] or max(p[1], q[1]) < box[1] or min(p[1], q[1]) > box[3]:
        return False  # apart (the common case, tested first)
    if _inside((min(p[0], q[0]), min(p[1], q[1]), max(p[0], q[0]), max(p[1], q[1])), box):
        return True
    corners = ((box[0], box[1]), (box[2], box[1]), (box[2], box[3]), (box[0], box[3]))
    return any(_segments_cross(p, q, corners[i], corners[(i + 1) % 4]) for i in range(4))


def _leader_end(anchor, box) -> tuple:
    """Where TechDraw's leader leaves a rectangular balloon: the middle of its side facing the anchor, then a
    horizontal kink of :data:`KINK` mm."""
    cy = 0.5 * (box[1] + box[3])
    return (box[0] - KINK, cy) if anchor[0] <= 0.5 * (box[0] + box[2]) else (box[2] + KINK, cy)


def _ring(rect, dist: float, w: float, h: float, step: float):
    """Balloon centres on a rectangle ``dist`` mm outside ``rect`` (so that the box clears it by ``dist``)."""
    x0, y0 = rect[0] - dist - w / 2, rect[1] - dist - h / 2
    x1, y1 = rect[2] + dist + w / 2, rect[3] + dist + h / 2
    nx, ny = max(1, int((x1 - x0) / step)), max(1, int((y1 - y0) / step))
    for i in range(nx + 1):
        x = x0 + (x1 - x0) * i / nx
        yield x, y1
        yield x, y0
    for j in range(1, ny):
        y = y0 + (y1 - y0) * j / ny
        yield x0, y
        yield x1, y


def place_balloons(items: list, obstacles: list, area: tuple) -> list:
    """Greedy placement: ``items`` = [(anchor (x, y), view rectangle, width, height)] in page mm; returns
    [(box, clean)] in the same order, each box clear of ``obstacles``, of the other boxes and inside ``area``
    where possible (``clean`` False where no such place was found), the shortest leader that crosses few other
    leaders and boxes."""
    placed: list = []  # (box, leader)
    out = []
    for anchor, rect, w, h in items:
        best = None
        for dist in (4.0, 8.0, 13.0, 19.0, 27.0, 38.0):
            free = []  # (leader length, order, box, leader end) of the places clear of everything
            for cx, cy in _ring(rect, dist, w, h, 2.5):
                box = (cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2)
                if not _inside(box, area):
                    continue
                if any(_overlap(box, o, 1.0) for o in obstacles) or any(_overlap(box, b, 1.5) for b, _ in placed):
                    continue
                end = _leader_end(anchor, box)
                free.append((math.hypot(end[0] - anchor[0], end[1] - anchor[1]), len(free), box, end))
            for length, _, box, end in sorted(free):
                if best is not None and length >= best[0]:
                    break  # the penalties only add: no longer leader can beat the best
                cost = length + 40.0 * sum(_segments_cross(anchor, end, a, e) for _, (a, e) in placed)
                cost += 150.0 * sum(_segment_hits_box(anchor, end, b) for b, _ in placed)
                cost += 150.0 * sum(_segment_hits_box(a, e, box) for _, (a, e) in placed)  # over an older leader
                cost += 15.0 * sum(_segment_hits_box(anchor, end, o) for o in obstacles if o is not rect)
                if best is None or cost < best[0]:
                    best = (cost, box, end)
            if best is not None and best[0] < dist + 35.0:
                break  # a clean place at this distance: farther rings only lengthen the leader
        if best is None:  # nothing free around the view: the free place in the whole area nearest the anchor
            free = _nearest_free(anchor, w, h, obstacles, [b for b, _ in placed], area)
            box = free or (anchor[0] + 3.0, anchor[1] + 3.0, anchor[0] + 3.0 + w, anchor[1] + 3.0 + h)
            placed.append((box, (anchor, _leader_end(anchor, box))))
            out.append((box, False))
        else:
            placed.append((best[1], (anchor, best[2])))
            out.append((best[1], True))
    return out


def _nearest_free(anchor, w: float, h: float, obstacles: list, boxes: list, area: tuple, step: float = 3.0):
    """The box of size ``w × h`` inside ``area`` clear of ``obstacles`` and ``boxes`` nearest ``anchor``, or None."""
    best = None
    nx, ny = int((area[2] - area[0] - w) / step), int((area[3] - area[1] - h) / step)
    for i in range(nx + 1):
        for j in range(ny + 1):
            x0, y0 = area[0] + i * step, area[1] + j * step
            box = (x0, y0, x0 + w, y0 + h)
            d = math.hypot(x0 + w / 2 - anchor[0], y0 + h / 2 - anchor[1])
            if best is not None and d >= best[0]:
                continue
            if any(_overlap(box, o, 1.0) for o in obstacles) or any(_overlap(box, o, 1.5) for o in boxes):
                continue
            best = (d, box)
    return None if best is None else best[1]


def drawn_text_factor() -> float:
    """How much larger TechDraw draws an annotation's or a balloon's text than its size property says: 1 on
    FreeCAD 0.x; 1.36 on 1.x (measured in its exported SVG under Xvfb: a 2.5 mm balloon text is drawn 3.4 mm
    high, a 4.5 mm annotation 6.1 mm). The layout reserves room for the text as drawn."""
    try:
        major = int(str(FreeCAD.Version()[0]))
    except (ValueError, IndexError):
        major = 0
    return 1.0 if major < 1 else 1.36


def balloon_size(text: str, size: float = BALLOON_FONT) -> tuple:
    """Estimated page size (mm) of a rectangular TechDraw balloon around ``text``, as drawn."""
    size *= drawn_text_factor()
    return text_width(text, size) + 3.5, size * 1.45 + 2.0


# --- the page ------------------------------------------------------------------------------------------------

def build_page(doc, group=None, *, colors: dict | None = None, sheet: str | None = None):
    """Build (or rebuild) the drawing of ``group`` (default: the newest result group) in one transaction; returns
    its first page (:func:`pages_of` gives them all). ``sheet``: "auto" / None (:func:`choose_sheet`) or a size,
    ``A4`` … ``A0``."""
    import TechDraw  # noqa: F401 (registers the TechDraw types)

    forced = None if sheet is None or str(sheet).strip().lower() == "auto" else get_sheet(sheet)
    groups = document.result_groups(doc)
    if group is None:
        if not groups:
            raise VoxInspectError(f"document {doc.Label} has no VoxInspect results: run the inspection first")
        group = groups[-1]
    nominal = group.Nominal
    if nominal is None:
        raise VoxInspectError(f"{group.Label}: its part is gone from the document")
    colors = colors or preferences.verdict_colors()
    results = document.results_of(group)
    shape = nominal.Shape
    plan = _plan_balloons(shape, results)
    sh, scale, boxes = choose_sheet(shape, plan, forced, len(results))
    template_file = sh.template if sh.name != "A3" else template_path()
    if not template_file.is_file():
        raise VoxInspectError(f"no {sh.name} template: {template_file} is missing")
    entries = [(row, r.Verdict) for row, r in zip(table_rows(results)[1:], results)]
    sheets = table_sheets(entries, sh)

    with transaction(doc, f"VoxInspect: drawing {group.ResultName}"):
        for old in [o for o in doc.Objects if o.TypeId == "TechDraw::DrawPage"
                    and getattr(o, "VoxInspectGroup", None) == group]:
            _remove_page(doc, old)
        page = _new_page(doc, group, sh, template_file, 1, len(sheets), scale)
        page.addProperty("App::PropertyInteger", "VoxInspectUnplaced", "VoxInspect",
                         "balloons that found no free place on this sheet (a larger sheet shows them apart)")
        page.VoxInspectUnplaced = sum(not clean for _, clean in boxes)
        layout = layout_views(shape, scale, sh.view_area)
        views = []
        for name, direction, xdir, _ in VIEWS:
            cx, cy, w, h, s = layout[name]
            view = doc.addObject("TechDraw::DrawViewPart", f"VoxInspect{name}")
            view.Label = f"{name} ({group.ResultName})"
            page.addView(view)
            view.Source = [nominal]
            view.Direction, view.XDirection = _vec(direction), _vec(xdir)
            view.ScaleType, view.Scale = "Custom", s
            view.X, view.Y = cx, cy
            views.append(view)
            caption = name if s == scale else f"{name} ({scale_text(s)})"
            note = _text(doc, page, f"VoxInspectCaption{name}", [caption], cx, cy - h / 2 - CAPTION_GAP,
                         (0.0, 0.0, 0.0), CAPTION_FONT)
            note.Label = f"Caption {name}"
        doc.recompute()
        wait_for_geometry(views)
        balloons = _add_balloons(doc, page, views, layout, plan, boxes)
        more = len(sheets) > 1
        if sheets[0]:
            _add_table(doc, page, group, sheets[0][0], colors, sh.table_area,
                       f"Results {group.ResultName}" + (f" (continued on sheet 2/{len(sheets)})" if more else ""))
        _add_notes(doc, page, group, colors, sh.notes_area, page.VoxInspectUnplaced)
        others = []
        for n, blocks in enumerate(sheets[1:], 2):
            cont = _new_page(doc, group, sh, template_file, n, len(sheets), scale)
            area = sh.continuation_area
            for b, rows in enumerate(blocks):
                x0 = area[0] + b * (TABLE_W + TABLE_GAP)
                _add_table(doc, cont, group, rows, colors, (x0, area[1], x0 + TABLE_W, area[3]),
                           f"Results {group.ResultName}, continued ({n}/{len(sheets)})")
            others.append(cont)
        doc.recompute()
        wait_for_geometry(views)
    if FreeCAD.GuiUp:
        style_page(page, balloons, colors)
        for cont in others:
            style_page(cont, [], colors)
    return page


def _new_page(doc, group, sh: Sheet, template_file: Path, number: int, count: int, scale: float):
    """A page of the drawing with its template, title block filled (sheet ``number`` of ``count``)."""
    page = doc.addObject("TechDraw::DrawPage", "VoxInspectPage")
    page.Label = f"Drawing {group.ResultName}" + (f" sheet {number}" if number > 1 else "")
    for kind, prop, doc_text in (("App::PropertyLinkGlobal", "VoxInspectGroup", "the result group drawn"),
                                 ("App::PropertyFloat", "VoxInspectScale", "scale of the orthographic views"),
                                 ("App::PropertyString", "VoxInspectSheet", "sheet size (ISO 216, landscape)"),
                                 ("App::PropertyInteger", "VoxInspectSheetNo", "number of this sheet"),
                                 ("App::PropertyInteger", "VoxInspectSheets", "sheets of the drawing")):
        page.addProperty(kind, prop, "VoxInspect", doc_text)
    page.VoxInspectGroup = group
    page.VoxInspectScale = scale
    page.VoxInspectSheet, page.VoxInspectSheetNo, page.VoxInspectSheets = sh.name, number, count
    template = doc.addObject("TechDraw::DrawSVGTemplate", "VoxInspectTemplate")
    template.Label = f"Template {sh.name}" + (f" sheet {number}" if number > 1 else "")
    template.Template = str(template_file)
    page.Template = template
    _fill_title_block(template, group, scale if number == 1 else None, number, count)
    return page


def pages_of(page) -> list:
    """Every sheet of the drawing ``page`` belongs to, in order (the first sheet first)."""
    group = getattr(page, "VoxInspectGroup", None)
    if group is None:
        return [page]
    pages = [o for o in page.Document.Objects if o.TypeId == "TechDraw::DrawPage"
             and getattr(o, "VoxInspectGroup", None) == group]
    return sorted(pages, key=lambda p: getattr(p, "VoxInspectSheetNo", 1)) or [page]


def table_sheets(entries: list, sh: Sheet) -> list:
    """The table rows (``entries``, header excluded) split over the sheets: [[rows of each block] of each
    sheet]; the first sheet holds one block in its table area, each continuation sheet as many blocks as fit
    side by side above its title block. At least one sheet (with an empty block when there are no rows)."""
    first = max(0, sh.rows_per_block() - 1)
    out = [[entries[:first]] if sh.table_on_first else []]
    rest = entries[first:]
    per_block, blocks = sh.rows_per_block(True) - 1, sh.blocks(True)
    while rest:
        page = []
        for _ in range(blocks):
            if rest:
                page.append(rest[:per_block])
                rest = rest[per_block:]
        out.append(page)
    return out


def style_page(page, balloons: list, colors: dict) -> None:
    """GUI-side looks: balloon colours (by verdict) and font; no frames or object labels on the page."""
    vo = page.ViewObject
    if vo is not None and "ShowFrames" in vo.PropertiesList:
        vo.ShowFrames = False
    for balloon, verdict in balloons:
        bvo = balloon.ViewObject
        if bvo is None:
            continue
        bvo.Color = ink(colors[verdict])
        bvo.Fontsize = BALLOON_FONT
        if "Font" in bvo.PropertiesList:
            bvo.Font = "DejaVu Sans"


def _float_or_none(x):
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def balloon_entries(obj) -> list:
    """The balloons of one result: [(id, characteristic dict, face names)] — one for a single feature, one per
    instance of a pattern (``instances`` of the results: ids ``D2.1``, ``D2.2``, …, each with the instance's
    value, verdict and faces)."""
    ch = _ch_of(obj)
    try:
        instances = json.loads(getattr(obj, "Instances", "") or "[]")
    except ValueError:
        instances = []
    if not isinstance(instances, list) or len(instances) <= 1:
        return [(ch["id"], ch, [str(f) for f in obj.FeatureNames])]
    out = []
    for i, inst in enumerate(instances, 1):
        one = dict(ch, id=f"{ch['id']}.{i}", value=_float_or_none(inst.get("value")),
                   verdict=str(inst.get("verdict") or "not measured"))
        out.append((one["id"], one, [str(f) for f in inst.get("features") or obj.FeatureNames]))
    return out


def _plan_balloons(shape, results: list) -> list:
    """Per balloon (:func:`balloon_entries`): (its best orthographic view's index, its anchor in unscaled view
    coordinates, its text, its verdict, its id)."""
    load = [0, 0, 0]
    centres = [view_centre(shape, VIEWS[k][1], VIEWS[k][2]) for k in range(3)]
    out = []
    for obj in results:
        for bid, ch, names in balloon_entries(obj):
            faces = [f for f in names if document.face_index(f, len(shape.Faces)) is not None]
            k = _best_view(shape, faces, load)
            load[k] += 1
            point, _ = document.face_anchor(shape, faces)
            x, y, _ = view_frame(VIEWS[k][1], VIEWS[k][2])
            out.append((k, (point.dot(x) - centres[k][0], point.dot(y) - centres[k][1]), balloon_text(ch),
                        ch["verdict"], bid))
    return out


def _obstacles(layout: dict) -> list:
    """Page rectangles balloons must not cover: the views (1 mm margin) and their captions."""
    out = []
    for name, (cx, cy, w, h, _) in layout.items():
        out.append((cx - w / 2 - 1.0, cy - h / 2 - 1.0, cx + w / 2 + 1.0, cy + h / 2 + 1.0))
        size = CAPTION_FONT * drawn_text_factor()
        tw = text_width(name + " (1:100)", size)
        cap = cy - h / 2 - CAPTION_GAP
        out.append((cx - tw / 2, cap - size, cx + tw / 2, cap + size))
    return out


def _balloon_boxes(shape, plan: list, scale: float, sh: Sheet = A3) -> list:
    layout = layout_views(shape, scale, sh.view_area)
    obstacles = _obstacles(layout)
    items = []
    for k, (ox, oy), text, *_ in plan:
        cx, cy, w, h, _ = layout[VIEWS[k][0]]
        rect = obstacles[2 * k]
        items.append(((cx + ox * scale, cy + oy * scale), rect, *balloon_size(text)))
    return place_balloons(items, obstacles, sh.view_area)


def _choose_layout(shape, plan: list, sh: Sheet = A3) -> tuple:
    """The scale (:func:`choose_scale`, one step smaller while balloons find no free place around their view, at
    most two steps: the one with the fewest such balloons) and the balloons' page boxes."""
    first = STANDARD_SCALES.index(choose_scale(shape, sh.view_area))
    best = None
    for i in range(first, min(first + 3, len(STANDARD_SCALES))):
        boxes = _balloon_boxes(shape, plan, STANDARD_SCALES[i], sh)
        unclean = sum(not clean for _, clean in boxes)
        if best is None or unclean < best[0]:
            best = (unclean, STANDARD_SCALES[i], boxes)
        if not unclean:
            break
    return best[1], best[2]


def choose_sheet(shape, plan: list, forced: Sheet | None = None, rows: int = 0) -> tuple:
    """(sheet, scale, balloon boxes): ``forced``, or the smallest sheet (A4 … A0) on which the largest orthographic
    view is drawn at least :data:`MIN_VIEW_MM` long (or at the largest standard scale), every balloon finds a free
    place and the table's ``rows`` (characteristics) fit on the first sheet; where the table fits no sheet so, the
    smallest one meeting the rest (the table continues on further sheets); none such: the sheet with the fewest
    balloons left without a place (the smaller of equals)."""
    if forced is not None:
        return (forced, *_choose_layout(shape, plan, forced))
    longest = max(_grid_size(shape))
    good, best = None, None
    for name in SHEETS:
        sh = get_sheet(name)
        scale, boxes = _choose_layout(shape, plan, sh)
        unclean = sum(not clean for _, clean in boxes)
        if not unclean and (scale * longest >= MIN_VIEW_MM or scale == STANDARD_SCALES[0]):
            if rows <= sh.rows_per_block() - 1:
                return sh, scale, boxes
            good = good or (sh, scale, boxes)
        if best is None or unclean < best[0]:
            best = (unclean, sh, scale, boxes)
    return good or best[1:]


def _add_balloons(doc, page, views: list, layout: dict, plan: list, boxes: list) -> list:
    out = []
    for (k, (ox, oy), text, verdict, bid), (box, _) in zip(plan, boxes):
        cx, cy, _, _, s = layout[VIEWS[k][0]]
        balloon = doc.addObject("TechDraw::DrawViewBalloon", "VoxInspectBalloon")
        balloon.Label = f"Balloon {bid}"
        balloon.SourceView = views[k]
        page.addView(balloon)
        balloon.Text = text
        balloon.BubbleShape = "Rectangle"
        balloon.OriginX, balloon.OriginY = ox, oy
        bx, by = 0.5 * (box[0] + box[2]), 0.5 * (box[1] + box[3])
        balloon.X, balloon.Y = (bx - cx) / s, (by - cy) / s
        for prop, value in (("EndType", "Dot"), ("EndTypeScale", 0.6), ("KinkLength", KINK)):
            if prop in balloon.PropertiesList:
                try:
                    setattr(balloon, prop, value)
                except Exception:  # noqa: BLE001 (a value this TechDraw does not take)
                    pass
        out.append((balloon, verdict))
    return out


def _fill_title_block(template, group, scale: float | None, number: int = 1, count: int = 1) -> None:
    texts = dict(template.EditableTexts)
    values = {"PartName": group.Part or group.Nominal.Label, "Cavity": group.ResultName, "Plan": plan_text(group),
              "CreationDate": time.strftime("%Y-%m-%d"),
              "FC-Scale": scale_text(scale) if scale else "\u2014", "SheetNumber": f"{number}/{count}",
              "Summary": summary_text(group),
              # FreeCAD's own templates (the fallback)
              "FC-Title": f"Inspection {group.Part or group.Nominal.Label}", "Subtitle": group.ResultName,
              "DrawingNumber": group.ResultName, "AuthorName": "VoxInspect", "SupervisorName": " ",
              "CheckDate": " ", "Weight": " ", "FC-Sheet": f"{number}/{count}", "FC-SH": f"{number}/{count}"}
    for key, value in values.items():
        if key in texts:
            width, size = TITLE_FIELDS.get(key, (1e9, 1.0))
            texts[key] = fit_text(value, width, size)
    template.EditableTexts = texts


def _text(doc, page, name: str, lines: list, x: float, y: float, rgb: tuple, size: float = 3.5,
          font: str = "DejaVu Sans"):
    note = doc.addObject("TechDraw::DrawViewAnnotation", name)
    page.addView(note)
    note.Text = lines
    note.TextColor = tuple(float(c) for c in rgb[:3])
    note.TextSize = size
    note.Font = font
    note.X, note.Y = x, y
    return note


def _hex(rgb) -> str:
    return "#" + "".join(f"{max(0, min(255, round(float(c) * 255))):02X}" for c in rgb[:3])


def table_rows(results: list) -> list:
    """The results table as text: header, then one row per characteristic (the TABLE_COLUMNS)."""
    rows = [[h for h, _ in TABLE_COLUMNS]]
    for obj in results:
        ch = _ch_of(obj)
        u = "" if math.isnan(obj.Uncertainty) else f"{obj.Uncertainty:.{max(3, _decimals(ch))}f}"
        rows.append([obj.CharacteristicId, characteristic_text(obj), nominal_text(ch), tolerance_text(ch),
                     actual_text(ch), deviation_text(ch), u, obj.Verdict, feature_text(obj)])
    return rows


def _column(i: int) -> str:
    return chr(ord("A") + i)


def _add_table(doc, page, group, entries: list, colors: dict, area: tuple, title_text: str):
    """A block of the results table: ``entries`` [(row, verdict)] under the header, a spreadsheet drawn by
    ``TechDraw::DrawViewSpreadsheet`` at the top left of ``area``, rows :data:`ROW_H` high (text just above
    :data:`MIN_TEXT`); the caller splits the rows so that they fit (:func:`table_sheets`)."""
    import Spreadsheet  # noqa: F401 (registers Spreadsheet::Sheet)

    x0, y0, x1, y1 = area
    rows = [[h for h, _ in TABLE_COLUMNS]] + [row for row, _ in entries]
    k = ROW_H / SHEET_ROW  # mm per sheet unit
    font_units = table_font_units()
    font_mm = font_units * k
    sheet = doc.addObject("Spreadsheet::Sheet", "VoxInspectTableSheet")
    more = f" (sheet {page.VoxInspectSheetNo})" if page.VoxInspectSheetNo > 1 else ""
    sheet.Label = f"Results sheet {group.ResultName}{more}"
    for i, (_, width) in enumerate(TABLE_COLUMNS):
        sheet.setColumnWidth(_column(i), int(round(width / k)))
    last = _column(len(TABLE_COLUMNS) - 1)
    verdict_col = _column(7)
    for r, row in enumerate(rows, 1):
        sheet.setRowHeight(str(r), int(SHEET_ROW))
        for i, cell in enumerate(row):
            if cell == "":
                continue
            sheet.set(f"{_column(i)}{r}", "'" + fit_text(cell, TABLE_COLUMNS[i][1] - 12.0 * k - 0.5, font_mm))
        if r > 1:
            for i in (2, 3, 4, 5, 6):
                sheet.setAlignment(f"{_column(i)}{r}", "right")
            verdict = entries[r - 2][1]
            sheet.setBackground(f"{verdict_col}{r}", tint(colors[verdict]))
            sheet.setForeground(f"{verdict_col}{r}", tuple(0.6 * c for c in ink(colors[verdict])))
            sheet.setBackground(f"A{r}", tint(colors[verdict], 0.2))
    sheet.setStyle(f"A1:{last}1", "bold")
    sheet.setBackground(f"A1:{last}1", (0.88, 0.88, 0.88))
    doc.recompute()
    table = doc.addObject("TechDraw::DrawViewSpreadsheet", "VoxInspectTable")
    table.Label = f"Results table {group.ResultName}{more}"
    page.addView(table)
    table.Source = sheet
    table.CellStart, table.CellEnd = "A1", f"{last}{len(rows)}"
    table.Font = "DejaVu Sans"
    table.TextSize = font_units
    table.LineWidth = 0.25 / k
    table.ScaleType, table.Scale = "Custom", k / SYMBOL_MM
    height = len(rows) * ROW_H
    table.X, table.Y = x0 + TABLE_W / 2, y1 - TABLE_TITLE_H - height / 2
    title = _text(doc, page, "VoxInspectTableTitle", [fit_text(title_text, TABLE_W, 4.5 * drawn_text_factor())],
                  x0 + TABLE_W / 2, y1 - 3.5, (0.0, 0.0, 0.0), 4.5)
    title.Label = "Results table title"
    return table


def table_font_units() -> int:
    """The table's text size in spreadsheet units (0.46 of a row)."""
    return round(0.46 * SHEET_ROW)


def table_text_mm() -> float:
    """The table's text height on the page (mm)."""
    return table_font_units() * ROW_H / SHEET_ROW


def _add_notes(doc, page, group, colors: dict, area: tuple = NOTES_AREA, unplaced: int = 0) -> None:
    """The band left of the title block: verdict colours, how to read a balloon, the scan and its alignment (the
    legend wraps where the band is narrow, the notes are shortened to its width)."""
    x0, y0, x1, y1 = area
    x, y = x0, y1 - 3.0
    drawn = drawn_text_factor()
    for verdict in document.VERDICTS:
        label = f"\u25A0 {verdict}"
        w = 1.15 * text_width(label, 3.2 * drawn)
        if x > x0 and x + w > x1:
            x, y = x0, y - 4.6
        note = _text(doc, page, "VoxInspectLegend", [label], x + w / 2, y, ink(colors[verdict]), 3.2)
        note.Label = f"Legend {verdict}"
        x += w + 6.0
    rms = "n/a" if math.isnan(group.AlignmentRms) else f"{group.AlignmentRms * 1000:.1f} \u00b5m"
    lines = ["Balloon: id, actual, deviation, nominal and tolerance, verdict mark (mm, \u00b0)",
             "U: expanded measurement uncertainty (k = 2); undecided: a limit within U of the actual",
             f"Scan: {group.Points} points, alignment RMS {rms}"
             + (f"; {len(group.Warnings)} warning(s) in the report" if len(group.Warnings) else "")]
    if unplaced:  # said on the sheet, not hidden: some balloons overlap (a forced sheet too small for them)
        lines.append(f"{unplaced} balloon(s) found no free place on this sheet and may overlap: choose a larger sheet")
    size = 2.6
    step = 5.0 if y >= y1 - 4.0 else 4.2
    for i, line in enumerate(lines):  # TechDraw centres an annotation on X: its width estimated generously
        line = fit_text(line, (x1 - x0) / 1.15, size * drawn)
        w = 1.15 * text_width(line, size * drawn)
        note = _text(doc, page, "VoxInspectNote", [line], x0 + w / 2, y - 6.0 - i * step, (0.15, 0.15, 0.15), size)
        note.Label = f"Note {i + 1}"


def _sheet_path(path: Path, number: int) -> Path:
    """``drawing.svg`` for sheet 1, ``drawing_sheet2.svg`` for sheet 2, …"""
    return path if number == 1 else path.with_name(f"{path.stem}_sheet{number}{path.suffix}")


def export_page(page, pdf_path, svg_path=None) -> tuple:
    """Write the drawing of ``page`` (every sheet, :func:`pages_of`) as one PDF (and an SVG per sheet:
    ``x.svg``, ``x_sheet2.svg``, …); needs the GUI. Each file is written to a temporary folder beside it and
    moved into place once whole (an error leaves the old file, or none). Without poppler's ``pdfunite`` the
    sheets after the first are written as ``x_sheet2.pdf``, …. Returns the written paths."""
    if not FreeCAD.GuiUp:
        raise VoxInspectError(GUI_NEEDED)
    import tempfile

    import FreeCADGui as Gui
    import TechDrawGui

    pages = pages_of(page)
    pdf_path = Path(pdf_path)
    svg_path = None if svg_path is None else Path(svg_path)
    for target in (pdf_path, svg_path):
        if target is not None:
            target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".voxinspect-drawing-", dir=pdf_path.parent))
    moves = []  # (temporary file, target)
    try:
        pdfs = []
        for n, p in enumerate(pages, 1):
            wait_for_geometry(p.Views)
            p.ViewObject.show()
            Gui.updateGui()
            one = tmp / f"sheet{n}.pdf"
            TechDrawGui.exportPageAsPdf(p, str(one))
            pdfs.append(one)
            if svg_path is not None:
                svg = tmp / f"sheet{n}.svg"
                TechDrawGui.exportPageAsSvg(p, str(svg))
                moves.append((svg, _sheet_path(svg_path, n)))
        for path in pdfs + [m for m, _ in moves]:
            if not path.exists() or path.stat().st_size == 0:
                raise VoxInspectError(f"TechDraw did not write {path.name} of the drawing {pdf_path}")
        if len(pdfs) == 1:
            moves.insert(0, (pdfs[0], pdf_path))
        elif shutil.which("pdfunite"):
            joined = tmp / "drawing.pdf"
            proc = subprocess.run(["pdfunite", *map(str, pdfs), str(joined)], capture_output=True, text=True)
            if proc.returncode != 0 or not joined.is_file():
                raise VoxInspectError(f"{pdf_path}: pdfunite could not join the {len(pdfs)} sheets: "
                                      f"{proc.stderr.strip()[:200]}")
            moves.insert(0, (joined, pdf_path))
        else:
            moves[:0] = [(one, _sheet_path(pdf_path, n)) for n, one in enumerate(pdfs, 1)]
        for src, dst in moves:
            os.replace(src, dst)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return tuple(dst for _, dst in moves)
