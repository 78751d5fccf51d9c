"""Conformance decision per ISO 14253-1 (decision rules with measurement uncertainty).

With the measured value v and its expanded uncertainty U, the result interval is [v − U, v + U]:

* "accept"  — the interval lies inside the specification zone [lower, upper] (limits included: a result
  whose interval just touches a limit is still conforming);
* "reject"  — the interval lies entirely outside (strictly beyond a limit; touching it is not enough);
* "undecided" — it straddles a limit (orange in the GUI);
* "not measured" — no value (occluded face, degenerate points, unsupported characteristic);
* "info" — measured, but there is nothing to decide: a basic (theoretically exact) or reference dimension,
  or a value without any limit. It is reported (it gives the true geometry), never accepted or rejected.

Limits are absolute values; either may be None (one-sided, e.g. a form tolerance has only an upper
limit). No limit at all means nothing to decide: a measured value is "info" (never "accept").
A missing U is taken as 0 (the decision then reduces to the plain comparison). Comparisons allow a
relative 1e-12 for floating-point rounding, so a result computed to lie exactly on a limit is on it.

``worst_verdict`` colours a face by the worst verdict of its characteristics, ordered
reject > undecided > not measured > accept: a face is green only if every characteristic on it was
measured and accepted (an unmeasured characteristic must not hide behind an accepted one); a face whose
characteristics are all unmeasured is "not measured". "info" is ignored there (it decides nothing): a face
whose characteristics are all "info" is "info" (shown neutral). :func:`count_verdicts` counts each verdict
of the vocabulary :data:`VERDICTS` separately (an "info" is never counted as an accept).

The verdict words and their order are defined in :mod:`freecad_voxinspect.common.vocabulary` (re-exported here).
"""

from __future__ import annotations

import math
from typing import Iterable

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.common.vocabulary import (  # noqa: F401  (the verdict words, defined once, re-exported)
    ACCEPT,
    DECIDED,
    INFO,
    NOT_MEASURED,
    REJECT,
    SEVERITY,
    UNDECIDED,
    VERDICTS,
)


def _finite(x, name: str) -> float | None:
    if x is None:
        return None
    try:
        x = float(x)
    except (TypeError, ValueError):
        raise InputError(f"{name} must be a number, got {x!r}", field=name) from None
    if math.isnan(x):
        return None
    return x


def decide(value: float | None, uncertainty: float | None, lower_limit: float | None,
           upper_limit: float | None) -> str:
    """ISO 14253-1 verdict of ``value`` ± ``uncertainty`` against the absolute limits; "info" when there is no
    limit at all (nothing to decide)."""
    v = _finite(value, "value")
    if v is None or math.isinf(v):
        return NOT_MEASURED
    u = _finite(uncertainty, "uncertainty") or 0.0
    if u < 0:
        raise InputError(f"uncertainty must not be negative, got {u}", field="uncertainty")
    lo, hi = _finite(lower_limit, "lower"), _finite(upper_limit, "upper")
    if lo is not None and hi is not None and lo > hi:
        raise InputError(f"lower limit {lo} is above upper limit {hi}", field="lower")
    if lo is None and hi is None:
        return INFO
    a, b = v - u, v + u
    eps = 1e-12 * max(1.0, abs(v) + u)  # floating-point rounding: 0.025 + 0.005 is "on" 0.030
    if (hi is not None and a > hi + eps) or (lo is not None and b < lo - eps):
        return REJECT
    if (hi is None or b <= hi + eps) and (lo is None or a >= lo - eps):
        return ACCEPT
    return UNDECIDED


def decide_characteristic(value: float | None, uncertainty: float | None, lower_limit: float | None,
                          upper_limit: float | None, informational: bool = False) -> str:
    """:func:`decide`, but "info" for a measured characteristic without limits to decide on (``informational``:
    a basic / theoretically exact or reference dimension, whatever limits it carries)."""
    verdict = decide(value, uncertainty, lower_limit, upper_limit)
    if informational and verdict != NOT_MEASURED:
        return INFO
    return verdict


def count_verdicts(verdicts: Iterable[str]) -> dict:
    """``{verdict: count}`` over the whole vocabulary (zeros included); an unknown verdict is an InputError."""
    out = dict.fromkeys(VERDICTS, 0)
    for v in verdicts:
        if v not in out:
            raise InputError(f"unknown verdict {v!r} (expected one of {', '.join(VERDICTS)})", field="verdict")
        out[v] += 1
    return out


def worst_verdict(verdicts: Iterable[str]) -> str:
    """The worst of ``verdicts`` (reject > undecided > not measured > accept; "info" only when every verdict is
    "info"); none → "not measured"."""
    worst = None
    for v in verdicts:
        if v not in SEVERITY:
            raise InputError(f"unknown verdict {v!r} (expected one of {', '.join(VERDICTS)})", field="verdict")
        if worst is None or SEVERITY[v] > SEVERITY[worst]:
            worst = v
    return worst if worst is not None else NOT_MEASURED
