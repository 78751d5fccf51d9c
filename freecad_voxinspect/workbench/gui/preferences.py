"""The VoxInspect preferences page (Edit → Preferences → VoxInspect, ``Gui.addPreferencePage``): Qt widgets over
the settings of :mod:`freecad_voxinspect.workbench.app.settings`, which hold the values and work headless."""

from __future__ import annotations

from freecad_voxinspect.workbench.app.settings import (
    SCAN_STORAGE,
    SCAN_STORAGE_TEXT,
    VERDICTS,
    scan_storage,
    set_scan_storage,
    set_verdict_color,
    settings,
    store_settings,
    verdict_colors,
)


class PreferencesPage:
    """The page FreeCAD shows under Edit → Preferences → VoxInspect (``Gui.addPreferencePage``)."""

    def __init__(self, parent=None):
        from PySide import QtGui

        self.form = QtGui.QWidget(parent)
        self.form.setWindowTitle("VoxInspect")
        layout = QtGui.QFormLayout(self.form)
        self.voxels = QtGui.QLineEdit()
        self.voxels.setToolTip("'auto' (~30–60 points per voxel) or kx×ky×kz powers of two, e.g. 32x16x8")
        self.l2 = QtGui.QDoubleSpinBox()
        self.l2.setDecimals(4)
        self.l2.setRange(0.0001, 1.0)
        self.l2.setSingleStep(0.001)
        self.bins = QtGui.QSpinBox()
        self.bins.setRange(5, 1000)
        self.instrument = QtGui.QDoubleSpinBox()
        self.instrument.setDecimals(2)
        self.instrument.setRange(0.0, 1000.0)
        self.instrument.setSuffix(" µm")
        layout.addRow("Default voxel resolution", self.voxels)
        layout.addRow("L2 orientation norm ε", self.l2)
        layout.addRow("First-guess histogram bins", self.bins)
        layout.addRow("Instrument uncertainty", self.instrument)
        self.storage = QtGui.QComboBox()
        for key in SCAN_STORAGE:
            self.storage.addItem(SCAN_STORAGE_TEXT[key], key)
        self.storage.setToolTip("what a saved document keeps of an imported scan")
        layout.addRow("Scans in saved documents", self.storage)
        self.color_buttons = {}
        for verdict in VERDICTS:
            button = QtGui.QPushButton()
            button.clicked.connect(lambda checked=False, v=verdict: self._pick(v))
            self.color_buttons[verdict] = button
            layout.addRow(f"Colour: {verdict}", button)
        self._colors = {}
        self.loadSettings()

    def _show(self, verdict: str, rgb: tuple) -> None:
        r, g, b = (int(round(c * 255)) for c in rgb)
        self._colors[verdict] = rgb
        self.color_buttons[verdict].setStyleSheet(f"background-color: rgb({r},{g},{b})")

    def _pick(self, verdict: str) -> None:
        from PySide import QtGui

        r, g, b = (int(round(c * 255)) for c in self._colors[verdict])
        chosen = QtGui.QColorDialog.getColor(QtGui.QColor(r, g, b), self.form, f"Colour for {verdict}")
        if chosen.isValid():
            self._show(verdict, (chosen.redF(), chosen.greenF(), chosen.blueF()))

    def loadSettings(self) -> None:  # noqa: N802 (FreeCAD's name)
        """Fill the widgets from the parameter group."""
        s = settings()
        self.voxels.setText(s["voxels"])
        self.l2.setValue(s["l2"])
        self.bins.setValue(s["bins"])
        self.instrument.setValue(s["instrument_u"] * 1000.0)
        self.storage.setCurrentIndex(SCAN_STORAGE.index(scan_storage()))
        for verdict, rgb in verdict_colors().items():
            self._show(verdict, rgb)

    def saveSettings(self) -> None:  # noqa: N802
        """Write the widgets back to the parameter group."""
        store_settings(self.voxels.text().strip() or "auto", self.l2.value(), self.bins.value(),
                       self.instrument.value() / 1000.0)
        set_scan_storage(SCAN_STORAGE[self.storage.currentIndex()])
        for verdict, rgb in self._colors.items():
            set_verdict_color(verdict, rgb)
