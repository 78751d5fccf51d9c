"""Callouts of a result group in the 3D view: one box per characteristic (and per pattern instance), a leader to
its feature, laid out so that no two boxes overlap — what a ZEISS INSPECT or PolyWorks report view shows.

Each box is a small image rendered with Qt (dark text on a light background, a verdict chip in the verdict's
colour, a border) and drawn by Coin as an ``SoImage``: screen-aligned, at a constant pixel size, inside an
``SoAnnotation`` so geometry never hides it; the leader is a line from the feature's anchor point to the box.

Layout (screen space, redone whenever the camera moves): the boxes stand in two columns, left and right of the
part's projection; a characteristic goes to the side of its anchor and the columns are sorted by the anchors'
height on screen, so leaders do not cross within a column. Boxes in a column are spaced by their height plus a
gap: they cannot overlap as long as a column fits the view (else the spacing shrinks to the view height, and the
layout is reported as ``crowded``). Positions are converted back to 3D on the camera's focal plane.

The scene graph is not document data: callouts are rebuilt from the result objects when a group is shown, so
an Undo of the inspection removes them with the group (:func:`remove` is called by the results view).
"""

from __future__ import annotations

import math

import FreeCAD

_SCENES: dict = {}  # (document name, group name) → _Callouts

MARGIN, GAP = 12, 6  # px from the view's edge, px between boxes


def _fmt(x, unit: str = "") -> str:
    if x is None or not isinstance(x, (int, float)) or not math.isfinite(x):
        return "–"
    return f"{x:.4f}{unit}"


def box_lines(obj) -> tuple:
    """(title, detail) of a result object's box: ``"D1  Ø  2.0003 mm"`` and ``"dev +0.0003  tol [1.98, 2.02]"``."""
    kind = obj.Characteristic or ""
    value = obj.Value
    title = f"{obj.CharacteristicId}  {kind}  {_fmt(value, ' mm')}"
    nominal = obj.Nominal
    dimension = kind in ("distance", "diameter", "radius", "angle")
    dev = (value - nominal) if (dimension and math.isfinite(value) and math.isfinite(nominal)) else None
    if dev is not None:
        dev = round(dev, 4) + 0.0  # no "-0.0000"
    lo, hi = obj.LowerLimit, obj.UpperLimit
    if math.isfinite(lo) and math.isfinite(hi):
        tol = f"[{lo:g}, {hi:g}]"
    elif math.isfinite(hi):
        tol = f"[\u2264 {hi:g}]"
    elif math.isfinite(lo):
        tol = f"[\u2265 {lo:g}]"
    else:
        tol = "no limits"
    detail = (f"dev {dev:+.4f}  " if dev is not None else "") + f"tol {tol}"
    return title, detail


def render_box(title: str, detail: str, verdict: str, rgb: tuple):
    """(width, height, RGBA bytes bottom row first) of a callout box."""
    from PySide import QtCore, QtGui

    font = QtGui.QFont("DejaVu Sans", 8)
    bold = QtGui.QFont(font)
    bold.setBold(True)
    fm, fb = QtGui.QFontMetrics(font), QtGui.QFontMetrics(bold)
    chip = verdict.upper() if verdict != "not measured" else "N/M"
    chip_w = fb.horizontalAdvance(chip) + 10 if hasattr(fb, "horizontalAdvance") else fb.width(chip) + 10
    text_w = max(_advance(fb, title), _advance(fm, detail))
    w, h = int(text_w + chip_w + 18), int(fb.height() + fm.height() + 10)
    img = QtGui.QImage(w, h, QtGui.QImage.Format_RGBA8888)
    img.fill(QtGui.QColor(252, 252, 250))
    p = QtGui.QPainter(img)
    try:
        r, g, b = (int(round(c * 255)) for c in rgb[:3])
        p.setPen(QtGui.QPen(QtGui.QColor(r, g, b), 2))
        p.drawRect(1, 1, w - 2, h - 2)
        p.fillRect(4, 4, chip_w, h - 8, QtGui.QColor(r, g, b))
        light = 0.299 * r + 0.587 * g + 0.114 * b > 150
        p.setPen(QtGui.QColor(20, 20, 20) if light else QtGui.QColor(255, 255, 255))
        p.setFont(bold)
        p.drawText(QtCore.QRect(4, 4, chip_w, h - 8), int(QtCore.Qt.AlignCenter), chip)
        p.setPen(QtGui.QColor(25, 30, 40))
        p.drawText(chip_w + 10, 4 + fb.ascent(), title)
        p.setFont(font)
        p.setPen(QtGui.QColor(60, 66, 78))
        p.drawText(chip_w + 10, 6 + fb.height() + fm.ascent(), detail)
    finally:
        p.end()
    flipped = img.mirrored(False, True)  # Coin images start at the bottom row
    data = flipped.constBits()
    raw = bytes(data) if not hasattr(data, "tobytes") else data.tobytes()
    return w, h, raw[: w * h * 4]


