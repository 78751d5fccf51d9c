"""Voxel structure [thesis Ch. 3 §2.1, eqs 3.1–3.4]: the bounding box split into k_x × k_y × k_z voxels, k = 2^r.

The thesis builds it by recursive splitting; the final grid is the same as binning every point at the finest
level, so we bin once (O(N): one integer key per point, one argsort) and keep the occupied voxels in CSR form
(``order`` = point indices sorted by voxel, ``offsets`` into it). ``auto`` picks (r, s, t) independently per axis
so voxels stay near-cubic and hold ~30–60 points on average (the density study of Ch. 4 §2). The optional offset
vector γ ("the need of offsetting") shifts the grid so that given nominal plane positions fall mid-voxel.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from freecad_voxinspect.common.arrays import bounds
from freecad_voxinspect.common.errors import InputError

MAX_LEVEL = 10  # at most 2^10 voxels along an axis (keys stay far inside int64)
DENSE_LOOKUP_CELLS = 2 ** 22  # grids up to this many cells keep a dense cell → voxel index for lookups
MAX_AUTO_VOXELS = 55_000  # auto: beyond ~2.5·10^6 points voxels grow instead of multiplying (see auto_shape)

# The 13 "forward" neighbour offsets: with their negatives they are the 26-neighbourhood.
_FORWARD = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                     if (i, j, k) > (0, 0, 0)], dtype=np.int64)


@dataclass(frozen=True)
class VoxelGrid:
    """Occupied voxels of a regular grid over the cloud, in CSR form (arrays indexed by occupied voxel)."""

    origin: np.ndarray      # (3,) corner of voxel (0, 0, 0)
    size: np.ndarray        # (3,) voxel lengths (eq 3.1)
    shape: tuple            # (kx, ky, kz), each a power of two
    gamma: np.ndarray       # (3,) offset vector γ applied to the grid
    keys: np.ndarray        # (V,) sorted linear keys (i·ky + j)·kz + k of occupied voxels
    offsets: np.ndarray     # (V+1,) CSR offsets into ``order``
    order: np.ndarray       # (N,) point indices sorted by voxel
    point_voxel: np.ndarray  # (N,) occupied-voxel index of every point (input order)

    @property
    def counts(self) -> np.ndarray:
        """Points per occupied voxel."""
        return np.diff(self.offsets)

    @property
    def resolution(self) -> tuple:
        """(r, s, t) with k = 2^r per axis."""
        return tuple(int(np.log2(k)) for k in self.shape)

    def coords(self, voxels: np.ndarray | None = None) -> np.ndarray:
        """Integer (i, j, k) of occupied voxels."""
        keys = self.keys if voxels is None else self.keys[voxels]
        _, ky, kz = self.shape
        return np.column_stack([keys // (ky * kz), (keys // kz) % ky, keys % kz])

    def centres(self, voxels: np.ndarray | None = None) -> np.ndarray:
        """Geometric centres of occupied voxels."""
        return self.origin + (self.coords(voxels) + 0.5) * self.size

    def points_of(self, voxel: int) -> np.ndarray:
        """Indices of the points in one occupied voxel."""
        return self.order[self.offsets[voxel]:self.offsets[voxel + 1]]

    def lookup(self, ijk: np.ndarray) -> np.ndarray:
        """Occupied-voxel index of integer coordinates (M, 3), -1 where empty or outside the grid."""
        ijk = np.asarray(ijk, dtype=np.int64)
        kx, ky, kz = self.shape
        inside = ((ijk[:, 0] >= 0) & (ijk[:, 0] < kx) & (ijk[:, 1] >= 0) & (ijk[:, 1] < ky)
                  & (ijk[:, 2] >= 0) & (ijk[:, 2] < kz))
        keys = (ijk[:, 0] * ky + ijk[:, 1]) * kz + ijk[:, 2]
        dense = self._dense_index
        if dense is not None:
            return np.where(inside, dense[np.where(inside, keys, 0)], -1)
        pos = np.searchsorted(self.keys, keys)
        pos = np.minimum(pos, len(self.keys) - 1)
        found = inside & (self.keys[pos] == keys)
        return np.where(found, pos, -1)

    @cached_property
    def _dense_index(self) -> np.ndarray | None:
        """Occupied-voxel index of every grid cell (-1 empty) when the grid is small enough (≤ 2^22 cells):
        lookups become one gather instead of a binary search."""
        if int(np.prod(self.shape)) > DENSE_LOOKUP_CELLS:
            return None
        dense = np.full(int(np.prod(self.shape)), -1, dtype=np.int32)
        dense[self.keys] = np.arange(len(self.keys), dtype=np.int32)
        return dense

    def adjacency(self, voxels: np.ndarray | None = None) -> np.ndarray:
        """Pairs (a, b), a < b, of 26-adjacent occupied voxels (restricted to ``voxels`` if given)."""
        subset = np.arange(len(self.keys)) if voxels is None else np.asarray(voxels, dtype=np.int64)
        if len(subset) == 0:
            return np.zeros((0, 2), dtype=np.int64)
        member = np.zeros(len(self.keys), dtype=bool)
        member[subset] = True
        ijk = self.coords(subset)
        pairs = []
        for off in _FORWARD:
            nb = self.lookup(ijk + off)
            ok = nb >= 0
            ok[ok] = member[nb[ok]]
            if ok.any():
                pairs.append(np.column_stack([subset[ok], nb[ok]]))
        if not pairs:
            return np.zeros((0, 2), dtype=np.int64)
        pairs = np.vstack(pairs)
        return np.sort(pairs, axis=1)

    def histogram(self, bins: int = 30) -> tuple:
        """Histogram (counts, edges) of points per occupied voxel, for the GUI."""
        return np.histogram(self.counts, bins=bins)

    @property
    def occupancy(self) -> float:
        """Fraction of the grid's voxels that hold points."""
        return len(self.keys) / float(np.prod(self.shape))


