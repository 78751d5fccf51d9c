"""Scan planning task panel (issue 6, "In the workbench"): pick the part, the number of cavities and the table;
Plan runs the planner with progress and Stop; the ranked resting poses are listed with their stability,
visibility and handling scores and a thumbnail, and their check boxes change the selection (Re-plan); the table
layout of every selected orientation is drawn; the passes are drawn in the 3D view (one Undo); Predict scan
adds the virtual scanner's cloud with its coverage; Export writes JSON / I++ DME / summary; Send drives the
machine (or a local simulator for a dry run) with progress, Stop and resume from the last completed command.

All document work goes through :mod:`freecad_voxinspect.workbench.app.scanplan_doc` (scripts and tests call the same
functions); the panel only holds the current plan and the link state. ``commands.ScanPlan`` opens it (and leaves
it off the toolbar when this module cannot be imported).
"""

from __future__ import annotations

import time

import FreeCAD
import FreeCADGui as Gui
from PySide import QtCore, QtGui

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.workbench.app import open3d_guard, scanplan_doc
from freecad_voxinspect.workbench.gui import panels
from freecad_voxinspect.workbench.gui.viewproviders import icon
from freecad_voxinspect.common.progress import Cancelled

open3d_guard.install()  # before anything imports open3d in this (GUI) process
open3d_guard.repair_module_names()  # what PySide2 did to typing/abc (isinstance(x, Sized) on Python 3.13)

SIMULATOR = "simulator"
COLUMNS = ("rank", "pose", "stability", "visibility", "handling", "score")
THUMB = (72, 54)
LAYOUT = (380, 300)


def _pixmap(png: bytes):
    pixmap = QtGui.QPixmap()
    pixmap.loadFromData(png, "PNG")
    return pixmap


def throttled(progress, interval: float = 0.15):
    """``progress`` called at most every ``interval`` s (and at the end): redrawing the task panel costs
    ~20 ms, which would dominate a link sending hundreds of short commands. Stop is seen at the next call."""
    last = [-1e9]

    def call(fraction: float, stage: str) -> None:
        now = time.monotonic()
        if fraction >= 1.0 or now - last[0] >= interval:
            last[0] = now
            progress(fraction, stage)

    return call


