"""The scan plan in the FreeCAD document: the scriptable layer under the scan-planning task panel.

Design: the planner itself is the pure core (:mod:`freecad_voxinspect.scanplan`); this module only converts a
part object into a ``Nominal``, writes what the plan means into the document and renders the panel's figures.
Every document change is one transaction (one Undo): a "Scan plan" group per part (replaced on re-planning)
with one sub-group per selected orientation holding a ``Part::Feature`` per laser pass, drawn in the part's own
frame (the laser sheet from the scanner side down to the TCP path, with an arrowhead in the sweep direction),
and the predicted cloud of the virtual scanner as a scan the Segment/Inspect commands accept. Headless-safe:
view properties are set only when a GUI exists. Figures (pose thumbnails, table layouts) are matplotlib Agg
PNG bytes, so the GUI turns them into pixmaps and the tests can check them without Qt.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.workbench.app import import_freecad, transaction
from freecad_voxinspect.nominal.faces import Nominal
from freecad_voxinspect.common.progress import ProgressFn, null_progress, scaled
from freecad_voxinspect.scanplan import (  # noqa: F401 (LinkError: what send_plan raises, for the panel)
    DmeSimulator,
    LinkError,
    ScanPlan,
    dme_program,
    plan_scan,
    plan_summary,
    plan_to_dict,
    predict_scan,
    send_program,
    write_plan_json,
    write_program,
)

GROUP_TYPE = "ScanPlan"
PASS_TYPE = "ScanPass"
PREDICTED_TYPE = "Scan"  # the predicted cloud is a scan for Segment/Inspect (see importer.SCAN_TYPE)
MAX_DISPLAY = 200_000
# colour of the k-th orientation in scanning order (matplotlib tab10): 3D passes, layout view, thumbnails
PALETTE = ((0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.4, 0.74),
           (0.55, 0.34, 0.29), (0.89, 0.47, 0.76))


def orientation_color(plan: ScanPlan, rank: int) -> tuple:
    """RGB of an orientation: by its place in the scanning order (grey if not selected)."""
    if rank in plan.order:
        return PALETTE[plan.order.index(rank) % len(PALETTE)]
    return (0.55, 0.58, 0.62)


# ----------------------------------------------------------------------------------------- planning
def nominal_of(part_obj) -> Nominal:
    """The nominal model of a part object (its shape with its placement: document coordinates)."""
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape

    shape = getattr(part_obj, "Shape", None)
    if shape is None or not shape.Faces:
        raise InputError(f"{getattr(part_obj, 'Label', part_obj)} has no faces to scan", field="part")
    return nominal_from_shape(shape, part_obj.Label)


def make_plan(doc, part_obj, cavities: int = 1, table=(500.0, 360.0), *, orientations: tuple | None = None,
              count: int = 3, samples: int = 8000, seed: int = 0, nominal: Nominal | None = None,
              progress: ProgressFn = null_progress) -> tuple:
    """Plan the scan of ``part_obj`` (``plan_scan``) and draw it into ``doc`` (:func:`draw_passes`):
    returns ``(ScanPlan, group)``; nothing is written when planning fails or is cancelled."""
    progress(0.0, "nominal model")
    nominal = nominal if nominal is not None else nominal_of(part_obj)
    plan = plan_scan(nominal, cavities, table, orientations=orientations, count=count, samples=samples, seed=seed,
                     progress=scaled(progress, 0.02, 0.95))
    progress(0.96, "drawing the passes")
    group = draw_passes(doc, plan, part_obj)
    progress(1.0, "plan ready")
    return plan, group


def plan_groups(doc, part_obj=None) -> list:
    """The "Scan plan" groups of a document (of one part when given)."""
    out = []
    for obj in doc.Objects:
        if getattr(obj, "VoxInspectType", None) == GROUP_TYPE:
            if part_obj is None or getattr(obj, "Part", None) == part_obj:
                out.append(obj)
    return out


def _vec(p):
    FreeCAD = import_freecad()
    return FreeCAD.Vector(*(float(c) for c in p))


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.linalg.norm(v))
    return v / n if n > 0 else v


def pass_geometry(plan: ScanPlan, p) -> dict:
    """A pass in the nominal (document) frame: TCP start/end, beam direction, sweep direction."""
    o = plan.orientation(p.orientation)
    to_nom = lambda x: (np.asarray(x, float) - o.offset) @ o.rotation  # noqa: E731 (inverse of o.to_table)
    return {"start": to_nom(p.start), "end": to_nom(p.end), "direction": _unit(np.asarray(p.direction) @ o.rotation),
            "sweep": _unit(np.asarray(p.sweep) @ o.rotation)}


def pass_shape(plan: ScanPlan, p, beam_length: float | None = None):
    """``Part.Shape`` of a pass: the laser sheet (a quad from the scanner side to the TCP path), the TCP path
    and an arrowhead at its end pointing in the sweep direction."""
    import_freecad()
    import Part

    g = pass_geometry(plan, p)
    diag = plan.surface.diagonal() if plan.surface is not None else 50.0
    length = beam_length if beam_length is not None else min(plan.scanner.stand_off, max(0.4 * diag, 5.0))
    a, b, d, s = g["start"], g["end"], g["direction"], g["sweep"]
    ha, hb = a - d * length, b - d * length
    parts = []
    if np.linalg.norm(b - a) > 1e-6:
        parts.append(Part.Face(Part.makePolygon([_vec(a), _vec(b), _vec(hb), _vec(ha), _vec(a)])))
        parts.append(Part.LineSegment(_vec(a), _vec(b)).toShape())
        size = max(0.03 * diag, 0.5)
        parts.append(Part.makeCone(size, 0.0, 2.5 * size, _vec(b), _vec(s)))
    else:
        parts.append(Part.LineSegment(_vec(ha), _vec(a)).toShape())
    return Part.Compound(parts)


def _add(obj, kind: str, name: str, value, doc: str = "") -> None:
    obj.addProperty(kind, name, "Scan plan", doc)
    setattr(obj, name, value)
    obj.setEditorMode(name, 1)


def _remove_tree(doc, obj) -> None:
    for child in list(getattr(obj, "Group", [])):
        _remove_tree(doc, child)
    doc.removeObject(obj.Name)


def draw_passes(doc, plan: ScanPlan, part_obj=None, *, label: str | None = None):
    """Write the plan into ``doc`` in ONE transaction (one Undo): a "Scan plan" group (replacing an earlier one
    of the same part) with a sub-group per selected orientation and a ``Part::Feature`` per pass; returns it."""
    with transaction(doc, "VoxInspect: scan plan"):
        for old in plan_groups(doc, part_obj):
            _remove_tree(doc, old)
        group = doc.addObject("App::DocumentObjectGroup", "VoxInspectScanPlan")
        group.Label = label or f"Scan plan {plan.part} ({plan.cavities} cavit{'y' if plan.cavities == 1 else 'ies'})"
        _add(group, "App::PropertyString", "VoxInspectType", GROUP_TYPE, "kind of VoxInspect object")
        group.addProperty("App::PropertyLink", "Part", "Scan plan", "the planned part")
        group.Part = part_obj
        for kind, name, value in (("App::PropertyInteger", "Cavities", plan.cavities),
                                  ("App::PropertyFloat", "TableX", float(plan.table.size[0])),
                                  ("App::PropertyFloat", "TableY", float(plan.table.size[1])),
                                  ("App::PropertyIntegerList", "Order", [int(r) for r in plan.order]),
                                  ("App::PropertyFloat", "Coverage", float(plan.coverage)),
                                  ("App::PropertyFloat", "Visible", float(plan.visible)),
                                  ("App::PropertyFloat", "TimeS", float(plan.time_s)),
                                  ("App::PropertyInteger", "PassCount", len(plan.passes)),
                                  ("App::PropertyString", "PlanJson", json.dumps(plan_to_dict(plan)))):
            _add(group, kind, name, value)
        for k, rank in enumerate(plan.order):
            o = plan.orientation(rank)
            sub = doc.addObject("App::DocumentObjectGroup", "VoxInspectOrientation")
            mine = [p for p in plan.passes if p.orientation == rank]
            sub.Label = f"Orientation {rank} (#{k + 1}, {len(mine)} passes)"
            for kind, name, value in (("App::PropertyInteger", "Rank", int(rank)),
                                      ("App::PropertyInteger", "ScanOrder", k + 1),
                                      ("App::PropertyFloat", "StabilityScore", float(o.stability)),
                                      ("App::PropertyFloat", "VisibilityScore", float(o.visibility)),
                                      ("App::PropertyFloat", "HandlingScore", float(o.handling))):
                _add(sub, kind, name, value)
            group.addObject(sub)
            color = orientation_color(plan, rank)
            for i, p in enumerate(mine, 1):
                obj = doc.addObject("Part::Feature", "ScanPass")
                obj.Label = f"Pass {rank}.{i} A{p.tilt_deg:g} B{p.azimuth_deg:g}"
                obj.Shape = pass_shape(plan, p)
                g = pass_geometry(plan, p)
                for kind, name, value in (("App::PropertyString", "VoxInspectType", PASS_TYPE),
                                          ("App::PropertyInteger", "Orientation", int(rank)),
                                          ("App::PropertyInteger", "Step", int(p.step)),
                                          ("App::PropertyFloat", "TiltDeg", float(p.tilt_deg)),
                                          ("App::PropertyFloat", "AzimuthDeg", float(p.azimuth_deg)),
                                          ("App::PropertyFloat", "Gain", float(p.gain)),
                                          ("App::PropertyInteger", "Sweeps", len(p.sweeps)),
                                          ("App::PropertyVector", "TcpStart", _vec(g["start"])),
                                          ("App::PropertyVector", "TcpEnd", _vec(g["end"])),
                                          ("App::PropertyVector", "Beam", _vec(g["direction"]))):
                    _add(obj, kind, name, value)
                sub.addObject(obj)
                _style_pass(obj, color)
        doc.recompute()
    return group


def _style_pass(obj, color: tuple) -> None:
    vo = getattr(obj, "ViewObject", None)
    if vo is None:
        return
    c = tuple(float(x) for x in color)
    vo.ShapeColor = c
    vo.LineColor = c
    vo.LineWidth = 2.0
    vo.Transparency = 55


def passes_of(group) -> list:
    """The pass objects of a plan group, in scanning order."""
    out = []
    for sub in getattr(group, "Group", []):
        out += [o for o in getattr(sub, "Group", []) if getattr(o, "VoxInspectType", None) == PASS_TYPE]
    return out


# ----------------------------------------------------------------------------------------- prediction
def predict_to_document(doc, part_obj, plan: ScanPlan, *, group=None, seed: int = 0, nominal: Nominal | None = None,
                        max_display: int = MAX_DISPLAY, progress: ProgressFn = null_progress) -> tuple:
    """Scan the part virtually along ``plan`` and add the predicted cloud (a scan for Segment/Inspect, full cloud
    kept as .npy) in one transaction, inside the plan ``group`` when given; returns ``(object, coverage)``."""
    from freecad_voxinspect.workbench.app.importer import add_cloud_object, display_subset

    nominal = nominal if nominal is not None else nominal_of(part_obj)
    points, coverage = predict_scan(nominal, plan, seed=seed, progress=scaled(progress, 0.0, 0.9))
    if len(points) == 0:
        raise InputError("the plan acquires no points (no passes): nothing to predict")
    progress(0.92, "predicted cloud into the document")
    shown = display_subset(len(points), max_display, seed)
    with transaction(doc, "VoxInspect: predicted scan"):
        props = (("App::PropertyString", "VoxInspectType", PREDICTED_TYPE),
                 ("App::PropertyString", "SourceFile", f"predicted:{plan.part}"),
                 ("App::PropertyInteger", "PointCount", len(points)),
                 ("App::PropertyInteger", "DisplayedPoints", len(shown)),
                 ("App::PropertyFloat", "ScaleToMm", 1.0),
                 ("App::PropertyFloat", "PredictedCoverage", float(coverage)),
                 ("App::PropertyIntegerList", "Orientations", [int(r) for r in plan.order]))
        obj = add_cloud_object(doc, "PredictedScan", f"Predicted scan {plan.part}", points, shown,
                               [(kind, name, value, name) for kind, name, value in props])
        if group is not None:
            group.addObject(obj)
        vo = getattr(obj, "ViewObject", None)
        if vo is not None:
            vo.ShapeColor = (0.85, 0.1, 0.45)
            vo.PointSize = 2
        doc.recompute()
    progress(1.0, f"predicted coverage {coverage:.1%}")
    return obj, float(coverage)


# ----------------------------------------------------------------------------------------- export / machine
def export_plan(plan: ScanPlan, *, json_path=None, program_path=None, summary_path=None) -> dict:
    """Write the plan as JSON, I++ DME program and/or text summary; returns ``{kind: Path}`` of what was written."""
    out = {}
    if json_path:
        out["json"] = write_plan_json(plan, json_path)
    if program_path:
        out["program"] = write_program(dme_program(plan), program_path)
    if summary_path:
        p = Path(summary_path)
        try:
            p.write_text(plan_summary(plan), encoding="utf-8")
        except OSError as exc:
            raise InputError(f"cannot write the summary: {exc.strerror}", path=p) from exc
        out["summary"] = p
    return out


def program(plan: ScanPlan):
    """The plan's I++ DME program (``dme_program``): what :func:`send_plan` sends and :func:`export_plan` writes."""
    return dme_program(plan)


