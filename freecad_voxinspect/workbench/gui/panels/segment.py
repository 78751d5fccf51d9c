"""Segment: voxel resolution (auto or per axis), L2 ε and first-guess bins; Preview runs the voxel segmentation
and shows the points-per-voxel and variance histograms (with the chosen threshold) and the clusters coloured in
the 3D view (a temporary Coin node, the document untouched); Apply writes one coloured Points feature per
cluster into a "Segmentation" group, in one transaction."""

from __future__ import annotations

import numpy as np
import FreeCADGui as Gui
from PySide import QtGui

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.workbench.app import api, importer, open3d_guard
from freecad_voxinspect.workbench.app import settings as app_settings
from freecad_voxinspect.workbench.app.segmentation_doc import (  # noqa: F401 (VERDICT_HUES, palette: the tests)
    VERDICT_HUES,
    _verdict_like,
    palette,
    point_colors,
    write_segmentation,
)
from freecad_voxinspect.workbench.gui import panels

open3d_guard.install()  # before anything imports open3d in this (GUI) process
open3d_guard.repair_module_names()  # what PySide2 did to typing/abc (isinstance(x, Sized) on Python 3.13)

PREVIEW_POINTS = 300_000


def rebin(counts, edges, bins: int) -> tuple:
    """A histogram re-binned to ``bins`` equal-width bins over the same range (counts summed), for display."""
    counts, edges = np.asarray(counts, dtype=float), np.asarray(edges, dtype=float)
    if len(counts) <= bins or bins < 1:
        return counts, edges
    centres = 0.5 * (edges[:-1] + edges[1:])
    new_edges = np.linspace(edges[0], edges[-1], bins + 1)
    new_counts, _ = np.histogram(centres, bins=new_edges, weights=counts)
    return new_counts, new_edges


def view_3d():
    """The active document's 3D view (the active view may be a drawing page)."""
    gdoc = Gui.ActiveDocument
    if gdoc is None:
        return None
    if hasattr(gdoc.ActiveView, "getSceneGraph"):
        return gdoc.ActiveView
    views = gdoc.mdiViewsOfType("Gui::View3DInventor") if hasattr(gdoc, "mdiViewsOfType") else []
    return views[0] if views else None


class _Preview:
    """A Coin point set with per-point colours in the active 3D view (removed by :meth:`clear`)."""

    def __init__(self):
        self.node = None

    def show(self, points: np.ndarray, colors: np.ndarray) -> None:
        from pivy import coin

        self.clear()
        view = view_3d()
        if view is None:
            return
        sep = coin.SoSeparator()
        style = coin.SoDrawStyle()
        style.pointSize = 2
        mat = coin.SoMaterial()
        mat.diffuseColor.setValues(0, len(colors), colors.astype(np.float32).tolist())
        bind = coin.SoMaterialBinding()
        bind.value = coin.SoMaterialBinding.PER_VERTEX
        coords = coin.SoCoordinate3()
        coords.point.setValues(0, len(points), points.astype(np.float32).tolist())
        sep.addChild(style)
        sep.addChild(mat)
        sep.addChild(bind)
        sep.addChild(coords)
        sep.addChild(coin.SoPointSet())
        view.getSceneGraph().addChild(sep)
        self.node, self.view = sep, view

    def clear(self) -> None:
        if self.node is not None:
            try:
                self.view.getSceneGraph().removeChild(self.node)
            except Exception:  # noqa: BLE001 (view closed meanwhile)
                pass
            self.node = None



