"""Inspection plan: the characteristics of a part as a table, imported from the STEP's AP242 PMI or a protocol
CSV/XLSX, exported to CSV/XLSX, added from selected faces (type, nominal pre-filled from the geometry, limits,
datum), edited and deleted. The plan itself lives in the document's "Inspection plan" group (plan_objects)."""

from __future__ import annotations

import math
from pathlib import Path

import FreeCADGui as Gui
from PySide import QtGui

from freecad_voxinspect.errors import InputError
from freecad_voxinspect.freecad import panels
from freecad_voxinspect.plan.model import CHARACTERISTICS, Characteristic, Plan, is_geometric

PROTOCOL_FILTERS = "Protocol (*.csv *.xlsx);;CSV (*.csv);;Excel (*.xlsx)"
STEP_FILTERS = "STEP AP242 (*.step *.stp)"
COLUMNS = ("id", "characteristic", "features", "nominal", "lower", "upper", "datums")


# ------------------------------------------------------------------------------------------ plan i/o adapters
def read_document_plan(doc):
    """The document's plan (empty if none)."""
    from freecad_voxinspect.freecad import plan_objects

    plan = plan_objects.read_plan(doc)
    return plan if plan is not None else Plan("fcstd", "mm", (), ())


def write_document_plan(doc, part, plan) -> None:
    """Replace the document's plan (one transaction, inside plan_objects)."""
    from freecad_voxinspect.freecad import plan_objects

    plan_objects.write_plan(doc, part, plan)


def import_plan_file(path, part):
    """A plan from a protocol CSV/XLSX, plan.json or AP242 STEP, checked against the part's faces."""
    from freecad_voxinspect.freecad import api

    return api._plan_from_file(Path(path), part)


def export_protocol(plan, path) -> None:
    """Write the plan as a protocol CSV/XLSX (by suffix)."""
    from freecad_voxinspect import plan as planmod

    planmod.write_protocol(plan, Path(path))


# ------------------------------------------------------------------------------------------ geometry
def _face(shape, name: str):
    idx = int(name[4:]) - 1
    if not 0 <= idx < len(shape.Faces):
        raise InputError(f"no {name} on the part (Face1…Face{len(shape.Faces)})")
    return shape.Faces[idx]


def _plane(face):
    u, v = face.Surface.parameter(face.CenterOfMass)
    return face.normalAt(u, v), face.CenterOfMass


def suggest_nominal(shape, faces: list, characteristic: str) -> float:
    """The nominal a characteristic of ``faces`` has on the CAD: diameter/radius of a cylinder, distance between
    two planes (or a plane and an axis), angle between two planes in degrees, 0 for geometric tolerances."""
    if is_geometric(characteristic) or not faces:
        return 0.0
    fs = [_face(shape, f) for f in faces]
    kinds = [type(f.Surface).__name__ for f in fs]
    if characteristic in ("diameter", "radius"):
        for f, k in zip(fs, kinds):
            if hasattr(f.Surface, "Radius"):
                r = float(f.Surface.Radius)
                return 2.0 * r if characteristic == "diameter" else r
        return 0.0
    if characteristic == "distance" and len(fs) >= 2:
        a, b = fs[0], fs[1]
        if kinds[0] == "Plane" and kinds[1] == "Plane":
            n, p = _plane(a)
            return abs(n.dot(b.CenterOfMass - p))
        plane, other = (a, b) if kinds[0] == "Plane" else (b, a)
        if type(plane.Surface).__name__ == "Plane" and hasattr(other.Surface, "Axis"):
            n, p = _plane(plane)
            return abs(n.dot(other.Surface.Center - p))
        return float(a.distToShape(b)[0])
    if characteristic == "angle" and len(fs) >= 2 and kinds[:2] == ["Plane", "Plane"]:
        n1, n2 = _plane(fs[0])[0], _plane(fs[1])[0]
        return math.degrees(math.acos(max(-1.0, min(1.0, abs(n1.dot(n2))))))
    return 0.0


def default_characteristic(kinds: list) -> str:
    """A sensible characteristic for the selected face kinds."""
    if len(kinds) == 1:
        return "diameter" if kinds[0] == "Cylinder" else "flatness"
    if len(kinds) == 2 and kinds == ["Plane", "Plane"]:
        return "distance"
    return "distance"


def selected_faces() -> tuple:
    """(part object, ["Face3", …]) of the current selection."""
    part, faces = None, []
    for sel in Gui.Selection.getSelectionEx():
        for sub in sel.SubElementNames:
            if sub.startswith("Face"):
                if part is None:
                    part = sel.Object
                if sel.Object == part:
                    faces.append(sub)
    return part, faces


