"""The annotated TechDraw page of one result group: front, top, right and isometric views of the part, a balloon
per characteristic at its face ("D1 4.071 [3.97, 4.03] ✗") coloured by verdict, and a results table.

The page is built with App-side TechDraw objects (possible headless); colours of balloons are view properties
and exporting to PDF/SVG needs TechDrawGui, so :func:`export_page` requires the GUI. Face positions on a view
are projected like TechDraw projects (its view frame, centred on the shape's bounding box in that frame; the test
compares with the edges TechDraw drew).
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import FreeCAD

from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.workbench.app import document, preferences, transaction

#: the A3 landscape title-block template, by its name in FreeCAD 1.x, then 0.20/0.21 (the first one present wins)
TEMPLATES = ("A3_Landscape_TD.svg", "A3_LandscapeTD.svg")
PAGE_W, PAGE_H = 420.0, 297.0
#: name, view direction, x direction, cell centre on the page (mm, TechDraw y up)
VIEWS = (
    ("Front", (0, -1, 0), (1, 0, 0), (90.0, 205.0)),
    ("Right", (1, 0, 0), (0, 1, 0), (226.0, 205.0)),
    ("Top", (0, 0, 1), (1, 0, 0), (90.0, 100.0)),
    ("Isometric", (1, -1, 1), (1, 1, 0), (226.0, 108.0)),
)
CELL_W, CELL_H = 66.0, 62.0  # the view itself; balloons go in columns left and right of it
BALLOON_GAP, BALLOON_PITCH = 24.0, 8.0  # page mm: balloon centre from the view's edge, vertical spacing
TABLE_X, TABLE_TOP, LINE = 352.0, 272.0, 5.2  # table centre x
NICE_SCALES = (0.02, 0.05, 0.1, 0.2, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 10.0, 20.0)
#: how long to wait for TechDraw to project a view (FreeCAD ≥ 0.21 projects in a worker thread)
GEOMETRY_TIMEOUT_S = 120.0
GUI_NEEDED = ("exporting the drawing needs the FreeCAD GUI (TechDrawGui): run it inside FreeCAD, or headless "
              "as `xvfb-run freecad script.py`")


def _vec(t) -> "FreeCAD.Vector":
    v = FreeCAD.Vector(*[float(c) for c in t])
    return v.normalize() if v.Length else v


def nice_scale(extent_w: float, extent_h: float) -> float:
    """The largest standard scale at which a ``w × h`` view fits a cell."""
    fit = min(CELL_W / max(extent_w, 1e-9), CELL_H / max(extent_h, 1e-9))
    return max([s for s in NICE_SCALES if s <= fit] or [NICE_SCALES[0]])


def _view_extent(shape, direction, xdir) -> tuple:
    d, x = _vec(direction), _vec(xdir)
    y = d.cross(x)
    bb = shape.BoundBox
    corners = [FreeCAD.Vector(a, b, c) for a in (bb.XMin, bb.XMax) for b in (bb.YMin, bb.YMax)
               for c in (bb.ZMin, bb.ZMax)]
    xs, ys = [p.dot(x) for p in corners], [p.dot(y) for p in corners]
    return max(xs) - min(xs), max(ys) - min(ys)


def _best_view(shape, faces: list, load: list | None = None) -> int:
    """Index of the orthographic view showing the first face edge-on (plane) or side-on (cylinder); among equally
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
        return min(range(3), key=lambda i: (scores[i], load[i], i))
    return 0


def template_path(resource_dir: str | None = None) -> Path:
    """FreeCAD's A3 landscape TechDraw template, looked up in its resource folder (the file name changed between
    0.20 and 1.0): one of :data:`TEMPLATES`, else any other A3 landscape template there (title block first)."""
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
    """Remove a page with its views, balloons first and the template last (TechDraw may take some along)."""
    views = sorted(page.Views, key=lambda v: v.TypeId != "TechDraw::DrawViewBalloon")
    names = [v.Name for v in views] + [page.Name] + ([page.Template.Name] if page.Template is not None else [])
    for name in names:
        if doc.getObject(name) is not None:
            doc.removeObject(name)


