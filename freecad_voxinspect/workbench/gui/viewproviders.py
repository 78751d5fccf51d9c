"""View providers of the VoxInspect result objects (GUI only): verdict icons, double-click to select and zoom
to the toleranced faces, annotation and face styling. Proxies carry no state, so documents reopen without them.

:func:`decorate_results` is the ``"results"`` view hook of ``objects.write_results`` (registered by
:func:`register_hooks`, see :mod:`freecad_voxinspect.workbench.app.viewhooks`)."""

from __future__ import annotations

from pathlib import Path

from freecad_voxinspect.workbench.app import Stateless, objects, settings, viewhooks

ICONS = Path(__file__).resolve().parents[3] / "resources" / "icons"


def icon(name: str) -> str:
    """Absolute path of ``resources/icons/<name>.svg``."""
    return str(ICONS / f"{name}.svg")


def style_annotation(view_object, rgb: tuple, size: int = 12) -> None:
    """Colour and size a 3D ``App::Annotation`` (a font with ✓/✗ glyphs)."""
    view_object.TextColor = tuple(float(c) for c in rgb[:3])
    view_object.FontSize = size
    try:
        view_object.FontName = "DejaVu Sans"
    except (AttributeError, ValueError):
        pass


def select_and_zoom(result_obj) -> int:
    """Select the faces of a result object and fit the view to them; returns the number of faces selected."""
    return select_faces(result_obj.Features or [])


def select_faces(pairs) -> int:
    """Select ``[(object, ["Face3", …]), …]`` (replacing the selection) and fit the view to it; returns the count."""
    import FreeCADGui as Gui

    Gui.Selection.clearSelection()
    count = 0
    for obj, subs in pairs:
        for sub in subs:
            Gui.Selection.addSelection(obj, sub)
            count += 1
    if count and Gui.ActiveDocument is not None:
        try:
            Gui.SendMsgToActiveView("ViewSelection")
        except Exception:  # noqa: BLE001 (no 3D view active, e.g. a drawing page)
            pass
    return count


class ViewProviderResult(Stateless):
    """Result object in the tree: icon by verdict; double-click selects and zooms to its faces."""

    def __init__(self, vobj):
        vobj.Proxy = self
        self.Object = vobj.Object

    def attach(self, vobj):
        self.Object = vobj.Object

    def getIcon(self):  # noqa: N802 (FreeCAD's name)
        verdict = getattr(getattr(self, "Object", None), "Verdict", "not measured")
        return icon("Result" + "".join(w.capitalize() for w in verdict.split()))

    def doubleClicked(self, vobj):  # noqa: N802
        select_and_zoom(vobj.Object)
        return True

    def updateData(self, obj, prop):  # noqa: N802
        pass

    def onChanged(self, vobj, prop):  # noqa: N802
        pass


class ViewProviderResultGroup(Stateless):
    """Result group in the tree; double-click re-applies its face colours to the part."""

    def __init__(self, vobj):
        vobj.Proxy = self
        self.Object = vobj.Object

    def attach(self, vobj):
        self.Object = vobj.Object

    def getIcon(self):  # noqa: N802
        return icon("ResultGroup")

    def doubleClicked(self, vobj):  # noqa: N802
        objects.apply_face_colors(vobj.Object)
        return True


def attach_view_providers(doc) -> int:
    """Give result objects of a document opened in the GUI (e.g. written headless) their view providers, annotation
    colours and — where the part still shows its default colour — the face colours; returns objects touched."""
    colors = settings.verdict_colors()
    count = 0
    for group in objects.result_groups(doc):
        if group.ViewObject is not None and not isinstance(group.ViewObject.Proxy, ViewProviderResultGroup):
            ViewProviderResultGroup(group.ViewObject)
        nominal = group.Nominal
        if nominal is not None and nominal.ViewObject is not None and len(set(nominal.ViewObject.DiffuseColor)) <= 1:
            objects.apply_face_colors(group)
        for obj in objects.results_of(group):
            if obj.ViewObject is not None and not isinstance(obj.ViewObject.Proxy, ViewProviderResult):
                ViewProviderResult(obj.ViewObject)
            note = getattr(obj, "Annotation", None)
            if note is not None and note.ViewObject is not None:
                style_annotation(note.ViewObject, colors.get(obj.Verdict, colors["not measured"]))
            count += 1
    return count


def decorate_results(group, objs: list, notes, nominal_obj, fcolors: list, colors: dict) -> None:
    """Colour faces and annotations, attach the view providers (the ``"results"`` hook of ``write_results``)."""
    vo = nominal_obj.ViewObject
    if vo is not None:
        vo.DiffuseColor = fcolors
    if group.ViewObject is not None:
        ViewProviderResultGroup(group.ViewObject)
    for obj in objs:
        if obj.ViewObject is not None:
            ViewProviderResult(obj.ViewObject)
        note = obj.Annotation
        if note is not None and note.ViewObject is not None:
            style_annotation(note.ViewObject, colors[obj.Verdict])


def register_hooks() -> None:
    """Install this module's decorators as the app's view hooks (the workbench does this at start-up)."""
    viewhooks.register("results", decorate_results)
