"""Mesh input (freecad_voxinspect/cloud/mesh.py): STL ascii/binary, OBJ, PLY with faces; a scan as points and as a mesh
segments alike; bad mesh files are one-line errors with exit code 2."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from freecad_voxinspect.cloud.io import read_cloud, write_cloud
from freecad_voxinspect.common.errors import InputError
from freecad_voxinspect.cloud.mesh import read_mesh, sample_surface

SIGMA = 0.004


def _grid(origin, du, dv, nu, nv):
    """Vertices and triangles of a planar grid origin + (i + ½)·du/nu + (j + ½)·dv/nv: cell centres, so faces
    share no vertex (a scanner's edge gap of half a step)."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    v = origin + ((i.ravel() + 0.5) / nu)[:, None] * du + ((j.ravel() + 0.5) / nv)[:, None] * dv
    return v, _quads(nu, nv)


def _quads(nu, nv, wrap=False):
    """Triangles of an nu × nv vertex grid (``wrap``: the last row joins the first, a closed cylinder)."""
    idx = np.arange(nu * nv).reshape(nu, nv)
    if wrap:
        idx = np.vstack([idx, idx[:1]])
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])


def scan_mesh(seed=3, step=0.25):
    """A scan-like mesh (vertices with σ = 4 µm noise): a 30×20×6 box and, beside it, a Ø8×10 cylinder with its
    top disc, in a random pose. Returns (vertices, triangles, face per vertex)."""
    rng = np.random.default_rng(seed)
    parts, tris, face, base = [], [], [], 0
    L, W, H = 30.0, 20.0, 6.0
    e = np.eye(3)
    boxes = [((0, 0, 0), e[0] * L, e[1] * W), ((0, 0, H), e[0] * L, e[1] * W), ((0, 0, 0), e[0] * L, e[2] * H),
             ((0, W, 0), e[0] * L, e[2] * H), ((0, 0, 0), e[1] * W, e[2] * H), ((L, 0, 0), e[1] * W, e[2] * H)]
    for k, (o, du, dv) in enumerate(boxes):
        nu, nv = int(round(np.linalg.norm(du) / step)), int(round(np.linalg.norm(dv) / step))
        v, t = _grid(np.array(o, float), du, dv, nu, nv)
        normal = np.cross(du, dv) / np.linalg.norm(np.cross(du, dv))
        parts.append(v + rng.normal(0, SIGMA, len(v))[:, None] * normal)
        tris.append(t + base)
        face.append(np.full(len(v), k))
        base += len(v)
    r, h, c = 4.0, 10.0, np.array([45.0, 10.0, 0.0])
    nu, nv = int(round(2 * np.pi * r / step)), int(round(h / step))
    th, z = np.meshgrid(np.arange(nu) / nu * 2 * np.pi, (np.arange(nv) + 0.5) / nv * h, indexing="ij")
    radial = np.column_stack([np.cos(th.ravel()), np.sin(th.ravel()), np.zeros(th.size)])
    v = c + r * radial + np.column_stack([np.zeros((th.size, 2)), z.ravel()])
    parts.append(v + rng.normal(0, SIGMA, len(v))[:, None] * radial)
    tris.append(_quads(nu, nv, wrap=True) + base)
    face.append(np.full(len(v), 6))
    base += len(v)
    # top disc: rings
    rings = int(round(r / step))
    pts, ring_start = [c + [0, 0, h]], []
    for k in range(1, rings + 1):
        m = 6 * k
        a = np.arange(m) / m * 2 * np.pi
        ring_start.append(len(pts))
        pts.extend(c + [0, 0, h] + (r * (k - 0.5) / rings) * np.column_stack([np.cos(a), np.sin(a), np.zeros(m)]))
    disc = np.array(pts)
    from scipy.spatial import Delaunay

    t = Delaunay(disc[:, :2]).simplices
    parts.append(disc + rng.normal(0, SIGMA, len(disc))[:, None] * e[2])
    tris.append(t + base)
    face.append(np.full(len(disc), 7))
    vertices, triangles, face = np.vstack(parts), np.vstack(tris), np.concatenate(face)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))
    return vertices @ q.T + rng.normal(0, 20, 3), triangles, face


