"""Multi-cavity layout: one sample per mould cavity on the table, in the same pose, on a regular grid.

All samples of an orientation share the pose so every relative pass is realised identically on each of them
(cavities stay comparable) and samples on one line share sweeps. The gap between footprints is at least the
shadow length of the tallest part at the steepest head tilt (``height · tan(tilt)``) plus the clearance, so
no sample can shadow another in any pass: a beam leaving a sample toward the scanner rises above every part
before it has travelled that far sideways. Grids of every column count and both yaws (0°/90°) are tried;
the most compact one that fits inside the table's usable area wins.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.scanplan.machine import CMM, Table
from freecad_voxinspect.scanplan.orientations import Orientation, PlanningSurface, _rot_z, _Scene


@dataclass(frozen=True)
class Placement:
    """Cavity ``cavity`` (1-based) in orientation ``orientation`` (rank): footprint centre ``position`` and
    footprint ``(xmin, ymin, xmax, ymax)`` in table coordinates (mm)."""

    cavity: int
    orientation: int
    position: tuple
    footprint: tuple


def shadow_gap(height: float, cmm: CMM = CMM(), table: Table = Table()) -> float:
    """Minimum gap between two footprints so that parts ``height`` tall never shadow each other."""
    t = math.radians(max(cmm.tilts_deg))
    return max(table.min_gap, height * math.tan(t) + cmm.clearance)


def _rotated(o: Orientation, yaw_deg: float) -> Orientation:
    if yaw_deg == 0:
        return o
    rz = _rot_z(math.radians(yaw_deg))
    fx, fy = o.footprint
    return replace(o, rotation=rz @ o.rotation, offset=rz @ o.offset, footprint=(fy, fx))


def _grid(fx: float, fy: float, n: int, gap: float, width: float, depth: float) -> list:
    """Feasible (area, rows, cols) grids of ``n`` footprints ``fx × fy`` inside ``width × depth``."""
    out = []
    for cols in range(1, n + 1):
        rows = math.ceil(n / cols)
        w = cols * fx + (cols - 1) * gap
        d = rows * fy + (rows - 1) * gap
        if w <= width + 1e-9 and d <= depth + 1e-9:
            out.append((w * d, rows, cols, w, d))
    return out


def max_cavities(o: Orientation, table: Table = Table(), cmm: CMM = CMM()) -> int:
    """How many samples of orientation ``o`` fit on the table."""
    gap = shadow_gap(o.height, cmm, table)
    width, depth = table.size[0] - 2 * table.edge_margin, table.size[1] - 2 * table.edge_margin
    best = 0
    for fx, fy in ((o.footprint[0], o.footprint[1]), (o.footprint[1], o.footprint[0])):
        cols = int((width + gap) // (fx + gap)) if fx <= width else 0
        rows = int((depth + gap) // (fy + gap)) if fy <= depth else 0
        best = max(best, cols * rows)
    return best


def layout_cavities(orientations: list, cavities: int, table: Table = Table(), cmm: CMM = CMM()) -> tuple:
    """``(orientations, placements)``: each orientation possibly turned by 90° about z to fit, and the placement
    of every cavity in every orientation. Raises InputError if the samples do not fit."""
    if not isinstance(cavities, (int, np.integer)) or cavities < 1:
        raise InputError(f"number of cavities must be a positive integer, got {cavities!r}", field="cavities")
    width, depth = table.size[0] - 2 * table.edge_margin, table.size[1] - 2 * table.edge_margin
    if width <= 0 or depth <= 0:
        raise InputError(f"table {table.size[0]:g} x {table.size[1]:g} mm leaves no usable area", field="table")
    out_o, placements = [], []
    for o in orientations:
        gap = shadow_gap(o.height, cmm, table)
        options = []
        for yaw in (0.0, 90.0):
            fx, fy = o.footprint if yaw == 0 else (o.footprint[1], o.footprint[0])
            options += [(area, rows, yaw, cols, w, d, fx, fy) for area, rows, cols, w, d in
                        _grid(fx, fy, cavities, gap, width, depth)]
        if not options:
            raise InputError(
                f"{cavities} samples in orientation {o.rank} (footprint {o.footprint[0]:.1f} x "
                f"{o.footprint[1]:.1f} mm, {gap:.1f} mm apart against shadowing) do not fit on the "
                f"{table.size[0]:g} x {table.size[1]:g} mm table; at most {max_cavities(o, table, cmm)} fit",
                field="cavities")
        _area, rows, yaw, cols, w, d, fx, fy = min(options)
        o2 = _rotated(o, yaw)
        x0 = table.size[0] / 2 - w / 2 + fx / 2
        y0 = table.size[1] / 2 - d / 2 + fy / 2
        for i in range(cavities):
            r, c = divmod(i, cols)
            x, y = x0 + c * (fx + gap), y0 + r * (fy + gap)
            placements.append(Placement(cavity=i + 1, orientation=o.rank, position=(float(x), float(y)),
                                        footprint=(float(x - fx / 2), float(y - fy / 2),
                                                   float(x + fx / 2), float(y + fy / 2))))
        out_o.append(o2)
    return out_o, placements


def positions_of(placements: list, rank: int) -> np.ndarray:
    """(K, 2) footprint centres of the cavities placed in orientation ``rank`` (cavity order)."""
    return np.array([p.position for p in sorted(placements, key=lambda p: p.cavity) if p.orientation == rank])


def placed_points(surface: PlanningSurface, o: Orientation, positions: np.ndarray) -> np.ndarray:
    """Sample points and convex-hull vertices of every placed part, table frame (obstacles for the head)."""
    try:
        hull = surface.vertices[ConvexHull(surface.vertices).vertices]
    except (QhullError, ValueError):
        hull = surface.vertices
    local = np.vstack([o.to_table(surface.points), o.to_table(hull)])
    return np.vstack([local + np.array([x, y, 0.0]) for x, y in positions])


def placement_transform(o: Orientation, placement: Placement) -> np.ndarray:
    """4×4 transform taking nominal coordinates to table coordinates for one placed cavity."""
    m = np.eye(4)
    m[:3, :3] = o.rotation
    m[:3, 3] = o.offset + np.array([placement.position[0], placement.position[1], 0.0])
    return m


def shadowed_fraction(surface: PlanningSurface, o: Orientation, positions: np.ndarray, beams: np.ndarray) -> float:
    """Fraction of the samples (all cavities, all ``beams``) whose way back to the scanner is blocked by
    *another* cavity (ray casting; 0 for a layout without shadowing)."""
    verts_local = o.to_table(surface.vertices)
    pts_local = o.to_table(surface.points)
    nrm = surface.normals @ o.rotation.T
    eps = 1e-4 * max(surface.diagonal(), 1.0)
    blocked, count = 0, 0
    for i, (xi, yi) in enumerate(positions):
        others = [j for j in range(len(positions)) if j != i]
        if not others:
            continue
        verts = np.vstack([verts_local + np.array([*positions[j], 0.0]) for j in others])
        tris = np.vstack([surface.triangles + k * len(verts_local) for k in range(len(others))])
        scene = _Scene(verts, tris)
        pts = pts_local + np.array([xi, yi, 0.0])
        for d in np.atleast_2d(beams):
            facing = nrm @ -d > 0
            hit = scene.occluded(pts[facing] + eps * nrm[facing], -d)
            blocked += int(hit.sum())
            count += int(facing.sum())
    return blocked / count if count else 0.0
