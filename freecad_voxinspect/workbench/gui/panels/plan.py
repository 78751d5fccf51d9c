"""Inspection plan: the characteristics of a part as a table, imported from the STEP's AP242 PMI or a protocol
CSV/XLSX, exported to CSV/XLSX, added from selected faces (type, nominal pre-filled from the geometry, limits,
datum), edited and deleted. The plan itself lives in the document's "Inspection plan" group (plan_objects)."""

from __future__ import annotations

import math
from pathlib import Path

import FreeCADGui as Gui
from PySide import QtGui

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.workbench.gui import panels
from freecad_voxinspect.plan.model import CHARACTERISTICS, Characteristic, Plan, is_geometric

PROTOCOL_FILTERS = "Protocol (*.csv *.xlsx);;CSV (*.csv);;Excel (*.xlsx)"
#: what Import… offers: every protocol the CLI reads, plan.json, and any other file (api.plan_from_file decides)
IMPORT_FILTERS = ("Plan (*.csv *.txt *.xlsx *.xlsm *.json);;Protocol CSV (*.csv *.txt);;Excel (*.xlsx *.xlsm);;"
                  "plan.json (*.json);;All files (*)")
STEP_FILTERS = "STEP AP242 (*.step *.stp)"
COLUMNS = ("id", "characteristic", "features", "nominal", "lower", "upper", "datums")


# ------------------------------------------------------------------------------------------ plan i/o adapters
def read_document_plan(doc):
    """The document's plan (empty if none)."""
    from freecad_voxinspect.workbench.app import plan_objects

    plan = plan_objects.read_plan(doc)
    return plan if plan is not None else Plan("fcstd", "mm", (), ())


def write_document_plan(doc, part, plan) -> None:
    """Replace the document's plan (one transaction, inside plan_objects)."""
    from freecad_voxinspect.workbench.app import plan_objects

    plan_objects.write_plan(doc, part, plan)


def import_plan_file(path, part):
    """A plan from a file (protocol CSV/TXT/XLSX/XLSM, plan.json, AP242 STEP, … as the CLI reads them), checked
    against the part's faces."""
    from freecad_voxinspect.workbench.app import api

    return api.plan_from_file(Path(path), part)


def export_protocol(plan, path) -> None:
    """Write the plan as a protocol CSV/XLSX (by suffix)."""
    from freecad_voxinspect.workbench.app import api

    api.export_protocol(plan, Path(path))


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


# ------------------------------------------------------------------------------------------ editor
def unit_of(characteristic: str) -> str:
    """The unit of a characteristic's nominal and deviations: degrees for an angle, millimetres otherwise."""
    return "\u00b0" if characteristic == "angle" else "mm"


def faces_text(faces) -> str:
    """``Face12, Face13`` in face order (what a user reads; the plan keeps its own order)."""
    names = [str(f) for f in faces]
    return ", ".join(sorted(names, key=lambda f: (len(f), f)))


class _Quantity(QtGui.QWidget):
    """A number with its unit, or nothing ("none" ticked): a deviation that may be absent (one-sided limit)."""

    def __init__(self, optional: bool = True, parent=None):
        super().__init__(parent)
        row = QtGui.QHBoxLayout(self)
        row.setContentsMargins(0, 0, 0, 0)
        self.box = QtGui.QDoubleSpinBox()
        self.box.setDecimals(4)
        self.box.setRange(-1e6, 1e6)
        self.box.setSingleStep(0.01)
        self.box.setMinimumWidth(60)
        row.addWidget(self.box, 1)
        self.none = QtGui.QCheckBox("none")
        self.none.setVisible(optional)
        self.none.toggled.connect(lambda on: self.box.setEnabled(not on))
        row.addWidget(self.none)

    def set_unit(self, unit: str) -> None:
        self.box.setSuffix(f" {unit}")

    def set(self, value) -> None:
        self.none.setChecked(value is None)
        if value is not None:
            self.box.setValue(float(value))

    def get(self):
        return None if self.none.isChecked() else float(self.box.value())

    def text(self) -> str:
        """The value as written in a protocol ("" when none)."""
        v = self.get()
        return "" if v is None else f"{v:g}"


