"""Triangle meshes as scan input: STL (ascii and binary), OBJ and PLY with faces. Units are mm.

Scanner software hands out meshes as often as point clouds. A mesh is read into vertices, triangles, per-vertex
area weights (a third of the area of every incident triangle) and area-weighted vertex normals
(:class:`Mesh`). The segmentation takes unweighted points, so a mesh enters it as a uniform sample of its
surface (:func:`sample_surface`: points drawn per triangle in proportion to its area, deterministic seed, at
least as many as the mesh has vertices): a scan meshed by its scanner and the same scan as points then carry the
same point density per area and segment alike, and a coarse CAD-like STL (few large triangles) still gets enough
points per face.

Binary and ascii STL are read here (numpy, the binary size is checked against the triangle count); OBJ and PLY
meshes by open3d's reader. Every unreadable, empty or degenerate file is an ``InputError`` naming it.

``cloud.read_cloud`` hands STL and OBJ files to :func:`read_mesh_points`; a PLY with faces stays a point cloud
of its vertices there (a scanner's PLY mesh: the vertices are the scan points; cloud.py checks its header and
sizes), and :func:`read_mesh` reads it as a mesh for callers that want the triangles, areas and normals.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from freecad_voxinspect.common.errors import InputError

MESH_SUFFIXES = (".stl", ".obj")   # read_cloud samples these; a .ply with faces (is_ply_mesh) reads as vertices
MIN_SAMPLES = 50_000               # a coarse mesh (a CAD STL) still gets this many surface samples
_FLOAT = rb"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_VERTEX = re.compile(rb"vertex\s+(" + _FLOAT + rb")\s+(" + _FLOAT + rb")\s+(" + _FLOAT + rb")")


@dataclass(frozen=True)
class Mesh:
    """A triangle mesh: ``vertices`` (V, 3), ``triangles`` (T, 3) vertex indices, ``vertex_area`` (V,) (a third
    of every incident triangle's area), unit ``vertex_normals`` (V, 3) (area-weighted triangle normals)."""

    vertices: np.ndarray
    triangles: np.ndarray
    vertex_area: np.ndarray
    vertex_normals: np.ndarray

    @property
    def area(self) -> float:
        return float(self.vertex_area.sum())


def is_ply_mesh(path: str | os.PathLike) -> bool:
    """True if the PLY header declares a non-empty ``face`` element (a mesh, not a point cloud)."""
    with open(path, "rb") as fh:
        head = fh.read(65536)
    end = head.find(b"end_header")
    header = head[:end if end >= 0 else len(head)]
    m = re.search(rb"^element\s+face\s+(\d+)", header, flags=re.M)
    return bool(m) and int(m.group(1)) > 0


def is_mesh_file(path: str | os.PathLike) -> bool:
    """True for STL/OBJ files and PLY files with faces."""
    suffix = Path(path).suffix.lower()
    return suffix in MESH_SUFFIXES or (suffix == ".ply" and is_ply_mesh(path))


def read_mesh(path: str | os.PathLike) -> Mesh:
    """Read an STL (ascii/binary), OBJ or PLY mesh; ``InputError`` naming the file on anything unusable."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file" if not path.exists() else "is a folder, not a mesh file", path)
    suffix = path.suffix.lower()
    if suffix == ".stl":
        vertices, triangles = _read_stl(path)
    elif suffix in (".obj", ".ply"):
        vertices, triangles = _read_open3d(path)
    else:
        raise InputError(f"unknown mesh type '{suffix}' (use .stl, .obj or .ply)", path)
    return _build(path, vertices, triangles)


def read_mesh_points(path: str | os.PathLike, seed: int = 0) -> np.ndarray:
    """The surface sample of :func:`sample_surface` for the mesh file ``path`` (what ``read_cloud`` returns)."""
    return sample_surface(read_mesh(path), seed=seed)[0]


def sample_surface(mesh: Mesh, n: int | None = None, seed: int = 0) -> tuple:
    """(points (n, 3), normals (n, 3)) drawn uniformly by area over the triangles (seeded).

    ``n`` defaults to max(vertex count, MIN_SAMPLES). Triangles are picked by a stratified draw over their
    cumulative area, so a triangle gets its expected share ± 1 point.

    >>> m = _build("square", np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.]]), np.array([[0, 1, 2], [0, 2, 3]]))
    >>> p, nrm = sample_surface(m, n=1000)
    >>> bool(np.all(p[:, 2] == 0) and np.allclose(abs(nrm[:, 2]), 1)), round(float(p[:, 0].mean()), 1)
    (True, 0.5)
    """
    n = max(len(mesh.vertices), MIN_SAMPLES) if n is None else int(n)
    rng = np.random.default_rng(seed)
    a, b, c = (mesh.vertices[mesh.triangles[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    cum = np.cumsum(_denoised_area(a, b, c, cross, area))
    u = (np.arange(n) + rng.random(n)) * (cum[-1] / n)        # stratified: one draw per equal-area slot
    tri = np.minimum(np.searchsorted(cum, u, side="right"), len(area) - 1)
    r1, r2 = rng.random(n), rng.random(n)
    flip = r1 + r2 > 1.0
    r1[flip], r2[flip] = 1.0 - r1[flip], 1.0 - r2[flip]
    points = a[tri] + r1[:, None] * (b[tri] - a[tri]) + r2[:, None] * (c[tri] - a[tri])
    normals = cross[tri] / np.maximum(2.0 * area[tri], 1e-300)[:, None]
    order = rng.permutation(n)  # no triangle order left in the sample (like a scanner's point stream)
    return np.ascontiguousarray(points[order]), np.ascontiguousarray(normals[order])


AREA_CELLS = 200   # the denoised area: cells of 1/200 of the bounding-box diagonal


def _denoised_area(a, b, c, cross, area) -> np.ndarray:
    """Triangle areas scaled per cell of ``AREA_CELLS`` (of the box diagonal) by |Σ cross| / Σ |cross| of the
    triangles whose centroids lie in it: the vector area of a patch depends only on its boundary, so noise on
    triangles much smaller than the noise (the fine strips of a tessellated fillet, vertices moved ±σ) no longer
    inflates their share of the samples (a 0.5 mm fillet got 20× its area); flat, clean patches keep 1."""
    centre = (a + b + c) / 3.0
    lo, hi = centre.min(axis=0), centre.max(axis=0)
    h = max(float(np.linalg.norm(hi - lo)) / AREA_CELLS, 1e-12)
    key = np.floor((centre - lo) / h).astype(np.int64)
    _, cell = np.unique(key, axis=0, return_inverse=True)
    cell = cell.reshape(-1)
    vec = np.zeros((int(cell.max()) + 1, 3))
    for k in range(3):
        vec[:, k] = np.bincount(cell, weights=cross[:, k], minlength=len(vec))
    total = np.bincount(cell, weights=2.0 * area, minlength=len(vec))
    ratio = np.linalg.norm(vec, axis=1) / np.maximum(total, 1e-300)
    out = area * ratio[cell]
    return out if out.sum() > 0 else area


# ---------------------------------------------------------------------------------------------- readers

def _read_stl(path: Path) -> tuple:
    data = path.read_bytes()
    if len(data) >= 84:
        count = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
        if len(data) == 84 + 50 * count:   # binary: 80-byte header, count, 50 bytes per triangle
            rec = np.dtype([("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
            tri = np.frombuffer(data, dtype=rec, count=count, offset=84)["v"].astype(np.float64)
            return _shared_vertices(tri.reshape(-1, 3))
    if data.lstrip()[:5].lower() != b"solid":
        size = f"{len(data)} bytes"
        if len(data) >= 84:
            size += f"; a binary STL of {count} triangles would be {84 + 50 * count}"
        raise InputError(f"not an STL file: neither ascii ('solid …') nor binary ({size})", path)
    vertex_lines = len(re.findall(rb"^\s*vertex\b", data, flags=re.M))
    found = _VERTEX.findall(data)
    if len(found) != vertex_lines:
        raise InputError(f"ascii STL: {vertex_lines - len(found)} 'vertex' line(s) without three numbers", path)
    if len(found) % 3:
        raise InputError(f"ascii STL: {len(found)} vertices, not a multiple of 3 (a facet is incomplete)", path)
    return _shared_vertices(np.array(found, dtype=np.float64).reshape(-1, 3))


def _shared_vertices(corners: np.ndarray) -> tuple:
    """STL stores three corners per facet: merge equal corners into shared vertices (vertex, triangles)."""
    if len(corners) == 0:
        return corners, np.zeros((0, 3), dtype=np.int64)
    vertices, inverse = np.unique(corners, axis=0, return_inverse=True)
    return vertices, inverse.reshape(-1, 3).astype(np.int64)


def _read_open3d(path: Path) -> tuple:
    import open3d as o3d

    try:
        with o3d.utility.VerbosityContextManager(o3d.utility.VerbosityLevel.Error):  # no warnings on stderr
            m = o3d.io.read_triangle_mesh(str(path), enable_post_processing=False, print_progress=False)
    except (RuntimeError, ValueError) as exc:  # open3d reports most bad files by an empty mesh, some by raising
        raise InputError(f"unreadable mesh ({exc})", path) from None
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.triangles, dtype=np.int64)


def _build(path, vertices: np.ndarray, triangles: np.ndarray) -> Mesh:
    """Validate and add area weights and normals."""
    if len(triangles) == 0 or len(vertices) == 0:
        raise InputError("the mesh holds no triangles (empty or unreadable file)", path)
    if triangles.min() < 0 or triangles.max() >= len(vertices):
        raise InputError("a triangle refers to a vertex that does not exist", path)
    if not np.all(np.isfinite(vertices)):
        raise InputError(f"{int(np.count_nonzero(~np.isfinite(vertices).all(axis=1)))} vertex(es) with NaN/inf "
                         "coordinates", path)
    a, b, c = (vertices[triangles[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    if not area.sum() > 0:
        raise InputError("every triangle has zero area", path)
    vertex_area = np.zeros(len(vertices))
    normals = np.zeros((len(vertices), 3))
    for k in range(3):
        np.add.at(vertex_area, triangles[:, k], area / 3.0)
        np.add.at(normals, triangles[:, k], 0.5 * cross)  # area-weighted face normals
    length = np.linalg.norm(normals, axis=1)
    normals = normals / np.where(length > 0, length, 1.0)[:, None]
    return Mesh(vertices, triangles, vertex_area, normals)
