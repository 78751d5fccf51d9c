"""Units of an AP242 file: length (→ mm) and plane-angle (→ degrees) factors of its unit entities,
the global length unit, and measure entities read as values in mm / degrees. Pure file text
(:mod:`~freecad_voxinspect.plan.p21`), no OCP."""

from __future__ import annotations

import math

from freecad_voxinspect.plan.p21 import P21File, Ref, Typed

_SI_PREFIX = {".EXA.": 1e18, ".PETA.": 1e15, ".TERA.": 1e12, ".GIGA.": 1e9, ".MEGA.": 1e6, ".KILO.": 1e3,
              ".HECTO.": 1e2, ".DECA.": 1e1, ".DECI.": 1e-1, ".CENTI.": 1e-2, ".MILLI.": 1e-3, ".MICRO.": 1e-6,
              ".NANO.": 1e-9, ".PICO.": 1e-12, ".FEMTO.": 1e-15, ".ATTO.": 1e-18}


class _Units:
    """Length (→ mm) and plane-angle (→ degrees) factors of the file's unit entities."""

    def __init__(self, p: P21File):
        self.p = p
        self._cache: dict = {}
        self.global_length = (1.0, "mm")
        self._find_global()

    def _find_global(self) -> None:
        for i in self.p.ids_of("GLOBAL_UNIT_ASSIGNED_CONTEXT"):
            units = self.p.args(i, "GLOBAL_UNIT_ASSIGNED_CONTEXT")[0]
            for u in units:
                if isinstance(u, Ref):
                    kind, fac = self.factor(u)
                    if kind == "length":
                        self.global_length = (fac, self._unit_name(u.id))
                        return

    def _unit_name(self, uid: int) -> str:
        parts = self.p.parts(uid)
        if "CONVERSION_BASED_UNIT" in parts:
            return str(parts["CONVERSION_BASED_UNIT"][0]).lower()
        if "SI_UNIT" in parts:
            a = parts["SI_UNIT"]
            prefix, name = a[-2], a[-1]
            short = {".MILLI.": "m", ".CENTI.": "c", ".MICRO.": "u", ".KILO.": "k", ".DECI.": "d"}
            if name == ".METRE.":
                return (short.get(prefix, "") if prefix else "") + "m"
            return str(name).strip(".").lower()
        return "?"

    def factor(self, unit) -> tuple:
        """``(kind, factor)`` of a unit reference: kind ``length`` (factor to mm), ``angle`` (to degrees)
        or ``other`` (factor 1)."""
        if not isinstance(unit, Ref) or unit.id not in self.p:
            return "other", 1.0
        got = self._cache.get(unit.id)
        if got is not None:
            return got
        self._cache[unit.id] = ("other", 1.0)  # guards against cycles
        parts = self.p.parts(unit.id)
        kind = "length" if "LENGTH_UNIT" in parts else "angle" if "PLANE_ANGLE_UNIT" in parts else None
        fac = 1.0
        if "SI_UNIT" in parts:
            a = parts["SI_UNIT"]
            prefix, name = a[-2], a[-1]
            scale = _SI_PREFIX.get(prefix, 1.0) if isinstance(prefix, str) else 1.0
            if name == ".METRE.":
                kind, fac = "length", scale * 1000.0
            elif name == ".RADIAN.":
                kind, fac = "angle", scale * 180.0 / math.pi
            else:
                kind, fac = kind or "other", scale
        elif "CONVERSION_BASED_UNIT" in parts:
            conv = parts["CONVERSION_BASED_UNIT"][1]
            value, k = self.measure(conv)
            fac = value if value is not None else 1.0
            kind = kind or k
        got = (kind or "other", fac)
        self._cache[unit.id] = got
        return got

    def measure(self, ref) -> tuple:
        """``(value, kind)`` of a measure entity (``…MEASURE_WITH_UNIT``/``MEASURE_REPRESENTATION_ITEM``),
        converted to mm / degrees; ``(None, None)`` if there is none."""
        if not isinstance(ref, Ref) or ref.id not in self.p:
            return None, None
        parts = self.p.parts(ref.id)
        pair = None
        for name, a in parts.items():
            if name == "MEASURE_REPRESENTATION_ITEM" and len(a) == 3:
                pair = (a[1], a[2])
                break
            if name.endswith("MEASURE_WITH_UNIT") and len(a) == 2:
                pair = (a[0], a[1])
        if pair is None:
            return None, None
        value, unit = pair
        vtype = ""
        if isinstance(value, Typed):
            vtype = value.type
            value = value.args[0] if value.args else None
        if not isinstance(value, float):
            return None, None
        kind, fac = self.factor(unit)
        if kind == "other" and not isinstance(unit, Ref):
            if "LENGTH" in vtype:
                kind, fac = "length", self.global_length[0]
            elif "ANGLE" in vtype:
                kind, fac = "angle", 1.0
        if kind == "other":
            kind = "length" if "LENGTH" in vtype else "angle" if "ANGLE" in vtype else "other"
        return value * fac, kind
