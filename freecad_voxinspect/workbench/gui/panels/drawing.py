"""Drawing: pick a result group and the output files; builds the annotated TechDraw page (views, balloons coloured
by verdict, results table) and exports it to PDF and SVG (``api.export_drawing``)."""

from __future__ import annotations

from pathlib import Path

from PySide import QtGui

from freecad_voxinspect.workbench.app import document
from freecad_voxinspect.workbench.gui import panels


class DrawingPanel:
    """Task panel: result group, PDF and SVG paths; OK builds and exports."""

    def __init__(self):
        self.doc = panels.active_document()
        self.form = QtGui.QWidget()
        self.form.setWindowTitle("Drawing")
        layout = QtGui.QFormLayout(self.form)
        self.group = QtGui.QComboBox()
        groups = document.result_groups(self.doc) if self.doc else []
        panels.fill_combo(self.group, groups, groups[-1] if groups else None)
        layout.addRow("Results", self.group)
        base = Path(self.doc.FileName).with_suffix("") if (self.doc and self.doc.FileName) else Path.home() / "inspection"
        self.pdf = QtGui.QLineEdit(str(base) + "_drawing.pdf")
        self.svg = QtGui.QLineEdit(str(base) + "_drawing.svg")
        for label, edit, filt in (("PDF", self.pdf, "PDF (*.pdf)"), ("SVG", self.svg, "SVG (*.svg)")):
            w = QtGui.QWidget()
            row = QtGui.QHBoxLayout(w)
            row.setContentsMargins(0, 0, 0, 0)
            row.addWidget(edit)
            b = QtGui.QPushButton("…")
            b.clicked.connect(lambda checked=False, e=edit, f=filt: panels.browse(self.form, e, "Export", f, save=True))
            row.addWidget(b)
            layout.addRow(label, w)
        self.progress = panels.ProgressBox()
        layout.addRow(self.progress)
        self.page = None

    def export(self):
        """Build and export; returns the page (None on error)."""
        from freecad_voxinspect.workbench.app import api

        group = panels.combo_object(self.group, self.doc)

        def work(progress):
            progress(0.2, "building the page")
            return api.export_drawing(self.doc, self.pdf.text().strip(), self.svg.text().strip() or None, group=group)

        self.page = self.progress.run(work, "Drawing")
        return self.page

    def accept(self):
        if self.export() is None:
            return False
        panels.close_panel()
        return True

    def reject(self):
        panels.close_panel()
        return True
