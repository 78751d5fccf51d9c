"""Drawing: pick a result group, the sheet size (automatic: chosen from the part and its characteristics; or A4 …
A0) and the output files; builds the annotated TechDraw page(s) (views at a standard scale, a balloon per
characteristic or pattern instance with actual / deviation / tolerance coloured by verdict, the results table —
continued on further sheets when long —, the title block) and exports them to PDF and SVG (``api.export_drawing``). Laid out for FreeCAD's default task-panel width: labels above
their fields, narrow "…" buttons, the outcome (scale, balloons, files) shown under the fields."""

from __future__ import annotations

from pathlib import Path

from PySide import QtGui

from freecad_voxinspect.workbench.app import document, drawing
from freecad_voxinspect.workbench.gui import panels


class DrawingPanel:
    """Task panel: result group, PDF and SVG paths; OK builds and exports."""

    def __init__(self):
        self.doc = panels.active_document()
        self.form = QtGui.QWidget()
        self.form.setWindowTitle("Drawing")
        layout = QtGui.QVBoxLayout(self.form)
        self.group = QtGui.QComboBox()
        panels.narrow(self.group)
        groups = document.result_groups(self.doc) if self.doc else []
        panels.fill_combo(self.group, groups, groups[-1] if groups else None)
        layout.addWidget(QtGui.QLabel("Results (cavity)"))
        layout.addWidget(self.group)
        self.sheet = QtGui.QComboBox()
        panels.narrow(self.sheet)
        for choice in drawing.SHEET_CHOICES:
            self.sheet.addItem("Automatic (from the part)" if choice == "auto" else f"{choice} landscape", choice)
        self.sheet.setToolTip("Sheet size: automatic picks the smallest sheet on which the views are drawn large "
                              "enough, every balloon has room and the results table fits (else it continues on a "
                              "second sheet)")
        layout.addWidget(QtGui.QLabel("Sheet"))
        layout.addWidget(self.sheet)
        base = Path(self.doc.FileName).with_suffix("") if (self.doc and self.doc.FileName) else Path.home() / "inspection"
        self.pdf = QtGui.QLineEdit(str(base) + "_drawing.pdf")
        self.svg = QtGui.QLineEdit(str(base) + "_drawing.svg")
        fields = (("PDF file", self.pdf, "PDF (*.pdf)"), ("SVG file (optional)", self.svg, "SVG (*.svg)"))
        for label, edit, filt in fields:
            edit.setMinimumWidth(80)
            layout.addWidget(QtGui.QLabel(label))
            w = QtGui.QWidget()
            row = QtGui.QHBoxLayout(w)
            row.setContentsMargins(0, 0, 0, 0)
            row.addWidget(edit, 1)
            b = QtGui.QPushButton("…")
            b.setToolTip(f"Choose the {label.split()[0]} file")
            b.setMaximumWidth(32)
            b.clicked.connect(lambda checked=False, e=edit, f=filt: panels.browse(self.form, e, "Export", f, save=True))
            row.addWidget(b)
            layout.addWidget(w)
        self.outcome = QtGui.QLabel("" if groups else "No results in this document: run Inspect first.")
        self.outcome.setWordWrap(True)
        layout.addWidget(self.outcome)
        self.progress = panels.ProgressBox()
        layout.addWidget(self.progress)
        layout.addStretch(1)
        self.page = None

    def export(self):
        """Build and export; returns the page (None on error)."""
        from freecad_voxinspect.workbench.app import api

        group = panels.combo_object(self.group, self.doc)
        pdf, svg = self.pdf.text().strip(), self.svg.text().strip() or None
        sheet = self.sheet.itemData(self.sheet.currentIndex()) or "auto"

        def work(progress):
            progress(0.2, "building the drawing")
            return api.export_drawing(self.doc, pdf, svg, group=group, sheet=sheet)

        self.page = self.progress.run(work, "Drawing")
        if self.page is not None:
            self.outcome.setText(describe(self.page, pdf, svg))
        return self.page

    def accept(self):
        if self.export() is None:
            return False
        panels.close_panel()
        return True

    def reject(self):
        panels.close_panel()
        return True


def describe(page, pdf: str, svg: str | None) -> str:
    """``A3, scale 1:10, 14 balloons, 2 sheets → /x/y_drawing.pdf, …svg``."""
    scale = getattr(page, "VoxInspectScale", 0.0)
    balloons = sum(1 for v in page.Views if v.TypeId == "TechDraw::DrawViewBalloon")
    sheets = len(drawing.pages_of(page))
    files = ", ".join(Path(p).name for p in (pdf, svg) if p)
    size = getattr(page, "VoxInspectSheet", "") or "A3"
    more = f", {sheets} sheets" if sheets > 1 else ""
    return f"{size}, scale {drawing.scale_text(scale) if scale else '?'}, {balloons} balloons{more} \u2192 {files}"