def start_simulator():
    """A local I++ DME simulator, started (``DmeSimulator``): the machine of a dry run; ``close()`` it after."""
    return DmeSimulator().start()


def send_plan(plan: ScanPlan, url: str, *, start: int = 0, timeout: float = 5.0, program=None,
              progress: ProgressFn = null_progress, before_session=None):
    """Send the plan's I++ DME program to ``url`` (from command index ``start``); see ``send_program``."""
    return send_program(url, program if program is not None else dme_program(plan), start=start, timeout=timeout,
                        cmm=plan.cmm, progress=progress, before_session=before_session)


# ----------------------------------------------------------------------------------------- figures
def _figure(width: int, height: int, dpi: int = 100):
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width / dpi, height / dpi), dpi=dpi)
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def thumbnail_png(plan: ScanPlan, rank: int, width: int = 96, height: int = 72) -> bytes:
    """A small shaded picture of the part resting in orientation ``rank`` on the table (painter's algorithm)."""
    from matplotlib.collections import PolyCollection

    o = plan.orientation(rank)
    s = plan.surface
    v = o.to_table(s.vertices)
    tri = v[s.triangles]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    az, el = np.radians(-60.0), np.radians(28.0)
    eye = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])  # toward the viewer
    right = _unit(np.cross([0.0, 0.0, 1.0], eye))
    up = np.cross(eye, right)
    light = _unit(eye + 0.6 * up + 0.3 * right)
    front = n @ eye > 0
    tri, n = tri[front], n[front]
    order = np.argsort(tri.mean(axis=1) @ eye)  # farthest first
    tri, n = tri[order], n[order]
    xy = np.stack([tri @ right, tri @ up], axis=-1)
    base = np.array(orientation_color(plan, rank))
    shade = 0.35 + 0.65 * np.clip(n @ light, 0.0, 1.0)
    colors = np.clip(base[None, :] * shade[:, None] + 0.15 * (1 - shade[:, None]), 0, 1)
    fx, fy = o.footprint
    m = 0.15 * max(fx, fy)
    ground = np.array([[-fx / 2 - m, -fy / 2 - m, 0], [fx / 2 + m, -fy / 2 - m, 0], [fx / 2 + m, fy / 2 + m, 0],
                       [-fx / 2 - m, fy / 2 + m, 0]])
    g2 = np.stack([ground @ right, ground @ up], axis=-1)
    fig = _figure(width, height)
    ax = fig.add_axes([0, 0, 1, 1])
    ax.add_collection(PolyCollection([g2], facecolors=[(0.86, 0.87, 0.89)], edgecolors=[(0.6, 0.6, 0.65)],
                                     linewidths=0.5))
    ax.add_collection(PolyCollection(xy, facecolors=colors, edgecolors=colors, linewidths=0.2))
    pts = np.vstack([xy.reshape(-1, 2), g2])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    pad = 0.05 * (hi - lo).max()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="datalim")
    ax.axis("off")
    return _png(fig)


