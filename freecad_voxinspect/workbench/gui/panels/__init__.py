"""Task panels of the workbench (one module per command) and what they share: a progress bar with Cancel that
drives long work through the core's ``progress`` callback, object pickers, histogram pixmaps, error boxes.

Work runs in the GUI thread in steps: every progress call updates the bar and processes events, so Cancel is
seen between steps (the callback raises :class:`~freecad_voxinspect.common.progress.Cancelled`).
"""

from __future__ import annotations

import io

import FreeCAD
import FreeCADGui as Gui
from PySide import QtCore, QtGui

from freecad_voxinspect.common.errors import VoxInspectError
from freecad_voxinspect.common.progress import Cancelled


class ProgressBox(QtGui.QWidget):
    """A progress bar, a stage label and a Cancel button; :meth:`run` calls ``work(progress)``."""

    def __init__(self, parent=None):
        super().__init__(parent)
        layout = QtGui.QGridLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.bar = QtGui.QProgressBar()
        self.bar.setRange(0, 100)
        self.bar.setMinimumWidth(40)
        self.stage = QtGui.QLabel("")
        self.stage.setWordWrap(True)
        self.cancel = QtGui.QPushButton("Cancel")
        self.cancel.setEnabled(False)
        self.cancel.clicked.connect(self._on_cancel)
        layout.addWidget(self.bar, 0, 0)
        layout.addWidget(self.cancel, 0, 1)
        layout.addWidget(self.stage, 1, 0, 1, 2)
        self._cancelled = False
        self.busy = False

    def _on_cancel(self):
        self._cancelled = True

    def progress(self, fraction: float, stage: str) -> None:
        """The ``ProgressFn`` handed to the core: shows progress, keeps the GUI alive, raises on Cancel.

        The label shows the stage in plain language (:func:`plain_stage`); the bar and the label are repainted
        only when the percentage or the stage changes, so thousands of calls do not cost thousands of redraws."""
        value = int(round(100 * max(0.0, min(1.0, fraction))))
        text = plain_stage(stage)
        if value != self.bar.value() or text != self.stage.text():
            self.bar.setValue(value)
            self.stage.setText(text)
            QtGui.QApplication.processEvents()
        if self._cancelled:
            raise Cancelled(f"cancelled during '{text}'")

    def run(self, work, title: str = "VoxInspect"):
        """``work(progress)``; user errors shown in a message box (returned as None), Cancel returns None."""
        self._cancelled, self.busy = False, True
        self.cancel.setEnabled(True)
        QtGui.QApplication.setOverrideCursor(QtCore.Qt.WaitCursor)
        try:
            result = work(self.progress)
            self.progress(1.0, "done")
            return result
        except Cancelled as exc:
            self.stage.setText(str(exc))
            return None
        except VoxInspectError as exc:
            self.stage.setText(f"error: {exc}")
            show_error(title, exc)
            return None
        except Exception as exc:  # noqa: BLE001 (a bug or a missing package: report it, keep FreeCAD alive)
            import traceback

            FreeCAD.Console.PrintError(traceback.format_exc())
            self.stage.setText(f"internal error: {type(exc).__name__}: {exc}")
            show_error(title, f"{type(exc).__name__}: {exc}\n(details in the Report view)")
            return None
        finally:
            QtGui.QApplication.restoreOverrideCursor()
            self.cancel.setEnabled(False)
            self.busy = False


#: The core's stage names as a user reads them in the panels' progress label (unknown names are shown as given).
PLAIN_STAGES = {
    "segment": "Finding the surfaces in the scan",
    "voxel structure": "Sorting the points into voxels",
    "local plane fits": "Fitting local planes",
    "threshold": "Estimating the scanner noise",
    "plane clustering": "Grouping the planar faces",
    "cylinders": "Finding the cylinders",
    "refinement": "Assigning every point to its surface",
    "second pass": "Looking for narrow faces",
    "sample nominal": "Sampling the CAD surfaces",
    "nominal model": "Reading the CAD surfaces",
    "reading the scan": "Reading the scan",
    "align": "Aligning the scan to the CAD",
    "match": "Matching scan points to the CAD faces",
    "measure": "Measuring the characteristics",
    "deviation map": "Computing the deviation map",
    "writing the results": "Writing the results into the document",
    "results written": "Results written",
    "done": "Done",
}


def plain_stage(stage: str) -> str:
    """A stage name of the core in plain language (``"refinement"`` → "Assigning every point to its surface")."""
    key = (stage or "").strip()
    return PLAIN_STAGES.get(key, PLAIN_STAGES.get(key.lower(), key[:1].upper() + key[1:]))


def show_error(title: str, exc) -> None:
    """A message box with a user error (and the same line in the Report view); silent when ``quiet`` is set."""
    FreeCAD.Console.PrintError(f"{title}: {exc}\n")
    if not QUIET:
        QtGui.QMessageBox.warning(Gui.getMainWindow(), title, str(exc))


QUIET = False  # scripted runs (tests, macros) set this to suppress modal message boxes


