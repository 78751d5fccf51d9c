"""The inspection plan as plain data: what to measure (characteristics), against which datums.

A :class:`Characteristic` is one toleranced requirement on one or more CAD faces (``FaceN`` in
FreeCAD's order). Dimensions carry a nominal value and *deviations* from it (``lower=-0.05``,
``upper=+0.05``; angles in degrees); geometric tolerances carry ``nominal=0``, ``lower=None`` and
``upper`` = the zone width. A :class:`Plan` is the whole list plus the datums, serialised as
``plan.json`` (see :meth:`Plan.to_json`). Readers (AP242, protocol, FCStd) all produce this type.

A dimension between two features may name its two ``sides`` (AP242 ``DIMENSIONAL_LOCATION`` relating and
related shape aspects): ``(("Face3",), ("Face7", "Face8"))`` — the distance or angle is measured from side 1
to side 2, every face of a side being one feature. Without sides (protocols, old plan.json) the features are
paired by their nominal geometry. A characteristic without limits to decide on (:attr:`Characteristic.informational`:
basic / theoretically exact, reference, or a dimension without any deviation) is measured and reported "info".

Datum references (``Characteristic.datums``) are compartments of the datum reference frame in
precedence order: ``"A"``, ``"B(M)"`` (modifiers in brackets, ``M``/``L`` for material condition)
or ``"A-B"`` (a common datum); a face name (``"Face4"``) is accepted as a datum too.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from typing import Iterable, Sequence

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.common.vocabulary import (  # noqa: F401  (defined once there, re-exported)
    ALIASES,
    CHARACTERISTICS,
    DIMENSIONS,
    FORM,
    GEOMETRIC,
    is_geometric,
    normalise_kind,
)
from freecad_voxinspect.results import absolute_limits as _limits
from freecad_voxinspect.results import is_informational

_FACE = re.compile(r"^Face([1-9][0-9]*)$")


def normalise_characteristic(name: str) -> str:
    """Our name for ``name`` (case, spaces and aliases folded); unknown names are returned folded."""
    return normalise_kind(name)


def is_face_name(name: str) -> bool:
    """True for ``Face1``, ``Face2``, … ."""
    return bool(_FACE.match(name))


def parse_datum_ref(compartment: str) -> list:
    """``"A-B(M)"`` → ``[("A", ()), ("B", ("M",))]``: the datums of one compartment with their modifiers."""
    out = []
    for part in compartment.split("-"):
        m = re.match(r"^\s*([^()]+?)\s*(?:\(([^)]*)\))?\s*$", part)
        if not m:
            raise InputError(f"cannot read datum reference '{compartment}'", field="datums")
        mods = tuple(x.strip() for x in (m.group(2) or "").split(",") if x.strip())
        out.append((m.group(1), mods))
    return out


def _opt_float(value, name: str):
    if value is None:
        return None
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"not a number: {value!r}", field=name) from None
    if not math.isfinite(v):
        raise InputError(f"not a finite number: {value!r}", field=name)
    return v


@dataclass(frozen=True)
class Characteristic:
    """One requirement: ``lower``/``upper`` are deviations from ``nominal`` (mm, or degrees for angles);
    for a geometric tolerance ``nominal`` is 0, ``lower`` None and ``upper`` the zone width."""

    id: str
    characteristic: str
    features: tuple
    nominal: float
    lower: float | None
    upper: float | None
    datums: tuple = ()
    modifiers: tuple = ()
    basic: bool = False
    label: str = ""
    sides: tuple = ()

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "id", str(self.id))
        name = normalise_characteristic(self.characteristic)
        if name not in CHARACTERISTICS:
            raise InputError(f"unknown characteristic '{self.characteristic}' (known: {', '.join(CHARACTERISTICS)})",
                             field="characteristic")
        set_(self, "characteristic", name)
        feats = (self.features,) if isinstance(self.features, str) else self.features
        set_(self, "features", tuple(str(f) for f in feats))
        set_(self, "datums", tuple(str(d) for d in ((self.datums,) if isinstance(self.datums, str) else self.datums)))
        set_(self, "modifiers", tuple(str(m) for m in ((self.modifiers,) if isinstance(self.modifiers, str)
                                                       else self.modifiers)))
        set_(self, "nominal", _opt_float(self.nominal, "nominal") if self.nominal is not None else 0.0)
        set_(self, "lower", _opt_float(self.lower, "lower"))
        set_(self, "upper", _opt_float(self.upper, "upper"))
        set_(self, "basic", bool(self.basic))
        set_(self, "label", str(self.label or ""))
        sides = self.sides or ()
        if isinstance(sides, str) or (sides and len(sides) != 2):
            raise InputError(f"characteristic {self.id}: sides must be two lists of faces", field="sides")
        sides = tuple(tuple(str(f) for f in ((s,) if isinstance(s, str) else s)) for s in sides)
        if sides and not (sides[0] and sides[1]):
            raise InputError(f"characteristic {self.id}: a side without faces", field="sides")
        set_(self, "sides", sides)
        if not self.id:
            raise InputError("empty characteristic id", field="id")
        if not self.features:
            raise InputError(f"characteristic {self.id} has no feature (face)", field="features")
        if is_geometric(name):
            if self.upper is None:
                raise InputError(f"{name} {self.id}: the zone width (upper) is missing", field="upper")
            if self.upper < 0:
                raise InputError(f"{name} {self.id}: negative zone width {self.upper:g}", field="upper")
            if self.lower is not None:
                raise InputError(f"{name} {self.id}: a geometric tolerance has no lower deviation "
                                 "(leave it empty; upper is the zone width)", field="lower")
            if self.nominal != 0.0:
                raise InputError(f"{name} {self.id}: the nominal of a geometric tolerance is 0", field="nominal")
        else:
            if self.lower is not None and self.upper is not None and self.lower > self.upper:
                raise InputError(f"{name} {self.id}: lower deviation {self.lower:g} above upper {self.upper:g}",
                                 field="lower")
            if name in ("diameter", "radius") and self.nominal <= 0:
                raise InputError(f"{name} {self.id}: nominal must be positive, got {self.nominal:g}", field="nominal")
        if self.sides:
            extra = [f for s in self.sides for f in s if f not in self.features]
            if extra:
                raise InputError(f"characteristic {self.id}: side face {extra[0]} is not one of its features",
                                 field="sides")

    @property
    def is_geometric(self) -> bool:
        return is_geometric(self.characteristic)

    @property
    def informational(self) -> bool:
        """True when there is nothing to decide: a basic (theoretically exact) or reference dimension, or a
        dimension without any deviation. Its measured value is reported with the verdict "info"."""
        return is_informational(self.characteristic, self.lower, self.upper, self.basic, self.modifiers)

    def to_dict(self) -> dict:
        """The ``plan.json`` entry."""
        d = {"id": self.id, "characteristic": self.characteristic, "features": list(self.features),
             "nominal": self.nominal, "lower": self.lower, "upper": self.upper, "datums": list(self.datums),
             "modifiers": list(self.modifiers), "basic": self.basic, "label": self.label}
        if self.sides:  # only when known: plan.json without it stays as it was
            d["sides"] = [list(s) for s in self.sides]
        return d

    @staticmethod
    def from_dict(d: dict) -> "Characteristic":
        """Inverse of :meth:`to_dict`; missing optional keys take their defaults."""
        for key in ("id", "characteristic", "features"):
            if key not in d:
                raise InputError(f"characteristic entry without '{key}'", field=key)
        return Characteristic(id=d["id"], characteristic=d["characteristic"], features=tuple(d["features"]),
                              nominal=d.get("nominal", 0.0), lower=d.get("lower"), upper=d.get("upper"),
                              datums=tuple(d.get("datums", ())), modifiers=tuple(d.get("modifiers", ())),
                              basic=bool(d.get("basic", False)), label=d.get("label", "") or "",
                              sides=_sides(d.get("sides")))


def _sides(value) -> tuple:
    if value is None:
        return ()
    if not isinstance(value, (list, tuple)) or len(value) != 2 or any(not isinstance(s, (list, tuple)) for s in value):
        raise InputError("'sides' must be two lists of face names", field="sides")
    return tuple(tuple(s) for s in value)


def absolute_limits(ch: Characteristic) -> tuple:
    """``(lo, hi)`` in absolute terms: nominal + deviations for a dimension (±inf where a side is open),
    ``(0, zone width)`` for a geometric tolerance, ``(-inf, inf)`` for a basic / reference dimension (no limits
    of its own, whatever deviations it carries: see :func:`freecad_voxinspect.results.absolute_limits`, the rule)."""
    lo, hi = _limits(ch.characteristic, ch.nominal, ch.lower, ch.upper, informational=ch.informational)
    return (-math.inf if lo is None else lo), (math.inf if hi is None else hi)


@dataclass(frozen=True)
class DatumTarget:
    """A datum target (``A1``): point, line, rectangle, circle or area on some faces; ``point`` in mm,
    ``size`` the target's length/width or diameter in mm where given."""

    name: str
    kind: str
    features: tuple = ()
    point: tuple | None = None
    size: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "features", tuple(self.features))
        object.__setattr__(self, "size", tuple(float(s) for s in self.size))
        if self.point is not None:
            object.__setattr__(self, "point", tuple(float(c) for c in self.point))

    def to_dict(self) -> dict:
        d = {"name": self.name, "kind": self.kind, "features": list(self.features)}
        if self.point is not None:
            d["point"] = list(self.point)
        if self.size:
            d["size"] = list(self.size)
        return d

    @staticmethod
    def from_dict(d: dict) -> "DatumTarget":
        return DatumTarget(name=str(d.get("name", "")), kind=str(d.get("kind", "")),
                           features=tuple(d.get("features", ())), point=d.get("point"), size=tuple(d.get("size", ())))


