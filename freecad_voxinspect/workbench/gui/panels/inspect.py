"""Inspect: part, scan and plan in; Run aligns, matches, measures and decides (progress, Cancel) and writes the
results back (``api.inspect``); the results panel is a sortable table whose rows select and zoom to their faces.

The table reads like a measurement report at FreeCAD's default task-panel width (~270 px): what a user looks at
first comes first (id, verdict, actual value, deviation from nominal), then the specification (characteristic,
nominal, limits, U), then the method values; every number carries its unit. The panel follows the document:
after an Undo/Redo that removes or restores a result group the group list, the table and the summary refresh
(a light timer compares the document's result groups; no FreeCAD observer has to be registered).
"""

from __future__ import annotations

import json
import math

from PySide import QtCore, QtGui

from freecad_voxinspect.workbench.app import labels, objects, settings
from freecad_voxinspect.workbench.gui import panels, results_view, viewproviders

FIXED = ("id", "verdict", "value", "deviation", "characteristic", "nominal", "lower limit", "upper limit", "U")
VERDICT_COLUMN = FIXED.index("verdict")
#: Characteristics whose value is compared with a nominal (the deviation column); the others are zones.
NOMINAL_VALUED = ("distance", "diameter", "radius", "angle")
PLAN_AUTO = "document plan / STEP PMI"
PLAN_FILE = "file…"


#: the panel's choices of ``api.inspect(align=...)`` (the CLI's --align), in the order shown
ALIGN_CHOICES = (("datums", "datum frames"), ("bestfit", "best fit"))

class _Num(QtGui.QTableWidgetItem):
    """A cell that sorts by number (NaN/blank last)."""

    def __init__(self, value: float, text: str):
        super().__init__(text)
        self.value = value

    def __lt__(self, other):
        b = getattr(other, "value", math.nan)
        a_ok, b_ok = math.isfinite(self.value), math.isfinite(b)
        if a_ok and b_ok:
            return self.value < b
        table = self.tableWidget()
        descending = table is not None and table.horizontalHeader().sortIndicatorOrder() == QtCore.Qt.DescendingOrder
        return (not a_ok and b_ok) if descending else (a_ok and not b_ok)  # blanks last either way


def method_columns(objs: list) -> list:
    """Union of the numeric method values of result objects, in first-seen order."""
    cols = []
    for obj in objs:
        for key in labels.flatten_methods(json.loads(obj.Methods or "{}")):
            if key not in cols:
                cols.append(key)
    return cols


def unit_of(characteristic: str) -> str:
    """The unit of a characteristic's values: degrees for an angle, millimetres otherwise."""
    return "\u00b0" if (characteristic or "").lower().startswith("angle") else "mm"


def _fmt(x: float, digits: int = 4, unit: str = "") -> str:
    if x is None or not math.isfinite(x):
        return ""
    return f"{x:.{digits}f} {unit}".rstrip()


def deviation(obj) -> float:
    """Actual − nominal for a dimension (NaN for a geometric tolerance, whose value is already a deviation)."""
    kind = (obj.Characteristic or "").lower()
    if not any(kind.startswith(k) for k in NOMINAL_VALUED):
        return math.nan
    value, nominal = obj.Value, obj.Nominal
    return value - nominal if (math.isfinite(value) and math.isfinite(nominal)) else math.nan