def active_document(create: bool = False):
    """The active document (a new one if ``create`` and none)."""
    doc = FreeCAD.ActiveDocument
    if doc is None and create:
        doc = FreeCAD.newDocument("Inspection")
    return doc


def part_objects(doc) -> list:
    """Solid part objects of a document (candidates to inspect)."""
    from freecad_voxinspect.workbench.app import objects

    out = []
    for obj in (doc.Objects if doc else []):
        if objects.is_result(obj) or objects.is_result_group(obj) or not obj.isDerivedFrom("Part::Feature"):
            continue
        try:
            if obj.Shape.Solids:
                out.append(obj)
        except Exception:  # noqa: BLE001 (broken shape)
            continue
    return out


def scan_objects(doc) -> list:
    """Scans of a document: imported or predicted point clouds, not the clouds the workbench derives from them
    (segmentation clusters, deviation maps)."""
    from freecad_voxinspect.workbench.gui.results_view import is_scan

    return [o for o in (doc.Objects if doc else []) if is_scan(o)]


def selected_part():
    """The selected solid part (or the only one in the document)."""
    for sel in Gui.Selection.getSelectionEx():
        obj = sel.Object
        if obj.isDerivedFrom("Part::Feature") and obj in part_objects(obj.Document):
            return obj
    parts = part_objects(FreeCAD.ActiveDocument)
    return parts[0] if len(parts) == 1 else None


def narrow(combo, chars: int = 10) -> None:
    """Let a combo box shrink to FreeCAD's default task-panel width (long labels are elided, not widening it)."""
    policy = getattr(QtGui.QComboBox, "AdjustToMinimumContentsLengthWithIcon", None)
    if policy is None:  # PySide6 scoped enums
        policy = QtGui.QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon
    combo.setSizeAdjustPolicy(policy)
    combo.setMinimumContentsLength(chars)


def fill_combo(combo, objects: list, current=None) -> None:
    """Objects into a combo box (label shown, name as data)."""
    combo.clear()
    for obj in objects:
        combo.addItem(obj.Label, obj.Name)
    if current is not None and current in objects:
        combo.setCurrentIndex(objects.index(current))


def combo_object(combo, doc):
    """The object chosen in a combo filled by :func:`fill_combo`."""
    name = combo.itemData(combo.currentIndex()) if combo.count() else None
    return doc.getObject(name) if (doc and name) else None


def histogram_pixmap(counts, edges, title: str, threshold: float | None = None, log: bool = False,
                     width: int = 360, height: int = 180):
    """A matplotlib bar chart (optionally with a threshold line) as a QPixmap for a QLabel."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = Figure(figsize=(width / 90.0, height / 90.0), dpi=90)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(111)
    widths = [b - a for a, b in zip(edges[:-1], edges[1:])]
    ax.bar(edges[:-1], counts, width=widths, align="edge", color="#3a8fd1", edgecolor="#1f2d3d", linewidth=0.3)
    if threshold is not None:
        ax.axvline(threshold, color="#d92020", linewidth=1.5, label=f"threshold {threshold:.3g}")
        ax.legend(fontsize=7)
    if log:
        ax.set_yscale("log")
    ax.set_title(title, fontsize=8)
    ax.tick_params(labelsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    pixmap = QtGui.QPixmap()
    pixmap.loadFromData(buf.getvalue(), "PNG")
    return pixmap


def browse(parent, line_edit, caption: str, filters: str, save: bool = False) -> None:
    """A file dialog whose choice goes into ``line_edit``."""
    start = line_edit.text() or ""
    if save:
        path, _ = QtGui.QFileDialog.getSaveFileName(parent, caption, start, filters)
    else:
        path, _ = QtGui.QFileDialog.getOpenFileName(parent, caption, start, filters)
    if path:
        line_edit.setText(path)


def exec_dialog(dialog) -> int:
    """Run a modal dialog (``exec_`` in PySide2, ``exec`` in PySide6)."""
    run = getattr(dialog, "exec_", None) or getattr(dialog, "exec")
    return run()


def enum_int(value) -> int:
    """A Qt enum as int (PySide6's Python enums have ``.value``)."""
    return int(getattr(value, "value", value))


def close_panel() -> None:
    """Close the task dialog."""
    Gui.Control.closeDialog()


def load_part_dialog() -> None:
    """Ask for a CAD file and load it (``api.load_part``) into the active (or a new) document; the Load part
    command."""
    from freecad_voxinspect.workbench.app import api

    path, _ = QtGui.QFileDialog.getOpenFileName(Gui.getMainWindow(), "Part", "",
                                                "CAD (*.step *.stp *.FCStd *.brep *.iges *.igs)")
    if path:
        try:
            api.load_part(active_document(create=True), path)
            Gui.SendMsgToActiveView("ViewFit")
        except Exception as exc:  # noqa: BLE001 (shown to the user)
            show_error("Load part", exc)


def show_preferences() -> None:
    """Open Edit → Preferences on the VoxInspect page; the Preferences command."""
    Gui.showPreferences("VoxInspect")
