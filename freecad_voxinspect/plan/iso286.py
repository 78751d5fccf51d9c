"""ISO 286-1 limits and fits: the deviations of a toleranced size such as ``Ø3.5 G6`` or ``Ø20 h7``.

AP242 stores a limits-and-fits dimension as its class (``LIMITS_AND_FITS('G6','hole',…)``), not as
numbers; inspection needs the numbers. Tables cover nominal sizes up to 500 mm, grades IT1–IT16 and
the fundamental deviations a–h / A–H, js / JS, k, m, n, p / K, M, N, P (ISO 286-1:2010, Tables 1–3),
which are the classes used on moulded and machined parts; other classes raise ``ValueError``.
"""

from __future__ import annotations

import re

# upper ends of the nominal size ranges (mm); a size belongs to the first range with size <= end
_RANGES = (3, 6, 10, 18, 30, 50, 80, 120, 180, 250, 315, 400, 500)

# standard tolerance grades, micrometres (ISO 286-1 Table 1)
_IT = {
    1: (0.8, 1, 1, 1.2, 1.5, 1.5, 2, 2.5, 3.5, 4.5, 6, 7, 8),
    2: (1.2, 1.5, 1.5, 2, 2.5, 2.5, 3, 4, 5, 7, 8, 9, 10),
    3: (2, 2.5, 2.5, 3, 4, 4, 5, 6, 8, 10, 12, 13, 15),
    4: (3, 4, 4, 5, 6, 7, 8, 10, 12, 14, 16, 18, 20),
    5: (4, 5, 6, 8, 9, 11, 13, 15, 18, 20, 23, 25, 27),
    6: (6, 8, 9, 11, 13, 16, 19, 22, 25, 29, 32, 36, 40),
    7: (10, 12, 15, 18, 21, 25, 30, 35, 40, 46, 52, 57, 63),
    8: (14, 18, 22, 27, 33, 39, 46, 54, 63, 72, 81, 89, 97),
    9: (25, 30, 36, 43, 52, 62, 74, 87, 100, 115, 130, 140, 155),
    10: (40, 48, 58, 70, 84, 100, 120, 140, 160, 185, 210, 230, 250),
    11: (60, 75, 90, 110, 130, 160, 190, 220, 250, 290, 320, 360, 400),
    12: (100, 120, 150, 180, 210, 250, 300, 350, 400, 460, 520, 570, 630),
    13: (140, 180, 220, 270, 330, 390, 460, 540, 630, 720, 810, 890, 970),
    14: (250, 300, 360, 430, 520, 620, 740, 870, 1000, 1150, 1300, 1400, 1550),
    15: (400, 480, 580, 700, 840, 1000, 1200, 1400, 1600, 1850, 2100, 2300, 2500),
    16: (600, 750, 900, 1100, 1300, 1600, 1900, 2200, 2500, 2900, 3200, 3600, 4000),
}

# shaft upper deviations es (micrometres) for d–h (ISO 286-1 Table 2)
_ES_SHAFT = {
    "d": (-20, -30, -40, -50, -65, -80, -100, -120, -145, -170, -190, -210, -230),
    "e": (-14, -20, -25, -32, -40, -50, -60, -72, -85, -100, -110, -125, -135),
    "f": (-6, -10, -13, -16, -20, -25, -30, -36, -43, -50, -56, -62, -68),
    "g": (-2, -4, -5, -6, -7, -9, -10, -12, -14, -15, -17, -18, -20),
    "h": (0,) * 13,
}
# shaft lower deviations ei (micrometres) for k (grades 4–7), m, n, p (ISO 286-1 Table 3)
_EI_SHAFT = {
    "k": (0, 1, 1, 1, 2, 2, 2, 3, 3, 4, 4, 4, 5),
    "m": (2, 4, 6, 7, 8, 9, 11, 13, 15, 17, 20, 21, 23),
    "n": (4, 8, 10, 12, 15, 17, 20, 23, 27, 31, 34, 37, 40),
    "p": (6, 12, 15, 18, 22, 26, 32, 37, 43, 50, 56, 62, 68),
}


def _range_index(size: float) -> int:
    if not 0 < size <= _RANGES[-1]:
        raise ValueError(f"nominal size {size:g} mm outside the ISO 286 tables (0 < size <= 500 mm)")
    for i, end in enumerate(_RANGES):
        if size <= end:
            return i
    raise AssertionError("unreachable")


def it_grade(size: float, grade: int) -> float:
    """IT tolerance in mm of ``grade`` for a nominal ``size`` in mm."""
    if grade not in _IT:
        raise ValueError(f"tolerance grade IT{grade} not tabulated (IT1–IT16)")
    return _IT[grade][_range_index(size)] / 1000.0


def parse_fit(text: str, zone: str = "") -> tuple:
    """``"G6"`` → ``("G", 6, True)``: letter(s), grade and whether it is a hole (capital letter,
    or ``zone`` says ``hole``)."""
    m = re.match(r"^\s*([A-Za-z]{1,2})\s*(?:IT)?\s*(\d{1,2})\s*$", text or "")
    if not m:
        raise ValueError(f"cannot read the fit class '{text}'")
    letters, grade = m.group(1), int(m.group(2))
    hole = letters[0].isupper()
    if zone:
        hole = zone.strip().lower() != "shaft" if zone.strip().lower() in ("hole", "shaft") else hole
    return letters, grade, hole


def fit_deviations(size: float, letters: str, grade: int, hole: bool | None = None) -> tuple:
    """``(lower, upper)`` deviations in mm of ``size letters grade`` (e.g. ``3.5, "G", 6`` → (0.004, 0.012))."""
    i = _range_index(size)
    it = it_grade(size, grade) * 1000.0
    if hole is None:
        hole = letters[0].isupper()
    key = letters.lower()
    if key == "js":
        return -it / 2000.0, it / 2000.0
    if not hole:
        if key in _ES_SHAFT:
            es = _ES_SHAFT[key][i]
            return (es - it) / 1000.0, es / 1000.0
        if key in _EI_SHAFT:
            ei = _EI_SHAFT[key][i]
            if key == "k" and not 4 <= grade <= 7:
                ei = 0
            return ei / 1000.0, (ei + it) / 1000.0
        raise ValueError(f"fit class {letters}{grade} not tabulated (a–h, js, k, m, n, p)")
    if key in _ES_SHAFT:  # A–H: EI = -es
        ei = -_ES_SHAFT[key][i]
        return ei / 1000.0, (ei + it) / 1000.0
    if key in _EI_SHAFT:  # K, M, N, P: ES = -ei (+ delta for the fine grades, sizes above 3 mm)
        ei = _EI_SHAFT[key][i]
        if key == "k" and not 4 <= grade <= 7:
            ei = 0
        delta_ok = grade <= (7 if key == "p" else 8) and size > 3
        delta = (it - _IT[grade - 1][i]) if delta_ok and grade > 1 else 0.0
        if key == "k" and grade > 8:
            es = 0.0
        elif key == "n" and grade > 8 and size > 3:
            es = 0.0
        else:
            es = -ei + delta
        return (es - it) / 1000.0, es / 1000.0
    raise ValueError(f"fit class {letters}{grade} not tabulated (A–H, JS, K, M, N, P)")
