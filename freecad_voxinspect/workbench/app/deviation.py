"""Scan points coloured by their deviation from the nominal surface, with a colour bar (part of the write-back).

The scan is brought into CAD coordinates with the alignment of the results; the signed distance of each point
to the nominal tessellation (exact closest points on its triangles, found through a k-d tree of points sampled
on them; positive = outside the material) is mapped onto a
blue–green–red scale clipped at ±``limit``. The cloud shown is decimated; the colour bar is a column of
annotations beside the part.

No open3d here: this runs inside the FreeCAD GUI, where importing open3d also imports its plotting stack
(dash, plotly, narwhals), which breaks ``isinstance(x, Sized)`` checks in FreeCAD 1.0 (and costs a second).
"""

from __future__ import annotations

import math

import numpy as np

import FreeCAD

from freecad_voxinspect.nominal.faces import Nominal

MAX_DISPLAY = 200_000
STOPS = np.array([[0.10, 0.25, 0.90], [0.20, 0.80, 0.20], [0.90, 0.10, 0.10]])  # −limit, 0, +limit


def to_cad(points: np.ndarray, matrix) -> np.ndarray:
    """Points mapped by the 4×4 scan → CAD transform."""
    m = np.asarray(matrix, dtype=float).reshape(4, 4)
    return points @ m[:3, :3].T + m[:3, 3]


#: samples per triangle mesh for the closest-point search (their spacing follows from the mesh's area)
MESH_SAMPLES = 200_000
CHUNK = 20_000  # query points per vectorised block