def _outline(plan: ScanPlan, rank: int) -> np.ndarray:
    """Closed xy outline (convex hull) of the part in orientation ``rank``, footprint centred on the origin."""
    from scipy.spatial import ConvexHull, QhullError

    xy = plan.orientation(rank).to_table(plan.surface.vertices)[:, :2]
    try:
        return xy[ConvexHull(xy).vertices]
    except (QhullError, ValueError):
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        return np.array([lo, [hi[0], lo[1]], hi, [lo[0], hi[1]]])


def layout_png(plan: ScanPlan, rank: int | None = None, width: int = 380, height: int = 300) -> bytes:
    """The table (mm) with the cavities placed in orientation ``rank`` (default: the first scanned): usable
    area, footprints labelled with the cavity number, part outlines and the realised sweeps."""
    from matplotlib.patches import Polygon, Rectangle

    rank = plan.order[0] if rank is None else rank
    tx, ty = plan.table.size
    margin = plan.table.edge_margin
    color = orientation_color(plan, rank)
    fig = _figure(width, height)
    ax = fig.add_subplot(111)
    ax.add_patch(Rectangle((0, 0), tx, ty, facecolor=(0.93, 0.94, 0.95), edgecolor="#1f2d3d", linewidth=1.2))
    ax.add_patch(Rectangle((margin, margin), tx - 2 * margin, ty - 2 * margin, fill=False, edgecolor="#8a96a3",
                           linewidth=0.6, linestyle="--"))
    outline = _outline(plan, rank)
    mine = [p for p in plan.layout if p.orientation == rank]
    for pl in mine:
        x0, y0, x1, y1 = pl.footprint
        ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="#1f2d3d", linewidth=0.6))
        ax.add_patch(Polygon(outline + np.asarray(pl.position), closed=True, facecolor=color, edgecolor="#1f2d3d",
                             linewidth=0.5, alpha=0.85))
        ax.text(pl.position[0], y1 + 4.0, str(pl.cavity), ha="center", va="bottom", fontsize=8, fontweight="bold",
                color="#1f2d3d")
    passes = [p for p in plan.passes if p.orientation == rank]
    for p in passes:
        for s0, s1 in p.sweeps:
            ax.plot([s0[0], s1[0]], [s0[1], s1[1]], color="#d92020", linewidth=0.6, alpha=0.35)
    k = plan.order.index(rank) + 1 if rank in plan.order else 0
    ax.set_title(f"orientation {rank} (#{k}): {len(mine)} cavities, {len(passes)} passes", fontsize=8)
    ax.set_xlim(-10, tx + 10)
    ax.set_ylim(-10, ty + 10)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=6)
    ax.set_xlabel("x (mm)", fontsize=7)
    ax.set_ylabel("y (mm)", fontsize=7)
    fig.tight_layout()
    return _png(fig)