def write_stl(path, vertices, triangles, ascii=False):
    tri = vertices[triangles]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    if ascii:
        lines = ["solid test"]
        for nn, t in zip(n, tri):
            lines += [f" facet normal {nn[0]:.9e} {nn[1]:.9e} {nn[2]:.9e}", "  outer loop"]
            lines += [f"   vertex {p[0]:.12e} {p[1]:.12e} {p[2]:.12e}" for p in t]
            lines += ["  endloop", " endfacet"]
        path.write_text("\n".join(lines + ["endsolid test", ""]))
        return path
    rec = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")])
    rec["n"], rec["v"] = n, tri
    path.write_bytes(b"binary test".ljust(80, b" ") + np.uint32(len(tri)).tobytes() + rec.tobytes())
    return path


def write_o3d(path, vertices, triangles):
    import open3d as o3d

    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(triangles))
    assert o3d.io.write_triangle_mesh(str(path), m, write_ascii=path.suffix == ".obj")
    return path


@pytest.fixture(scope="module")
def mesh():
    return scan_mesh()


def test_every_format_reads_the_same_surface(tmp_path, mesh):
    vertices, triangles, _ = mesh
    true_area = 2 * (29.75 * 19.75 + 29.75 * 5.75 + 19.75 * 5.75) + 2 * np.pi * 4 * 9.75 + np.pi * 3.875 ** 2
    files = [write_stl(tmp_path / "b.stl", vertices, triangles), write_stl(tmp_path / "a.stl", vertices, triangles, True),
             write_o3d(tmp_path / "m.obj", vertices, triangles), write_o3d(tmp_path / "m.ply", vertices, triangles)]
    for f in files:
        m = read_mesh(f)
        assert len(m.triangles) == len(triangles), f
        assert len(m.vertices) == len(vertices), f          # STL corners merged into shared vertices
        assert abs(m.area - true_area) < 0.01 * true_area, f  # the disc is a polygon: ≤ 1 % short
        assert np.allclose(np.linalg.norm(m.vertex_normals, axis=1), 1.0)
        assert abs(m.vertex_area.sum() - m.area) < 1e-9 * m.area
        pts = read_cloud(f)
        if f.suffix == ".ply":  # a PLY mesh is a cloud of its vertices (the scan points)
            assert np.allclose(pts, vertices, atol=1e-4)
            continue
        assert len(pts) == max(len(vertices), 50_000)          # STL/OBJ: a surface sample …
        assert np.array_equal(pts, read_cloud(f)), "sampling must be deterministic"
    a, b = read_cloud(files[0]), read_cloud(files[1])
    same = np.abs(a - b).max(axis=1) < 1e-5  # binary float32 vs ascii: the same sample (but for draws that a
    assert same.mean() > 0.999               # float32-rounded triangle area moves to the next triangle)


def test_sample_is_uniform_by_area(mesh):
    vertices, triangles, _ = mesh
    m = read_mesh_from(vertices, triangles)
    p, n = sample_surface(m, n=200_000, seed=1)
    # the share of samples on the cylinder side equals its share of the area
    c_side = 2 * np.pi * 4 * 10 / m.area
    from scipy.spatial import cKDTree

    _, idx = cKDTree(vertices).query(p[:20_000])
    face = mesh[2][idx]
    assert abs(np.mean(face == 6) - c_side) < 0.01
    assert np.allclose(np.linalg.norm(n, axis=1), 1.0)