class FigureLabel(QtGui.QWidget):
    """Shows a figure scaled down to the available width (aspect kept), so the panel fits a narrow combo view."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.source = QtGui.QPixmap()
        self.setSizePolicy(QtGui.QSizePolicy.Expanding, QtGui.QSizePolicy.Preferred)

    def setPixmap(self, pixmap) -> None:  # noqa: N802 (Qt's name)
        self.source = pixmap
        self.updateGeometry()
        self.update()

    def pixmap(self):
        return self.source

    def sizeHint(self):  # noqa: N802
        return self.source.size() if not self.source.isNull() else QtCore.QSize(200, 150)

    def minimumSizeHint(self):  # noqa: N802
        return QtCore.QSize(120, 96)

    def hasHeightForWidth(self):  # noqa: N802
        return not self.source.isNull()

    def heightForWidth(self, width):  # noqa: N802
        w, h = self.source.width(), self.source.height()
        return int(h * min(1.0, width / w)) if w else 0

    def paintEvent(self, event):  # noqa: N802
        if self.source.isNull():
            return
        scaled = self.source.scaled(min(self.width(), self.source.width()), self.height(), QtCore.Qt.KeepAspectRatio,
                                    QtCore.Qt.SmoothTransformation)
        painter = QtGui.QPainter(self)
        painter.drawPixmap((self.width() - scaled.width()) // 2, 0, scaled)
        painter.end()


def _alive(doc, obj) -> bool:
    """True while ``obj`` is still in ``doc`` (undo or the user may have removed it)."""
    try:
        return obj is not None and doc.getObject(obj.Name) is not None
    except Exception:  # noqa: BLE001 (deleted object: any access raises)
        return False


class ScanPlanPanel:
    """Task panel: parameters and Plan; tabs Orientations, Table layout, Predict & export, Machine."""

    def __init__(self, part_obj=None):
        self.doc = panels.active_document(create=True)
        self.plan = None
        self.group = None
        self.program = None
        self.predicted = None
        self.simulator = None
        self.link_state: dict = {}
        self.sessions_seen: list = []
        self._nominal = (None, None)
        self.form = QtGui.QWidget()
        self.form.setWindowTitle("Scan plan")
        self.form.setWindowIcon(QtGui.QIcon(icon("VoxInspect_ScanPlan")))
        outer = QtGui.QVBoxLayout(self.form)
        form = QtGui.QFormLayout()
        self.part = QtGui.QComboBox()
        panels.fill_combo(self.part, panels.part_objects(self.doc), part_obj or panels.selected_part())
        form.addRow("Part", self.part)
        self.cavities = QtGui.QSpinBox()
        self.cavities.setRange(1, 99)
        self.cavities.setToolTip("one sample per mould cavity, laid out on the table")
        form.addRow("Cavities", self.cavities)
        table = QtGui.QHBoxLayout()
        self.table_x, self.table_y = QtGui.QDoubleSpinBox(), QtGui.QDoubleSpinBox()
        for box, value in ((self.table_x, 500.0), (self.table_y, 360.0)):
            box.setRange(10.0, 5000.0)
            box.setDecimals(0)
            box.setValue(value)
            table.addWidget(box)
        table.insertWidget(1, QtGui.QLabel("×"))
        form.addRow("Table (mm)", table)
        self.count = QtGui.QSpinBox()
        self.count.setRange(1, 7)
        self.count.setValue(3)
        form.addRow("Orientations", self.count)
        outer.addLayout(form)
        self.plan_button = QtGui.QPushButton("Plan")
        self.plan_button.clicked.connect(lambda: self.run_plan())
        outer.addWidget(self.plan_button)
        self.progress = panels.ProgressBox()
        self.progress.cancel.setText("Stop")
        outer.addWidget(self.progress)
        self.info = QtGui.QLabel("no plan yet: press Plan")
        self.info.setWordWrap(True)
        outer.addWidget(self.info)
        self.tabs = QtGui.QTabWidget()
        self.tabs.setUsesScrollButtons(True)
        self.tabs.addTab(self._orientations_tab(), "Orientations")
        self.tabs.addTab(self._layout_tab(), "Table layout")
        self.tabs.addTab(self._export_tab(), "Predict && export")
        self.tabs.addTab(self._machine_tab(), "Machine")
        outer.addWidget(self.tabs)
        self._set_enabled(False)
        groups = scanplan_doc.plan_groups(self.doc, self.part_obj) if self.part_obj is not None else []
        if groups:
            self.cavities.setValue(int(groups[-1].Cavities))
            self.table_x.setValue(float(groups[-1].TableX))
            self.table_y.setValue(float(groups[-1].TableY))

    # ------------------------------------------------------------------------------------------- tabs
    def _orientations_tab(self):
        w = QtGui.QWidget()
        v = QtGui.QVBoxLayout(w)
        self.orient_table = QtGui.QTableWidget(0, len(COLUMNS))
        self.orient_table.setHorizontalHeaderLabels(list(COLUMNS))
        for c, tip in enumerate(("tick to scan this orientation (#k = place in the scanning order), then Re-plan",
                                 "the part resting on the table in this orientation",
                                 "tan of the tipping angle: centre of mass to support edge / its height",
                                 "surface fraction the laser can see from the allowed head directions",
                                 "ease of placing: large support, low part", "weighted score (ranking)")):
            self.orient_table.horizontalHeaderItem(c).setToolTip(tip)
        self.orient_table.setEditTriggers(QtGui.QAbstractItemView.NoEditTriggers)
        self.orient_table.setSelectionBehavior(QtGui.QAbstractItemView.SelectRows)
        self.orient_table.verticalHeader().setVisible(False)
        self.orient_table.setMinimumHeight(3 * (THUMB[1] + 6) + 30)
        self.orient_table.itemChanged.connect(self._on_item_changed)
        v.addWidget(self.orient_table)
        self.replan_button = QtGui.QPushButton("Re-plan")
        self.replan_button.setToolTip("plan again with the ticked orientations")
        self.replan_button.setEnabled(False)
        self.replan_button.clicked.connect(lambda: self.replan())
        v.addWidget(self.replan_button)
        return w

    def _layout_tab(self):
        w = QtGui.QWidget()
        v = QtGui.QVBoxLayout(w)
        self.layout_combo = QtGui.QComboBox()
        self.layout_combo.currentIndexChanged.connect(lambda *_: self._show_layout())
        v.addWidget(self.layout_combo)
        self.layout_view = FigureLabel()
        v.addWidget(self.layout_view)
        v.addStretch(1)
        return w

    def _export_tab(self):
        w = QtGui.QWidget()
        v = QtGui.QVBoxLayout(w)
        self.predict_button = QtGui.QPushButton("Predict scan")
        self.predict_button.setToolTip("scan the part virtually along the plan: a predicted cloud and its coverage")
        self.predict_button.clicked.connect(lambda: self.predict())
        v.addWidget(self.predict_button)
        self.coverage = QtGui.QLabel("")
        self.coverage.setWordWrap(True)
        v.addWidget(self.coverage)
        row = QtGui.QVBoxLayout()
        self.export_buttons = {}
        for text, slot in (("Export JSON…", self.export_json), ("Export I++ DME program…", self.export_program),
                           ("Export summary…", self.export_summary)):
            b = QtGui.QPushButton(text)
            b.clicked.connect(lambda checked=False, s=slot: self._safe("Export", s))
            row.addWidget(b)
            self.export_buttons[text] = b
        v.addLayout(row)
        self.export_status = QtGui.QLabel("")
        self.export_status.setWordWrap(True)
        v.addWidget(self.export_status)
        v.addStretch(1)
        return w

    def _machine_tab(self):
        w = QtGui.QWidget()
        form = QtGui.QFormLayout(w)
        self.url = QtGui.QLineEdit(SIMULATOR)
        self.url.setToolTip("'simulator' for a dry run on a local I++ DME simulator; a serial port (/dev/ttyUSB0, "
                            "COM3) or socket://host:1294 for the machine")
        form.addRow("URL", self.url)
        self.timeout = QtGui.QDoubleSpinBox()
        self.timeout.setRange(0.1, 600.0)
        self.timeout.setValue(5.0)
        self.timeout.setSuffix(" s")
        form.addRow("Time-out", self.timeout)
        self.start_tag = QtGui.QSpinBox()
        self.start_tag.setRange(1, 1)
        self.start_tag.setToolTip("tag of the first command to send (set to the resume point after an error/Stop)")
        form.addRow("Start at tag", self.start_tag)
        self.send_button = QtGui.QPushButton("Connect && send")
        self.send_button.clicked.connect(lambda: self.send())
        form.addRow(self.send_button)
        self.link_status = QtGui.QLabel("")
        self.link_status.setWordWrap(True)
        form.addRow(self.link_status)
        return w

    def _set_enabled(self, planned: bool) -> None:
        for b in [self.predict_button, self.send_button, *self.export_buttons.values()]:
            b.setEnabled(planned)

    def _safe(self, title: str, slot):
        try:
            return slot()
        except Exception as exc:  # noqa: BLE001 (shown to the user)
            panels.show_error(title, exc)
            return None

    # ------------------------------------------------------------------------------------------- planning
    @property
    def part_obj(self):
        return panels.combo_object(self.part, self.doc)

    def nominal(self):
        """The part's nominal model (cached while the part's shape is unchanged)."""
        part = self.part_obj
        key = (part.Name, part.Shape.hashCode() if hasattr(part.Shape, "hashCode") else id(part.Shape))
        if self._nominal[0] != key:
            self._nominal = (key, scanplan_doc.nominal_of(part))
        return self._nominal[1]

    def run_plan(self, orientations: tuple | None = None):
        """Plan (all parameters from the panel; ``orientations`` = ranks in scanning order, else the best)."""
        part = self.part_obj
        if part is None:
            panels.show_error("Scan plan", InputError("no solid part in the document: load one first", field="part"))
            return None
        count = len(orientations) if orientations else self.count.value()
        table = (self.table_x.value(), self.table_y.value())

        def work(progress):
            return scanplan_doc.make_plan(self.doc, part, self.cavities.value(), table, orientations=orientations,
                                          count=count, nominal=self.nominal(), progress=throttled(progress))

        out = self.progress.run(work, "Scan plan")
        if out is None:
            return None
        self.plan, self.group = out
        self.program, self.predicted = None, None
        self.link_state = {}
        self._show_plan()
        if Gui.ActiveDocument is not None:
            try:
                Gui.SendMsgToActiveView("ViewFit")
            except Exception:  # noqa: BLE001 (no 3D view)
                pass
        return self.plan

    def replan(self):
        """Plan again with the checked orientations."""
        ranks = self.checked_ranks()
        if not ranks:
            panels.show_error("Scan plan", InputError("check at least one orientation", field="orientations"))
            return None
        return self.run_plan(tuple(ranks))

    def checked_ranks(self) -> list:
        """Checked ranks in scanning order: those already scanned keep their place, new ones follow by rank."""
        checked = []
        for r in range(self.orient_table.rowCount()):
            item = self.orient_table.item(r, 0)
            if item is not None and item.checkState() == QtCore.Qt.Checked:
                checked.append(int(item.data(QtCore.Qt.UserRole)))
        old = [r for r in (self.plan.order if self.plan else ()) if r in checked]
        return old + sorted(r for r in checked if r not in old)

    def set_checked(self, rank: int, checked: bool) -> None:
        """Tick or untick an orientation (as the user's click on its check box)."""
        for r in range(self.orient_table.rowCount()):
            if int(self.orient_table.item(r, 0).data(QtCore.Qt.UserRole)) == rank:
                self.orient_table.item(r, 0).setCheckState(QtCore.Qt.Checked if checked else QtCore.Qt.Unchecked)
                return
        raise KeyError(f"no orientation of rank {rank}")

    def _on_item_changed(self, item) -> None:
        if item.column() != 0 or self.plan is None:
            return
        changed = tuple(self.checked_ranks()) != tuple(self.plan.order)
        self.replan_button.setEnabled(changed and bool(self.checked_ranks()))
        if changed:
            self.info.setText(f"selection changed to {self.checked_ranks()}: press Re-plan")

    def _show_plan(self) -> None:
        p = self.plan
        self.info.setText(f"{len(p.passes)} passes in {len(p.order)} orientation(s) {list(p.order)}, "
                          f"{p.cavities} cavit{'y' if p.cavities == 1 else 'ies'}; coverage {p.coverage:.1%} "
                          f"({p.coverage_of_visible:.1%} of the visible area); estimated time "
                          f"{p.time_s / 60:.1f} min; planned in {p.planning_s:.1f} s")
        self._fill_orientations()
        self.layout_combo.blockSignals(True)
        self.layout_combo.clear()
        for k, rank in enumerate(p.order, 1):
            self.layout_combo.addItem(f"orientation {rank} (#{k})", rank)
        self.layout_combo.blockSignals(False)
        self._show_layout()
        self.coverage.setText("")
        self.export_status.setText("")
        self.start_tag.setRange(1, max(1, len(self._program().commands)))
        self.start_tag.setValue(1)
        self.send_button.setText("Connect && send")
        self.link_status.setText(f"I++ DME program: {len(self._program().commands)} commands in "
                                 f"{len(self._program().sessions)} session(s)")
        self._set_enabled(True)
        self.replan_button.setEnabled(False)

    def _fill_orientations(self) -> None:
        t, p = self.orient_table, self.plan
        t.blockSignals(True)
        t.clearContents()
        t.setRowCount(len(p.orientations))
        for r, o in enumerate(p.orientations):
            place = f" #{p.order.index(o.rank) + 1}" if o.rank in p.order else ""
            check = QtGui.QTableWidgetItem(f"{o.rank}{place}")
            check.setData(QtCore.Qt.UserRole, int(o.rank))
            check.setFlags(QtCore.Qt.ItemIsUserCheckable | QtCore.Qt.ItemIsEnabled | QtCore.Qt.ItemIsSelectable)
            check.setCheckState(QtCore.Qt.Checked if o.rank in p.order else QtCore.Qt.Unchecked)
            check.setToolTip("scan this orientation (then Re-plan)")
            t.setItem(r, 0, check)
            thumb = QtGui.QLabel()
            thumb.setPixmap(_pixmap(scanplan_doc.thumbnail_png(p, o.rank, *THUMB)))
            thumb.setToolTip(f"support {o.support_area:.0f} mm², height {o.height:.1f} mm, footprint "
                             f"{o.footprint[0]:.1f} × {o.footprint[1]:.1f} mm")
            t.setItem(r, 1, QtGui.QTableWidgetItem(""))
            t.setCellWidget(r, 1, thumb)
            for c, (value, text) in enumerate(((o.stability, f"{o.stability:.3f}"),
                                               (o.visibility, f"{o.visibility:.1%}"),
                                               (o.handling, f"{o.handling:.3f}"),
                                               (o.score, f"{o.score:.3f}")), start=2):
                item = QtGui.QTableWidgetItem(text)
                item.setData(QtCore.Qt.UserRole, float(value))
                item.setTextAlignment(panels.enum_int(QtCore.Qt.AlignRight | QtCore.Qt.AlignVCenter))
                t.setItem(r, c, item)
            t.setRowHeight(r, THUMB[1] + 4)
        t.setColumnWidth(1, THUMB[0] + 4)
        for c in (0, 2, 3, 4, 5):
            t.resizeColumnToContents(c)
        t.blockSignals(False)

    def _show_layout(self) -> None:
        if self.plan is None or self.layout_combo.count() == 0:
            return
        rank = self.layout_combo.itemData(self.layout_combo.currentIndex())
        self.layout_view.setPixmap(_pixmap(scanplan_doc.layout_png(self.plan, rank, *LAYOUT)))

    # ------------------------------------------------------------------------------------------- predict, export
    def predict(self):
        """Virtual scan along the plan: the predicted cloud into the document and its coverage."""
        if self.plan is None:
            return None
        part = self.part_obj
        group = self.group if _alive(self.doc, self.group) else None

        def work(progress):
            return scanplan_doc.predict_to_document(self.doc, part, self.plan, group=group, nominal=self.nominal(),
                                                    progress=throttled(progress))

        out = self.progress.run(work, "Predict scan")
        if out is None:
            return None
        self.predicted, cov = out
        self.coverage.setText(f"predicted coverage {cov:.1%} of the surface ({self.predicted.PointCount:,} points, "
                              f"'{self.predicted.Label}': ready for Segment / Inspect)")
        return out

    def _path(self, path, caption: str, filters: str, suffix: str):
        if path:
            return path
        start = f"{self.plan.part}_scan{suffix}" if self.plan else ""
        chosen, _ = QtGui.QFileDialog.getSaveFileName(Gui.getMainWindow(), caption, start, filters)
        return chosen or None

    def _export(self, kind: str, path, caption: str, filters: str, suffix: str):
        if self.plan is None:
            return None
        path = self._path(path, caption, filters, suffix)
        if not path:
            return None
        written = scanplan_doc.export_plan(self.plan, **{f"{kind}_path": path})[kind]
        self.export_status.setText(f"wrote {written}")
        return written

    def export_json(self, path=None):
        return self._export("json", path, "Scan plan (JSON)", "JSON (*.json)", ".json")

    def export_program(self, path=None):
        return self._export("program", path, "I++ DME program", "I++ DME (*.dme *.txt)", ".dme")

    def export_summary(self, path=None):
        return self._export("summary", path, "Plan summary", "Text (*.txt)", ".txt")

    # ------------------------------------------------------------------------------------------- machine
    def _program(self):
        if self.program is None:
            self.program = scanplan_doc.program(self.plan)
        return self.program

    @property
    def dry_run(self) -> bool:
        return self.url.text().strip().lower() in ("", SIMULATOR)

    def _before_session(self, k: int, rank: int) -> None:
        self.sessions_seen.append(rank)
        text = f"session {k + 1}: turn every sample to orientation {rank} (see the Table layout tab)"
        self.link_status.setText(text)
        if self.dry_run or panels.QUIET:
            return
        answer = QtGui.QMessageBox.question(Gui.getMainWindow(), "Scan plan", text + ", then press OK.",
                                            QtGui.QMessageBox.Ok | QtGui.QMessageBox.Cancel)
        if answer != QtGui.QMessageBox.Ok:
            raise Cancelled(f"stopped before session {k + 1}")

    def send(self):
        """Send the I++ DME program from the 'Start at tag' command; after an error or Stop the field holds the
        resume point (start of the interrupted pass) and the next Send resumes there."""
        LinkError = scanplan_doc.LinkError  # noqa: N806 (the link's error class)

        if self.plan is None:
            return None
        program = self._program()
        if self.dry_run:
            if self.simulator is None:
                self.simulator = scanplan_doc.start_simulator()
            url = self.simulator.url
        else:
            url = self.url.text().strip()
        start = self.start_tag.value() - 1
        n = len(program.commands)

        def work(progress):
            self.link_state = {"status": "running", "url": url, "start": start, "total": n}
            try:
                result = scanplan_doc.send_plan(self.plan, url, start=start, timeout=self.timeout.value(),
                                                program=program, progress=throttled(progress),
                                                before_session=self._before_session)
            except LinkError as exc:
                self.link_state.update(status=exc.kind, completed=exc.completed, resume_at=exc.resume_at,
                                       message=str(exc))
                raise
            except Cancelled as exc:
                self.link_state.update(status="stopped", completed=getattr(exc, "completed", start),
                                       resume_at=getattr(exc, "resume_at", start), message=str(exc))
                raise
            self.link_state.update(status="complete", completed=result.completed, warnings=list(result.warnings))
            return result

        result = self.progress.run(work, "Send to the machine")
        state = self.link_state
        if result is not None:
            self.start_tag.setValue(1)
            self.send_button.setText("Connect && send")
            self.link_status.setText(f"program complete: {result.completed}/{result.total} commands"
                                     + (" on the simulator (dry run)" if self.dry_run else f" on {url}")
                                     + (f"; {len(result.warnings)} warning(s)" if result.warnings else ""))
        elif "resume_at" in state:
            resume = int(state["resume_at"])
            self.start_tag.setValue(resume + 1)
            self.send_button.setText(f"Resume at tag {resume + 1:05d}")
            self.link_status.setText(f"{state['status']}: {state['completed']}/{n} commands done; "
                                     f"resume at tag {resume + 1:05d} (start of the interrupted pass)")
        return result

    # ------------------------------------------------------------------------------------------- task dialog
    def _close(self) -> None:
        if self.simulator is not None:
            self.simulator.close()
        panels.close_panel()

    def accept(self):
        self._close()
        return True

    def reject(self):
        self._close()
        return True

    def getStandardButtons(self):  # noqa: N802 (FreeCAD's name)
        return panels.enum_int(QtGui.QDialogButtonBox.Close)