@dataclass(frozen=True)
class Datum:
    """A datum label and the faces of its datum feature (and its targets, if defined by targets)."""

    label: str
    features: tuple
    targets: tuple = ()

    def __post_init__(self):
        object.__setattr__(self, "label", str(self.label))
        feats = (self.features,) if isinstance(self.features, str) else self.features
        object.__setattr__(self, "features", tuple(str(f) for f in feats))
        object.__setattr__(self, "targets", tuple(self.targets))
        if not self.label:
            raise InputError("datum without label", field="label")

    def to_dict(self) -> dict:
        d = {"label": self.label, "features": list(self.features)}
        if self.targets:
            d["targets"] = [t.to_dict() for t in self.targets]
        return d

    @staticmethod
    def from_dict(d: dict) -> "Datum":
        if "label" not in d:
            raise InputError("datum entry without 'label'", field="label")
        return Datum(label=d["label"], features=tuple(d.get("features", ())),
                     targets=tuple(DatumTarget.from_dict(t) for t in d.get("targets", ())))


SOURCES = ("AP242", "csv", "xlsx", "fcstd", "json")


@dataclass(frozen=True)
class Plan:
    """The inspection plan: characteristics and datums of one part, lengths in ``units`` (always mm)."""

    source: str
    units: str
    characteristics: tuple
    datums: tuple
    part: str = ""

    def __post_init__(self):
        object.__setattr__(self, "characteristics", tuple(self.characteristics))
        object.__setattr__(self, "datums", tuple(self.datums))
        if self.units != "mm":
            raise InputError(f"plan units must be 'mm', got '{self.units}'", field="units")
        ids = [c.id for c in self.characteristics]
        dup = sorted({i for i in ids if ids.count(i) > 1})
        if dup:
            raise InputError(f"duplicate characteristic id(s): {', '.join(dup)}", field="id")

    def datum(self, label: str) -> Datum:
        """The datum called ``label``; KeyError lists the defined labels."""
        for d in self.datums:
            if d.label == label:
                return d
        raise KeyError(f"no datum '{label}' (defined: {', '.join(d.label for d in self.datums) or 'none'})")

    def characteristic(self, ident: str) -> Characteristic:
        """The characteristic with id ``ident``."""
        for c in self.characteristics:
            if c.id == ident:
                return c
        raise KeyError(f"no characteristic '{ident}'")

    def faces(self) -> list:
        """Every face name the plan refers to (characteristics, datums, targets, face datums), sorted by index."""
        names = set()
        for c in self.characteristics:
            names.update(c.features)
            for comp in c.datums:
                for label, _ in parse_datum_ref(comp):
                    if is_face_name(label):
                        names.add(label)
        for d in self.datums:
            names.update(d.features)
            for t in d.targets:
                names.update(t.features)
        return sorted(names, key=lambda n: (0, int(n[4:])) if is_face_name(n) else (1, n))

    def to_dict(self) -> dict:
        d = {"source": self.source, "units": self.units,
             "characteristics": [c.to_dict() for c in self.characteristics],
             "datums": [x.to_dict() for x in self.datums]}
        if self.part:
            d["part"] = self.part
        return d

    def to_json(self, indent: int | None = 2) -> str:
        """``plan.json`` text: ``{"source", "units", "characteristics": [...], "datums": [...]}``."""
        return json.dumps(self.to_dict(), indent=indent)

    @staticmethod
    def from_dict(d: dict) -> "Plan":
        if not isinstance(d, dict):
            raise InputError("plan.json must hold an object")
        for key in ("characteristics",):
            if key not in d:
                raise InputError(f"plan without '{key}'", field=key)
        chars = []
        for k, c in enumerate(d["characteristics"]):
            try:
                chars.append(Characteristic.from_dict(c))
            except InputError as exc:
                raise InputError(f"characteristic #{k + 1}: {exc}") from None
        datums = [Datum.from_dict(x) for x in d.get("datums", ())]
        return Plan(source=str(d.get("source", "json")), units=str(d.get("units", "mm")),
                    characteristics=tuple(chars), datums=tuple(datums), part=str(d.get("part", "") or ""))

    @staticmethod
    def from_json(text: str | bytes | dict) -> "Plan":
        """Parse ``plan.json`` text (or an already decoded dict)."""
        if isinstance(text, dict):
            return Plan.from_dict(text)
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise InputError(f"not valid JSON ({exc})") from None
        return Plan.from_dict(data)

    def write(self, path) -> None:
        """Write ``plan.json``."""
        from pathlib import Path

        Path(path).write_text(self.to_json() + "\n", encoding="utf-8")

    @staticmethod
    def read(path) -> "Plan":
        """Read ``plan.json``; errors name the file."""
        from pathlib import Path

        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise InputError(f"cannot read ({exc.strerror})", path=path) from None
        try:
            return Plan.from_json(text)
        except InputError as exc:
            raise InputError(str(exc), path=path) from None

    def replace_source(self, source: str) -> "Plan":
        """The same plan with another ``source`` tag."""
        return Plan(source=source, units=self.units, characteristics=self.characteristics, datums=self.datums,
                    part=self.part)


