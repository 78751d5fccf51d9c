"""Noise filter for zone evaluations (form, orientation, inscribed/circumscribed sizes).

Why: a zone width is the difference of two *extremes*. On raw scan points the probing noise dominates
it — N Gaussian points with σ = 4 µm span ≈ 2σ·√(2 ln N) ≈ 30 µm on a perfect plane. ISO 12781-2,
12181-2, 12780-2 and 12180-2 therefore evaluate form on a low-pass filtered extracted feature; this
module is that filter, for scattered points over a 1-D or 2-D parameter domain (plane: in-plane
coordinates; cylinder: arc length R·θ — periodic when the face is seen all round — and axial z).

What, applied to the residuals r (normal deviations from the least-squares feature):

1. trend — a least-squares polynomial of low total degree (Legendre in bounded coordinates, Fourier in
   periodic ones): captures bows, twists, tapers, ovality without bias, also at the boundary;
2. local — a Gaussian normalised convolution of the trend residuals on a grid (O(N)); its width s is
   chosen from the local point density so that about n_eff = clip(√N, 32, 1000) points fall under the
   kernel, making the filter consistent (s → 0 and noise σ/√n_eff → 0 as N grows). It keeps local
   features such as sink marks (widths ≳ 2 s);
3. soft threshold — the local term is shrunk by 3× its own noise so that pure noise contributes ~nothing
   while real features survive (shrunk by that small amount, which the uncertainty model covers);
4. isolated outliers — points whose deviation from trend + local exceeds k·σ (σ robust, 1.4826·MAD;
   k = max(5, √(2 ln N) + 1.5), above what Gaussian noise reaches for that N) are dropped and the filter
   is refitted (3 rounds). A cluster of deviating points wide enough to move the local term is surface,
   not an outlier.

Everything is computed in intrinsic coordinates centred on the data, so a rigid motion of the points
changes nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.polynomial import legendre
from scipy import ndimage
from scipy.spatial import cKDTree

from freecad_voxinspect.common.arrays import mad_scale

MIN_POINTS = 60
MAX_CELLS = 4_000_000


@dataclass(frozen=True)
class SurfaceFilter:
    """Filtered residual per input point, the inlier mask and the noise figures the uncertainty model needs."""

    filtered: np.ndarray
    inliers: np.ndarray
    sigma: float
    local_sigma: float
    n_eff: float
    bandwidth: float
    cells: float
    method: str

    @property
    def outliers(self) -> int:
        return int(np.count_nonzero(~self.inliers))


def outlier_k(n: int) -> float:
    """Outlier threshold in robust standard deviations for ``n`` points."""
    return max(5.0, math.sqrt(2.0 * math.log(max(n, 2))) + 1.5)


def robust_sigma(r: np.ndarray) -> float:
    """1.4826·MAD, floored at 1e-7 mm so that noise-free data keeps all its points."""
    if len(r) == 0:
        return 1e-7
    return max(mad_scale(r), 1e-7)


def filter_residuals(coords: np.ndarray, r: np.ndarray, periods: tuple = (), degree: int = 4) -> SurfaceFilter:
    """Filter residuals ``r`` (N,) over parameter coordinates ``coords`` (N,d) in mm; ``periods[k]`` is the
    period (mm) of coordinate k or None."""
    coords = np.asarray(coords, dtype=np.float64)
    if coords.ndim == 1:
        coords = coords[:, None]
    r = np.asarray(r, dtype=np.float64)
    n, d = coords.shape
    periods = tuple(periods) + (None,) * (d - len(periods))
    if n < MIN_POINTS:
        sig = robust_sigma(r - np.median(r))
        keep = np.abs(r - np.median(r)) <= outlier_k(n) * sig if n >= 8 else np.ones(n, bool)
        rms = float(np.std(r[keep])) if keep.any() else 0.0
        return SurfaceFilter(r.copy(), keep, rms, rms, 1.0, 0.0, float(n), "none (too few points)")

    n_eff = float(np.clip(math.sqrt(n), 32.0, 1000.0))
    s = _bandwidth(coords, n_eff, periods)
    basis = _trend_basis(coords, periods, degree, n)
    grid = _Grid(coords, s, periods)
    keep = np.ones(n, bool)
    for _ in range(4):
        beta = _least_squares(basis, r, keep)
        e = r - basis @ beta
        local, noise_ratio = grid.smooth(e, keep)
        eps = e - local
        sigma = robust_sigma(eps[keep])
        new = np.abs(eps - np.median(eps[keep])) <= outlier_k(int(keep.sum())) * sigma
        if np.array_equal(new, keep):
            break
        keep = new
    thr = 3.0 * sigma * noise_ratio
    shrunk = np.sign(local) * np.maximum(np.abs(local) - thr, 0.0)
    filtered = basis @ beta + shrunk
    local_sigma = float(sigma * np.median(noise_ratio[keep]))
    cells = max(keep.sum() / n_eff, 2.0)
    return SurfaceFilter(filtered, keep, float(sigma), local_sigma, n_eff, float(s), float(cells),
                         f"trend(deg {degree}) + gaussian(s={s:.4g} mm) + soft threshold")


def _least_squares(basis: np.ndarray, r: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Coefficients of the trend on the kept rows, by the normal equations (the Legendre/Fourier basis is well
    conditioned; 5–10× faster than an SVD-based lstsq on 10^5 rows), falling back to lstsq if singular."""
    b = basis[keep]
    gram = b.T @ b
    try:
        beta = np.linalg.solve(gram, b.T @ r[keep])
        if np.all(np.isfinite(beta)) and np.linalg.cond(gram) < 1e12:
            return beta
    except np.linalg.LinAlgError:
        pass
    return np.linalg.lstsq(b, r[keep], rcond=None)[0]