def stable_order(keys: np.ndarray) -> np.ndarray:
    """``np.argsort(keys, kind="stable")`` for non-negative integer keys, in O(N): LSD radix sort by 16-bit
    digits (numpy sorts 16-bit integers with a radix sort), instead of an O(N log N) merge sort."""
    keys = np.asarray(keys)
    if len(keys) == 0:
        return np.zeros(0, dtype=np.int64)
    top = int(keys.max())
    if top < 0 or int(keys.min()) < 0:
        return np.argsort(keys, kind="stable")
    order = np.argsort((keys & 0xFFFF).astype(np.uint16), kind="stable")
    shift = 16
    while top >> shift:
        digit = ((keys[order] >> shift) & 0xFFFF).astype(np.uint16)
        order = order[np.argsort(digit, kind="stable")]
        shift += 16
    return order


def parse_voxels(spec: str | tuple | None) -> str | tuple:
    """``"auto"``/None or ``"32x16x8"``/(32, 16, 8) → ``"auto"`` or a tuple of powers of two."""
    if spec is None or (isinstance(spec, str) and spec.strip().lower() == "auto"):
        return "auto"
    if isinstance(spec, str):
        m = re.fullmatch(r"\s*(\d+)\s*[xX×,]\s*(\d+)\s*[xX×,]\s*(\d+)\s*", spec)
        if not m:
            raise InputError(f"voxel resolution '{spec}' is neither 'auto' nor KXxKYxKZ (e.g. 32x16x8)",
                             field="voxels")
        spec = tuple(int(g) for g in m.groups())
    shape = tuple(int(k) for k in spec)
    if len(shape) != 3 or any(k < 1 or k & (k - 1) or k > 2 ** MAX_LEVEL for k in shape):
        raise InputError(f"voxel counts {shape} must be three powers of two between 1 and {2 ** MAX_LEVEL}",
                         field="voxels")
    return shape


