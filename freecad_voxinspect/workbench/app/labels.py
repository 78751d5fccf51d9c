"""The text of a result — limits, measured value, verdict mark, the annotation line — the face → worst-verdict
rule and the method values as property names. Pure Python (no FreeCAD): the result objects, the drawing and the
GUI callouts all format a characteristic with these functions.

Limits and verdict words are not defined here: ``results.entry_limits`` and ``common.vocabulary``.
"""

from __future__ import annotations

import math

from freecad_voxinspect.common.vocabulary import SEVERITY, VERDICT_MARKS, VERDICTS  # noqa: F401 (VERDICTS re-exported)
from freecad_voxinspect.measure.decide import worst_verdict as _worst
from freecad_voxinspect.results import entry_limits

SYMBOLS = VERDICT_MARKS
WORDS = {"accept": "OK", "reject": "NOK", "undecided": "?", "not measured": "n/m", "info": "info"}


def worst_verdict(verdicts) -> str:
    """The verdict that colours a face (the project's rule, ``decide.worst_verdict``):
    reject > undecided > not measured > accept; "info" only when nothing else is on the face."""
    return _worst([v for v in verdicts if v in SEVERITY])


def face_verdicts(characteristics: list) -> dict:
    """``{"Face3": worst verdict}`` over the faces referenced by each characteristic's ``features``; the faces
    of a characteristic's ``instances`` take that instance's verdict."""
    per_face: dict = {}
    for ch in characteristics:
        own = {}
        for inst in ch.get("instances") or ():
            for face in inst.get("features") or ():
                own.setdefault(face, []).append(inst.get("verdict", "not measured"))
        for face in ch.get("features") or ():
            per_face.setdefault(face, []).extend(own.get(face) or [ch.get("verdict", "not measured")])
    return {face: worst_verdict(vs) for face, vs in per_face.items()}


def absolute_limits(ch: dict) -> tuple:
    """(lower limit, upper limit) of a results entry, ∓inf where a side is open: the one rule,
    :func:`freecad_voxinspect.results.entry_limits` (stored ``lower_limit`` / ``upper_limit`` win; a basic or
    reference dimension has none)."""
    return entry_limits(ch, infinite=True)


def _open_below(ch: dict) -> bool:
    return ch.get("lower") is None


def decimals_for(lo: float, hi: float) -> int:
    width = hi - lo if math.isfinite(hi - lo) else (hi if math.isfinite(hi) else 0.0)
    return 3 if not width else max(3, min(6, 1 - int(math.floor(math.log10(abs(width))))))


def short_number(x: float, decimals: int) -> str:
    """A limit as written on a drawing: no trailing zeros (3.96, 10, 0.005)."""
    return f"{x:.{decimals + 1}f}".rstrip("0").rstrip(".")


def limits_text(ch: dict) -> str:
    """``[3.96, 4.04]``, or ``[≤ 0.05]`` for a zone with no lower limit."""
    lo, hi = absolute_limits(ch)
    d = decimals_for(lo, hi)
    if (_open_below(ch) or not math.isfinite(lo)) and math.isfinite(hi):
        return f"[\u2264 {short_number(hi, d)}]"
    if math.isfinite(lo) and not math.isfinite(hi):
        return f"[\u2265 {short_number(lo, d)}]"
    if not math.isfinite(lo):
        return "[\u2013]"
    return f"[{short_number(lo, d)}, {short_number(hi, d)}]"


def value_text(ch: dict) -> str:
    """The measured value with as many decimals as the tolerance needs, or "n/m" when not measured."""
    value = ch.get("value")
    if value is None or not math.isfinite(float(value)):
        return "n/m"
    return f"{float(value):.{decimals_for(*absolute_limits(ch))}f}"


def annotation_text(ch: dict, symbol: bool = True) -> str:
    """``"T 4.012 [3.96, 4.04] ✓"``: id, measured value, absolute limits and a verdict mark."""
    verdict = ch.get("verdict", "not measured")
    mark = SYMBOLS.get(verdict, "?") if symbol else WORDS.get(verdict, "?")
    return f"{ch.get('id', '?')} {value_text(ch)} {limits_text(ch)} {mark}"


def _camel(key: str) -> str:
    return "".join(part[:1].upper() + part[1:] for part in str(key).replace("-", "_").split("_") if part)


def flatten_methods(methods: dict, prefix: str = "") -> dict:
    """``{"gauge": {"min": 1}, "least_squares": 2}`` → ``{"GaugeMin": 1.0, "LeastSquares": 2.0}`` (numbers only)."""
    out = {}
    for key, value in (methods or {}).items():
        name = prefix + _camel(key)
        if isinstance(value, dict):
            out.update(flatten_methods(value, name))
        elif isinstance(value, (int, float)) and not isinstance(value, bool) and name.isidentifier():
            out[name] = float(value)
    return out


def face_index(name: str, n_faces: int) -> int | None:
    """0-based index of ``FaceN`` if the shape has that face, else None."""
    return int(name[4:]) - 1 if name.startswith("Face") and name[4:].isdigit() and 1 <= int(name[4:]) <= n_faces \
        else None

