"""Import scan: a cloud file (PLY/PCD/XYZ/ASC/PTS/E57) into a Points feature, with the units check (mm vs m vs
inch, against the part if one is in the document) and decimated display above 10^6 points."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PySide import QtGui

from freecad_voxinspect.cloud.units import FACTORS
from freecad_voxinspect.workbench.app import importer
from freecad_voxinspect.workbench.gui import panels

FILTERS = "Scans (*.ply *.pcd *.xyz *.asc *.pts *.txt *.e57);;All files (*)"
#: the choices of the Units box: detect (the core's check, :mod:`freecad_voxinspect.cloud.units`) or a unit's factor
UNITS = (("detect", None), ("mm", FACTORS["mm"]), ("m → mm (×1000)", FACTORS["m"]),
         ("inch → mm (×25.4)", FACTORS["in"]))


class ImportScanPanel:
    """Task panel: file, units, display limit; Preview reads the file and checks the units, OK imports."""

    def __init__(self, path: str = ""):
        self.form = QtGui.QWidget()
        self.form.setWindowTitle("Import scan")
        layout = QtGui.QFormLayout(self.form)
        row = QtGui.QHBoxLayout()
        self.path = QtGui.QLineEdit(path)
        self.path.setMinimumWidth(40)
        button = QtGui.QPushButton("…")
        button.setFixedWidth(28)
        button.clicked.connect(lambda: panels.browse(self.form, self.path, "Scan file", FILTERS))
        row.addWidget(self.path, 1)
        row.addWidget(button)
        layout.addRow("Scan file", row)
        self.units = QtGui.QComboBox()
        for text, _ in UNITS:
            self.units.addItem(text)
        panels.narrow(self.units)
        layout.addRow("Units", self.units)
        self.max_display = QtGui.QSpinBox()
        self.max_display.setRange(1000, 50_000_000)
        self.max_display.setSingleStep(100_000)
        self.max_display.setValue(importer.MAX_DISPLAY)
        self.max_display.setMinimumWidth(60)
        layout.addRow("Points drawn", self.max_display)
        self.check = QtGui.QPushButton("Check file")
        self.check.clicked.connect(self.preview)
        layout.addRow(self.check)
        self.info = QtGui.QLabel("")
        self.info.setWordWrap(True)
        layout.addRow(self.info)
        self.progress = panels.ProgressBox()
        layout.addRow(self.progress)
        self._points = None
        self._detected = None
        self.imported = None

    def _read(self, progress):
        from freecad_voxinspect.cloud.io import read_cloud

        progress(0.1, "reading")
        return read_cloud(Path(self.path.text().strip()))

    def preview(self):
        """Read the file, show point count, extent and the units verdict; returns the check (or None)."""
        pts = self.progress.run(self._read, "Import scan")
        if pts is None:
            return None
        self._points = pts
        parts = panels.part_objects(panels.active_document())
        box = parts[0].Shape.BoundBox if parts else None
        extents = (box.XLength, box.YLength, box.ZLength) if box is not None else None
        self._detected = importer.check_units(pts, extents)
        extent = np.ptp(pts, axis=0)
        shown = min(len(pts), self.max_display.value())
        self.info.setText(f"{len(pts):,} points, extent {extent[0]:.4g} × {extent[1]:.4g} × {extent[2]:.4g}; "
                          f"units: {self._detected.message}; {shown:,} drawn")
        return self._detected

    def factor(self) -> float:
        """The factor to mm chosen (or detected)."""
        choice = UNITS[self.units.currentIndex()][1]
        if choice is not None:
            return choice
        if self._detected is None:
            self.preview()
        return self._detected.factor if self._detected else 1.0

    def accept(self):
        doc = panels.active_document(create=True)
        if self._points is None and self.preview() is None:
            return False
        factor = self.factor()

        def work(progress):
            progress(0.5, "creating the Points feature")
            return importer.import_scan(doc, self.path.text().strip(), factor=factor,
                                        max_display=self.max_display.value(), points=self._points)

        self.imported = self.progress.run(work, "Import scan")
        if self.imported is None:
            return False
        import FreeCADGui as Gui

        Gui.SendMsgToActiveView("ViewFit")
        panels.close_panel()
        return True

    def reject(self):
        panels.close_panel()
        return True