def _face_count(face_names) -> int:
    if isinstance(face_names, int):
        return face_names
    return len(list(face_names))


def unknown_faces(names: Iterable[str], face_names) -> list:
    """The names in ``names`` that are not faces of a part with ``face_names`` (a list of names or a count)."""
    if isinstance(face_names, int):
        valid = {f"Face{i}" for i in range(1, face_names + 1)}
    else:
        valid = set(face_names)
    return [n for n in names if n not in valid]


def face_range_text(face_names) -> str:
    """``"Face1…Face117"`` (or ``"none: the part has no faces"``)."""
    n = _face_count(face_names)
    return f"Face1…Face{n}" if n else "none: the part has no faces"


def validate_against_faces(plan: Plan, face_names: Sequence[str] | int, path=None) -> Plan:
    """Check every face the plan names exists; InputError names the first bad item and the valid range."""
    def check(names, what):
        bad = unknown_faces(names, face_names)
        if bad:
            raise InputError(f"{what} refers to unknown face {bad[0]} (valid: {face_range_text(face_names)})",
                             path=path)

    for c in plan.characteristics:
        check(c.features, f"characteristic {c.id}")
        check([lab for comp in c.datums for lab, _ in parse_datum_ref(comp) if is_face_name(lab)],
              f"datum of characteristic {c.id}")
    for d in plan.datums:
        check(d.features, f"datum {d.label}")
        for t in d.targets:
            check(t.features, f"datum target {t.name}")
    return plan
