"""The one scan-units check: is this cloud in millimetres, metres or inches? Used by the inspection
(``--scan-units``) and by the workbench's scan import.

Design: the cloud's extent is measured robustly — along its principal axes, 0.5–99.5 percentile, on at most
~20 000 points (a few outliers do not change it) — and compared with the part's:

* with the part's box extents (3 numbers): the median ratio of sorted extents (a pose-independent size ratio);
* with one number (the part's box diagonal): the ratio of the cloud's box diagonal to it;
* without a part: a cloud less than 1 across cannot be a moulded part in mm — it is taken as metres.

A ratio in 0.2–5 is mm; 1/1000 (0.0002–0.005) is metres; 1/25.4 (0.03–0.05) is inches; anything else matches
no unit (a scan of another part?): :class:`UnitsCheck` ``units`` is then None. What to do with the answer is the
caller's: ``pipeline.inspection.check_units`` converts metres in ``auto`` mode, refuses inches unless declared
(``--scan-units in``) and refuses a mismatch; the import panel proposes the factor and the user decides.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

import numpy as np

#: factor to millimetres of every unit a scan may come in
FACTORS = {"mm": 1.0, "m": 1000.0, "in": 25.4}
#: the size ratio (scan / part) windows that identify each unit
WINDOWS = {"mm": (0.2, 5.0), "m": (0.0002, 0.005), "in": (0.03, 0.05)}
NAMES = {"mm": "millimetres", "m": "metres", "in": "inches"}
#: the choices of ``--scan-units`` (``auto``: detect)
CHOICES = ("auto", "mm", "m", "in")


@dataclass(frozen=True)
class UnitsCheck:
    """What the extent says: ``units`` "mm" | "m" | "in" (None: matches none), ``factor`` to mm (1 when None),
    ``message`` for the user, ``ratio`` scan/part size (None without a part), the scan's and the part's sizes."""

    units: Optional[str]
    factor: float
    message: str
    ratio: Optional[float] = None
    scan_size: float = 0.0
    part_size: Optional[float] = None


def principal_extent(points: np.ndarray) -> np.ndarray:
    """Sorted extents (3,) of the cloud along its principal axes, 0.5–99.5 percentile, on ≤ ~20 000 points."""
    sub = np.asarray(points, dtype=float)[:: max(1, len(points) // 20000)]
    centred = sub - sub.mean(axis=0)
    _, _, vt = np.linalg.svd(centred, full_matrices=False)
    proj = centred @ vt.T
    return np.sort(np.percentile(proj, 99.5, axis=0) - np.percentile(proj, 0.5, axis=0))


def unit_of_ratio(ratio: float) -> Optional[str]:
    """The unit whose window holds the scan/part size ratio, or None."""
    for units, (lo, hi) in WINDOWS.items():
        if lo <= ratio <= hi:
            return units
    return None


def check_units(points: np.ndarray, part=None) -> UnitsCheck:
    """Guess the cloud's units against ``part``: its box extents (3,), its box diagonal (a number), or None."""
    points = np.asarray(points, dtype=float)
    if len(points) < 3:
        return UnitsCheck(None, 1.0, f"only {len(points)} points: units unknown")
    if part is None:
        size = float(np.linalg.norm(np.ptp(points, axis=0)))
        if 0 < size < 1.0:
            return UnitsCheck("m", FACTORS["m"], f"the scan is only {size:.4g} across: it looks like metres, not mm",
                              scan_size=size)
        return UnitsCheck("mm", 1.0, f"scan extent {size:.4g} mm", scan_size=size)
    ext = principal_extent(points)
    part_arr = np.atleast_1d(np.asarray(part, dtype=float))
    if part_arr.size == 3:
        cad = np.sort(part_arr)
        ratio = float(np.median(ext / np.maximum(cad, 1e-9)))
        scan_size, part_size = float(ext.max()), float(cad.max())
    else:
        part_size = float(part_arr.ravel()[0])
        scan_size = float(np.linalg.norm(np.ptp(points, axis=0)))
        ratio = scan_size / max(part_size, 1e-9)
    units = unit_of_ratio(ratio)
    sizes = f"({scan_size:.4g} vs {part_size:.4g})"
    if units == "mm":
        message = f"scan extent {scan_size:.4g} mm matches the part ({part_size:.4g} mm)"
    elif units is not None:
        message = (f"the scan is about 1/{FACTORS[units]:g} of the part's size {sizes}: it looks like "
                   f"{NAMES[units]}, not mm")
    else:
        message = (f"the scan's size ({scan_size:.4g}) does not match the part's ({part_size:.4g} mm) in mm, m or "
                   "inches: wrong units, or a scan of another part")
    return UnitsCheck(units, FACTORS.get(units, 1.0), message, ratio, scan_size, part_size)