class ResultsTable(QtGui.QTableWidget):
    """The sortable results table of one result group; clicking a row selects and zooms to its faces."""

    def __init__(self, parent=None):
        super().__init__(0, len(FIXED), parent)
        self.setSelectionBehavior(QtGui.QAbstractItemView.SelectRows)
        self.setEditTriggers(QtGui.QAbstractItemView.NoEditTriggers)
        self.setSortingEnabled(True)
        self.itemSelectionChanged.connect(self._on_select)
        self.doc = None
        self.selected_faces = 0
        self.selecting = False

    def show_group(self, group) -> None:
        self.setSortingEnabled(False)
        self.doc = group.Document
        objs = objects.results_of(group)
        methods = method_columns(objs)
        headers = list(FIXED) + methods
        self.setColumnCount(len(headers))
        self.setHorizontalHeaderLabels(headers)
        self.setRowCount(len(objs))
        colors = settings.verdict_colors()
        for r, obj in enumerate(objs):
            flat = labels.flatten_methods(json.loads(obj.Methods or "{}"))
            unit = unit_of(obj.Characteristic)
            dev = deviation(obj)
            cells = [QtGui.QTableWidgetItem(obj.CharacteristicId), QtGui.QTableWidgetItem(obj.Verdict),
                     _Num(obj.Value, _fmt(obj.Value, unit=unit)), _Num(dev, _fmt(dev, unit=unit)),
                     QtGui.QTableWidgetItem(obj.Characteristic), _Num(obj.Nominal, _fmt(obj.Nominal, unit=unit)),
                     _Num(obj.LowerLimit, _fmt(obj.LowerLimit, unit=unit)),
                     _Num(obj.UpperLimit, _fmt(obj.UpperLimit, unit=unit)),
                     _Num(obj.Uncertainty, _fmt(obj.Uncertainty, unit="mm"))]
            cells += [_Num(flat.get(m, math.nan), _fmt(flat.get(m, math.nan), unit=unit)) for m in methods]
            cells[0].setData(QtCore.Qt.UserRole, obj.Name)
            verdict_cell = cells[VERDICT_COLUMN]
            r_, g_, b_ = (int(c * 255) for c in colors.get(obj.Verdict, colors["not measured"]))
            verdict_cell.setBackground(QtGui.QBrush(QtGui.QColor(r_, g_, b_)))
            light = 0.299 * r_ + 0.587 * g_ + 0.114 * b_ > 150  # dark text on a light chip, white on a dark one
            verdict_cell.setForeground(QtGui.QBrush(QtGui.QColor(*((20, 20, 20) if light else (255, 255, 255)))))
            if obj.Reason:
                verdict_cell.setToolTip(obj.Reason)
            for c, item in enumerate(cells):
                self.setItem(r, c, item)
        self.horizontalHeader().setSortIndicator(-1, QtCore.Qt.AscendingOrder)  # plan order until a header click
        self.setSortingEnabled(True)
        self.resizeColumnsToContents()

    def select_rows_of_face(self, obj_name: str, sub: str) -> list:
        """Select the rows whose characteristic lies on face ``sub`` of object ``obj_name`` (the 3D view's
        selection reflected in the table); returns the ids selected. The faces are not re-selected."""
        ids = []
        self.blockSignals(True)
        try:
            self.clearSelection()
            mode = self.selectionMode()
            self.setSelectionMode(QtGui.QAbstractItemView.MultiSelection)
            for row in range(self.rowCount()):
                obj = self.result_at(row)
                if obj is None:
                    continue
                if any(o.Name == obj_name and sub in subs for o, subs in (obj.Features or [])):
                    self.selectRow(row)
                    ids.append(obj.CharacteristicId)
            self.setSelectionMode(mode)
            if ids:
                self.scrollToItem(self.selectedItems()[0])
        finally:
            self.blockSignals(False)
        return ids

    def clear_results(self) -> None:
        """Empty the table (its result group was undone or deleted)."""
        self.setRowCount(0)
        self.selected_faces = 0

    def result_at(self, row: int):
        item = self.item(row, 0)
        return self.doc.getObject(item.data(QtCore.Qt.UserRole)) if (item and self.doc) else None

    def _on_select(self):
        rows = sorted({i.row() for i in self.selectedItems()})
        if rows:
            obj = self.result_at(rows[0])
            if obj is not None:
                self.selecting = True  # the 3D selection this makes is not reflected back into the table
                try:
                    self.selected_faces = viewproviders.select_and_zoom(obj)
                finally:
                    self.selecting = False


class _FaceObserver:
    """FreeCAD selection observer: a face picked in the 3D view selects its characteristics' rows."""

    def __init__(self, table: ResultsTable):
        self.table = table
        self.last: list = []

    def addSelection(self, doc, obj, sub, pnt):  # noqa: N802 (FreeCAD's name)
        if not (sub and str(sub).startswith("Face")) or self.table.selecting:
            return
        try:  # signalsBlocked() is the first call into Qt: it raises once the table was deleted with its panel
            if not self.table.signalsBlocked():
                self.last = self.table.select_rows_of_face(obj, str(sub))
        except RuntimeError:
            pass


