"""Shared helpers of the kernels: normals from neighbours, the axis of a surface of revolution, meridian
coordinates, and the normalised coordinates that keep the solves well conditioned.

The normal line of every point of a surface of revolution (cylinder, cone, torus) meets the axis. A line with
direction ``u`` and moment ``m`` meets the normal line (p, n) iff ``u·(p × n) + m·n = 0`` — linear in (u, m)
(the linear line complex, Pottmann & Wallner): the axis is the eigenvector of the smallest eigenvalue of the 6×6
moment matrix of the vectors (p × n, n), independent of the normals' signs.
"""

from __future__ import annotations

import numpy as np

from freecad_voxinspect.common.arrays import orthonormal_frame

NEIGHBOURS = 10


def estimate_normals(points: np.ndarray, k: int = NEIGHBOURS) -> np.ndarray:
    """Unit normals (unsigned) from the PCA of each point's ``k`` nearest neighbours.

    >>> p = np.random.default_rng(0).random((200, 3)) * [1, 1, 0]
    >>> bool(np.allclose(np.abs(estimate_normals(p)[:, 2]), 1))
    True
    """
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64)
    k = int(min(k, len(points)))
    _, idx = cKDTree(points).query(points, k=k)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vec = np.linalg.eigh(cov)
    return vec[:, :, 0]


def line_complex_axis(points: np.ndarray, normals: np.ndarray) -> tuple:
    """(point on the axis, unit direction, smallest-eigenvalue ratio) of the line all normal lines meet best.

    >>> t = np.linspace(0, 6, 60); p = np.column_stack([2 * np.cos(t), 2 * np.sin(t), t])
    >>> n = p * [1, 1, 0]
    >>> c, u, _ = line_complex_axis(p, n)
    >>> bool(abs(abs(u[2]) - 1) < 1e-9 and np.linalg.norm(c[:2]) < 1e-9)
    True
    """
    origin = points.mean(axis=0)
    q = points - origin
    scale = max(float(np.sqrt(np.mean(np.einsum("ij,ij->i", q, q)))), 1e-12)
    q = q / scale
    n = normals / np.maximum(np.linalg.norm(normals, axis=1), 1e-300)[:, None]
    pxn = np.cross(q, n)
    a, b, cc = pxn.T @ pxn, pxn.T @ n, n.T @ n
    # minimise |W (u, m)|² with |u| = 1 (not |(u, m)| = 1, whose minimum for a cylinder is the line at
    # infinity u = 0): m = −C⁺Bᵀu, then u is the smallest eigenvector of the Schur complement A − B C⁺ Bᵀ
    cinv = np.linalg.pinv(cc, rcond=1e-10)
    schur = a - b @ cinv @ b.T
    val, vec = np.linalg.eigh(0.5 * (schur + schur.T))
    u = vec[:, 0]
    m = -cinv @ b.T @ u
    if not np.all(np.isfinite(m)):
        return None, None, float("inf")
    m = m - (m @ u) * u  # a line's moment is ⊥ its direction
    c = np.cross(u, m)  # the axis point nearest the origin
    return origin + c * scale, u, float(val[0] / max(val.sum(), 1e-300))


def perpendicular_axis(normals: np.ndarray) -> np.ndarray:
    """The direction the normals are most nearly perpendicular to (a cylinder's or a small-angle cone's axis).

    Parameters
    ----------
    normals : (N, 3) ndarray
        Unit normals (their signs do not matter).

    Returns
    -------
    (3,) ndarray
        Unit direction (sign arbitrary).

    >>> t = np.linspace(0, 3, 30)
    >>> np.abs(perpendicular_axis(np.column_stack([np.cos(t), np.sin(t), 0 * t]))).round(9).tolist()
    [0.0, 0.0, 1.0]
    """
    _, vec = np.linalg.eigh(normals.T @ normals)
    return vec[:, 0]


