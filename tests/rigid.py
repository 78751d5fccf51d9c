"""Rigid motions for the measurement tests: quaternion and axis-angle rotations, and a face moved with its
nominal parameters (the invariance tests move points and nominal together)."""

import numpy as np

from freecad_voxinspect.measure import FacePoints


def rotation(q) -> np.ndarray:
    """Rotation matrix of the (not necessarily unit) quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def axis_rotation(axis, deg) -> np.ndarray:
    """Rotation by ``deg`` degrees about ``axis`` (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    t = np.radians(deg)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * k + (1 - np.cos(t)) * k @ k


def moved(face: FacePoints, rot, t) -> FacePoints:
    """``face`` after x → rot·x + t, points and nominal parameters alike."""
    p = dict(face.params)
    for key in ("normal", "axis"):
        if key in p:
            p[key] = rot @ p[key]
    for key in ("point", "center"):
        if key in p:
            p[key] = rot @ p[key] + t
    if "offset" in p:
        p["offset"] = float(np.dot(p["normal"], p["point"]))
    return FacePoints(face.name, face.kind, p, face.points @ rot.T + t)
