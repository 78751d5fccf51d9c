"""The surface comparison map: the nominal's own tessellation, shaded, coloured by the signed deviation of the
scan from it — what ZEISS INSPECT calls a surface comparison on CAD, and PolyWorks a colour map on the reference.

Computation (numpy/scipy, no FreeCAD): every scan point (CAD coordinates, a seeded subsample of at most
``MAX_POINTS``) gets its closest triangle of the nominal mesh and its signed distance (positive outside the
material). A vertex of face *f* takes the median deviation of the points of *f* within ``radius`` of it — points
of a neighbouring face never colour an edge of this one; a vertex with fewer than ``MIN_POINTS`` such points is
"not scanned" (NaN, drawn light grey), never extrapolated.

Display (GUI): a Coin ``SoIndexedFaceSet`` with per-vertex colours and normals, drawn with a polygon offset over
the part (shaded, so small features stay visible); a continuous colour bar with its scale, the tolerance band
marks and "not scanned" as a heads-up display in the view's corner; a click on the map reports the deviation at
the picked point. The palette (blue → white → magenta) shares no hue with the verdict colours (green, red,
orange, grey). Like the callouts, the map is view data, not document data (:mod:`results_view` switches it).
"""

from __future__ import annotations

import math

import numpy as np

MAX_POINTS = 300_000
MIN_POINTS = 3
#: diverging palette: −limit, 0, +limit (no green, red, orange or grey: the verdict colours)
STOPS = np.array([[0.13, 0.24, 0.62], [0.97, 0.97, 0.97], [0.64, 0.08, 0.48]])
NOT_SCANNED = (0.86, 0.86, 0.84)

_MAPS: dict = {}  # (document name, group name) → SurfaceMap in the view


def vertex_normals(verts: np.ndarray, tris: np.ndarray, tri_normals: np.ndarray) -> np.ndarray:
    """Per-vertex normals: the area-weighted mean of the normals of the triangles around each vertex (vertices
    are per face in :meth:`Nominal.mesh`, so a sharp edge keeps two normals)."""
    a, b, c = (verts[tris[:, i]] for i in range(3))
    area = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    acc = np.zeros_like(verts)
    for i in range(3):
        np.add.at(acc, tris[:, i], tri_normals * area[:, None])
    n = np.linalg.norm(acc, axis=1)
    return acc / np.where(n > 0, n, 1.0)[:, None]


MAX_TRIANGLES = 150_000  # the map's mesh after subdivision (Coin draws this many smoothly)


