"""One rule for every numeric command-line option (and the API checks that mirror them).

``argparse`` calls the ``type=`` functions made here; a bad value becomes one line on stderr,
``voxinspect COMMAND: error: argument --edge-margin: must be ≥ 0, got -1``, and exit code 2 (see
:class:`OneLineParser`). :func:`check_number` applies the same rule to values given through the API, raising the
project's :class:`~freecad_voxinspect.common.errors.InputError`.
"""

from __future__ import annotations

import argparse
import math
from typing import Callable

from freecad_voxinspect.common.errors import InputError

SEED_MAX = 2 ** 32 - 1  # numpy, open3d and the per-cavity seeds all accept 32-bit seeds


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (``PROG: error: MESSAGE (see PROG --help)``), exit code 2."""

    def error(self, message: str):  # noqa: D401 (argparse's signature)
        text = " ".join(str(message).split())
        self.exit(2, f"{self.prog}: error: {text} (see {self.prog} --help)\n")


def _bound_text(value: float, inclusive: bool, above: bool) -> str:
    op = ("≥" if inclusive else ">") if above else ("≤" if inclusive else "<")
    return f"{op} {value:g}"


def _range_error(x: float, lo, hi, lo_incl: bool, hi_incl: bool) -> str | None:
    """None if ``x`` lies in the range, else the reason."""
    bad_lo = lo is not None and (x < lo or (x == lo and not lo_incl))
    bad_hi = hi is not None and (x > hi or (x == hi and not hi_incl))
    if not (bad_lo or bad_hi):
        return None
    if lo is not None and hi is not None:
        return (f"must be {_bound_text(lo, lo_incl, True)} and {_bound_text(hi, hi_incl, False)}, "
                f"got {x:g}")
    return f"must be {_bound_text(lo, lo_incl, True) if bad_lo else _bound_text(hi, hi_incl, False)}, got {x:g}"


def number_problem(value, *, min=None, max=None, min_inclusive: bool = True, max_inclusive: bool = True,
                   integer: bool = False) -> str | None:
    """Why ``value`` is not an acceptable number in the range (None if it is)."""
    if isinstance(value, (bool, str)) or value is None:
        return f"must be a number, got {value!r}"
    try:
        x = float(value)
    except (TypeError, ValueError, OverflowError):
        return f"must be a number, got {value!r}"
    if not math.isfinite(x):
        return f"must be a finite number, got {value!r}"
    if integer and x != int(x):
        return f"must be a whole number, got {value!r}"
    return _range_error(x, min, max, min_inclusive, max_inclusive)


def check_number(value, name: str, **limits) -> float:
    """``value`` as a float if finite and within ``limits`` (see :func:`number_problem`), else InputError naming
    ``name`` (e.g. ``instrument``)."""
    why = number_problem(value, **limits)
    if why:
        raise InputError(why, field=name)
    return float(value)


def finite_float(min: float | None = None, max: float | None = None, *, min_inclusive: bool = True,
                 max_inclusive: bool = True) -> Callable[[str], float]:
    """argparse ``type=``: a finite float in [min, max] (bounds optional, exclusive on request)."""

    def parse(text: str) -> float:
        try:
            x = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        why = number_problem(x, min=min, max=max, min_inclusive=min_inclusive, max_inclusive=max_inclusive)
        if why:
            raise argparse.ArgumentTypeError(why if math.isfinite(x) else f"must be a finite number, got {text!r}")
        return x

    parse.__name__ = "number"
    return parse


def int_range(min: int | None = None, max: int | None = None) -> Callable[[str], int]:
    """argparse ``type=``: a whole number in [min, max]."""

    def parse(text: str) -> int:
        try:
            x = int(text.strip().replace("_", ""), 10)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a whole number: {text!r}") from None
        if (min is not None and x < min) or (max is not None and x > max):
            if min is not None and max is not None:
                raise argparse.ArgumentTypeError(f"must be between {min} and {max}, got {x}")
            raise argparse.ArgumentTypeError(f"must be ≥ {min}, got {x}" if min is not None else
                                             f"must be ≤ {max}, got {x}")
        return x

    parse.__name__ = "whole number"
    return parse


def positive_int(max: int | None = None) -> Callable[[str], int]:
    """argparse ``type=``: a whole number ≥ 1 (≤ max)."""
    return int_range(1, max)


seed = int_range(0, SEED_MAX)
"""argparse ``type=`` of every ``--seed``: 0 … 2³²−1."""


def voxels(text: str):
    """argparse ``type=`` of ``--voxels``: ``auto`` or KXxKYxKZ powers of two (kept as the text given)."""
    from freecad_voxinspect.segment.voxel import parse_voxels

    try:
        parse_voxels(text)
    except InputError as exc:
        raise argparse.ArgumentTypeError(str(exc).split(": ", 1)[-1]) from None
    return text