class CharacteristicEditor(QtGui.QWidget):
    """Id, type, faces (picked in the 3D view while the editor is open: it is part of a task panel, not a modal
    dialog), nominal pre-filled from the geometry, lower/upper deviation or zone with their unit, datums."""

    def __init__(self, part, faces: list, existing: Characteristic | None = None, ident: str = "", parent=None):
        super().__init__(parent)
        self.setWindowTitle("Characteristic")
        self.part = part
        layout = QtGui.QFormLayout(self)
        self.ident = QtGui.QLineEdit(existing.id if existing else ident)
        self.kind = QtGui.QComboBox()
        self.kind.addItems(list(CHARACTERISTICS))
        panels.narrow(self.kind)
        self._faces = list(existing.features if existing else faces)
        self.faces = QtGui.QLabel(faces_text(self._faces) or "(none: select faces, then Use selection)")
        self.faces.setWordWrap(True)
        self.pick = QtGui.QPushButton("Use selected faces")
        self.pick.setToolTip("take the faces selected in the 3D view (the editor stays open while you pick)")
        self.pick.clicked.connect(self.use_selection)
        self.nominal = QtGui.QDoubleSpinBox()
        self.nominal.setDecimals(4)
        self.nominal.setRange(-1e6, 1e6)
        self.nominal.setMinimumWidth(60)
        self.lower = _Quantity(optional=True)
        self.upper = _Quantity(optional=True)
        self.datum = QtGui.QLineEdit(";".join(existing.datums) if existing else "")
        self.datum.setPlaceholderText("A;B or Face4")
        layout.addRow("Id", self.ident)
        layout.addRow("Characteristic", self.kind)
        layout.addRow("Faces", self.faces)
        layout.addRow("", self.pick)
        layout.addRow("Nominal", self.nominal)
        layout.addRow("Lower deviation", self.lower)
        self.upper_label = QtGui.QLabel("Upper deviation")
        layout.addRow(self.upper_label, self.upper)
        layout.addRow("Datums", self.datum)
        kinds = [type(_face(part.Shape, f).Surface).__name__ for f in self.face_list() if f[4:].isdigit()]
        self.kind.setCurrentIndex(CHARACTERISTICS.index(existing.characteristic if existing
                                                        else default_characteristic(kinds)))
        self.kind.currentIndexChanged.connect(self.prefill)
        if existing:
            self._units(existing.characteristic)
            self.nominal.setValue(existing.nominal)
            self.lower.set(existing.lower)
            self.upper.set(existing.upper)
            self._enable(existing.characteristic)
        else:
            self.prefill()

    def face_list(self) -> list:
        return list(self._faces)

    def use_selection(self) -> list:
        """Take the faces selected on the part (the nominal is re-suggested for them)."""
        part, faces = selected_faces()
        if part is None or not faces:
            raise InputError("select one or more faces of the part in the 3D view first")
        self.part, self._faces = part, faces
        self.faces.setText(faces_text(faces))
        self.prefill()
        return faces

    def _units(self, kind: str) -> None:
        unit = unit_of(kind)
        self.nominal.setSuffix(f" {unit}")
        self.lower.set_unit(unit)
        self.upper.set_unit("mm" if is_geometric(kind) else unit)

    def _enable(self, kind: str) -> None:
        geometric = is_geometric(kind)
        self.nominal.setEnabled(not geometric)
        self.lower.setEnabled(not geometric)
        self.upper_label.setText("Tolerance zone" if geometric else "Upper deviation")

    def prefill(self, *_):
        """Nominal from the geometry; default limits ±0.05 (dimension) or a 0.05 zone (geometric)."""
        kind = self.kind.currentText()
        self._units(kind)
        self.nominal.setValue(suggest_nominal(self.part.Shape, self.face_list(), kind))
        geometric = is_geometric(kind)
        self._enable(kind)
        self.lower.set(None if geometric else -0.05)
        self.upper.set(0.05)

    def characteristic(self) -> Characteristic:
        """The characteristic as entered (InputError names the field)."""
        kind = self.kind.currentText()
        if not self.ident.text().strip():
            raise InputError("the characteristic needs an id", field="id")
        if not self._faces:
            raise InputError("the characteristic needs at least one face", field="faces")
        return Characteristic(id=self.ident.text().strip(), characteristic=kind, features=tuple(self.face_list()),
                              nominal=0.0 if is_geometric(kind) else self.nominal.value(),
                              lower=None if is_geometric(kind) else self.lower.get(),
                              upper=self.upper.get(),
                              datums=tuple(d.strip() for d in self.datum.text().split(";") if d.strip()))


class CharacteristicPanel:
    """The "Add characteristic" command: the editor as a task panel (faces stay pickable); OK stores it."""

    def __init__(self, part, faces: list, ident: str = ""):
        self.doc = part.Document
        self.part = part
        self.form = CharacteristicEditor(part, faces, ident=ident)
        self.added = None

    def accept(self):
        from freecad_voxinspect.workbench.app import plan_objects

        try:
            ch = self.form.characteristic()
        except InputError as exc:
            panels.show_error("Add characteristic", exc)
            return False
        plan_objects.add_characteristic(self.doc, self.form.part, ch)
        self.added = ch
        panels.close_panel()
        return True

    def reject(self):
        panels.close_panel()
        return True


