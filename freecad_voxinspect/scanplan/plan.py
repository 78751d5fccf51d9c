"""The scan planner end to end: orientations → selection → multi-cavity layout → passes → time, as one pure
function ``plan_scan`` (plain data in, a frozen ``ScanPlan`` out), and ``predict_scan`` to close the loop by
scanning the nominal virtually along the planned poses and passes.

The GUI calls the same function with a progress callback (raise ``Cancelled`` in it to stop) and may pass its
own orientation choice (``orientations=(1, 2, 4)``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.nominal.faces import Nominal
from freecad_voxinspect.common.progress import ProgressFn, null_progress, scaled
from freecad_voxinspect.scanplan.layout import layout_cavities, placed_points, positions_of
from freecad_voxinspect.scanplan.machine import CMM, LineScanner, Table
from freecad_voxinspect.scanplan.orientations import (
    Orientation,
    PlanningSurface,
    candidate_orientations,
    planning_surface,
    select_orientations,
)
from freecad_voxinspect.scanplan.passes import Pass, acquisition_time, plan_passes, safe_height


@dataclass(frozen=True, eq=False)
class ScanPlan:
    """A complete acquisition plan. ``orientations`` are all ranked candidates (rank order, the selected ones
    as placed on the table); ``order`` the ranks scanned, in scanning order. ``coverage`` is the fraction of the
    surface area acquired, ``visible`` the fraction any allowed head direction can reach in the selected
    orientations; ``time_s`` the estimated machine time."""

    part: str
    cavities: int
    orientations: tuple
    order: tuple
    layout: tuple
    passes: tuple
    coverage: float
    visible: float
    time_s: float
    z_safe: dict
    planning_s: float
    scanner: LineScanner = LineScanner()
    cmm: CMM = CMM()
    table: Table = Table()
    surface: PlanningSurface | None = field(default=None, repr=False)

    @property
    def coverage_of_visible(self) -> float:
        """Acquired area relative to the area the selected orientations can show to the laser."""
        return self.coverage / self.visible if self.visible > 0 else 0.0

    def orientation(self, rank: int) -> Orientation:
        for o in self.orientations:
            if o.rank == rank:
                return o
        raise KeyError(f"no orientation of rank {rank}")

    @property
    def selected(self) -> list:
        """The selected orientations in scanning order."""
        return [self.orientation(r) for r in self.order]

    def acquired(self) -> np.ndarray:
        """Mask of the planning samples acquired by any pass."""
        m = np.zeros(len(self.surface.points), bool)
        for p in self.passes:
            m |= p.acquired
        return m

    def face_coverage(self, nominal: Nominal) -> dict:
        """Acquired fraction of each face's area, by face name."""
        acq = self.acquired()
        out = {}
        for i, f in enumerate(nominal.faces):
            sel = self.surface.face == i
            w = self.surface.weight[sel]
            out[f.name] = float(w[acq[sel]].sum() / w.sum()) if w.sum() > 0 else 0.0
        return out


def _table(table) -> Table:
    if isinstance(table, Table):
        return table
    try:
        x, y = (float(v) for v in table)
    except (TypeError, ValueError) as exc:
        raise InputError(f"table must be (x, y) in mm, got {table!r}", field="table") from exc
    if not (x > 0 and y > 0):
        raise InputError(f"table sides must be positive, got {x:g} x {y:g}", field="table")
    return Table(size=(x, y))


