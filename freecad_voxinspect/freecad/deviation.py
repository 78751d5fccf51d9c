"""Scan points coloured by their deviation from the nominal surface, with a colour bar (part of the write-back).

The scan is brought into CAD coordinates with the alignment of the results; the signed distance of each point
to the nominal tessellation (open3d closest points; positive = outside the material) is mapped onto a
blue–green–red scale clipped at ±``limit``. The cloud shown is decimated; the colour bar is a column of
annotations beside the part.
"""

from __future__ import annotations

import math

import numpy as np

import FreeCAD

from freecad_voxinspect.nominal import Nominal

MAX_DISPLAY = 200_000
STOPS = np.array([[0.10, 0.25, 0.90], [0.20, 0.80, 0.20], [0.90, 0.10, 0.10]])  # −limit, 0, +limit


def to_cad(points: np.ndarray, matrix) -> np.ndarray:
    """Points mapped by the 4×4 scan → CAD transform."""
    m = np.asarray(matrix, dtype=float).reshape(4, 4)
    return points @ m[:3, :3].T + m[:3, 3]


def signed_deviations(nominal: Nominal, cad_points: np.ndarray) -> np.ndarray:
    """Signed distance (mm) of each point to the nominal's tessellation, positive on the outward side."""
    import open3d as o3d

    verts, tris, normals, _ = nominal.mesh()
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(verts, dtype=np.float32)),
                        o3d.core.Tensor(np.ascontiguousarray(tris, dtype=np.uint32)))
    query = o3d.core.Tensor(np.ascontiguousarray(cad_points, dtype=np.float32))
    ans = scene.compute_closest_points(query)
    closest = ans["points"].numpy().astype(np.float64)
    tri = ans["primitive_ids"].numpy().astype(np.int64)
    delta = cad_points - closest
    dist = np.linalg.norm(delta, axis=1)
    sign = np.sign(np.einsum("ij,ij->i", delta, normals[tri]))
    return np.where(sign < 0, -dist, dist)


def nice_limit(dev: np.ndarray) -> float:
    """The colour-scale half range: the 99th percentile of |deviation| rounded up to 1/2/5·10^k (≥ 1 µm)."""
    p = float(np.percentile(np.abs(dev), 99)) if len(dev) else 0.0
    p = max(p, 0.001)
    k = math.floor(math.log10(p))
    for m in (1, 2, 5, 10):
        if m * 10 ** k >= p:
            return m * 10 ** k
    return 10 ** (k + 1)


def deviation_colors(dev: np.ndarray, limit: float) -> np.ndarray:
    """RGB per point: blue (−limit) → green (0) → red (+limit), clipped."""
    t = np.clip(dev / limit, -1.0, 1.0) + 1.0  # 0 … 2
    lo = np.floor(np.minimum(t, 1.999)).astype(int)
    f = (t - lo)[:, None]
    return STOPS[lo] * (1 - f) + STOPS[lo + 1] * f


def write_deviation(doc, parent, name: str, shape, cad_points: np.ndarray, dev: np.ndarray,
                    max_display: int = MAX_DISPLAY):
    """Inside the caller's transaction: a group with the coloured (decimated) cloud and its colour bar."""
    import Points

    from freecad_voxinspect.freecad.importer import display_subset

    limit = nice_limit(dev)
    shown = display_subset(len(cad_points), max_display)
    colors = deviation_colors(dev[shown], limit)
    group = doc.addObject("App::DocumentObjectGroup", "VoxInspectDeviation")
    group.Label = f"Deviation {name}"
    parent.addObject(group)
    cloud = doc.addObject("Points::Feature", "VoxInspectDeviationCloud")
    cloud.Label = f"Deviation cloud {name}"
    kernel = Points.Points()
    kernel.addPoints([tuple(p) for p in cad_points[shown].tolist()])
    cloud.Points = kernel
    cloud.addProperty("App::PropertyColorList", "Color", "Deviation", "colour per point (deviation scale)")
    cloud.Color = [(float(r), float(g), float(b), 0.0) for r, g, b in colors]
    for prop, value, doc_ in (("DeviationLimit", limit, "colour scale ±limit (mm)"),
                              ("DeviationMean", float(np.mean(dev)), "mean signed deviation (mm)"),
                              ("DeviationRms", float(np.sqrt(np.mean(dev ** 2))), "RMS deviation (mm)"),
                              ("DeviationMax", float(np.max(np.abs(dev))), "largest |deviation| (mm)")):
        cloud.addProperty("App::PropertyFloat", prop, "Deviation", doc_)
        setattr(cloud, prop, value)
        cloud.setEditorMode(prop, 1)
    group.addObject(cloud)
    bb = shape.BoundBox
    step = 0.06 * (bb.DiagonalLength or 1.0)
    x, y, z = bb.XMax + 2 * step, bb.YMax, bb.ZMax + step
    title = doc.addObject("App::Annotation", "VoxInspectColorBar")
    title.Label = f"Colour bar {name}"
    title.LabelText = ["deviation (mm)"]
    title.Position = FreeCAD.Vector(x, y, z)
    group.addObject(title)
    bar = [title]
    for k, frac in enumerate((1.0, 0.5, 0.0, -0.5, -1.0)):
        note = doc.addObject("App::Annotation", "VoxInspectColorBar")
        note.Label = f"Colour bar {name} {frac:+.1f}"
        note.LabelText = [f"\u25A0 {frac * limit:+.4f}"]
        note.Position = FreeCAD.Vector(x, y, z - (k + 1) * step)
        group.addObject(note)
        bar.append((note, deviation_colors(np.array([frac * limit]), limit)[0]))
    if cloud.ViewObject is not None:
        cloud.ViewObject.DisplayMode = "Color"
        cloud.ViewObject.PointSize = 2
        title.ViewObject.TextColor = (0.0, 0.0, 0.0)
        title.ViewObject.FontSize = 12
        for item in bar[1:]:
            note, rgb = item
            note.ViewObject.TextColor = tuple(float(c) for c in rgb)
            note.ViewObject.FontSize = 12
    return cloud