def _closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest point to each ``p[i]`` on triangle ``(a[i], b[i], c[i])`` (all (n, 3); Ericson, Real-Time Collision
    Detection 5.1.5, vectorised). Degenerate triangles fall back to their edges' regions."""
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = np.einsum("ij,ij->i", ab, ap), np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3, d4 = np.einsum("ij,ij->i", ab, bp), np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5, d6 = np.einsum("ij,ij->i", ab, cp), np.einsum("ij,ij->i", ac, cp)
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v_in, w_in = vb / denom, vc / denom
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    out = a + v_in[:, None] * ab + w_in[:, None] * ac  # interior (overwritten by the regions below)
    regions = [  # later entries win: same order of tests as Ericson's early returns, reversed
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + t_bc[:, None] * (c - b)),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + t_ac[:, None] * ac),
        ((d6 >= 0) & (d5 <= d6), c),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + t_ab[:, None] * ab),
        ((d3 >= 0) & (d4 <= d3), b),
        ((d1 <= 0) & (d2 <= 0), a),
    ]
    for mask, value in regions:
        out = np.where(mask[:, None], value, out)
    bad = ~np.isfinite(out).all(axis=1)
    if bad.any():  # a zero-area triangle: the closest of its three edges
        best, best_d = None, None
        for s0, s1 in ((a, b), (b, c), (c, a)):
            e = s1[bad] - s0[bad]
            ee = np.einsum("ij,ij->i", e, e)
            t = np.clip(np.einsum("ij,ij->i", p[bad] - s0[bad], e) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
            q = s0[bad] + t[:, None] * e
            dq = np.linalg.norm(p[bad] - q, axis=1)
            if best is None:
                best, best_d = q, dq
            else:
                take = dq < best_d
                best[take], best_d[take] = q[take], dq[take]
        out[bad] = best
    return out


class MeshDistance:
    """Exact closest points on a triangle mesh (numpy + scipy only).

    Every triangle is covered by a lattice of sample points (in the frame of its vertex whose angle is nearest a
    right angle) such that each point of the triangle lies within ``cover`` of one of its samples. For a query
    point, the triangles of its ``k`` nearest samples give an upper bound ``u`` of its distance to the mesh; a
    triangle nearer than ``u`` has a sample within ``u + cover``, so when the k-th sample is farther than that,
    the answer is exact; otherwise all samples within ``u + cover`` are checked (exact in every case).
    """

    def __init__(self, verts: np.ndarray, tris: np.ndarray, n_samples: int = MESH_SAMPLES):
        from scipy.spatial import cKDTree

        self.a, self.b, self.c = (np.asarray(verts, dtype=np.float64)[np.asarray(tris)[:, i]] for i in range(3))
        # origin: the vertex whose angle is nearest 90° (fewest lattice points for a given spacing)
        corners = np.stack([self.a, self.b, self.c], axis=1)  # (T, 3, 3)
        sines = []
        for i in range(3):
            u, v = corners[:, (i + 1) % 3] - corners[:, i], corners[:, (i + 2) % 3] - corners[:, i]
            nu, nv = np.linalg.norm(u, axis=1), np.linalg.norm(v, axis=1)
            sines.append(np.linalg.norm(np.cross(u, v), axis=1) / np.maximum(nu * nv, 1e-300))
        first = np.argmax(np.stack(sines, axis=1), axis=1)
        rows = np.arange(len(first))
        o, u_end, v_end = corners[rows, first], corners[rows, (first + 1) % 3], corners[rows, (first + 2) % 3]
        u, v = u_end - o, v_end - o
        lu, lv = np.linalg.norm(u, axis=1), np.linalg.norm(v, axis=1)
        area = 0.5 * np.linalg.norm(np.cross(u, v), axis=1)
        best_sine = np.maximum(np.max(np.stack(sines, axis=1), axis=1), 1e-6)
        # spacing h so that about n_samples lattice points are made, then every triangle's lattice refined until
        # its cells are at most h across (so that `cover` is h everywhere, and the samples evenly dense)
        h = math.sqrt(max(float(np.sum(area / best_sine)), 1e-12) / max(n_samples / 2, 1))
        for _ in range(40):
            n1, n2 = np.maximum(np.ceil(lu / h), 1), np.maximum(np.ceil(lv / h), 1)
            for _ in range(8):
                cell = self._cell(u, v, n1, n2)
                big = cell > h
                if not big.any():
                    break
                grow = np.where(big, cell / h, 1.0)
                n1, n2 = np.ceil(n1 * grow), np.ceil(n2 * grow)
            if float(np.sum((n1 + 1) * (n2 + 2) / 2)) <= 1.5 * n_samples:
                break
            h *= 1.2
        n1, n2 = n1.astype(np.int64), n2.astype(np.int64)
        points, owner = [], []
        for key in np.unique(np.stack([n1, n2], axis=1), axis=0):
            sel = np.flatnonzero((n1 == key[0]) & (n2 == key[1]))
            i, j = np.meshgrid(np.arange(key[0] + 1), np.arange(key[1] + 1), indexing="ij")
            s, t = (i / key[0]).ravel(), (j / key[1]).ravel()
            keep = s + t <= 1.0 + 1e-12
            s, t = s[keep], t[keep]
            pts = o[sel, None, :] + s[None, :, None] * u[sel, None, :] + t[None, :, None] * v[sel, None, :]
            points.append(pts.reshape(-1, 3))
            owner.append(np.repeat(sel, len(s)))
        self.samples = np.concatenate(points) if points else np.zeros((0, 3))
        self.owner = np.concatenate(owner) if owner else np.zeros(0, np.int64)
        cell = self._cell(u, v, n1, n2)
        self.cover = float(np.max(cell)) * (1 + 1e-9) + 1e-12 if len(cell) else 0.0
        self.tree = cKDTree(self.samples)

    @staticmethod
    def _cell(u, v, n1, n2) -> np.ndarray:
        """Per triangle: any of its points is within max(|du|, |dv|, |du + dv|) of the lattice point at the origin
        of its lattice cell (that one is always inside the triangle)."""
        du, dv = u / n1[:, None], v / n2[:, None]
        return np.max(np.stack([np.linalg.norm(du, axis=1), np.linalg.norm(dv, axis=1),
                                np.linalg.norm(du + dv, axis=1)], axis=1), axis=1)

    def _exact_pairs(self, p: np.ndarray, cand: np.ndarray) -> tuple:
        """Like :meth:`_exact`, over the distinct candidates of each row only."""
        n, k = cand.shape
        cand = np.sort(cand, axis=1)
        keep = np.ones_like(cand, dtype=bool)
        keep[:, 1:] = cand[:, 1:] != cand[:, :-1]
        rows = np.repeat(np.arange(n), k)[keep.ravel()]
        tris = cand[keep]
        q = _closest_on_triangles(p[rows], self.a[tris], self.b[tris], self.c[tris])
        d = np.linalg.norm(q - p[rows], axis=1)
        # the minimum per row: sort by (row, distance), first of each row
        order = np.lexsort((d, rows))
        first = order[np.r_[True, rows[order][1:] != rows[order][:-1]]]
        return q[first], tris[first], d[first]

    def _exact(self, p: np.ndarray, cand: np.ndarray) -> tuple:
        """Closest point of each p[i] over candidate triangles cand[i, :] → (points, triangle ids, distances)."""
        n, k = cand.shape
        q = _closest_on_triangles(np.repeat(p, k, axis=0), self.a[cand.ravel()], self.b[cand.ravel()],
                                  self.c[cand.ravel()]).reshape(n, k, 3)
        d = np.linalg.norm(q - p[:, None, :], axis=2)
        j = np.argmin(d, axis=1)
        rows = np.arange(n)
        return q[rows, j], cand[rows, j], d[rows, j]

    def closest(self, points: np.ndarray, ks: tuple = (24, 96)) -> tuple:
        """(closest points (n, 3), triangle index per point (n,)) on the mesh."""
        points = np.asarray(points, dtype=np.float64)
        if len(self.samples) == 0:
            raise ValueError("the mesh has no triangles")
        closest, tri = np.zeros_like(points), np.zeros(len(points), dtype=np.int64)
        dist = np.full(len(points), np.inf)
        todo = np.arange(len(points))
        for k in ks:  # more neighbours for the points whose answer is not proven yet
            k = min(k, len(self.samples))
            unsure = []
            for lo in range(0, len(todo), max(1, CHUNK * 12 // k)):
                idx = todo[lo:lo + max(1, CHUNK * 12 // k)]
                p = points[idx]
                dk, ik = self.tree.query(p, k=k, workers=-1)
                dk, ik = dk.reshape(len(p), k), ik.reshape(len(p), k)
                q, t, d = self._exact_pairs(p, self.owner[ik])
                better = d < dist[idx]
                closest[idx[better]], tri[idx[better]], dist[idx[better]] = q[better], t[better], d[better]
                if k < len(self.samples):
                    unsure.append(idx[dk[:, -1] <= dist[idx] + self.cover])
            todo = np.concatenate(unsure) if unsure else np.zeros(0, np.int64)
            if len(todo) == 0:
                break
        for i in todo:  # rare: far from the surface: every sample within reach
            near = np.unique(self.owner[self.tree.query_ball_point(points[i], dist[i] + self.cover)])
            if len(near):
                q, t, d = self._exact(points[i:i + 1], near[None, :])
                if d[0] < dist[i]:
                    closest[i], tri[i], dist[i] = q[0], t[0], d[0]
        return closest, tri


def signed_deviations(nominal: Nominal, cad_points: np.ndarray) -> np.ndarray:
    """Signed distance (mm) of each point to the nominal's tessellation, positive on the outward side."""
    verts, tris, normals, _ = nominal.mesh()
    cad_points = np.asarray(cad_points, dtype=np.float64)
    closest, tri = MeshDistance(verts, tris).closest(cad_points)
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

    from freecad_voxinspect.workbench.app.importer import display_subset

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