def _bandwidth(coords: np.ndarray, n_eff: float, periods: tuple) -> float:
    """Gaussian width s (mm) holding ≈ n_eff points, from the median k-NN distance on a strided subsample."""
    n, d = coords.shape
    stride = max(1, n // 4000)
    sub = coords[::stride]
    k = 8
    dist, _ = cKDTree(sub).query(sub, k=k + 1)
    rk = float(np.median(dist[:, -1]))
    span = np.ptp(coords, axis=0)
    if rk <= 0:
        return float(max(span.max(), 1e-6) / 10)
    if d == 1:
        rho = k / (2 * rk) * (n / len(sub))
        s = n_eff / (2 * math.sqrt(math.pi) * rho)
    else:
        rho = k / (math.pi * rk * rk) * (n / len(sub))
        s = math.sqrt(n_eff / (4 * math.pi * rho))
    return float(max(s, 1e-6))


def _trend_basis(coords: np.ndarray, periods: tuple, degree: int, n: int) -> np.ndarray:
    """Tensor basis of total degree ≤ ``degree`` (reduced until it has ≤ n/20 terms)."""
    d = coords.shape[1]
    while True:
        per_dim = []
        for k in range(d):
            x = coords[:, k]
            if periods[k]:
                phi = 2 * np.pi * x / periods[k]
                funcs = [(np.ones_like(x), 0)]
                for h in range(1, degree + 1):
                    funcs += [(np.cos(h * phi), h), (np.sin(h * phi), h)]
            else:
                mid, half = (x.max() + x.min()) / 2, max((x.max() - x.min()) / 2, 1e-12)
                v = legendre.legvander((x - mid) / half, degree)
                funcs = [(v[:, j], j) for j in range(degree + 1)]
            per_dim.append(funcs)
        cols = [(np.ones(n), 0)]
        for funcs in per_dim:
            cols = [(c * f, o + p) for c, o in cols for f, p in funcs if o + p <= degree]
        if len(cols) <= max(n / 20, 1) or degree == 0:
            return np.column_stack([c for c, _ in cols])
        degree -= 1


class _Grid:
    """Cells of width s/2 over the parameter domain (centred on 0, wrapped in periodic coordinates)."""

    def __init__(self, coords: np.ndarray, s: float, periods: tuple):
        n, d = coords.shape
        c = s / 2
        span = np.ptp(coords, axis=0)
        while np.prod([(periods[k] or span[k]) / c + 1 for k in range(d)]) > MAX_CELLS:
            c *= 1.5
        idx, shape, sig, modes = [], [], [], []
        for k in range(d):
            x = coords[:, k]
            if periods[k]:
                m = max(int(round(periods[k] / c)), 1)
                ck = periods[k] / m
                i = np.floor(np.mod(x, periods[k]) / ck).astype(np.int64) % m
                modes.append("wrap")
            else:
                ck = c
                i = np.rint(x / ck).astype(np.int64)
                i -= i.min()
                m = int(i.max()) + 1
                modes.append("constant")
            idx.append(i)
            shape.append(m)
            sig.append(s / ck)
        self.flat = np.ravel_multi_index(idx, shape)
        self.shape, self.sig, self.modes = tuple(shape), np.array(sig), modes

    def _blur(self, a: np.ndarray, sig) -> np.ndarray:
        return ndimage.gaussian_filter(a, sig, mode=self.modes, truncate=3.0)

    def smooth(self, values: np.ndarray, mask: np.ndarray) -> tuple:
        """Normalised-convolution mean of ``values[mask]`` at every point's cell, and the ratio
        (std of that mean)/(std of one value)."""
        size = int(np.prod(self.shape))
        f = self.flat[mask]
        s_sum = np.bincount(f, weights=values[mask], minlength=size).reshape(self.shape)
        count = np.bincount(f, minlength=size).astype(np.float64).reshape(self.shape)
        w1 = self._blur(count, self.sig)
        num = self._blur(s_sum, self.sig)
        w2 = self._blur(count, self.sig / math.sqrt(2.0)) / np.prod(2 * math.sqrt(math.pi) * self.sig)
        w1p, nump, w2p = (a.ravel()[self.flat] for a in (w1, num, w2))
        ok = w1p > 1e-12
        mean = np.where(ok, nump / np.where(ok, w1p, 1.0), 0.0)
        ratio = np.where(ok, np.sqrt(np.maximum(w2p, 0.0)) / np.where(ok, w1p, 1.0), 1.0)
        return mean, np.minimum(ratio, 1.0)