def plan_scan(nominal: Nominal, cavities: int = 1, table=(500.0, 360.0), scanner: LineScanner = LineScanner(),
              cmm: CMM = CMM(), *, orientations: tuple | None = None, count: int = 3, samples: int = 8000,
              seed: int = 0, progress: ProgressFn = null_progress) -> ScanPlan:
    """Plan the acquisition of ``cavities`` samples of ``nominal``: ranked poses (≤ 7), the ``count`` selected
    ones (or the ranks in ``orientations``), their table layout, laser passes and the estimated time."""
    t0 = time.perf_counter()
    tab = _table(table)
    if not isinstance(cavities, (int, np.integer)) or isinstance(cavities, bool) or cavities < 1:
        raise InputError(f"number of cavities must be a positive integer, got {cavities!r}", field="cavities")
    progress(0.0, "sampling the surface")
    surface = planning_surface(nominal, samples, seed)
    ranked = candidate_orientations(nominal, surface, scanner, cmm, progress=scaled(progress, 0.02, 0.3))
    ranked, order = select_orientations(ranked, surface, count, orientations)
    progress(0.3, "table layout")
    chosen = [o for r in order for o in ranked if o.rank == r]
    placed, placements = layout_cavities(chosen, int(cavities), tab, cmm)
    by_rank = {o.rank: o for o in placed}
    ranked = [by_rank.get(o.rank, o) for o in ranked]
    selected = [by_rank[r] for r in order]
    pos = {o.rank: positions_of(placements, o.rank) for o in selected}
    obstacles = {o.rank: placed_points(surface, o, pos[o.rank]) for o in selected}
    passes = plan_passes(surface, selected, pos, obstacles, scanner, cmm, tab, scaled(progress, 0.32, 0.97))
    z_safe = {r: safe_height(float(obstacles[r][:, 2].max()), scanner, cmm) for r in order}
    acquired = np.zeros(len(surface.points), bool)
    for p in passes:
        acquired |= p.acquired
    visible = np.zeros(len(surface.points), bool)
    for o in selected:
        visible |= o.visible
    t = acquisition_time(passes, scanner, cmm, z_safe)
    progress(1.0, "plan ready")
    return ScanPlan(part=nominal.name, cavities=int(cavities), orientations=tuple(ranked), order=tuple(order),
                    layout=tuple(placements), passes=tuple(passes), coverage=surface.fraction(acquired),
                    visible=surface.fraction(visible), time_s=float(t), z_safe=z_safe,
                    planning_s=time.perf_counter() - t0, scanner=scanner, cmm=cmm, table=tab, surface=surface)


def pass_members(local: np.ndarray, p: Pass, scanner: LineScanner) -> np.ndarray:
    """Points (posed part frame, footprint centred) inside the field of view swept by pass ``p``."""
    s, d = p.sweep, p.direction
    c = np.cross(d, s)
    c /= np.linalg.norm(c)
    rel = local - p.start
    u = rel @ s
    return ((np.abs(rel @ c) <= scanner.fov_width / 2) & (np.abs(rel @ d) <= scanner.depth_of_field / 2)
            & (u >= 0) & (u <= float((p.end - p.start) @ s)))


def predict_scan(nominal: Nominal, plan: ScanPlan, seed: int = 0, spacing: float | None = None,
                 sigma: float = 0.004, progress: ProgressFn = null_progress) -> tuple:
    """Scan the nominal with the virtual scanner along the plan: ``(points (N, 3) in the nominal frame,
    coverage)`` — the merged cloud of every selected orientation (as after registration; Gaussian noise
    ``sigma`` along the normal) and the fraction of the surface area it covers. Each head position of a pose
    is one virtual scan; its points are kept where a pass of that head sweeps its field of view over them.
    ``spacing`` defaults to about 60 000 samples over the surface."""
    from freecad_voxinspect.cloud.virtualscan import virtual_scan

    area = float(sum(max(f.area, 0.0) for f in nominal.faces))
    if not area > 0:
        raise InputError(f"the nominal '{nominal.name}' has no surface area")
    spacing = float(np.sqrt(area / 60000.0)) if spacing is None else float(spacing)
    total = int(round(area / spacing ** 2))
    kept_p, kept_n = [], []
    jobs = []
    for o in plan.selected:
        heads = {}
        for p in plan.passes:
            if p.orientation == o.rank:
                heads.setdefault((p.tilt_deg, p.azimuth_deg), []).append(p)
        jobs += [(o, group) for group in heads.values()]
    for k, (o, group) in enumerate(jobs):
        progress(k / max(len(jobs), 1), f"virtual scan {k + 1}/{len(jobs)} (orientation {o.rank})")
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = o.rotation, o.offset
        scan = virtual_scan(nominal, spacing=spacing, directions=-group[0].direction[None, :],
                            max_incidence_deg=plan.scanner.max_incidence_deg, sigma=0.0, outlier_fraction=0.0,
                            misalign=False, seed=seed, poses=[pose])
        local = o.to_table(scan.points)
        inside = np.zeros(len(local), bool)
        for p in group:
            inside |= pass_members(local, p, plan.scanner)
        kept_p.append(scan.points[inside])
        kept_n.append(scan.normals[inside])
    if not kept_p:
        return np.zeros((0, 3)), 0.0
    pts, idx = np.unique(np.vstack(kept_p), axis=0, return_index=True)
    nrm = np.vstack(kept_n)[idx]
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(pts))
    pts, nrm = pts[order], nrm[order]
    if sigma > 0:
        pts = pts + nrm * rng.normal(0.0, sigma, (len(pts), 1))
    progress(1.0, "virtual scan done")
    return pts, min(1.0, len(pts) / max(total, 1))