# ------------------------------------------------------------------------------------------ dialog
class CharacteristicDialog(QtGui.QDialog):
    """Type, faces, nominal (pre-filled from the geometry), lower/upper deviations or zone, datum."""

    def __init__(self, part, faces: list, existing: Characteristic | None = None, ident: str = "", parent=None):
        super().__init__(parent or Gui.getMainWindow())
        self.setWindowTitle("Characteristic")
        self.part = part
        layout = QtGui.QFormLayout(self)
        self.ident = QtGui.QLineEdit(existing.id if existing else ident)
        self.kind = QtGui.QComboBox()
        self.kind.addItems(list(CHARACTERISTICS))
        self.faces = QtGui.QLineEdit(";".join(existing.features if existing else faces))
        self.nominal = QtGui.QDoubleSpinBox()
        self.lower = QtGui.QLineEdit()
        self.upper = QtGui.QLineEdit()
        self.datum = QtGui.QLineEdit(";".join(existing.datums) if existing else "")
        for box in (self.nominal,):
            box.setDecimals(4)
            box.setRange(-1e6, 1e6)
        layout.addRow("Id", self.ident)
        layout.addRow("Characteristic", self.kind)
        layout.addRow("Faces", self.faces)
        layout.addRow("Nominal", self.nominal)
        layout.addRow("Lower deviation", self.lower)
        layout.addRow("Upper deviation / zone", self.upper)
        layout.addRow("Datum (A, Face4, …)", self.datum)
        buttons = QtGui.QDialogButtonBox(QtGui.QDialogButtonBox.Ok | QtGui.QDialogButtonBox.Cancel)
        buttons.accepted.connect(self.accept)
        buttons.rejected.connect(self.reject)
        layout.addRow(buttons)
        kinds = [type(_face(part.Shape, f).Surface).__name__ for f in self.face_list() if f[4:].isdigit()]
        self.kind.setCurrentIndex(CHARACTERISTICS.index(existing.characteristic if existing
                                                        else default_characteristic(kinds)))
        self.kind.currentIndexChanged.connect(self.prefill)
        if existing:
            self.nominal.setValue(existing.nominal)
            self.lower.setText("" if existing.lower is None else f"{existing.lower:g}")
            self.upper.setText("" if existing.upper is None else f"{existing.upper:g}")
        else:
            self.prefill()

    def face_list(self) -> list:
        return [f.strip() for f in self.faces.text().replace(",", ";").split(";") if f.strip()]

    def prefill(self, *_):
        """Nominal from the geometry; default limits ±0.05 (dimension) or a 0.05 zone (geometric)."""
        kind = self.kind.currentText()
        self.nominal.setValue(suggest_nominal(self.part.Shape, self.face_list(), kind))
        geometric = is_geometric(kind)
        self.nominal.setEnabled(not geometric)
        self.lower.setEnabled(not geometric)
        self.lower.setText("" if geometric else "-0.05")
        self.upper.setText("0.05")

    def characteristic(self) -> Characteristic:
        """The characteristic as entered (InputError names the field)."""
        def num(edit, name):
            text = edit.text().strip()
            if not text:
                return None
            try:
                return float(text)
            except ValueError:
                raise InputError(f"not a number: {text!r}", field=name) from None

        kind = self.kind.currentText()
        return Characteristic(id=self.ident.text().strip(), characteristic=kind, features=tuple(self.face_list()),
                              nominal=0.0 if is_geometric(kind) else self.nominal.value(),
                              lower=None if is_geometric(kind) else num(self.lower, "lower"),
                              upper=num(self.upper, "upper"),
                              datums=tuple(d.strip() for d in self.datum.text().split(";") if d.strip()))


