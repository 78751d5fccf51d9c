"""Expanded measurement uncertainty U (k = 2), GUM-style, from two independent contributions.

Model (all lengths mm):

* ``u_fit`` — the standard uncertainty of the estimate from the scan itself. For least-squares quantities
  (distance, diameter, angle, axis position) it is the standard error of the fitted parameter,
  σ²·(JᵀJ)⁻¹ with σ the residual standard deviation: it falls like 1/√N and grows for partial arcs or
  short faces. For zone quantities (flatness, roundness, orientation and form zones: extreme values of
  the noise-filtered surface, see ``filtering.py``) it is the spread of the two extremes of a field whose
  noise is ``σ_local`` (the smoother's noise, ≈ σ/√n_eff) over ``m`` independent cells:
  u = √2 · σ_local · √(2 ln m) — the Gumbel location of a Gaussian maximum, which also bounds the
  bias left by the filter's soft threshold (3 σ_local per extreme).
* ``instrument`` — the scanner's own expanded uncertainty (k = 2), systematic and therefore not reduced by
  averaging points: default 3.9 µm, the accuracy of the thesis' Nikon LC15Dx laser (Chapter 1).

U = k · √(u_fit² + (instrument / 2)²) with k = 2, i.e. √((2 u_fit)² + instrument²): U never falls below
the instrument term and tends to it as the number of points grows. Angles convert the instrument term
over the lever arm of the shorter face (U_angle = instrument / L in radians).
"""

from __future__ import annotations

import math

from freecad_voxinspect.common.vocabulary import INSTRUMENT_U  # noqa: F401  (the default, defined once there)

K = 2.0


def expanded(u_fit: float, instrument: float = INSTRUMENT_U, k: float = K) -> float:
    """U = k·√(u_fit² + (instrument/k)²): the fit's standard uncertainty combined with the instrument term."""
    u_fit = float(u_fit) if u_fit is not None and math.isfinite(u_fit) else 0.0
    return float(k * math.hypot(u_fit, instrument / k))


def mean_u(sigma: float, n: int) -> float:
    """Standard uncertainty of a mean of ``n`` points with residual standard deviation ``sigma``."""
    return float(sigma / math.sqrt(max(n, 1)))


def zone_u(local_sigma: float, cells: float) -> float:
    """Standard uncertainty of a zone width (difference of two extremes of a field with noise
    ``local_sigma`` over ``cells`` independent cells)."""
    m = max(float(cells), 2.0)
    return float(math.sqrt(2.0) * local_sigma * math.sqrt(2.0 * math.log(m)))


def angle_instrument(instrument: float, lever: float) -> float:
    """The instrument term as an angle (radians) over a lever arm ``lever`` (mm)."""
    return float(instrument / max(lever, 1e-9))