def test_noise_on_tiny_triangles_does_not_inflate_their_share():
    """Two 10 × 10 mm squares side by side, one in 2 triangles, one in 2·400² tiny ones (0.025 mm) with vertex
    noise σ 12 µm along z (a finely tessellated fillet of a noisy scanner mesh): the raw triangle areas of the
    noisy one are ~1.35× its true area; the samples still split about evenly."""
    rng = np.random.default_rng(4)
    k = 401
    g = np.linspace(0.0, 10.0, k)
    x, y = np.meshgrid(g, g, indexing="ij")
    fine = np.column_stack([x.ravel() + 10.0, y.ravel(), rng.normal(0.0, 0.012, k * k)])
    i = np.arange(k - 1)[:, None] * k + np.arange(k - 1)[None, :]
    i = i.ravel()
    tri = np.vstack([np.column_stack([i, i + k, i + k + 1]), np.column_stack([i, i + k + 1, i + 1])])
    coarse = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0.]])
    vertices = np.vstack([coarse, fine])
    triangles = np.vstack([[[0, 1, 2], [0, 2, 3]], tri + 4])
    m = read_mesh_from(vertices, triangles)
    assert m.area > 230.0  # the noise inflates the raw area of the fine square by a third
    p, _ = sample_surface(m, n=100_000, seed=0)
    assert abs(np.mean(p[:, 0] > 10.0) - 0.5) < 0.03


def read_mesh_from(vertices, triangles):
    from freecad_voxinspect.cloud.mesh import _build

    return _build("test", vertices, triangles)


def test_scan_as_points_and_as_stl_segment_alike(tmp_path, mesh):
    from scipy.spatial import cKDTree

    from freecad_voxinspect.segment.pipeline import segment

    vertices, triangles, face = mesh
    write_cloud(tmp_path / "scan.ply", vertices)
    write_stl(tmp_path / "scan.stl", vertices, triangles)
    seg_p = segment(read_cloud(tmp_path / "scan.ply"), seed=0)
    mesh_points = read_cloud(tmp_path / "scan.stl")
    seg_m = segment(mesh_points, seed=0)
    # each true face is found in both, with the same type
    for seg in (seg_p, seg_m):
        assert sorted(c.type for c in seg.clusters if len(c.points) >= 100) == ["cylinder"] + ["plane"] * 7
    # the mesh sample's labels carried to the vertices (nearest sample) cover the same points as the cloud's
    _, near = cKDTree(mesh_points).query(vertices)
    carried = seg_m.labels[near]
    for c in seg_p.clusters:
        if len(c.points) < 100:
            continue
        mine = np.zeros(len(vertices), bool)
        mine[c.points] = True
        best = max(np.sum(mine & (carried == k)) / np.sum(mine | (carried == k)) for k in range(len(seg_m.clusters)))
        assert best >= 0.95, (c.type, best)
    cyl_p = next(c for c in seg_p.clusters if c.type == "cylinder")
    cyl_m = next(c for c in seg_m.clusters if c.type == "cylinder")
    assert abs(cyl_p.radius - 4.0) < 0.002 and abs(cyl_m.radius - 4.0) < 0.002


BAD = {
    "empty.stl": b"",
    "truncated.stl": b"x" * 80 + np.uint32(10).tobytes() + b"\0" * 200,
    "badvertex.stl": b"solid s\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 zero\n   vertex 1 0 0\n"
                     b"   vertex 0 1 0\n  endloop\n endfacet\nendsolid s\n",
    "incomplete.stl": b"solid s\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 0 0\n"
                      b"  endloop\n endfacet\nendsolid s\n",
    "flat.stl": b"solid s\n facet normal 0 0 1\n  outer loop\n   vertex 0 0 0\n   vertex 1 1 1\n"
                b"   vertex 2 2 2\n  endloop\n endfacet\nendsolid s\n",
    "garbage.obj": b"this is not an obj file\n\x00\x01\x02",
    "nofaces.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\n",
    "badindex.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n",
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_mesh_files_are_one_line_errors(tmp_path, name):
    path = tmp_path / name
    path.write_bytes(BAD[name])
    with pytest.raises(InputError) as err:
        read_cloud(path)
    assert name in str(err.value)
    proc = subprocess.run([sys.executable, "-m", "freecad_voxinspect", "segment", str(path), "--out",
                           str(tmp_path / "s.json"), "--quiet"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and name in lines[0] and "Traceback" not in proc.stderr
    assert not (tmp_path / "s.json").exists()
