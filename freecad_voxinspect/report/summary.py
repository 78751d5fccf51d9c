"""Cross-cavity summary of a batch: what the mould maker acts on (thesis Chapter 5 §1.2, the PDM).

Input is one :class:`CavityOutcome` per cavity (the inspect results dict of issue 4, or the error that
stopped it). Output is plain frozen data:

- one :class:`Measurement` per cavity × characteristic (the rows of ``summary.csv``, limits absolute);
- per characteristic (:class:`CharacteristicStats`): cavities accepted/rejected/undecided, mean, range,
  sample standard deviation (ddof=1), Cp/Cpk *across cavities*, the worst cavity and the direction of
  the mean deviation from the middle of the tolerance band (which way to correct the die);
- per cavity (:class:`CavityStats`): failures, worst characteristic and a rank (1 = best);
- the "further decision" (orange, undecided) list.

Conventions (:mod:`freecad_voxinspect.results`, the one rule): limits are the results' own ``lower_limit`` /
``upper_limit`` (else ``nominal + lower`` / ``nominal + upper``; None where a side is open; none for a basic or
reference dimension); a geometric tolerance (flatness, position, …) is the zone ``[0, upper]``, treated as
one-sided in the statistics (no Cp, Cpk = (zone − mean)/3s, no direction). The *band position* ``t`` of a
value is ``(value - middle) / half-width`` for two-sided limits (±1 at the limits) and ``value / zone`` for a
zone (1 at the limit); ``|t|`` is the severity of "worst".
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

from freecad_voxinspect.common.vocabulary import GEOMETRIC as _PLAN_GEOMETRIC
from freecad_voxinspect.common.vocabulary import SEVERITY as _VERDICT_RANK  # info ranks below accept
from freecad_voxinspect.common.vocabulary import VERDICTS  # accept reject undecided "not measured" info
from freecad_voxinspect.results import entry_limits, limits_text
from freecad_voxinspect.results import optional_number as _num

GEOMETRIC = frozenset(_PLAN_GEOMETRIC)
CSV_HEADER = ("cavity", "characteristic", "value", "lower_limit", "upper_limit", "verdict", "uncertainty", "reason")


@dataclass(frozen=True)
class CavityOutcome:
    """What the batch got for one cavity: the inspect results dict, or the error that stopped it."""

    cavity: str
    scan: str
    results: dict | None = None
    error: str | None = None
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return self.results is not None and self.error is None


@dataclass(frozen=True)
class Measurement:
    """One cavity × characteristic: the measured value with absolute limits and the verdict."""

    cavity: str
    characteristic: str
    kind: str
    nominal: float | None
    value: float | None
    lower_limit: float | None
    upper_limit: float | None
    verdict: str
    uncertainty: float | None
    reason: str = ""
    features: tuple = ()

    @property
    def measured(self) -> bool:
        return self.verdict != "not measured" and self.value is not None and math.isfinite(self.value)

    @property
    def is_zone(self) -> bool:
        """A geometric tolerance: the value must stay within ``[0, upper_limit]``."""
        return self.kind in GEOMETRIC

    @property
    def band_position(self) -> float | None:
        """Signed position in the tolerance band (±1 at the limits; a zone: 0 … 1); None if unknown."""
        if not self.measured:
            return None
        return band_position(self.value, self.lower_limit, self.upper_limit, zone=self.is_zone)

    @property
    def deviation(self) -> float | None:
        """value − nominal (None when not measured)."""
        if not self.measured:
            return None
        return self.value - (self.nominal or 0.0)

    @property
    def correction(self) -> float | None:
        """Shift that brings the value to the middle of a two-sided band (None for zones/unknown)."""
        if not self.measured or self.is_zone or self.lower_limit is None or self.upper_limit is None:
            return None
        return 0.5 * (self.lower_limit + self.upper_limit) - self.value


@dataclass(frozen=True)
class CharacteristicStats:
    """One characteristic across all cavities."""

    id: str
    kind: str
    features: tuple
    nominal: float | None
    lower_limit: float | None
    upper_limit: float | None
    accepted: tuple = ()
    rejected: tuple = ()
    undecided: tuple = ()
    not_measured: tuple = ()
    n: int = 0
    mean: float | None = None
    minimum: float | None = None
    maximum: float | None = None
    range: float | None = None
    std: float | None = None
    cp: float | None = None
    cpk: float | None = None
    worst_cavity: str | None = None
    worst_value: float | None = None
    mean_deviation: float | None = None
    direction: str = ""
    correction: float | None = None

    @property
    def is_zone(self) -> bool:
        return self.kind in GEOMETRIC

    @property
    def worst_verdict(self) -> str:
        if self.rejected:
            return "reject"
        if self.undecided:
            return "undecided"
        if self.accepted:
            return "accept"
        if self.n:  # measured, nothing decided: a basic / reference value
            return "info"
        return "not measured"

    @property
    def label(self) -> str:
        feats = ";".join(self.features)
        return f"{self.id} {self.kind}" + (f" ({feats})" if feats else "")


@dataclass(frozen=True)
class CavityStats:
    """One cavity across all characteristics (rank 1 = best cavity)."""

    cavity: str
    scan: str
    error: str | None
    accepted: int
    rejected: int
    undecided: int
    not_measured: int
    worst_characteristic: str | None
    worst_severity: float | None
    rank: int = 0

    @property
    def failures(self) -> int:
        return self.rejected


@dataclass(frozen=True)
class Summary:
    """The whole batch summary; ``cavities`` sorted, ``characteristics`` in plan order."""

    part: str
    cavities: tuple
    characteristics: tuple
    cavity_stats: tuple
    measurements: tuple
    errors: dict = field(default_factory=dict)
    further_decision: tuple = ()
    ranking: tuple = ()

    def measurement(self, cavity: str, characteristic: str) -> Measurement | None:
        """The measurement of ``characteristic`` (id) in ``cavity``, or None."""
        return self._index().get((cavity, characteristic))

    def characteristic(self, char_id: str) -> CharacteristicStats:
        for c in self.characteristics:
            if c.id == char_id:
                return c
        raise KeyError(char_id)

    def cavity(self, name: str) -> CavityStats:
        for c in self.cavity_stats:
            if c.cavity == name:
                return c
        raise KeyError(name)

    def rejected(self, cavity: str) -> set:
        """Ids of the characteristics rejected in ``cavity``."""
        return {m.characteristic for m in self.measurements if m.cavity == cavity and m.verdict == "reject"}

    @property
    def worst_cavity(self) -> str | None:
        """The last-ranked cavity that was inspected (None if none was)."""
        ok = [c for c in self.ranking if c not in self.errors]
        return ok[-1] if ok else None

    def _index(self) -> dict:
        idx = self.__dict__.get("_idx")
        if idx is None:
            idx = {(m.cavity, m.characteristic): m for m in self.measurements}
            object.__setattr__(self, "_idx", idx)
        return idx


def band_position(value: float | None, lower: float | None, upper: float | None, zone: bool = False) -> float | None:
    """Signed position of ``value`` in the band: ±1 at two-sided limits, 1 at a zone's or one-sided limit."""
    if value is None or not math.isfinite(value):
        return None
    if zone:
        return value / upper if upper is not None and upper > 0 else None
    if lower is not None and upper is not None:
        half = 0.5 * (upper - lower)
        if half <= 0:
            return None
        return (value - 0.5 * (upper + lower)) / half
    if upper is not None:
        return value / upper if upper > 0 else None
    if lower is not None and lower != 0:
        return 1.0 - (value - lower) / abs(lower)
    return None


