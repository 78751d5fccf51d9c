"""Typed inspection results: what ``results.json`` holds, and the one place of the rules about limits and verdicts.

``results.json`` (written by :func:`freecad_voxinspect.pipeline.inspection.inspect`) is read back by the
reports, the batch summary, the history and the workbench. Each of them used to re-derive the absolute limits
from the deviations, in three different ways; they now ask this module:

* :func:`absolute_limits` — the rule. A geometric tolerance is the zone ``[0, t]``; a dimension is
  ``nominal + lower`` … ``nominal + upper`` (None where a side is open); a basic (theoretically exact) or
  reference dimension has **no limits of its own**, whatever deviations a reader attached: its tolerance is
  that of the geometric tolerance that refers to it (ISO 1101 / ASME Y14.5 TED / basic dimension; a reference
  dimension is for information only). Its value is reported with the verdict "info", never decided.
* :func:`entry_limits` — the limits of one results entry: the stored ``lower_limit`` / ``upper_limit`` win
  (they are what the inspection decided on); a document without them (an old or hand-written one, a plan
  entry) gets them from the rule above.
* :func:`limits_text` — ``[lo, hi]`` / ``≤ hi`` / ``≥ lo`` for report tables and trend listings.

The dataclasses (:class:`InspectionResult` → :class:`CharacteristicResult` → :class:`InstanceResult`, and
:class:`AlignmentResult`) are what a reader gets from :meth:`InspectionResult.from_json`; ``to_json()``
gives the same document back, key for key and in the same order (unknown keys are kept in ``extra``), so
``json.dumps(InspectionResult.from_json(d).to_json(), indent=1)`` is byte-identical to the file.
Values are kept as the document has them (no rounding, no coercion of numbers).

>>> absolute_limits("distance", 75.0, -0.1, 0.1)
(74.9, 75.1)
>>> absolute_limits("distance", 75.0, -0.1, 0.1, informational=True)  # basic: no limits of its own
(None, None)
>>> absolute_limits("flatness", 0.0, None, 0.02), limits_text(0.0, 0.02, zone=True)
((0.0, 0.02), '≤ 0.0200')
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.common.vocabulary import NOT_MEASURED, SEVERITY, VERDICTS, is_geometric, normalise_kind


# ------------------------------------------------------------------------------------------------ the rules
def is_informational(kind: str, lower=None, upper=None, basic: bool = False, modifiers=()) -> bool:
    """True when a characteristic has nothing to decide: a basic (theoretically exact) or reference dimension,
    or a dimension without any deviation. Never for a geometric tolerance."""
    if is_geometric(normalise_kind(kind)):
        return False
    return bool(basic) or "reference" in tuple(modifiers or ()) or (lower is None and upper is None)


def absolute_limits(kind: str, nominal, lower, upper, *, informational: bool = False) -> tuple:
    """``(lower limit, upper limit)`` in absolute terms, None for an open side: ``(0, upper)`` for a geometric
    tolerance (a zone), ``nominal + lower`` / ``nominal + upper`` for a dimension, ``(None, None)`` for an
    ``informational`` dimension (basic / reference: no limits of its own)."""
    if is_geometric(normalise_kind(kind)):
        return 0.0, (None if upper is None else float(upper))
    if informational:
        return None, None
    nom = nominal or 0.0
    return (None if lower is None else nom + lower), (None if upper is None else nom + upper)


def optional_number(x):
    """``x`` as a finite float, or None (None, "", a bool, text that is not a number, NaN, ±inf)."""
    if x is None or x == "" or isinstance(x, bool):
        return None
    try:
        v = float(x)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def entry_limits(entry: dict, infinite: bool = False) -> tuple:
    """The absolute limits of one results (or plan) entry: stored ``lower_limit`` / ``upper_limit`` keys win;
    otherwise :func:`absolute_limits` of its kind, nominal, deviations, ``basic`` and ``modifiers``. None for an
    open side (``infinite``: ∓inf instead, for arithmetic)."""
    kind = str(entry.get("characteristic") or "")
    nominal, lower, upper = (optional_number(entry.get(k)) for k in ("nominal", "lower", "upper"))
    lo, hi = absolute_limits(kind, nominal, lower, upper,
                             informational=bool(entry.get("basic")) or "reference" in (entry.get("modifiers") or ()))
    if "lower_limit" in entry:
        lo = optional_number(entry.get("lower_limit"))
    if "upper_limit" in entry:
        hi = optional_number(entry.get("upper_limit"))
    if infinite:
        return (-math.inf if lo is None else float(lo)), (math.inf if hi is None else float(hi))
    return lo, hi


def limits_text(lo, hi, zone: bool = False, digits: int = 4) -> str:
    """``[lo, hi]``, ``≤ hi`` (a zone, or open below), ``≥ lo`` (open above), numbers to ``digits`` decimals,
    "–" for a missing one (report tables and trend listings)."""
    def g(x):
        return "–" if x is None else f"{x:.{digits}f}"

    if zone or lo is None:
        return f"≤ {g(hi)}"
    if hi is None:
        return f"≥ {g(lo)}"
    return f"[{g(lo)}, {g(hi)}]"


# --------------------------------------------------------------------------------------- the typed documents
def _as_dict(value, what: str) -> dict:
    if not isinstance(value, dict):
        raise InputError(f"{what} must be an object, got {type(value).__name__}", field=what)
    return value


def _list(value, what: str) -> list:
    if value is None:
        return []
    if not isinstance(value, (list, tuple)):
        raise InputError(f"{what} must be a list, got {type(value).__name__}", field=what)
    return list(value)


def _ordered(values: dict, keys: tuple | None, canonical: tuple, optional: dict, extra: dict) -> dict:
    """The JSON object: the keys the source had, in its order (``keys``), else the canonical ones (``optional``
    keys left out while they hold their empty value); ``extra`` keys after them."""
    if keys is None:
        keys = tuple(k for k in canonical if k not in optional or values[k] != optional[k])
    out = {}
    for k in keys:
        if k in values:
            out[k] = values[k]
        elif k in extra:
            out[k] = extra[k]
    for k, v in extra.items():
        out.setdefault(k, v)
    return out


@dataclass
class InstanceResult:
    """One evaluation of a characteristic on one feature (or feature pair) of an n× callout."""

    features: tuple
    value: float | None
    uncertainty: float | None
    verdict: str
    points_used: int = 0
    reason: str = ""
    extra: dict = field(default_factory=dict, repr=False)
    keys: tuple | None = field(default=None, repr=False, compare=False)

    KEYS = ("features", "value", "uncertainty", "verdict", "points_used", "reason")

    @property
    def measured(self) -> bool:
        return self.value is not None

    def to_json(self) -> dict:
        values = {"features": list(self.features), "value": self.value, "uncertainty": self.uncertainty,
                  "verdict": self.verdict, "points_used": self.points_used, "reason": self.reason}
        return _ordered(values, self.keys, self.KEYS, {"reason": ""}, self.extra)

    @classmethod
    def from_json(cls, d: dict) -> "InstanceResult":
        d = _as_dict(d, "instance")
        return cls(features=tuple(_list(d.get("features"), "features")), value=d.get("value"),
                   uncertainty=d.get("uncertainty"), verdict=d.get("verdict", NOT_MEASURED),
                   points_used=d.get("points_used", 0), reason=d.get("reason", ""),
                   extra={k: v for k, v in d.items() if k not in cls.KEYS}, keys=tuple(d))


@dataclass
class CharacteristicResult:
    """One characteristic of ``results.json``: the plan's definition (kind, nominal, deviations, datums), the
    absolute limits decided on, the measured value ± U (k = 2), the verdict and why, every method's value and,
    for an n× callout, the instances (the entry's own value and verdict are the worst instance's)."""

    id: str
    characteristic: str
    features: tuple = ()
    datums: tuple = ()
    nominal: float | None = None
    lower: float | None = None
    upper: float | None = None
    lower_limit: float | None = None
    upper_limit: float | None = None
    value: float | None = None
    uncertainty: float | None = None
    verdict: str = NOT_MEASURED
    reason: str = ""
    methods: dict = field(default_factory=dict)
    points_used: int = 0
    label: str = ""
    instances: tuple | None = None
    extra: dict = field(default_factory=dict, repr=False)
    keys: tuple | None = field(default=None, repr=False, compare=False)

    KEYS = ("id", "characteristic", "features", "datums", "nominal", "lower", "upper", "lower_limit", "upper_limit",
            "value", "uncertainty", "verdict", "reason", "methods", "points_used", "label", "instances")

    @property
    def kind(self) -> str:
        return self.characteristic

    @property
    def is_zone(self) -> bool:
        """A geometric tolerance: the value must lie in ``[0, upper_limit]``."""
        return is_geometric(normalise_kind(self.characteristic))

    @property
    def measured(self) -> bool:
        return self.verdict != NOT_MEASURED and optional_number(self.value) is not None

    @property
    def deviation(self) -> float | None:
        """value − nominal (None when not measured)."""
        return None if not self.measured else float(self.value) - (self.nominal or 0.0)

    @property
    def limits(self) -> tuple:
        """(lower limit, upper limit), None for an open side (see :func:`entry_limits`)."""
        return entry_limits(self.to_json())

    def to_json(self) -> dict:
        values = {"id": self.id, "characteristic": self.characteristic, "features": list(self.features),
                  "datums": list(self.datums), "nominal": self.nominal, "lower": self.lower, "upper": self.upper,
                  "lower_limit": self.lower_limit, "upper_limit": self.upper_limit, "value": self.value,
                  "uncertainty": self.uncertainty, "verdict": self.verdict, "reason": self.reason,
                  "methods": self.methods, "points_used": self.points_used, "label": self.label,
                  "instances": None if self.instances is None else [i.to_json() for i in self.instances]}
        return _ordered(values, self.keys, self.KEYS, {"instances": None}, self.extra)

    @classmethod
    def from_json(cls, d: dict) -> "CharacteristicResult":
        d = _as_dict(d, "characteristic")
        if "id" not in d:
            raise InputError("characteristic entry without 'id'", field="id")
        inst = d.get("instances")
        keys = tuple(d)
        present = {k: d[k] for k in cls.KEYS if k in d}
        return cls(id=d["id"], characteristic=d.get("characteristic", ""),
                   features=tuple(_list(d.get("features"), "features")),
                   datums=tuple(_list(d.get("datums"), "datums")),
                   nominal=d.get("nominal"), lower=d.get("lower"), upper=d.get("upper"),
                   lower_limit=present.get("lower_limit"), upper_limit=present.get("upper_limit"),
                   value=d.get("value"), uncertainty=d.get("uncertainty"), verdict=d.get("verdict", NOT_MEASURED),
                   reason=d.get("reason", ""), methods=d.get("methods", {}), points_used=d.get("points_used", 0),
                   label=d.get("label", ""),
                   instances=None if inst is None else tuple(InstanceResult.from_json(i)
                                                            for i in _list(inst, "instances")),
                   extra={k: v for k, v in d.items() if k not in cls.KEYS}, keys=keys)

    @classmethod
    def from_characteristic(cls, ch, reason: str = "") -> "CharacteristicResult":
        """The entry of a plan :class:`~freecad_voxinspect.plan.model.Characteristic` before (or instead of)
        its measurement: "not measured", limits by :func:`absolute_limits`."""
        lo, hi = absolute_limits(ch.characteristic, ch.nominal, ch.lower, ch.upper, informational=ch.informational)
        return cls(id=ch.id, characteristic=ch.characteristic, features=tuple(ch.features), datums=tuple(ch.datums),
                   nominal=ch.nominal, lower=ch.lower, upper=ch.upper, lower_limit=lo, upper_limit=hi,
                   reason=reason, label=ch.label)


@dataclass
class AlignmentResult:
    """The pose found (``matrix``: CAD ← scan, 4×4, None when no pose), its rms (mm), the notes, and every
    other quality figure the alignment reports (``extra``, as written)."""

    matrix: list | None
    rms: float | None
    notes: tuple = ()
    extra: dict = field(default_factory=dict, repr=False)
    keys: tuple | None = field(default=None, repr=False, compare=False)

    KEYS = ("matrix", "rms", "notes")

    @property
    def ok(self) -> bool:
        return self.matrix is not None

    def to_json(self) -> dict:
        values = {"matrix": self.matrix, "rms": self.rms, "notes": list(self.notes)}
        return _ordered(values, self.keys, self.KEYS, {}, self.extra)

    @classmethod
    def from_json(cls, d) -> "AlignmentResult":
        d = _as_dict(d if d is not None else {}, "alignment")
        return cls(matrix=d.get("matrix"), rms=d.get("rms"), notes=tuple(_list(d.get("notes"), "notes")),
                   extra={k: v for k, v in d.items() if k not in cls.KEYS}, keys=tuple(d))


@dataclass
class InspectionResult:
    """One inspected scan: ``results.json``."""

    part: str
    scan: str = ""
    points: int = 0
    units: str = "mm"
    warnings: tuple = ()
    alignment: AlignmentResult | None = None
    characteristics: tuple = ()
    faces: dict | None = None
    segmentation: dict | None = None
    clusters: list | None = None
    timings: dict | None = None
    outliers_removed: int | None = None
    extra: dict = field(default_factory=dict, repr=False)
    keys: tuple | None = field(default=None, repr=False, compare=False)

    KEYS = ("part", "scan", "points", "units", "warnings", "outliers_removed", "alignment", "faces", "segmentation",
            "clusters", "characteristics", "timings")

    def characteristic(self, ident: str) -> CharacteristicResult:
        for c in self.characteristics:
            if str(c.id) == str(ident):
                return c
        raise KeyError(f"no characteristic '{ident}'")

    @property
    def counts(self) -> dict:
        """``{verdict: count}`` over the whole vocabulary (unknown verdicts are not counted)."""
        out = dict.fromkeys(VERDICTS, 0)
        for c in self.characteristics:
            if c.verdict in out:
                out[c.verdict] += 1
        return out

    @property
    def verdict(self) -> str:
        """The worst verdict of the part (reject > undecided > not measured > accept; "info" only when every
        characteristic is "info"; none: "not measured")."""
        known = [c.verdict for c in self.characteristics if c.verdict in SEVERITY]
        if not known:
            return NOT_MEASURED
        return max(known, key=SEVERITY.__getitem__)  # INFO ranks lowest: it shows only when alone

    @property
    def summary(self) -> dict:
        """``{"verdict": worst, "counts": {verdict: n}}``."""
        return {"verdict": self.verdict, "counts": self.counts}

    def to_json(self) -> dict:
        values = {"part": self.part, "scan": self.scan, "points": self.points, "units": self.units,
                  "warnings": list(self.warnings), "outliers_removed": self.outliers_removed,
                  "alignment": None if self.alignment is None else self.alignment.to_json(),
                  "faces": self.faces, "segmentation": self.segmentation, "clusters": self.clusters,
                  "characteristics": [c.to_json() for c in self.characteristics], "timings": self.timings}
        return _ordered(values, self.keys, self.KEYS, {"outliers_removed": None, "faces": None, "alignment": None,
                                                       "segmentation": None, "clusters": None, "timings": None},
                        self.extra)

    def dumps(self, indent: int | None = 1) -> str:
        """The ``results.json`` text (as ``voxinspect inspect`` writes it: ``indent=1``)."""
        return json.dumps(self.to_json(), indent=indent, default=float)

    @classmethod
    def from_json(cls, d) -> "InspectionResult":
        """From the decoded document (or its text)."""
        if isinstance(d, (str, bytes)):
            try:
                d = json.loads(d)
            except ValueError as exc:
                raise InputError(f"not valid JSON ({exc})") from None
        d = _as_dict(d, "results")
        al = d.get("alignment")
        return cls(part=d.get("part", ""), scan=d.get("scan", ""), points=d.get("points", 0),
                   units=d.get("units", "mm"), warnings=tuple(_list(d.get("warnings"), "warnings")),
                   alignment=None if al is None else AlignmentResult.from_json(al),
                   characteristics=tuple(CharacteristicResult.from_json(c)
                                         for c in _list(d.get("characteristics"), "characteristics")),
                   faces=d.get("faces"), segmentation=d.get("segmentation"), clusters=d.get("clusters"),
                   timings=d.get("timings"), outliers_removed=d.get("outliers_removed"),
                   extra={k: v for k, v in d.items() if k not in cls.KEYS}, keys=tuple(d))

    @classmethod
    def read(cls, path) -> "InspectionResult":
        """Read ``results.json``; errors name the file."""
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as exc:
            raise InputError(f"cannot read ({exc.strerror})", path=path) from None
        try:
            return cls.from_json(text)
        except InputError as exc:
            raise InputError(str(exc), path=path) from None