class InspectPanel:
    """Task panel: part, scan, plan; Run; results table."""

    def __init__(self):
        self.doc = panels.active_document(create=True)
        self.form = QtGui.QWidget()
        self.form.setWindowTitle("Inspect")
        layout = QtGui.QVBoxLayout(self.form)
        fl = QtGui.QFormLayout()
        self.part = QtGui.QComboBox()
        panels.fill_combo(self.part, panels.part_objects(self.doc), panels.selected_part())
        fl.addRow("Part", self.part)
        self.scan = QtGui.QComboBox()
        panels.fill_combo(self.scan, panels.scan_objects(self.doc))
        self.scan.addItem(PLAN_FILE, None)
        fl.addRow("Scan", self.scan)
        self.scan_path = QtGui.QLineEdit()
        fl.addRow("Scan file", self._with_browse(self.scan_path, "Scan", "Scans (*.ply *.pcd *.xyz *.asc *.pts *.e57)"))
        self.plan = QtGui.QComboBox()
        self.plan.addItems([PLAN_AUTO, PLAN_FILE])
        fl.addRow("Plan", self.plan)
        self.plan_path = QtGui.QLineEdit()
        fl.addRow("Plan file", self._with_browse(self.plan_path, "Plan", "Plans (*.csv *.txt *.xlsx *.xlsm *.json "
                                                 "*.step *.stp);;All files (*)"))
        self.cavity = QtGui.QLineEdit()
        self.cavity.setMinimumWidth(40)
        self.cavity.setPlaceholderText("from the scan's name")
        self.cavity.setToolTip("the cavity (result group) name; an earlier result of the same name is replaced")
        fl.addRow("Cavity", self.cavity)
        self.align = QtGui.QComboBox()
        for mode, text in ALIGN_CHOICES:
            self.align.addItem(text, mode)
        self.align.setToolTip("datum frames: each datum-referenced characteristic in its own datum reference frame "
                              "fitted to the scan (GD&T); best fit: everything in the best-fit alignment of the scan")
        fl.addRow("Evaluate in", self.align)
        layout.addLayout(fl)
        self.run_button = QtGui.QPushButton("Run inspection")
        self.run_button.clicked.connect(self.run)
        layout.addWidget(self.run_button)
        self.progress = panels.ProgressBox()
        layout.addWidget(self.progress)
        self.groups = QtGui.QComboBox()
        self.groups.currentIndexChanged.connect(self._show_selected_group)
        layout.addWidget(self.groups)
        show = QtGui.QGridLayout()
        self.layer_boxes = {}
        for i, name in enumerate(results_view.LAYERS):
            box = QtGui.QCheckBox(name)
            box.setToolTip({"faces": "the part's faces coloured by verdict",
                            "colour map": "the scan coloured by its deviation from the CAD, with a colour bar",
                            "labels": "the 3D annotation of every characteristic",
                            "scan": "the scans in their scanner pose"}[name])
            box.toggled.connect(lambda on, n=name: self._toggle_layer(n, on))
            show.addWidget(box, i // 2, i % 2)
            self.layer_boxes[name] = box
        layout.addLayout(show)
        self.table = ResultsTable()
        self.table.setMinimumWidth(120)
        self.table.setMinimumHeight(160)
        layout.addWidget(self.table)
        self.summary = QtGui.QLabel("")
        self.summary.setWordWrap(True)
        layout.addWidget(self.summary)
        self.export_button = QtGui.QPushButton("Export report…")
        self.export_button.setToolTip("this cavity's report as the batch writes it: PDF, with HTML and CSV beside it")
        self.export_button.clicked.connect(lambda: self.export_report())
        layout.addWidget(self.export_button)
        for combo in (self.part, self.scan, self.plan, self.groups):
            panels.narrow(combo)
        self.results = None
        self._group_names: tuple = ()
        self._fill_groups()
        self._watch = QtCore.QTimer(self.form)
        self._watch.setInterval(500)
        self._watch.timeout.connect(self.refresh_if_changed)
        self._watch.start()
        self._observer = _FaceObserver(self.table)
        import FreeCADGui as Gui

        Gui.Selection.addObserver(self._observer)

    def _with_browse(self, edit, caption, filters):
        w = QtGui.QWidget()
        row = QtGui.QHBoxLayout(w)
        row.setContentsMargins(0, 0, 0, 0)
        edit.setMinimumWidth(40)
        row.addWidget(edit, 1)
        b = QtGui.QPushButton("…")
        b.setFixedWidth(28)
        b.clicked.connect(lambda: panels.browse(self.form, edit, caption, filters))
        row.addWidget(b)
        return w

    def _result_group_names(self) -> tuple:
        try:
            return tuple(g.Name for g in objects.result_groups(self.doc))
        except Exception:  # noqa: BLE001 (the document was closed under the panel)
            return ()

    def _fill_groups(self, current=None) -> None:
        groups = objects.result_groups(self.doc)
        self._group_names = tuple(g.Name for g in groups)
        self.groups.blockSignals(True)
        panels.fill_combo(self.groups, groups, current or (groups[-1] if groups else None))
        self.groups.blockSignals(False)
        self._show_selected_group()

    def refresh_if_changed(self) -> bool:
        """Refill the group list and the table when Undo/Redo (or a deletion) changed the result groups."""
        names = self._result_group_names()
        if names == self._group_names:
            return False
        self._fill_groups()
        return True

    def _show_selected_group(self, *_):
        group = panels.combo_object(self.groups, self.doc)
        if group is not None:
            self.table.show_group(group)
            objects.apply_face_colors(group)
            self.summary.setText(", ".join(f"{group.Summary.get(v, '0')} {v}" for v in labels.VERDICTS))
            self._sync_layer_boxes(group)
        else:
            self.table.clear_results()
            self.summary.setText("no inspection results in this document")

    def _sync_layer_boxes(self, group) -> None:
        for name, on in results_view.layers(group).items():
            box = self.layer_boxes[name]
            box.blockSignals(True)
            box.setChecked(on)
            box.blockSignals(False)

    def _toggle_layer(self, name: str, on: bool) -> None:
        group = panels.combo_object(self.groups, self.doc)
        if group is not None:
            results_view.show_layers(group, **{name.replace(" ", "_"): on})

    def export_report(self, path: str | None = None):
        """Write the shown group's report (PDF + HTML + CSV); returns the paths, or None (cancelled/error)."""
        from freecad_voxinspect.workbench.app import api

        group = panels.combo_object(self.groups, self.doc)
        if group is None:
            panels.show_error("Export report", "no inspection results to report")
            return None
        if path is None:
            path, _ = QtGui.QFileDialog.getSaveFileName(self.form, "Export report", f"{group.ResultName}.pdf",
                                                        "PDF report (*.pdf)")
            if not path:
                return None
        try:
            out = api.export_report(self.doc, path, group=group)
        except Exception as exc:  # noqa: BLE001 (shown to the user)
            panels.show_error("Export report", exc)
            return None
        self.progress.stage.setText(f"report written: {out['pdf']} (+ .html, .csv)")
        return out

    def scan_input(self):
        obj = panels.combo_object(self.scan, self.doc)
        return obj if obj is not None else self.scan_path.text().strip()

    def segment_options(self, scan) -> dict | None:
        """The settings last applied in the Segment panel to this scan (None: the preferences)."""
        name = getattr(scan, "Name", None)
        for obj in reversed(self.doc.Objects if (self.doc and name) else []):  # the newest segmentation wins
            linked = getattr(obj, "SegmentedScan", None)
            if linked is not None and linked.Name == name and hasattr(obj, "SegmentVoxels"):
                return {"voxels": obj.SegmentVoxels, "l2": obj.SegmentL2, "bins": obj.SegmentBins}
        return None

    def plan_input(self):
        return None if self.plan.currentText() == PLAN_AUTO else (self.plan_path.text().strip() or None)

    def run(self):
        """Inspect with the panel's inputs; returns the result objects (None on error/cancel)."""
        from freecad_voxinspect.workbench.app import api

        part = panels.combo_object(self.part, self.doc)
        scan, plan = self.scan_input(), self.plan_input()

        def work(progress):
            if part is None:
                from freecad_voxinspect.common.errors import InputError

                raise InputError("no part to inspect in the document")
            return api.inspect(self.doc, part, scan, plan, name=self.cavity.text().strip() or None,
                               segment_options=self.segment_options(scan), align=self.align.currentData(),
                               progress=progress)

        objs = self.progress.run(work, "Inspect")
        if objs:
            self.results = objs
            group = objs[0].getParentGroup() if hasattr(objs[0], "getParentGroup") else None
            self._fill_groups(group)
        return objs

    def _stop(self) -> None:
        import FreeCADGui as Gui

        self._watch.stop()
        Gui.Selection.removeObserver(self._observer)

    def accept(self):
        self._stop()
        panels.close_panel()
        return True

    def reject(self):
        self._stop()
        panels.close_panel()
        return True

    def getStandardButtons(self):  # noqa: N802 (FreeCAD's name)
        return panels.enum_int(QtGui.QDialogButtonBox.Close)
