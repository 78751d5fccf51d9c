"""VoxInspect settings in FreeCAD's parameter tree (headless: no Qt; the batch macro and ``api`` read them).

Settings live in ``User parameter:BaseApp/Preferences/Mod/VoxInspect``; the page that edits them (Edit →
Preferences → VoxInspect) is :mod:`freecad_voxinspect.workbench.gui.preferences`.
"""

from __future__ import annotations

from freecad_voxinspect.common.vocabulary import INSTRUMENT_U, VERDICTS  # the one vocabulary and default

PARAM_PATH = "User parameter:BaseApp/Preferences/Mod/VoxInspect"

DEFAULT_COLORS = {  # RGB floats: green accept, red reject, orange undecided, grey not measured, light blue info
    "accept": (0.10, 0.70, 0.20),
    "reject": (0.90, 0.10, 0.10),
    "undecided": (1.00, 0.55, 0.00),
    "not measured": (0.45, 0.45, 0.45),
    "info": (0.62, 0.78, 0.90),  # measured, nothing to decide (basic/reference): neutral
}
UNTOLERANCED_COLOR = (0.80, 0.80, 0.80)  # faces that carry no characteristic
DEFAULTS = {"Voxels": "auto", "L2": 0.01, "Bins": 20, "InstrumentUncertainty": INSTRUMENT_U}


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