def _characteristic_defs(outcomes: Sequence[CavityOutcome]) -> list:
    """The characteristics in plan order: those of the first inspected cavity, then any others seen."""
    defs, seen = [], set()
    for o in outcomes:
        if not o.ok:
            continue
        for ch in o.results.get("characteristics", ()):
            cid = str(ch.get("id"))
            if cid in seen:
                continue
            seen.add(cid)
            defs.append(ch)
    return defs


def measurements_of(outcome: CavityOutcome, defs: Sequence[dict]) -> list:
    """One :class:`Measurement` per characteristic of ``defs`` for this cavity (not measured if absent)."""
    found = {}
    if outcome.ok:
        for ch in outcome.results.get("characteristics", ()):
            found.setdefault(str(ch.get("id")), ch)
    rows = []
    for d in defs:
        cid = str(d.get("id"))
        ch = found.get(cid)
        src = ch if ch is not None else d
        kind = str(src.get("characteristic", ""))
        nominal = _num(src.get("nominal"))
        lo, hi = entry_limits(src)  # the limits the inspection decided on (results.py)
        features = tuple(src.get("features") or ())
        if ch is None:
            reason = outcome.error or "not in the inspection results"
            rows.append(Measurement(outcome.cavity, cid, kind, nominal, None, lo, hi, "not measured", None,
                                    reason, features))
            continue
        verdict = str(ch.get("verdict") or "not measured")
        if verdict not in VERDICTS:
            verdict = "not measured"
        value = _num(ch.get("value"))
        if value is None:
            verdict = "not measured"
        rows.append(Measurement(outcome.cavity, cid, kind, nominal, value, lo, hi, verdict,
                                _num(ch.get("uncertainty")), str(ch.get("reason") or ""), features))
    return rows