def build_page(doc, group=None, *, colors: dict | None = None):
    """Build (or rebuild) the drawing of ``group`` (default: the newest result group) in one transaction."""
    import TechDraw  # noqa: F401 (registers the TechDraw types)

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
    extents = [_view_extent(shape, d, x) for _, d, x, _ in VIEWS]
    scale = min(nice_scale(w, h) for w, h in extents[:3])  # one scale for the orthographic views
    iso_scale = nice_scale(*extents[3])
    template_file = template_path()

    with transaction(doc, f"VoxInspect: drawing {group.ResultName}"):
        for old in [o for o in doc.Objects if o.TypeId == "TechDraw::DrawPage"
                    and getattr(o, "VoxInspectGroup", None) == group]:
            _remove_page(doc, old)
        page = doc.addObject("TechDraw::DrawPage", "VoxInspectPage")
        page.Label = f"Drawing {group.ResultName}"
        page.addProperty("App::PropertyLinkGlobal", "VoxInspectGroup", "VoxInspect", "the result group drawn")
        page.VoxInspectGroup = group
        template = doc.addObject("TechDraw::DrawSVGTemplate", "VoxInspectTemplate")
        template.Template = str(template_file)
        page.Template = template
        _fill_title_block(template, group, scale)
        views = []
        for name, direction, xdir, (cx, cy) in VIEWS:
            view = doc.addObject("TechDraw::DrawViewPart", f"VoxInspect{name}")
            view.Label = f"{name} ({group.ResultName})"
            page.addView(view)
            view.Source = [nominal]
            view.Direction, view.XDirection = _vec(direction), _vec(xdir)
            view.ScaleType, view.Scale = "Custom", (iso_scale if name == "Isometric" else scale)
            view.X, view.Y = cx, cy
            views.append(view)
            half_h = 0.5 * _view_extent(shape, direction, xdir)[1] * view.Scale
            _text(doc, page, f"VoxInspectCaption{name}", [name], cx, cy - half_h - 8, (0.0, 0.0, 0.0), 4.0)
        doc.recompute()
        wait_for_geometry(views)
        balloons = _add_balloons(doc, page, views, results, shape, scale)
        _add_table(doc, page, group, results, colors)
        doc.recompute()
        wait_for_geometry(views)
    if FreeCAD.GuiUp:
        for balloon, verdict in balloons:
            if balloon.ViewObject is not None:
                balloon.ViewObject.Color = tuple(float(c) for c in colors[verdict])
                balloon.ViewObject.Fontsize = 3.5
    return page


def _fill_title_block(template, group, scale: float) -> None:
    texts = dict(template.EditableTexts)
    summary = ", ".join(f"{group.Summary.get(v, '0')} {v}" for v in document.VERDICTS)
    values = {"FC-Title": f"Inspection {group.Part or group.Nominal.Label}", "Subtitle": f"{group.ResultName}: {summary}",
              "CreationDate": time.strftime("%Y-%m-%d"), "FC-Scale": f"{scale:g}:1" if scale >= 1 else f"1:{1 / scale:g}",
              "DrawingNumber": group.ResultName, "AuthorName": "VoxInspect", "SheetNumber": "1 / 1",
              "SupervisorName": " ", "CheckDate": " ", "Weight": " "}
    for key, value in values.items():
        if key in texts:
            texts[key] = value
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


def _ch_of(obj) -> dict:
    """The characteristic dict (inspect format) back from a result object."""
    nan = math.isnan
    return {"id": obj.CharacteristicId, "characteristic": obj.Characteristic, "verdict": obj.Verdict,
            "value": None if nan(obj.Value) else obj.Value, "nominal": obj.Nominal,
            "lower": None if nan(obj.Lower) else obj.Lower, "upper": None if nan(obj.Upper) else obj.Upper}


