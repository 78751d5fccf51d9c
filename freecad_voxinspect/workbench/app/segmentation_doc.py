"""The segmentation in the FreeCAD document: one coloured ``Points::Feature`` per cluster in a "Segmentation"
group, in one transaction (Undo removes it), with the settings used kept on the group. Works headless (colours are
set only where a view object exists); the Segment panel previews and then calls :func:`write_segmentation`.
"""

from __future__ import annotations

import numpy as np

from freecad_voxinspect.workbench.app import importer, transaction


#: hue ranges (HSV, 0–1) of the verdict colours — red reject, orange undecided, green accept — that cluster
#: colours keep clear of, so a cluster never reads as a verdict
VERDICT_HUES = ((0.0, 0.13), (0.20, 0.45), (0.94, 1.0))


def _verdict_like(h: float) -> bool:
    return any(lo <= h <= hi for lo, hi in VERDICT_HUES)


def palette(n: int) -> np.ndarray:
    """``n`` distinct RGB colours: a few hand-picked ones, then golden-ratio hues; none in the hue ranges of the
    verdict colours (:data:`VERDICT_HUES`), so the preview cannot be read as accept/reject."""
    import colorsys

    base = [(0.12, 0.47, 0.71), (0.58, 0.40, 0.74), (0.09, 0.75, 0.81), (0.89, 0.47, 0.76), (0.25, 0.25, 0.65),
            (0.40, 0.76, 0.90), (0.74, 0.20, 0.62), (0.30, 0.55, 0.95), (0.55, 0.55, 0.80), (0.05, 0.55, 0.60)]
    out = list(base[:n])
    k = 0
    while len(out) < n:
        h = (k * 0.618034) % 1.0
        k += 1
        if not _verdict_like(h):
            out.append(colorsys.hsv_to_rgb(h, 0.70 if k % 2 else 0.45, 0.9 if k % 3 else 0.7))
    return np.array(out, dtype=float)


def point_colors(labels: np.ndarray) -> np.ndarray:
    """RGB per point: cluster colour, light grey for unassigned (-1)."""
    n = int(labels.max()) + 1 if len(labels) and labels.max() >= 0 else 0
    colors = np.vstack([palette(n), [[0.85, 0.85, 0.85]]]) if n else np.array([[0.85, 0.85, 0.85]])
    return colors[np.where(labels >= 0, labels, n)]


def write_segmentation(doc, scan_obj, points: np.ndarray, seg, max_display: int = importer.MAX_DISPLAY,
                       settings: dict | None = None):
    """One Points feature per cluster (coloured, decimated for display) in a group, one transaction; returns it.
    ``settings`` (voxels, l2, bins) are kept on the group with a link to the scan, so Inspect segments this scan
    with the values tuned here."""
    import Points

    labels = np.asarray(seg.labels)
    colors = palette(len(seg.clusters))
    with transaction(doc, "VoxInspect: segmentation"):
        group = doc.addObject("App::DocumentObjectGroup", "VoxInspectSegmentation")
        group.Label = f"Segmentation {scan_obj.Label if scan_obj else ''}".strip()
        if settings is not None and scan_obj is not None:
            for kind, prop, value, doc_ in (
                    ("App::PropertyLink", "SegmentedScan", scan_obj, "the scan segmented"),
                    ("App::PropertyString", "SegmentVoxels", str(settings["voxels"]), "voxel resolution used"),
                    ("App::PropertyFloat", "SegmentL2", float(settings["l2"]), "L2 orientation norm ε used"),
                    ("App::PropertyInteger", "SegmentBins", int(settings["bins"]), "first-guess bins used")):
                group.addProperty(kind, prop, "Segmentation", doc_)
                setattr(group, prop, value)
        share = max_display / max(len(points), 1)
        for k, cluster in enumerate(seg.clusters):
            idx = np.flatnonzero(labels == k) if len(labels) else np.asarray(cluster.points)
            if len(idx) == 0:
                idx = np.asarray(cluster.points)
            shown = idx[importer.display_subset(len(idx), max(1, int(len(idx) * min(1.0, share))))]
            obj = doc.addObject("Points::Feature", "Cluster")
            what = (f"R {cluster.radius:.4f}" if cluster.type == "cylinder" and cluster.radius is not None else "")
            obj.Label = f"Cluster {cluster.id} {cluster.type} {what}".strip()
            kernel = Points.Points()
            kernel.addPoints([tuple(p) for p in points[shown].tolist()])
            obj.Points = kernel
            for kind, prop, value in (("App::PropertyString", "ClusterType", cluster.type),
                                      ("App::PropertyInteger", "ClusterId", int(cluster.id)),
                                      ("App::PropertyInteger", "PointCount", int(len(idx))),
                                      ("App::PropertyFloat", "Rms", float(cluster.rms))):
                obj.addProperty(kind, prop, "Cluster", prop)
                setattr(obj, prop, value)
            group.addObject(obj)
            if obj.ViewObject is not None:
                obj.ViewObject.ShapeColor = tuple(float(c) for c in colors[k])
                obj.ViewObject.PointSize = 2
        if scan_obj is not None and scan_obj.ViewObject is not None:
            scan_obj.ViewObject.Visibility = False
        doc.recompute()
    return group
