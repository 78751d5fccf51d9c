"""The deviation map's closest points on the nominal tessellation (numpy/scipy, no open3d in the GUI process):
exact against analytic distances and against open3d's closest points."""

from __future__ import annotations

import numpy as np
import pytest

from freecad_voxinspect.workbench.app import import_freecad

import_freecad()
from freecad_voxinspect.workbench.app.deviation import MeshDistance, signed_deviations  # noqa: E402

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)


def cube_mesh(size: float = 10.0):
    """An axis-aligned cube [0, size]^3 as 12 triangles with outward normals."""
    v = np.array([[x, y, z] for x in (0, size) for y in (0, size) for z in (0, size)], dtype=float)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tris = []
    for a, b, c, d in quads:
        tris += [(a, b, c), (a, c, d)]
    return v, np.array(tris)


def box_distance(p: np.ndarray, size: float) -> np.ndarray:
    """Unsigned distance of points to the surface of the cube [0, size]^3."""
    q = np.abs(p - size / 2) - size / 2
    outside = np.linalg.norm(np.maximum(q, 0), axis=1)
    inside = np.minimum(np.max(q, axis=1), 0)
    return np.abs(outside + inside)


def test_closest_points_on_a_cube_are_exact():
    v, t = cube_mesh()
    rng = np.random.default_rng(3)
    pts = np.concatenate([rng.uniform(-5, 15, (3000, 3)),            # far inside and outside
                          rng.uniform(0, 10, (2000, 3)) * [1, 1, 0] + [0, 0, 1e-4],  # just above the bottom
                          [[5, 5, 5], [-3, -3, -3], [100, 5, 5]]])  # centre, beyond a corner, far away
    md = MeshDistance(v, t, n_samples=2000)
    closest, tri = md.closest(pts)
    d = np.linalg.norm(pts - closest, axis=1)
    assert np.allclose(d, box_distance(pts, 10.0), atol=1e-9)
    assert np.all((closest >= -1e-9) & (closest <= 10 + 1e-9))  # on the surface
    assert tri.min() >= 0 and tri.max() < len(t)


def test_closest_points_on_a_part_are_exact_and_never_worse_than_open3d(part_nominal):
    from freecad_voxinspect.workbench.app.deviation import _closest_on_triangles

    nominal = part_nominal("latching_lever")
    verts, tris, _, _ = nominal.mesh()
    rng = np.random.default_rng(0)
    on = verts[tris[rng.integers(0, len(tris), 3000)]].mean(axis=1)
    pts = np.concatenate([on + rng.normal(0, 0.01, on.shape), on[:300] + rng.normal(0, 1.0, (300, 3))])
    closest, tri = MeshDistance(verts, tris).closest(pts)
    ours = np.linalg.norm(pts - closest, axis=1)
    brute = np.empty(len(pts))  # every triangle for every point
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    for i, p in enumerate(pts):
        brute[i] = np.min(np.linalg.norm(_closest_on_triangles(np.broadcast_to(p, a.shape), a, b, c) - p, axis=1))
    assert np.allclose(ours, brute, atol=1e-9, rtol=0)
    assert np.allclose(closest, _closest_on_triangles(pts, a[tri], b[tri], c[tri]), atol=1e-9)  # on triangle `tri`
    o3d = pytest.importorskip("open3d")  # the former implementation: never closer than ours (float32, approximate)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(np.ascontiguousarray(verts, np.float32)),
                        o3d.core.Tensor(np.ascontiguousarray(tris, np.uint32)))
    ref = scene.compute_closest_points(o3d.core.Tensor(np.ascontiguousarray(pts, np.float32)))["points"].numpy()
    assert np.all(ours <= np.linalg.norm(pts - ref.astype(float), axis=1) + 1e-5)


def test_deviation_module_does_not_import_open3d():
    import subprocess
    import sys

    code = ("import sys; from freecad_voxinspect.workbench.app import import_freecad; import_freecad(); "
            "import numpy as np; from freecad_voxinspect.workbench.app import deviation; "
            "from freecad_voxinspect.nominal.faces import Nominal; "
            "print('open3d' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"


def test_signed_deviation_sign_follows_the_outward_normal():
    from freecad_voxinspect.nominal.faces import Nominal, NominalFace

    v, t = cube_mesh()
    n = np.cross(v[t[:, 1]] - v[t[:, 0]], v[t[:, 2]] - v[t[:, 0]])
    n /= np.linalg.norm(n, axis=1)[:, None]
    centre = v[t].mean(axis=1) - 5.0
    n *= np.sign(np.einsum("ij,ij->i", n, centre))[:, None]  # outward
    face = NominalFace("Face1", "other", {}, 600.0, np.array([[0, 0, 0], [10, 10, 10.0]]), vertices=v, triangles=t,
                       triangle_normals=n)
    nominal = Nominal("cube", (face,))
    dev = signed_deviations(nominal, np.array([[5, 5, 10.02], [5, 5, 9.97], [-0.5, 5, 5], [5, 5, 5]]))
    assert dev == pytest.approx([0.02, -0.03, 0.5, -5.0], abs=1e-9)