def auto_shape(points: np.ndarray, target: float = 45.0, seed: int = 0) -> tuple:
    """Powers of two per axis giving near-cubic voxels with ~``target`` points per occupied voxel.

    The thesis' 30–60 points per voxel hold up to ~2.5·10^6 points; denser scans keep about
    ``MAX_AUTO_VOXELS`` occupied voxels instead: a voxel far smaller than the features makes cylinders look
    like flat strips and costs time without gaining accuracy (10^7-point flange: mean IoU 0.962 → 0.994)."""
    target = max(target, len(points) / MAX_AUTO_VOXELS)
    lo, hi = bounds(points)
    extent = np.maximum(hi - lo, 1e-9)
    n = len(points)
    rng = np.random.default_rng(seed)
    sub = points if n <= 100_000 else points[rng.choice(n, 100_000, replace=False)]

    def occupied(edge: float) -> int:
        keys = np.floor((sub - lo) / edge).astype(np.int64)
        return len(np.unique((keys[:, 0] * 2_000_003 + keys[:, 1]) * 2_000_003 + keys[:, 2]))

    # A scan is a surface: occupied voxels ≈ area / edge². Measure the area where the subsample is dense
    # (15–40 points per voxel), then pick the edge that gives ``target`` points per voxel for all N points.
    edge = float(extent.max()) / 16
    for _ in range(40):
        mean_sub = len(sub) / occupied(edge)
        if mean_sub > 40:
            edge /= 1.5
        elif mean_sub < 15:
            edge *= 1.5
        else:
            break
    area = occupied(edge) * edge ** 2
    edge = float(np.sqrt(target * area / n))
    levels = np.clip(np.round(np.log2(extent / edge)), 0, MAX_LEVEL).astype(int)
    return tuple(int(2 ** r) for r in levels)


def gamma_for_planes(lo: np.ndarray, extent: np.ndarray, shape: tuple, positions: list) -> np.ndarray:
    """Offset γ per axis that puts the given plane positions (per-axis lists, mm) as close to mid-voxel as
    possible, knowing that γ also enlarges the voxels (size = (extent + γ) / k): a 1-D search over γ."""
    gamma = np.zeros(3)
    for axis in range(3):
        pos = np.asarray(positions[axis] if axis < len(positions) else [], dtype=np.float64)
        if pos.size == 0:
            continue
        k = shape[axis]
        cand = np.linspace(0.0, 2 * extent[axis] / k, 4001)[:-1]  # up to two voxels of enlargement
        size = (extent[axis] + cand) / k
        phase = ((pos[None, :] - lo[axis] + cand[:, None]) / size[:, None]) % 1.0
        cost = np.abs(phase - 0.5).max(axis=1)  # the worst plane decides
        gamma[axis] = cand[int(np.argmin(cost))]
    return gamma


def voxelize(points: np.ndarray, voxels: str | tuple | None = "auto", gamma: np.ndarray | None = None,
             plane_positions: list | None = None, target: float = 45.0) -> VoxelGrid:
    """Bin the cloud into the voxel structure; ``plane_positions`` (per-axis lists) derive γ if given."""
    points = np.asarray(points, dtype=np.float64)
    spec = parse_voxels(voxels)
    shape = auto_shape(points, target) if spec == "auto" else spec
    lo, hi = bounds(points)
    extent = np.maximum(hi - lo, 1e-9)
    k = np.array(shape, dtype=np.float64)
    size = extent / k
    if plane_positions is not None and gamma is None:
        gamma = gamma_for_planes(lo, extent, shape, plane_positions)
    gamma = np.zeros(3) if gamma is None else np.asarray(gamma, dtype=np.float64)
    if np.any(gamma):
        size = (extent + gamma) / k  # the structure is enlarged by γ so it still covers the cloud
    origin = lo - gamma
    inv = 1.0 / size
    clamp_low = bool(np.any(gamma < 0))
    cols = []
    for a in range(3):  # per coordinate: no (N, 3) temporaries
        c = ((points[:, a] - origin[a]) * inv[a]).astype(np.int64)  # ≥ 0 when γ ≥ 0: truncation is the floor
        if clamp_low:
            np.maximum(c, 0, out=c)
        np.minimum(c, shape[a] - 1, out=c)  # the points on the far faces of the box
        cols.append(c)
    kx, ky, kz = shape
    key = cols[0] * ky
    key += cols[1]
    key *= kz
    key += cols[2]
    del cols
    order = stable_order(key)
    sorted_keys = key[order]
    starts = np.flatnonzero(np.r_[True, sorted_keys[1:] != sorted_keys[:-1]])
    keys = sorted_keys[starts]
    offsets = np.r_[starts, len(points)].astype(np.int64)
    point_voxel = np.empty(len(points), dtype=np.int32)
    point_voxel[order] = np.repeat(np.arange(len(keys), dtype=np.int32), np.diff(offsets))
    return VoxelGrid(origin, size, tuple(int(s) for s in shape), gamma, keys, offsets, order, point_voxel)