# ------------------------------------------------------------------------------------------ panel
class PlanPanel:
    """Task panel: the plan table with import/export, add (from selected faces), edit and delete."""

    def __init__(self):
        self.doc = panels.active_document(create=True)
        self.form = QtGui.QWidget()
        self.form.setWindowTitle("Inspection plan")
        layout = QtGui.QVBoxLayout(self.form)
        top = QtGui.QHBoxLayout()
        top.addWidget(QtGui.QLabel("Part"))
        self.part = QtGui.QComboBox()
        panels.fill_combo(self.part, panels.part_objects(self.doc), panels.selected_part())
        top.addWidget(self.part)
        layout.addLayout(top)
        self.table = QtGui.QTableWidget(0, len(COLUMNS))
        self.table.setHorizontalHeaderLabels(list(COLUMNS))
        self.table.setSelectionBehavior(QtGui.QAbstractItemView.SelectRows)
        self.table.setEditTriggers(QtGui.QAbstractItemView.NoEditTriggers)
        self.table.doubleClicked.connect(lambda *_: self.edit())
        layout.addWidget(self.table)
        grid = QtGui.QGridLayout()
        actions = (("Import PMI from STEP", self.import_pmi), ("Import CSV/XLSX…", self.import_protocol),
                   ("Export CSV/XLSX…", self.export), ("Add from selected faces", self.add),
                   ("Edit", self.edit), ("Delete", self.delete))
        self.buttons = {}
        for k, (text, slot) in enumerate(actions):
            b = QtGui.QPushButton(text)
            b.clicked.connect(lambda checked=False, s=slot: self._safe(s))
            grid.addWidget(b, k // 2, k % 2)
            self.buttons[text] = b
        layout.addLayout(grid)
        self.status = QtGui.QLabel("")
        self.status.setWordWrap(True)
        layout.addWidget(self.status)
        self.plan = read_document_plan(self.doc)
        self.refresh()

    def _safe(self, slot):
        try:
            slot()
        except Exception as exc:  # noqa: BLE001 (shown to the user)
            panels.show_error("Inspection plan", exc)

    @property
    def part_obj(self):
        return panels.combo_object(self.part, self.doc)

    def refresh(self) -> None:
        """Re-read the plan from the document and fill the table."""
        self.plan = read_document_plan(self.doc)
        chars = self.plan.characteristics
        self.table.setRowCount(len(chars))
        for r, c in enumerate(chars):
            values = (c.id, c.characteristic, ";".join(c.features), f"{c.nominal:g}",
                      "" if c.lower is None else f"{c.lower:g}", "" if c.upper is None else f"{c.upper:g}",
                      ";".join(c.datums))
            for k, v in enumerate(values):
                self.table.setItem(r, k, QtGui.QTableWidgetItem(v))
        self.status.setText(f"{len(chars)} characteristic(s), {len(self.plan.datums)} datum(s)")

    def _store(self, plan) -> None:
        write_document_plan(self.doc, self.part_obj, plan)
        self.refresh()

    def import_file(self, path) -> int:
        """Replace the plan with the one in ``path``; returns the number of characteristics."""
        plan = import_plan_file(path, self.part_obj)
        self._store(plan)
        return len(plan.characteristics)

    def import_pmi(self) -> int:
        from freecad_voxinspect.freecad import api

        src = api.source_file(self.part_obj) if self.part_obj else ""
        if not src or Path(src).suffix.lower() not in (".step", ".stp"):
            src, _ = QtGui.QFileDialog.getOpenFileName(self.form, "AP242 STEP with PMI", "", STEP_FILTERS)
        return self.import_file(src) if src else 0

    def import_protocol(self) -> int:
        path, _ = QtGui.QFileDialog.getOpenFileName(self.form, "Protocol", "", PROTOCOL_FILTERS)
        return self.import_file(path) if path else 0

    def export(self, path: str | None = None) -> None:
        if path is None:
            path, _ = QtGui.QFileDialog.getSaveFileName(self.form, "Export protocol", "plan.csv", PROTOCOL_FILTERS)
        if path:
            export_protocol(self.plan, path)
            self.status.setText(f"written {path}")

    def _next_id(self) -> str:
        ids = {c.id for c in self.plan.characteristics}
        k = len(ids) + 1
        while f"C{k}" in ids:
            k += 1
        return f"C{k}"

    def add(self, characteristic: Characteristic | None = None) -> Characteristic | None:
        """Add a characteristic (from the dialog on the selected faces, or the one given)."""
        if characteristic is None:
            part, faces = selected_faces()
            if part is None:
                raise InputError("select one or more faces of the part first")
            dialog = CharacteristicDialog(part, faces, ident=self._next_id())
            if not panels.exec_dialog(dialog):
                return None
            characteristic = dialog.characteristic()
        from freecad_voxinspect.freecad import plan_objects

        plan_objects.add_characteristic(self.doc, self.part_obj, characteristic)
        self.refresh()
        return characteristic

    def _current(self) -> Characteristic | None:
        row = self.table.currentRow()
        return self.plan.characteristics[row] if 0 <= row < len(self.plan.characteristics) else None

    def edit(self) -> None:
        ch = self._current()
        if ch is None:
            return
        dialog = CharacteristicDialog(self.part_obj, list(ch.features), existing=ch)
        if panels.exec_dialog(dialog):
            new = dialog.characteristic()
            chars = [new if c.id == ch.id else c for c in self.plan.characteristics]
            self._store(Plan(self.plan.source, "mm", tuple(chars), self.plan.datums, self.plan.part))

    def delete(self, ident: str | None = None) -> None:
        ch = self._current() if ident is None else self.plan.characteristic(ident)
        if ch is None:
            return
        from freecad_voxinspect.freecad import plan_objects

        plan_objects.remove_characteristic(self.doc, ch.id)
        self.refresh()

    def accept(self):
        panels.close_panel()
        return True

    def reject(self):
        panels.close_panel()
        return True


def add_characteristic_from_selection() -> Characteristic | None:
    """The "Add characteristic" command: the dialog on the selected faces, stored in the document's plan."""
    panel = PlanPanel()
    try:
        return panel.add()
    except InputError as exc:
        panels.show_error("Add characteristic", exc)
        return None