def _split_once(verts: np.ndarray, tris: np.ndarray) -> tuple:
    """Every triangle into four (edge midpoints shared between neighbours: no cracks inside a face)."""
    edges = np.sort(np.vstack([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1)
    uniq, inverse = np.unique(edges, axis=0, return_inverse=True)
    inverse = np.asarray(inverse).ravel()
    mids = 0.5 * (verts[uniq[:, 0]] + verts[uniq[:, 1]])
    base = len(verts)
    n = len(tris)
    m01, m12, m20 = (base + inverse[i * n:(i + 1) * n] for i in range(3))
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    new = np.vstack([np.stack([a, m01, m20], 1), np.stack([m01, b, m12], 1), np.stack([m20, m12, c], 1),
                     np.stack([m01, m12, m20], 1)])
    return np.vstack([verts, mids]), new


def subdivide(verts: np.ndarray, tris: np.ndarray, tri_normals: np.ndarray, owner: np.ndarray,
              max_triangles: int = MAX_TRIANGLES) -> tuple:
    """Refine each face's triangles uniformly (2^k splits per edge, k per face) so that edges are at most a common
    length L, the smallest L that keeps the mesh under ``max_triangles``: colours interpolated across the long
    triangles of a flat face's CAD tessellation would mean nothing. A face's boundary edges are split on their
    straight segments, so neighbouring faces meet without cracks. Returns (verts, tris, tri_normals, owner)."""
    a, b, c = (verts[tris[:, i]] for i in range(3))
    longest = np.max(np.stack([np.linalg.norm(b - a, axis=1), np.linalg.norm(c - b, axis=1),
                               np.linalg.norm(a - c, axis=1)]), axis=0)
    faces = np.unique(owner)
    face_max = {f: float(longest[owner == f].max()) for f in faces}
    face_n = {f: int(np.sum(owner == f)) for f in faces}

    def levels(length: float) -> dict:
        return {f: max(0, min(8, int(math.ceil(math.log2(max(face_max[f] / length, 1.0)))))) for f in faces}

    lo, hi = 1e-4, max(face_max.values()) + 1e-9
    for _ in range(40):  # bisect L on a log scale: the smallest L within the budget
        mid = math.sqrt(lo * hi)
        count = sum(face_n[f] * 4 ** k for f, k in levels(mid).items())
        lo, hi = (mid, hi) if count > max_triangles else (lo, mid)
    ks = levels(hi)
    out_v, out_t, out_n, out_o = [], [], [], []
    base = 0
    for f in faces:
        sel = np.flatnonzero(owner == f)
        used, local = np.unique(tris[sel], return_inverse=True)
        fv, ft = verts[used], np.asarray(local).reshape(-1, 3)
        normal_of = tri_normals[sel]
        parent = np.arange(len(ft))
        for _ in range(ks[f]):
            fv, ft = _split_once(fv, ft)
            parent = np.tile(parent, 4)
        out_v.append(fv)
        out_t.append(ft + base)
        out_n.append(normal_of[parent])
        out_o.append(np.full(len(ft), f, dtype=np.int64))
        base += len(fv)
    return np.vstack(out_v), np.vstack(out_t), np.vstack(out_n), np.concatenate(out_o)


def compute(nominal, cad_points: np.ndarray, radius: float | None = None, seed: int = 0) -> dict:
    """Per-vertex deviation of the nominal's tessellation from the scan.

    Parameters
    ----------
    nominal : Nominal
        The part (its :meth:`~freecad_voxinspect.nominal.faces.Nominal.mesh`).
    cad_points : (N, 3) ndarray
        The scan in CAD coordinates (after the alignment).
    radius : float, optional
        Neighbourhood of a vertex (mm); default 3× the scan's mean spacing on the part, at least 0.05 mm.

    Returns
    -------
    dict
        ``verts`` (V, 3), ``tris`` (T, 3), ``normals`` (V, 3), ``owner`` (T,) face index, ``dev`` (V,) signed
        deviation in mm (NaN = not scanned), ``radius``, ``points`` (the points used).
    """
    from scipy.spatial import cKDTree

    from freecad_voxinspect.workbench.app.deviation import MeshDistance

    verts, tris, tri_normals, owner = nominal.mesh()
    pts = np.asarray(cad_points, dtype=np.float64)
    exact = MeshDistance(verts, tris)  # closest points on the CAD tessellation itself
    if len(pts) > MAX_POINTS:
        pts = pts[np.sort(np.random.default_rng(seed).choice(len(pts), MAX_POINTS, replace=False))]
    closest, tri = exact.closest(pts)
    delta = pts - closest
    dist = np.linalg.norm(delta, axis=1)
    sign = np.sign(np.einsum("ij,ij->i", delta, tri_normals[tri]))
    dev_pts = np.where(sign < 0, -dist, dist)
    face_of_point = owner[tri]
    verts, tris, tri_normals, owner = subdivide(verts, tris, tri_normals, owner)
    if radius is None:
        area = sum(f.area for f in nominal.faces) or 1.0
        radius = max(0.05, 3.0 * math.sqrt(area / max(len(pts), 1)))
    normals = vertex_normals(verts, tris, tri_normals)
    dev = np.full(len(verts), np.nan)
    vert_face = np.full(len(verts), -1, dtype=np.int64)
    for i in range(3):
        vert_face[tris[:, i]] = owner
    order = np.argsort(face_of_point, kind="stable")
    bounds = np.searchsorted(face_of_point[order], np.arange(len(nominal.faces) + 1))
    for f in range(len(nominal.faces)):
        mine = order[bounds[f]:bounds[f + 1]]
        vmask = np.flatnonzero(vert_face == f)
        if len(mine) < MIN_POINTS or not len(vmask):
            continue
        tree = cKDTree(pts[mine])
        neighbours = tree.query_ball_point(verts[vmask], r=radius)
        for vi, nb in zip(vmask, neighbours):
            if len(nb) >= MIN_POINTS:
                dev[vi] = float(np.median(dev_pts[mine[nb]]))
    return {"verts": verts, "tris": tris, "normals": normals, "owner": owner, "dev": dev, "radius": radius,
            "points": len(pts)}


def colors(dev: np.ndarray, limit: float) -> np.ndarray:
    """RGB per value on the diverging palette clipped at ±``limit``; NaN → :data:`NOT_SCANNED`."""
    dev = np.asarray(dev, dtype=np.float64)
    t = np.clip(np.nan_to_num(dev) / max(limit, 1e-12), -1.0, 1.0) + 1.0  # 0 … 2
    lo = np.floor(np.minimum(t, 1.999)).astype(int)
    f = (t - lo)[:, None]
    out = STOPS[lo] * (1 - f) + STOPS[lo + 1] * f
    out[~np.isfinite(dev)] = NOT_SCANNED
    return out


def tolerance_band(characteristics) -> float | None:
    """Half the smallest surface-profile zone of the results (the band a surface deviation must stay in), else
    None: the map then shows no band marks."""
    zones = [float(c["upper"]) for c in characteristics or ()
             if str(c.get("characteristic", "")).endswith("profile") and c.get("upper")]
    return min(zones) / 2.0 if zones else None


def render_bar(limit: float, band: float | None, height: int = 220):
    """(width, height, RGBA bytes bottom row first) of the colour bar: gradient, ticks, band marks, title."""
    from PySide import QtGui

    font = QtGui.QFont("DejaVu Sans", 8)
    w, h = 150, height + 48
    img = QtGui.QImage(w, h, QtGui.QImage.Format_RGBA8888)
    img.fill(QtGui.QColor(252, 252, 250, 235))
    p = QtGui.QPainter(img)
    try:
        p.setFont(font)
        p.setPen(QtGui.QColor(25, 30, 40))
        p.drawText(8, 14, "deviation (mm)")
        top, x0, bw = 24, 10, 22
        for row in range(height):
            value = limit * (1 - 2 * row / (height - 1))
            r, g, b = (int(round(c * 255)) for c in colors(np.array([value]), limit)[0])
            p.fillRect(x0, top + row, bw, 1, QtGui.QColor(r, g, b))
        p.setPen(QtGui.QColor(60, 66, 78))
        p.drawRect(x0, top, bw, height)
        for value in (limit, limit / 2, 0.0, -limit / 2, -limit):
            y = top + int(round((1 - value / limit) / 2 * (height - 1)))
            p.drawLine(x0 + bw, y, x0 + bw + 5, y)
            p.drawText(x0 + bw + 8, y + 4, f"{value:+.4g}" if value else "0")
        if band is not None and band < limit:
            p.setPen(QtGui.QPen(QtGui.QColor(20, 20, 20), 2))
            for value in (band, -band):
                y = top + int(round((1 - value / limit) / 2 * (height - 1)))
                p.drawLine(x0 - 4, y, x0 + bw + 4, y)
            p.drawText(x0 + bw + 60, top + height // 2 + 4, f"±{band:g}")
        r, g, b = (int(round(c * 255)) for c in NOT_SCANNED)
        p.fillRect(x0, top + height + 8, bw, 10, QtGui.QColor(r, g, b))
        p.setPen(QtGui.QColor(60, 66, 78))
        p.drawRect(x0, top + height + 8, bw, 10)
        p.drawText(x0 + bw + 8, top + height + 18, "not scanned")
    finally:
        p.end()
    flipped = img.mirrored(False, True)
    data = flipped.constBits()
    raw = bytes(data) if not hasattr(data, "tobytes") else data.tobytes()
    return w, h, raw[: w * h * 4]


class SurfaceMap:
    """The Coin nodes of one group's map in a 3D view."""

    def __init__(self, group, view, data: dict, limit: float, band: float | None):
        from pivy import coin

        self.group, self.view, self.data, self.limit, self.band = group, view, data, limit, band
        self.root = coin.SoSeparator()
        self.root.setName("VoxInspectSurfaceMap")
        self.switch = coin.SoSwitch()
        self.root.addChild(self.switch)
        body = coin.SoSeparator()
        self.switch.addChild(body)
        hints = coin.SoShapeHints()
        hints.vertexOrdering = coin.SoShapeHints.COUNTERCLOCKWISE
        hints.shapeType = coin.SoShapeHints.UNKNOWN_SHAPE_TYPE
        offset = coin.SoPolygonOffset()
        offset.factor, offset.units = -1.0, -1.0
        coords = coin.SoCoordinate3()
        coords.point.setValues(0, len(data["verts"]), data["verts"].tolist())
        normals = coin.SoNormal()
        normals.vector.setValues(0, len(data["normals"]), data["normals"].tolist())
        nbind = coin.SoNormalBinding()
        nbind.value = coin.SoNormalBinding.PER_VERTEX_INDEXED
        material = coin.SoMaterial()
        rgb = colors(data["dev"], limit)
        material.diffuseColor.setValues(0, len(rgb), rgb.tolist())
        mbind = coin.SoMaterialBinding()
        mbind.value = coin.SoMaterialBinding.PER_VERTEX_INDEXED
        faces = self.faces = coin.SoIndexedFaceSet()
        index = np.hstack([data["tris"], -np.ones((len(data["tris"]), 1), dtype=np.int64)]).ravel().tolist()
        faces.coordIndex.setValues(0, len(index), index)
        for node in (hints, offset, coords, normals, nbind, material, mbind, faces):
            body.addChild(node)
        # the colour bar: a heads-up display with its own fixed camera, top-left of the view
        hud = coin.SoSeparator()
        camera = coin.SoOrthographicCamera()
        camera.viewportMapping = coin.SoCamera.LEAVE_ALONE
        camera.position = (0, 0, 1)
        camera.height = 2.0
        camera.nearDistance, camera.farDistance = 0.5, 1.5
        hud.addChild(camera)
        move = coin.SoTranslation()
        self._hud_move = move
        hud.addChild(move)
        image = coin.SoImage()
        w, h, raw = render_bar(limit, band)
        image.image.setValue(coin.SbVec2s(w, h), 4, raw)
        image.horAlignment = coin.SoImage.LEFT
        image.vertAlignment = coin.SoImage.TOP
        hud.addChild(image)
        self.bar_size = (w, h)
        annotation = coin.SoAnnotation()
        annotation.addChild(hud)
        self.switch.addChild(annotation)
        self.switch.whichChild = coin.SO_SWITCH_ALL
        view.getSceneGraph().addChild(self.root)
        self._place_bar()
        from scipy.spatial import cKDTree

        scanned = np.flatnonzero(np.isfinite(data["dev"]))
        self._scanned = scanned
        self._tree = cKDTree(data["verts"][scanned]) if len(scanned) else None
        self.last_pick = None
        self._callback = view.addEventCallbackPivy(coin.SoMouseButtonEvent.getClassTypeId(), self._on_click) \
            if hasattr(view, "addEventCallbackPivy") else None

    def _place_bar(self) -> None:
        """Top-left corner of the view (the HUD camera spans −aspect…aspect × −1…1)."""
        try:
            vw, vh = self.view.getSize()
        except Exception:  # noqa: BLE001 (view closed)
            return
        # LEAVE_ALONE: the HUD camera's view volume (−1…1 both ways) is stretched over the whole viewport
        self._hud_move.translation = (-1 + 2.0 * 12 / max(vw, 1), 1 - 2.0 * 12 / max(vh, 1), 0)

    def deviation_near(self, point) -> float | None:
        """The map's deviation (mm) at the scanned vertex nearest ``point`` (None where nothing was scanned)."""
        if self._tree is None:
            return None
        d, i = self._tree.query(np.asarray([point.x, point.y, point.z] if hasattr(point, "x") else point, float))
        if d > 2 * self.data["radius"]:
            return None
        return float(self.data["dev"][self._scanned[i]])

    def pick(self, x: int, y: int) -> dict | None:
        """What a click at pixel (x, y) (y up, Coin's convention) shows: the point on the map and its deviation."""
        from pivy import coin

        manager = self.view.getViewer().getSoRenderManager()
        action = coin.SoRayPickAction(manager.getViewportRegion())
        action.setPoint(coin.SbVec2s(int(x), int(y)))
        action.setPickAll(True)
        action.apply(manager.getSceneGraph())  # the graph with the camera (a pick needs its view volume)
        picked = None
        points = action.getPickedPointList()
        for i in range(points.getLength()):
            if points[i].getPath().containsNode(self.faces):
                picked = points[i]
                break
        if picked is None:
            return None
        p = picked.getPoint()
        point = (float(p[0]), float(p[1]), float(p[2]))
        dev = self.deviation_near(point)
        self.last_pick = {"point": point, "deviation": dev}
        return self.last_pick

    def _on_click(self, event_callback) -> None:
        from pivy import coin

        event = event_callback.getEvent()
        if event.getButton() != coin.SoMouseButtonEvent.BUTTON1 or event.getState() != coin.SoButtonEvent.DOWN:
            return
        if self.switch.whichChild.getValue() != coin.SO_SWITCH_ALL:
            return
        pos = event.getPosition()
        info = self.pick(pos[0], pos[1])
        if info is None:
            return
        import FreeCADGui as Gui

        text = ("deviation: not scanned here" if info["deviation"] is None
                else f"deviation {info['deviation']:+.4f} mm at ({info['point'][0]:.3f}, {info['point'][1]:.3f}, "
                     f"{info['point'][2]:.3f})")
        Gui.getMainWindow().statusBar().showMessage(f"VoxInspect: {text}", 10000)

    def set_visible(self, on: bool) -> None:
        from pivy import coin

        self.switch.whichChild = coin.SO_SWITCH_ALL if on else coin.SO_SWITCH_NONE
        if on:
            self._place_bar()

    @property
    def visible(self) -> bool:
        from pivy import coin

        return self.switch.whichChild.getValue() == coin.SO_SWITCH_ALL

    def remove(self) -> None:
        if self._callback is not None:
            try:
                from pivy import coin

                self.view.removeEventCallbackPivy(coin.SoMouseButtonEvent.getClassTypeId(), self._callback)
            except Exception:  # noqa: BLE001 (view closed)
                pass
        try:
            self.view.getSceneGraph().removeChild(self.root)
        except Exception:  # noqa: BLE001
            pass


def _key(group) -> tuple:
    return group.Document.Name, group.Name


def register(group, data: dict, limit: float, band: float | None):
    """Build the map of a result group in its document's 3D view (hidden until shown); returns it or None."""
    import FreeCAD

    if not FreeCAD.GuiUp:
        return None
    from freecad_voxinspect.workbench.gui.callouts import _view_3d

    prune()
    old = _MAPS.pop(_key(group), None)
    if old is not None:
        old.remove()
    view = _view_3d(group.Document)
    if view is None:
        return None
    item = _MAPS[_key(group)] = SurfaceMap(group, view, data, limit, band)
    item.set_visible(False)
    return item


def get(group):
    """The map of ``group`` if one was built this session (None otherwise: the deviation cloud stands in)."""
    import FreeCAD

    if FreeCAD.GuiUp:
        prune()
    return _MAPS.get(_key(group))


def prune() -> None:
    """Drop maps whose group or document no longer exists (Undo, deletion, closed document)."""
    import FreeCAD

    docs = FreeCAD.listDocuments()
    for key in list(_MAPS):
        doc = docs.get(key[0])
        if doc is None or doc.getObject(key[1]) is None:
            _MAPS.pop(key).remove()