def _stats(d: dict, rows: Sequence[Measurement]) -> CharacteristicStats:
    first = rows[0] if rows else None
    kind = first.kind if first else str(d.get("characteristic", ""))
    by = {v: tuple(m.cavity for m in rows if m.verdict == v) for v in VERDICTS}
    measured = [m for m in rows if m.measured]
    base = dict(id=str(d.get("id")), kind=kind, features=first.features if first else (),
                nominal=first.nominal if first else None,
                lower_limit=first.lower_limit if first else None,
                upper_limit=first.upper_limit if first else None,
                accepted=by["accept"], rejected=by["reject"], undecided=by["undecided"],
                not_measured=by["not measured"], n=len(measured))
    if not measured:
        return CharacteristicStats(**base)
    values = [m.value for m in measured]
    n = len(values)
    mean = math.fsum(values) / n
    std = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1)) if n >= 2 else None
    lo, hi = base["lower_limit"], base["upper_limit"]
    cp = cpk = None
    zone = kind in GEOMETRIC
    if std is not None and std > 0:
        if zone:
            cpk = None if hi is None else (hi - mean) / (3 * std)
        elif lo is not None and hi is not None:
            cp = (hi - lo) / (6 * std)
            cpk = min(hi - mean, mean - lo) / (3 * std)
        elif hi is not None:
            cpk = (hi - mean) / (3 * std)
        elif lo is not None:
            cpk = (mean - lo) / (3 * std)
    worst = max(measured, key=lambda m: (_VERDICT_RANK[m.verdict], abs(m.band_position or 0.0)))
    direction, correction = "", None
    if lo is not None and hi is not None and not zone:
        middle = 0.5 * (lo + hi)
        correction = middle - mean
        half = 0.5 * (hi - lo)
        if abs(correction) <= 0.01 * half:
            direction = "0"
        else:
            direction = "+" if mean > middle else "-"
    return CharacteristicStats(**base, mean=mean, minimum=min(values), maximum=max(values),
                               range=max(values) - min(values), std=std, cp=cp, cpk=cpk,
                               worst_cavity=worst.cavity, worst_value=worst.value,
                               mean_deviation=mean - (base["nominal"] or 0.0),
                               direction=direction, correction=correction)


def _cavity_stats(outcome: CavityOutcome, rows: Sequence[Measurement]) -> CavityStats:
    count = {v: sum(1 for m in rows if m.verdict == v) for v in VERDICTS}
    measured = [m for m in rows if m.measured]
    worst = max(measured, key=lambda m: (_VERDICT_RANK[m.verdict], abs(m.band_position or 0.0)), default=None)
    return CavityStats(outcome.cavity, outcome.scan, outcome.error, count["accept"], count["reject"],
                       count["undecided"], count["not measured"],
                       worst.characteristic if worst else None,
                       abs(worst.band_position) if worst and worst.band_position is not None else None)


def summarize(outcomes: Iterable[CavityOutcome], part: str = "", characteristics: Sequence[dict] = ()) -> Summary:
    """The batch summary of ``outcomes`` (sorted by cavity name).

    ``characteristics`` (plan-format dicts) are used when no cavity could be inspected, so failed
    cavities still get one "not measured" row per characteristic.
    """
    outs = sorted(outcomes, key=lambda o: o.cavity)
    defs = _characteristic_defs(outs) or [dict(c) for c in characteristics]
    if not part:
        part = next((str(o.results.get("part", "")) for o in outs if o.ok), "")
    per_cavity = {o.cavity: measurements_of(o, defs) for o in outs}
    rows = [m for o in outs for m in per_cavity[o.cavity]]
    chars = tuple(_stats(d, [m for m in rows if m.characteristic == str(d.get("id"))]) for d in defs)
    cav = [_cavity_stats(o, per_cavity[o.cavity]) for o in outs]
    order = sorted(cav, key=lambda c: (c.error is not None, c.rejected, c.undecided, c.not_measured,
                                       c.worst_severity or 0.0, c.cavity))
    rank = {c.cavity: i + 1 for i, c in enumerate(order)}
    cav = tuple(CavityStats(**{**c.__dict__, "rank": rank[c.cavity]}) for c in cav)
    further = tuple(m for m in rows if m.verdict == "undecided")
    errors = {o.cavity: o.error for o in outs if o.error is not None}
    return Summary(part=part, cavities=tuple(o.cavity for o in outs), characteristics=chars,
                   cavity_stats=cav, measurements=tuple(rows), errors=errors, further_decision=further,
                   ranking=tuple(c.cavity for c in order))