# ------------------------------------------------------------------------------------------ panel
class PlanPanel:
    """Task panel: the plan table with import/export, add (from selected faces), edit and delete.

    A row click selects the characteristic's faces (and its datum faces) in the 3D view. Add and Edit open the
    characteristic editor inside the panel, so faces can be picked while it is open. OK keeps what the panel did;
    Cancel undoes it (every change is a transaction of its own: the panel undoes those made since it opened)."""

    def __init__(self):
        self.doc = panels.active_document(create=True)
        self._undo_start = self.doc.UndoCount if self.doc is not None else 0
        self.form = QtGui.QWidget()
        self.form.setWindowTitle("Inspection plan")
        layout = QtGui.QVBoxLayout(self.form)
        top = QtGui.QHBoxLayout()
        top.addWidget(QtGui.QLabel("Part"))
        self.part = QtGui.QComboBox()
        panels.narrow(self.part)
        panels.fill_combo(self.part, panels.part_objects(self.doc), panels.selected_part())
        top.addWidget(self.part, 1)
        layout.addLayout(top)
        self.table = QtGui.QTableWidget(0, len(COLUMNS))
        self.table.setHorizontalHeaderLabels(list(COLUMNS))
        self.table.setSelectionBehavior(QtGui.QAbstractItemView.SelectRows)
        self.table.setEditTriggers(QtGui.QAbstractItemView.NoEditTriggers)
        self.table.setMinimumWidth(120)
        self.table.doubleClicked.connect(lambda *_: self._safe(self.edit))
        self.table.itemSelectionChanged.connect(self._on_select)
        self.selected_faces = 0
        layout.addWidget(self.table)
        grid = QtGui.QGridLayout()
        actions = (("Import PMI", "the AP242 PMI of the part's STEP file", self.import_pmi),
                   ("Import…", "a protocol CSV/XLSX or plan.json", self.import_protocol),
                   ("Export…", "the plan as a protocol CSV/XLSX", self.export),
                   ("Add", "a characteristic on the faces selected in the 3D view", self.add),
                   ("Edit", "the selected characteristic", self.edit),
                   ("Delete", "the selected characteristic", self.delete))
        self.buttons = {}
        for k, (text, tip, slot) in enumerate(actions):
            b = QtGui.QPushButton(text)
            b.setToolTip(tip)
            b.clicked.connect(lambda checked=False, s=slot: self._safe(s))
            grid.addWidget(b, k // 2, k % 2)
            self.buttons[text] = b
        layout.addLayout(grid)
        self.editor_box = QtGui.QGroupBox("Characteristic")
        self.editor_layout = QtGui.QVBoxLayout(self.editor_box)
        self.editor_box.setVisible(False)
        layout.addWidget(self.editor_box)
        self.editor = None
        self._editing = None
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

    def _datum_faces(self, labels) -> list:
        out = []
        for label in labels:
            datum = next((d for d in self.plan.datums if d.label == label), None)
            if datum is not None:
                out += list(datum.features)
            elif str(label).startswith("Face"):
                out.append(str(label))
        return out

    def _datums_text(self, labels) -> str:
        parts = []
        for label in labels:
            faces = self._datum_faces([label])
            parts.append(f"{label} ({faces_text(faces)})" if faces and faces != [label] else str(label))
        return "; ".join(parts)

    def refresh(self) -> None:
        """Re-read the plan from the document and fill the table."""
        self.plan = read_document_plan(self.doc)
        chars = self.plan.characteristics
        self.table.setRowCount(len(chars))
        for r, c in enumerate(chars):
            unit = unit_of(c.characteristic)
            zone_unit = "mm" if is_geometric(c.characteristic) else unit
            values = (c.id, c.characteristic, faces_text(c.features),
                      "" if is_geometric(c.characteristic) else f"{c.nominal:g} {unit}",
                      "" if c.lower is None else f"{c.lower:+g} {unit}",
                      "" if c.upper is None else f"{c.upper:+g} {zone_unit}".replace("+", "" if is_geometric(
                          c.characteristic) else "+"),
                      self._datums_text(c.datums))
            for k, v in enumerate(values):
                self.table.setItem(r, k, QtGui.QTableWidgetItem(v))
        self.table.resizeColumnsToContents()
        datums = ", ".join(f"{d.label} ({faces_text(d.features)})" for d in self.plan.datums)
        self.status.setText(f"{len(chars)} characteristic(s), {len(self.plan.datums)} datum(s)"
                            + (f": {datums}" if datums else ""))

    def _on_select(self) -> None:
        ch = self._current()
        part = self.part_obj
        if ch is None or part is None:
            return
        from freecad_voxinspect.workbench.gui import viewproviders

        faces = [f for f in list(ch.features) + self._datum_faces(ch.datums) if str(f).startswith("Face")]
        self.selected_faces = viewproviders.select_faces([(part, faces)])

    def _store(self, plan) -> None:
        write_document_plan(self.doc, self.part_obj, plan)
        self.refresh()

    def import_file(self, path) -> int:
        """Replace the plan with the one in ``path``; returns the number of characteristics."""
        plan = import_plan_file(path, self.part_obj)
        self._store(plan)
        return len(plan.characteristics)

    def import_pmi(self) -> int:
        from freecad_voxinspect.workbench.app import api

        src = api.source_file(self.part_obj) if self.part_obj else ""
        if not src or Path(src).suffix.lower() not in (".step", ".stp"):
            src, _ = QtGui.QFileDialog.getOpenFileName(self.form, "AP242 STEP with PMI", "", STEP_FILTERS)
        return self.import_file(src) if src else 0

    def import_protocol(self) -> int:
        path, _ = QtGui.QFileDialog.getOpenFileName(self.form, "Protocol", "", IMPORT_FILTERS)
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

    # -- the editor inside the panel
    def open_editor(self, existing: Characteristic | None = None) -> CharacteristicEditor:
        """Show the characteristic editor in the panel (for a new characteristic on the selected faces, or to edit
        ``existing``); Save stores it, Discard closes it."""
        self.close_editor()
        part = self.part_obj
        if existing is None:
            sel_part, faces = selected_faces()
            part = sel_part or part
            if part is None:
                raise InputError("select one or more faces of the part first")
            editor = CharacteristicEditor(part, faces, ident=self._next_id())
        else:
            editor = CharacteristicEditor(part, list(existing.features), existing=existing)
        self.editor, self._editing = editor, existing
        self.editor_layout.addWidget(editor)
        row = QtGui.QHBoxLayout()
        save, discard = QtGui.QPushButton("Save"), QtGui.QPushButton("Discard")
        save.clicked.connect(lambda: self._safe(self.save_editor))
        discard.clicked.connect(self.close_editor)
        row.addWidget(save)
        row.addWidget(discard)
        self._editor_buttons = QtGui.QWidget()
        self._editor_buttons.setLayout(row)
        self.editor_layout.addWidget(self._editor_buttons)
        self.editor_box.setTitle("Edit characteristic" if existing else "New characteristic")
        self.editor_box.setVisible(True)
        return editor

    def close_editor(self) -> None:
        if self.editor is not None:
            for w in (self.editor, self._editor_buttons):
                self.editor_layout.removeWidget(w)
                w.deleteLater()
        self.editor, self._editing = None, None
        self.editor_box.setVisible(False)

    def save_editor(self) -> Characteristic | None:
        """Store the editor's characteristic (added, or replacing the one edited); returns it."""
        if self.editor is None:
            return None
        new = self.editor.characteristic()
        if self._editing is None:
            self.add(new)
        else:
            old = self._editing
            chars = [new if c.id == old.id else c for c in self.plan.characteristics]
            self._store(Plan(self.plan.source, "mm", tuple(chars), self.plan.datums, self.plan.part))
        self.close_editor()
        return new

    def add(self, characteristic: Characteristic | None = None) -> Characteristic | None:
        """Add ``characteristic``; without one, open the editor on the selected faces (stored on Save)."""
        if characteristic is None:
            self.open_editor()
            return None
        from freecad_voxinspect.workbench.app import plan_objects

        plan_objects.add_characteristic(self.doc, self.part_obj, characteristic)
        self.refresh()
        return characteristic

    def _current(self) -> Characteristic | None:
        row = self.table.currentRow()
        return self.plan.characteristics[row] if 0 <= row < len(self.plan.characteristics) else None

    def edit(self) -> None:
        ch = self._current()
        if ch is not None:
            self.open_editor(ch)

    def delete(self, ident: str | None = None) -> None:
        ch = self._current() if ident is None else self.plan.characteristic(ident)
        if ch is None:
            return
        from freecad_voxinspect.workbench.app import plan_objects

        plan_objects.remove_characteristic(self.doc, ch.id)
        self.refresh()

    def changes(self) -> int:
        """Undo steps this panel added to the document since it opened."""
        return max(0, (self.doc.UndoCount if self.doc is not None else 0) - self._undo_start)

    def accept(self):
        panels.close_panel()
        return True

    def reject(self):
        """Cancel: undo every change the panel made (imports, adds, edits, deletes), then close."""
        for _ in range(self.changes()):
            self.doc.undo()
        panels.close_panel()
        return True


def add_characteristic_from_selection():
    """The "Add characteristic" command: the editor on the selected faces as a task panel (faces stay pickable)."""
    part, faces = selected_faces()
    if part is None:
        part = panels.selected_part()
    if part is None:
        panels.show_error("Add characteristic", InputError("select one or more faces of the part first"))
        return None
    plan = read_document_plan(part.Document)
    ids = {c.id for c in plan.characteristics}
    k = len(ids) + 1
    while f"C{k}" in ids:
        k += 1
    return CharacteristicPanel(part, faces, ident=f"C{k}")
