"""Iterative threshold on the variance histogram [thesis Ch. 3 §2.2, Figs 21–22].

Planar voxels populate the first bins of the histogram of local-fit variances; curved and edge voxels spread
to the right. The thesis refines the first-guess bin count until the edge of the minimum-variance population
stops moving. Here, for b = b0, 2·b0, 3·b0, … bins over [min, 99th percentile] (robust to a few huge edge
variances), the planar population is the run of bins from the first one while the count stays above 2 % of the
modal bin; the threshold T(b) is the upper edge of that run. The iteration stops when T(b) converges (relative
change < 2 %, the "derivative" of the minimum bin vanishing) or after 50 refinements.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Threshold:
    """The converged threshold, the final bin count, and the histogram it was read from."""

    value: float
    bins: int
    counts: np.ndarray
    edges: np.ndarray
    history: tuple  # (bins, threshold) per iteration


def iterative_threshold(values: np.ndarray, first_bins: int = 20, tolerance: float = 0.02,
                        max_iterations: int = 50, floor_fraction: float = 0.02) -> Threshold:
    """Threshold separating the low-variance (planar) population of ``values`` from the rest."""
    values = np.asarray(values, dtype=np.float64)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return Threshold(0.0, first_bins, np.zeros(first_bins, int), np.linspace(0, 1, first_bins + 1), ())
    lo = float(values.min())
    hi = float(np.percentile(values, 99.0))
    if hi <= lo:
        hi = float(values.max()) if values.max() > lo else lo + 1e-12
    history, previous = [], None
    for it in range(1, max_iterations + 1):
        bins = first_bins * it
        counts, edges = np.histogram(values, bins=bins, range=(lo, hi))
        mode = int(np.argmax(counts[: max(1, bins // 2)]))  # the planar mode lies in the lower half
        floor = max(1.0, floor_fraction * counts[mode])
        end = mode
        while end + 1 < bins and counts[end + 1] >= floor:
            end += 1
        current = float(edges[end + 1])
        history.append((bins, current))
        if previous is not None and abs(current - previous) <= tolerance * max(previous, 1e-300):
            break
        previous = current
    return Threshold(current, bins, counts, edges, tuple(history))