def _advance(metrics, text: str) -> int:
    return metrics.horizontalAdvance(text) if hasattr(metrics, "horizontalAdvance") else metrics.width(text)


def _view_3d(doc):
    import FreeCADGui as Gui

    gdoc = Gui.getDocument(doc.Name)
    for view in ([gdoc.ActiveView] if gdoc is not None else []) + list(getattr(gdoc, "mdiViewsOfType", lambda t: [])(
            "Gui::View3DInventor") if gdoc is not None else []):
        if view is not None and hasattr(view, "getSceneGraph"):
            return view
    return None


class _Callouts:
    """The Coin nodes of one group's callouts and their layout."""

    def __init__(self, group, view):
        from pivy import coin

        from freecad_voxinspect.workbench.app import objects, settings

        self.group, self.view = group, view
        self.root = coin.SoSeparator()
        self.root.setName("VoxInspectCallouts")
        self.switch = coin.SoSwitch()
        self.switch.whichChild = coin.SO_SWITCH_ALL
        annotation = coin.SoAnnotation()
        self.switch.addChild(annotation)
        self.root.addChild(self.switch)
        colors = settings.verdict_colors()
        shape = group.Nominal.Shape
        self.items = []  # (anchor Vector, translation node, leader coords node, (w, h))
        for obj in objects.results_of(group):
            faces = [s for _, subs in (obj.Features or []) for s in subs] or list(obj.FeatureNames or [])
            point, _normal = objects.face_anchor(shape, faces)
            rgb = colors.get(obj.Verdict, colors["not measured"])
            w, h, raw = render_box(*box_lines(obj), obj.Verdict, rgb)
            sep = coin.SoSeparator()
            color = coin.SoBaseColor()
            color.rgb = tuple(float(c) for c in rgb[:3])
            style = coin.SoDrawStyle()
            style.lineWidth = 1.5
            coords = coin.SoCoordinate3()
            coords.point.setValues(0, 2, [(point.x, point.y, point.z)] * 2)
            line = coin.SoLineSet()
            line.numVertices.setValue(2)
            sep.addChild(color)
            sep.addChild(style)
            sep.addChild(coords)
            sep.addChild(line)
            move = coin.SoTranslation()
            image = coin.SoImage()
            image.image.setValue(coin.SbVec2s(w, h), 4, raw)
            image.vertAlignment = coin.SoImage.HALF
            sep.addChild(move)
            sep.addChild(image)
            annotation.addChild(sep)
            self.items.append((point, move, coords, (w, h), image, obj.CharacteristicId))
        self.boxes: dict = {}
        self.crowded = False
        view.getSceneGraph().addChild(self.root)
        self._sensor = None
        camera = view.getCameraNode()
        if camera is not None:
            self._sensor = coin.SoFieldSensor(lambda *_: self.layout(), None)
            self._sensor.attach(camera.orientation)
            self._sensor2 = coin.SoFieldSensor(lambda *_: self.layout(), None)
            self._sensor2.attach(camera.position)
        self.layout()

    def layout(self) -> dict:
        """Place the boxes in two columns beside the part (screen space); returns {id: (x, y, w, h)} in pixels,
        y down from the view's top."""
        view = self.view
        try:
            vw, vh = view.getSize()
        except Exception:  # noqa: BLE001 (view closed)
            return {}
        if not self.items:
            return {}
        screen = []
        for point, *_ in self.items:
            x, y = view.getPointOnScreen(point)
            screen.append((x, vh - y))
        xs = sorted(x for x, _ in screen)
        centre_x = xs[len(xs) // 2]
        left = [i for i, (x, _) in enumerate(screen) if x < centre_x]
        right = [i for i, (x, _) in enumerate(screen) if x >= centre_x]
        if not left and len(right) > 1:
            left, right = right[: len(right) // 2], right[len(right) // 2:]
        boxes, crowded = {}, False
        for side, members in (("left", left), ("right", right)):
            members.sort(key=lambda i: screen[i][1])
            heights = [self.items[i][3][1] for i in members]
            need = sum(heights) + GAP * max(0, len(members) - 1)
            room = vh - 2 * MARGIN
            gap = GAP if need <= room else max(0.0, (room - sum(heights)) / max(1, len(members) - 1))
            crowded = crowded or need > room
            # centre the column on the anchors' mean height, clamped to the view
            total = sum(heights) + gap * max(0, len(members) - 1)
            mean_y = sum(screen[i][1] for i in members) / max(1, len(members))
            top = min(max(MARGIN, mean_y - total / 2), max(MARGIN, vh - MARGIN - total))
            y = top
            for i, hgt in zip(members, heights):
                w = self.items[i][3][0]
                x = MARGIN if side == "left" else vw - MARGIN - w
                boxes[self.items[i][5]] = (x, y, w, hgt)
                cy = y + hgt / 2
                anchor_x = x + (w if side == "left" else 0)  # the leader meets the box's inner edge
                p = view.getPoint(int(round(anchor_x)), int(round(vh - cy)))
                point, move, coords = self.items[i][0], self.items[i][1], self.items[i][2]
                image = self.items[i][4]
                from pivy import coin

                image.horAlignment = coin.SoImage.RIGHT if side == "left" else coin.SoImage.LEFT
                move.translation = (p.x, p.y, p.z)
                coords.point.setValues(0, 2, [(point.x, point.y, point.z), (p.x, p.y, p.z)])
                y += hgt + gap
        self.boxes, self.crowded = boxes, crowded
        return boxes

    def anchors_on_screen(self) -> dict:
        """{id: (x, y)} of the leaders' feature ends in pixels, y down."""
        vw, vh = self.view.getSize()
        out = {}
        for point, *_rest, ident in self.items:
            x, y = self.view.getPointOnScreen(point)
            out[ident] = (x, vh - y)
        return out

    def make_room(self) -> float:
        """Zoom out (orthographic camera) until the part's projection leaves the two columns free; returns the
        factor applied (1 when it already fits)."""
        camera = self.view.getCameraNode()
        if camera is None or not hasattr(camera, "height") or not self.items:
            return 1.0
        vw, vh = self.view.getSize()
        bb = self.group.Nominal.Shape.BoundBox
        corners = [FreeCAD.Vector(x, y, z) for x in (bb.XMin, bb.XMax) for y in (bb.YMin, bb.YMax)
                   for z in (bb.ZMin, bb.ZMax)]
        xs = [self.view.getPointOnScreen(c)[0] for c in corners]
        widest = max(w for *_a, (w, _h), _img, _id in self.items)
        free = vw - 2 * (widest + 2 * MARGIN)
        span = max(xs) - min(xs)
        if free <= 0 or span <= free:
            return 1.0
        factor = min(4.0, span / free * 1.05)
        camera.height.setValue(camera.height.getValue() * factor)
        return factor

    def set_visible(self, on: bool) -> None:
        from pivy import coin

        self.switch.whichChild = coin.SO_SWITCH_ALL if on else coin.SO_SWITCH_NONE

    @property
    def visible(self) -> bool:
        from pivy import coin

        return self.switch.whichChild.getValue() == coin.SO_SWITCH_ALL

    def remove(self) -> None:
        for sensor in (self._sensor, getattr(self, "_sensor2", None)):
            if sensor is not None:
                sensor.detach()
        try:
            self.view.getSceneGraph().removeChild(self.root)
        except Exception:  # noqa: BLE001 (the view was closed first)
            pass


def _key(group) -> tuple:
    return group.Document.Name, group.Name


def get(group):
    """The callouts of ``group`` if built (None headless or before :func:`show`)."""
    if FreeCAD.GuiUp:
        prune()
    return _SCENES.get(_key(group))


def show(group, on: bool = True):
    """Build (once) and show or hide the callouts of a result group in its document's 3D view; returns them."""
    if not FreeCAD.GuiUp:
        return None
    prune()
    item = _SCENES.get(_key(group))
    if item is None:
        if not on:
            return None
        view = _view_3d(group.Document)
        if view is None:
            return None
        item = _SCENES[_key(group)] = _Callouts(group, view)
    item.set_visible(on)
    if on:
        item.make_room()
        item.layout()
    return item


def remove(group=None, doc_name: str | None = None) -> None:
    """Drop the callouts of a group (or of every group of a document)."""
    for key in list(_SCENES):
        if (group is not None and key == _key(group)) or (doc_name is not None and key[0] == doc_name):
            _SCENES.pop(key).remove()


def prune() -> None:
    """Drop callouts whose group or document no longer exists (Undo, deletion, closed document)."""
    docs = FreeCAD.listDocuments()
    for key in list(_SCENES):
        doc = docs.get(key[0])
        if doc is None or doc.getObject(key[1]) is None:
            _SCENES.pop(key).remove()