def fmt(x: float | None, digits: int = 6) -> str:
    """A number for files: fixed ``digits`` decimals, empty for None."""
    return "" if x is None else f"{x:.{digits}f}"


def write_summary_csv(summary: Summary, path: str | Path) -> Path:
    """``summary.csv``: one row per cavity × characteristic, header :data:`CSV_HEADER`, limits absolute;
    ``reason`` says why a value is missing or undecided (for a failed cavity: its error). Text cells are
    protected against formula injection (:func:`freecad_voxinspect.common.outputs.csv_text`); written atomically."""
    from freecad_voxinspect.common.outputs import atomic_write, csv_text

    path = Path(path)
    with atomic_write(path, "w", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(CSV_HEADER)
        for m in summary.measurements:
            w.writerow([csv_text(m.cavity), csv_text(m.characteristic), fmt(m.value), fmt(m.lower_limit),
                        fmt(m.upper_limit), m.verdict, fmt(m.uncertainty), csv_text(m.reason)])
    return path


# ---- tables shared by the HTML and PDF reports: (header, rows of strings) ----

def _g(x: float | None, digits: int = 4) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def _limits(lo: float | None, hi: float | None, zone: bool = False) -> str:
    return limits_text(lo, hi, zone)


def cavity_table(summary: Summary) -> tuple:
    """Cavities in rank order (1 = best): verdict counts, worst characteristic, error."""
    header = ("rank", "cavity", "accept", "reject", "undecided", "not measured", "worst characteristic", "error")
    rows = []
    for name in summary.ranking:
        c = summary.cavity(name)
        rows.append((str(c.rank), c.cavity, str(c.accepted), str(c.rejected), str(c.undecided),
                     str(c.not_measured), c.worst_characteristic or "–", c.error or ""))
    return header, rows


def characteristic_table(summary: Summary) -> tuple:
    """Per characteristic: limits, verdict counts, mean/range/s, Cp/Cpk, worst cavity, die-correction direction."""
    header = ("id", "characteristic", "features", "nominal", "limits", "acc", "rej", "und", "n/m", "mean",
              "range", "s", "Cp", "Cpk", "worst cavity", "dir", "correction")
    rows = []
    for ch in summary.characteristics:
        limits = _limits(ch.lower_limit, ch.upper_limit, ch.is_zone)
        rows.append((ch.id, ch.kind, ";".join(ch.features), _g(ch.nominal), limits,
                     str(len(ch.accepted)), str(len(ch.rejected)), str(len(ch.undecided)), str(len(ch.not_measured)),
                     _g(ch.mean), _g(ch.range), _g(ch.std), _g(ch.cp, 2), _g(ch.cpk, 2), ch.worst_cavity or "–",
                     ch.direction or "–", _g(ch.correction)))
    return header, rows


def further_decision_table(summary: Summary) -> tuple:
    """The orange list: undecided cavity × characteristic (value ± U straddles a limit)."""
    header = ("cavity", "characteristic", "kind", "value", "U", "limits", "reason")
    rows = [(m.cavity, m.characteristic, m.kind, _g(m.value), _g(m.uncertainty),
             _limits(m.lower_limit, m.upper_limit, m.is_zone), m.reason) for m in summary.further_decision]
    return header, rows


def correction_table(summary: Summary) -> tuple:
    """Rejected and undecided measurements: deviation from nominal and the shift to the band middle."""
    header = ("cavity", "characteristic", "kind", "verdict", "value", "limits", "value − nominal", "shift to middle")
    rows = []
    for m in summary.measurements:
        if m.verdict in ("reject", "undecided"):
            rows.append((m.cavity, m.characteristic, m.kind, m.verdict, _g(m.value),
                         _limits(m.lower_limit, m.upper_limit, m.is_zone), _g(m.deviation), _g(m.correction)))
    return header, rows
