"""VoxInspect settings in FreeCAD's parameter tree and their preferences page (Edit → Preferences → VoxInspect).

Settings live in ``User parameter:BaseApp/Preferences/Mod/VoxInspect`` so they work headless too (the batch
macro reads them); the Qt page is built only when the GUI asks for it.
"""

from __future__ import annotations

from freecad_voxinspect.measure.decide import VERDICTS  # the one verdict vocabulary

PARAM_PATH = "User parameter:BaseApp/Preferences/Mod/VoxInspect"

DEFAULT_COLORS = {  # RGB floats: green accept, red reject, orange undecided, grey not measured, light blue info
    "accept": (0.10, 0.70, 0.20),
    "reject": (0.90, 0.10, 0.10),
    "undecided": (1.00, 0.55, 0.00),
    "not measured": (0.45, 0.45, 0.45),
    "info": (0.62, 0.78, 0.90),  # measured, nothing to decide (basic/reference): neutral
}
UNTOLERANCED_COLOR = (0.80, 0.80, 0.80)  # faces that carry no characteristic
DEFAULTS = {"Voxels": "auto", "L2": 0.01, "Bins": 20, "InstrumentUncertainty": 0.0039}


def params():
    """The VoxInspect parameter group."""
    import FreeCAD

    return FreeCAD.ParamGet(PARAM_PATH)


def _color_key(verdict: str) -> str:
    return "Color" + "".join(w.capitalize() for w in verdict.split())


def _pack(rgb: tuple) -> int:
    r, g, b = (int(round(max(0.0, min(1.0, c)) * 255)) for c in rgb[:3])
    return (r << 24) | (g << 16) | (b << 8)


def _unpack(value: int) -> tuple:
    return (((value >> 24) & 255) / 255.0, ((value >> 16) & 255) / 255.0, ((value >> 8) & 255) / 255.0)


def verdict_colors() -> dict:
    """Verdict → RGB float triple, from the preferences (defaults: green, red, orange, grey)."""
    p = params()
    return {v: _unpack(p.GetUnsigned(_color_key(v), _pack(c))) for v, c in DEFAULT_COLORS.items()}


def set_verdict_color(verdict: str, rgb: tuple) -> None:
    """Store the colour of one verdict."""
    if verdict not in DEFAULT_COLORS:
        raise ValueError(f"unknown verdict '{verdict}' (one of {', '.join(VERDICTS)})")
    params().SetUnsigned(_color_key(verdict), _pack(rgb))


def settings() -> dict:
    """Segmentation/inspection defaults: ``voxels`` ("auto" or "32x16x8"), ``l2``, ``bins``, ``instrument_u`` (mm)."""
    p = params()
    return {
        "voxels": p.GetString("Voxels", DEFAULTS["Voxels"]) or "auto",
        "l2": p.GetFloat("L2", DEFAULTS["L2"]),
        "bins": p.GetInt("Bins", DEFAULTS["Bins"]),
        "instrument_u": p.GetFloat("InstrumentUncertainty", DEFAULTS["InstrumentUncertainty"]),
    }


def store_settings(voxels: str, l2: float, bins: int, instrument_u: float) -> None:
    """Write the defaults shown on the preferences page."""
    p = params()
    p.SetString("Voxels", voxels)
    p.SetFloat("L2", float(l2))
    p.SetInt("Bins", int(bins))
    p.SetFloat("InstrumentUncertainty", float(instrument_u))


SCAN_STORAGE = ("link", "full")
SCAN_STORAGE_TEXT = {"link": "link to the scan file (small documents)",
                     "full": "full copy inside the document (self-contained, large)"}


def scan_storage() -> str:
    """How saved documents keep imported scans: "link" (the file's path + the display copy) or "full"."""
    value = params().GetString("ScanStorage", "link")
    return value if value in SCAN_STORAGE else "link"


def set_scan_storage(value: str) -> None:
    if value not in SCAN_STORAGE:
        raise ValueError(f"scan storage must be one of {', '.join(SCAN_STORAGE)}, got {value!r}")
    params().SetString("ScanStorage", value)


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