def axis_point_from_normals(points: np.ndarray, normals: np.ndarray, axis: np.ndarray) -> np.ndarray | None:
    """Least-squares meeting point of the normal lines projected on the plane ⊥ ``axis`` (level with the
    centroid); None when the projected normals are (nearly) parallel.

    Parameters
    ----------
    points, normals : (N, 3) ndarray
    axis : (3,) ndarray
        Unit axis direction.

    Returns
    -------
    (3,) ndarray or None

    >>> t = np.linspace(0, 3, 30); n = np.column_stack([np.cos(t), np.sin(t), 0 * t])
    >>> (axis_point_from_normals(2 * n + [1, 2, 0], n, np.array([0, 0, 1.0])).round(9) + 0.0).tolist()
    [1.0, 2.0, 0.0]
    """
    e1, e2 = orthonormal_frame(axis)
    origin = points.mean(axis=0)
    q = np.column_stack([(points - origin) @ e1, (points - origin) @ e2])
    d = np.column_stack([normals @ e1, normals @ e2])
    length = np.linalg.norm(d, axis=1)
    ok = length > 1e-3
    if ok.sum() < 2:
        return None
    d = d[ok] / length[ok, None]
    proj = np.eye(2)[None] - d[:, :, None] * d[:, None, :]
    a = proj.sum(axis=0)
    b = np.einsum("nij,nj->i", proj, q[ok])
    if np.linalg.cond(a) > 1e8:
        return None
    c = np.linalg.solve(a, b)
    return origin + c[0] * e1 + c[1] * e2


def meridian(points: np.ndarray, centre: np.ndarray, axis: np.ndarray) -> tuple:
    """(h, ρ): height along ``axis`` from ``centre`` and distance from the axis of every point.

    >>> meridian(np.array([[3.0, 4, 2]]), np.zeros(3), np.array([0, 0, 1.0]))
    (array([2.]), array([5.]))
    """
    d = points - centre
    h = d @ axis
    rho = np.sqrt(np.maximum(np.einsum("ij,ij->i", d, d) - h ** 2, 0.0))
    return h, rho


def tilted(u0: np.ndarray, a: float, b: float, basis: tuple | None = None) -> np.ndarray:
    """``u0`` tilted by (a, b) along its orthonormal complement ``basis`` (computed when None), renormalised
    (the LM axis parameters).

    >>> tilted(np.array([0, 0, 1.0]), 0.0, 0.0).tolist()
    [0.0, 0.0, 1.0]
    """
    e1, e2 = orthonormal_frame(u0) if basis is None else basis
    u = u0 + a * e1 + b * e2
    return u / np.linalg.norm(u)


def subsample(points: np.ndarray, normals: np.ndarray | None, max_points: int) -> tuple:
    """Every k-th point (and normal), k = N // ``max_points``: fewer than 2·max_points remain (deterministic).

    >>> len(subsample(np.zeros((10, 3)), None, 4)[0]), len(subsample(np.zeros((10, 3)), None, 20)[0])
    (5, 10)
    """
    step = max(1, len(points) // max_points)
    return points[::step], None if normals is None else normals[::step]


def normalise(points: np.ndarray, normals: np.ndarray | None, max_points: int) -> tuple:
    """(q, normals, origin, scale): every k-th point (and normal, :func:`subsample`) moved to the centroid
    ``origin`` and divided by the rms distance ``scale`` from it (scale 0, q not divided, when all are equal) —
    the well-conditioned coordinates the sphere, cone and torus solves run in.

    >>> q, _, origin, scale = normalise(np.array([[1.0, 0, 0], [3.0, 0, 0]]), None, 100)
    >>> q.tolist(), origin.tolist(), scale
    ([[-1.0, 0.0, 0.0], [1.0, 0.0, 0.0]], [2.0, 0.0, 0.0], 1.0)
    """
    work, wn = subsample(points, normals, max_points)
    origin = work.mean(axis=0)
    q = work - origin
    scale = float(np.sqrt(np.mean(np.einsum("ij,ij->i", q, q))))
    return (q / scale if scale > 0 else q), wn, origin, scale