class SegmentPanel:
    """Task panel: parameters, Preview (histograms + coloured clusters), Apply."""

    def __init__(self):
        self.doc = panels.active_document(create=True)
        s = app_settings.settings()
        self.form = QtGui.QWidget()
        self.form.setWindowTitle("Segment")
        layout = QtGui.QFormLayout(self.form)
        self.scan = QtGui.QComboBox()
        panels.fill_combo(self.scan, panels.scan_objects(self.doc))
        layout.addRow("Scan", self.scan)
        self.voxels = QtGui.QLineEdit(s["voxels"])
        self.voxels.setToolTip("auto, or kx×ky×kz powers of two (e.g. 32x16x8)")
        layout.addRow("Voxels", self.voxels)
        self.l2 = QtGui.QDoubleSpinBox()
        self.l2.setDecimals(4)
        self.l2.setRange(0.0001, 0.9999)
        self.l2.setSingleStep(0.001)
        self.l2.setValue(s["l2"])
        layout.addRow("L2 ε", self.l2)
        self.bins = QtGui.QSpinBox()
        self.bins.setRange(2, 1000)
        self.bins.setValue(s["bins"])
        layout.addRow("First-guess bins", self.bins)
        self.preview_button = QtGui.QPushButton("Preview")
        self.preview_button.clicked.connect(self.preview)
        layout.addRow(self.preview_button)
        self.progress = panels.ProgressBox()
        layout.addRow(self.progress)
        self.voxel_plot = QtGui.QLabel()
        self.variance_plot = QtGui.QLabel()
        layout.addRow(self.voxel_plot)
        layout.addRow(self.variance_plot)
        self.info = QtGui.QLabel("")
        self.info.setWordWrap(True)
        layout.addRow(self.info)
        self.segmentation = None
        self.points = None
        self.group = None
        self._preview = _Preview()

    def scan_obj(self):
        return panels.combo_object(self.scan, self.doc)

    def preview(self):
        """Segment the chosen scan with the panel's parameters; show histograms and coloured clusters."""
        scan = self.scan_obj()
        if scan is None:
            panels.show_error("Segment", InputError("no scan in the document: import one first"))
            return None

        def work(progress):
            return api.segment_scan(scan, self.settings(), seed=0, progress=progress)

        out = self.progress.run(work, "Segment")
        if out is None:
            return None
        self.points, self.segmentation = out
        self._show(self.segmentation)
        return self.segmentation

    def _show(self, seg) -> None:
        counts, edges = seg.voxel_histogram
        bins = self.bins.value()
        counts, edges = rebin(counts, edges, max(bins, 10))
        self.voxel_plot.setPixmap(panels.histogram_pixmap(counts, edges, "points per voxel"))
        thr = seg.threshold
        v_counts, v_edges = rebin(thr.counts, thr.edges, bins)  # what the field asks for, not the search's 1000
        self.variance_plot.setPixmap(panels.histogram_pixmap(v_counts, v_edges,
                                                             f"voxel variance ({len(v_counts)} bins)",
                                                             threshold=thr.value, log=True))
        planes = sum(1 for c in seg.clusters if c.type == "plane")
        unassigned = int(np.count_nonzero(np.asarray(seg.labels) < 0))
        self.info.setText(f"{len(seg.clusters)} clusters ({planes} planes, {len(seg.clusters) - planes} cylinders); "
                          f"grid {' × '.join(str(int(k)) for k in seg.grid.shape)}; {unassigned:,} points unassigned")
        shown = importer.display_subset(len(self.points), PREVIEW_POINTS)
        scan = self.scan_obj()
        if scan is not None and getattr(scan, "ViewObject", None) is not None and scan.ViewObject.Visibility:
            scan.ViewObject.Visibility = False  # the preview's clusters are not drawn under the scan
            self._hidden_scan = scan
        self._preview.show(self.points[shown], point_colors(np.asarray(seg.labels)[shown]))

    def settings(self) -> dict:
        """The segmentation settings in the panel."""
        return {"voxels": self.voxels.text().strip() or "auto", "l2": self.l2.value(), "bins": self.bins.value()}

    def accept(self):
        if self.segmentation is None and self.preview() is None:
            return False
        self._preview.clear()
        self.group = write_segmentation(self.doc, self.scan_obj(), self.points, self.segmentation,
                                        settings=self.settings())
        panels.close_panel()
        return True

    def reject(self):
        self._preview.clear()
        scan = getattr(self, "_hidden_scan", None)
        if scan is not None and getattr(scan, "ViewObject", None) is not None:
            scan.ViewObject.Visibility = True  # Cancel leaves the view as it was
        panels.close_panel()
        return True