def _add_balloons(doc, page, views: list, results: list, shape, scale: float) -> list:
    """One balloon per result on its best view; balloons stacked in a column left or right of the view (the side
    of their face), in the order of their faces' heights, so leaders do not cross and texts do not overlap."""
    load = [0, 0, 0]
    todo = []
    centres = [view_centre(shape, VIEWS[k][1], VIEWS[k][2]) for k in range(3)]
    for obj in results:
        faces = [f for f in obj.FeatureNames if document.face_index(f, len(shape.Faces)) is not None]
        k = _best_view(shape, faces, load)
        load[k] += 1
        point, _ = document.face_anchor(shape, faces)
        ox, oy = _project(views[k], point, centres[k])
        todo.append((k, ox, oy, obj))
    out = {}
    for k in range(3):
        w, h = _view_extent(shape, VIEWS[k][1], VIEWS[k][2])
        for side in (-1, 1):
            column = sorted([t for t in todo if t[0] == k and (t[1] >= 0) == (side > 0)], key=lambda t: -t[2])
            pitch = BALLOON_PITCH / scale
            top = 0.5 * pitch * (len(column) - 1)
            bx = side * (0.5 * w + BALLOON_GAP / scale)
            for j, (_, ox, oy, obj) in enumerate(column):
                balloon = doc.addObject("TechDraw::DrawViewBalloon", "VoxInspectBalloon")
                balloon.SourceView = views[k]
                page.addView(balloon)
                balloon.Text = document.annotation_text(_ch_of(obj))
                balloon.BubbleShape = "Rectangle"
                balloon.OriginX, balloon.OriginY = ox, oy
                balloon.X, balloon.Y = bx, top - j * pitch
                out[obj.Name] = (balloon, obj.Verdict)
    return [out[obj.Name] for obj in results]


def _pad(text: str, width: int) -> str:
    """Left-justified with non-breaking spaces (TechDraw collapses ordinary runs of spaces)."""
    return (text + " " * max(0, width - len(text))).replace(" ", "\u00a0")


def _row(cells: list, widths: list) -> str:
    return "".join(_pad(str(c), w) for c, w in zip(cells, widths))


def _add_table(doc, page, group, results: list, colors: dict) -> None:
    widths = [6, 17, 9, 16, 7, 2]
    y = TABLE_TOP
    _text(doc, page, "VoxInspectTableTitle", [f"Results: {group.ResultName}"], TABLE_X, y, (0.0, 0.0, 0.0), 5.0)
    y -= 1.5 * LINE
    rms = "n/a" if math.isnan(group.AlignmentRms) else f"{group.AlignmentRms * 1000:.1f} µm"
    _text(doc, page, "VoxInspectTableInfo", [f"{group.Points} points · alignment RMS {rms}"], TABLE_X, y,
          (0.2, 0.2, 0.2), 3.2)
    y -= 1.4 * LINE
    header = _row(["id", "char.", "value", "limits", "U", ""], widths)
    _text(doc, page, "VoxInspectTableHeader", [header], TABLE_X, y, (0.0, 0.0, 0.0), 3.0, "DejaVu Sans Mono")
    for obj in results:
        y -= LINE
        if y < 80:
            _text(doc, page, "VoxInspectTableMore", ["… (see the result objects)"], TABLE_X, y, (0.0, 0.0, 0.0), 3.0)
            break
        ch = _ch_of(obj)
        u = "" if math.isnan(obj.Uncertainty) else f"{obj.Uncertainty:.4f}"
        line = _row([obj.CharacteristicId[:5], obj.Characteristic[:16], document.value_text(ch),
                     document.limits_text(ch), u, document.SYMBOLS[obj.Verdict]], widths)
        _text(doc, page, "VoxInspectTableRow", [line], TABLE_X, y, colors[obj.Verdict], 3.0, "DejaVu Sans Mono")
    y -= 1.6 * LINE
    x = TABLE_X - 48
    for verdict in document.VERDICTS:
        _text(doc, page, "VoxInspectLegend", [f"\u25A0 {verdict}"], x, y, colors[verdict], 3.2)
        x += 30


def export_page(page, pdf_path, svg_path=None) -> tuple:
    """Write ``page`` as PDF (and SVG); needs the GUI. Returns the written paths."""
    if not FreeCAD.GuiUp:
        raise VoxInspectError(GUI_NEEDED)
    import FreeCADGui as Gui
    import TechDrawGui

    pdf_path = Path(pdf_path)
    pdf_path.parent.mkdir(parents=True, exist_ok=True)
    wait_for_geometry(page.Views)
    page.ViewObject.show()
    Gui.updateGui()
    TechDrawGui.exportPageAsPdf(page, str(pdf_path))
    written = [pdf_path]
    if svg_path is not None:
        svg_path = Path(svg_path)
        svg_path.parent.mkdir(parents=True, exist_ok=True)
        TechDrawGui.exportPageAsSvg(page, str(svg_path))
        written.append(svg_path)
    for path in written:
        if not path.exists() or path.stat().st_size == 0:
            raise VoxInspectError(f"TechDraw did not write {path}")
    return tuple(written)
