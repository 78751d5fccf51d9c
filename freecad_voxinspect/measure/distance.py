"""Distance between two faces, as in thesis Chapter 5 §2.1.

Two (nominally parallel) planes A and B:

* ``least_squares`` (the value): LS plane of each face's robust points; d_AB = mean distance of B's
  points to A's plane = |n_A·(c_B − c_A)| (an LS plane passes through its centroid), d_BA likewise with
  n_B; value = (d_AB + d_BA) / 2, which cancels first-order errors of either normal.
* ``gauge`` — Gauge simulation: m = min(N_A, N_B) random couples (one point from each face, the
  smaller face's points all used once, the larger face sampled without replacement, seeded generator),
  each couple's distance along the mean normal n; min / mean / max.
* ``min_max`` — Min-Max Range: centroid distance along n (mean), with the innermost couple
  (min) and the outermost couple (max) along n.
* ``p10_90`` — 10-90 Percentile: median positions along n (mean); min = P10(B) − P90(A),
  max = P90(B) − P10(A), heights oriented so that B lies above A.

The thesis' three methods run on the points as given (so they show outliers; the percentile trims
them); least squares uses the robust inliers. The thesis measures along the IRS principal direction; here
n = the normalised mean of the two LS normals, the part's own direction, so no CAD registration matters.

Plane–cylinder: distance from the plane to the axis (midpoint of the axis within the feature length);
cylinder–cylinder: distance between (nominally parallel) axes, averaged both ways. Least squares only.
"""

from __future__ import annotations

import math

import numpy as np

from freecad_voxinspect.measure.fitting import PlaneLS, cylinder_surface, plane_surface, unit
from freecad_voxinspect.measure.result import Degenerate, FacePoints, Measurement, as_points, guarded
from freecad_voxinspect.measure.uncertainty import INSTRUMENT_U, expanded, mean_u


def _plane_distance_u(a: PlaneLS, b: PlaneLS, n: np.ndarray) -> float:
    """Standard uncertainty of the averaged LS distance: both centroids along n, both normals' tilt times
    the lateral offset of the centroids."""
    dc = b.centroid - a.centroid
    lateral = dc - n * np.dot(dc, n)
    u2 = mean_u(a.sigma, a.n) ** 2 + mean_u(b.sigma, b.n) ** 2
    for f in (a, b):
        tilt = f.tilt_u
        u2 += ((np.dot(lateral, f.e1) * tilt[0]) ** 2 + (np.dot(lateral, f.e2) * tilt[1]) ** 2) / 4
    return math.sqrt(u2)


def _triple(lo: float, mean: float, hi: float) -> dict:
    return {"min": float(lo), "mean": float(mean), "max": float(hi)}


@guarded
def plane_distance(face_a: FacePoints, face_b: FacePoints, rng: np.random.Generator | None = None,
                   instrument: float = INSTRUMENT_U) -> Measurement:
    """Distance (mm) between two nominally parallel planar faces; value = least squares."""
    rng = rng if rng is not None else np.random.default_rng(0)
    pa = as_points(face_a, 3, "a plane")
    pb = as_points(face_b, 3, "a plane")
    sa = plane_surface(pa, face_a.params.get("normal"), face_a.name)
    sb = plane_surface(pb, face_b.params.get("normal"), face_b.name)
    a, b = sa.fit, sb.fit
    cosang = float(np.dot(a.normal, b.normal))
    sign = 1.0 if cosang >= 0 else -1.0
    n = unit(a.normal + sign * b.normal)
    dc = b.centroid - a.centroid
    d_ab = abs(float(np.dot(a.normal, dc)))
    d_ba = abs(float(np.dot(b.normal, dc)))
    ls = (d_ab + d_ba) / 2
    # thesis methods on the points as given, heights along n with B above A
    ha, hb = pa @ n, pb @ n
    if hb.mean() < ha.mean():
        ha, hb = -ha, -hb
    m = min(len(ha), len(hb))
    ia = rng.permutation(len(ha))[:m]
    ib = rng.permutation(len(hb))[:m]
    couples = hb[ib] - ha[ia]
    methods = {
        "least_squares": ls, "a_to_b": d_ab, "b_to_a": d_ba,
        "angle_deg": float(np.degrees(np.arccos(min(1.0, abs(cosang))))),
        "gauge": {**_triple(couples.min(), couples.mean(), couples.max()), "couples": int(m)},
        "min_max": _triple(hb.min() - ha.max(), hb.mean() - ha.mean(), hb.max() - ha.min()),
        "p10_90": _triple(np.percentile(hb, 10) - np.percentile(ha, 90), np.median(hb) - np.median(ha),
                          np.percentile(hb, 90) - np.percentile(ha, 10)),
        "outliers": int(sa.outliers + sb.outliers),
    }
    u = _plane_distance_u(a, b, n)
    return Measurement(ls, expanded(u, instrument), a.n + b.n, methods)


def _line_distance(p: np.ndarray, c: np.ndarray, d: np.ndarray) -> float:
    q = p - c
    return float(np.linalg.norm(q - d * np.dot(q, d)))


@guarded
def distance(face_a: FacePoints, face_b: FacePoints, rng: np.random.Generator | None = None,
             instrument: float = INSTRUMENT_U) -> Measurement:
    """Distance (mm) between two faces: plane–plane (all methods), plane–axis or axis–axis (least squares)."""
    kinds = (face_a.kind, face_b.kind)
    if kinds == ("plane", "plane"):
        return plane_distance(face_a, face_b, rng, instrument)
    if set(kinds) - {"plane", "cylinder"}:
        raise Degenerate(f"distance between a {kinds[0]} ({face_a.name}) and a {kinds[1]} ({face_b.name}) "
                         "is not supported yet")
    if kinds == ("cylinder", "cylinder"):
        ca = cylinder_surface(as_points(face_a, 6, "a cylinder"), face_a.params, face_a.name).fit
        cb = cylinder_surface(as_points(face_b, 6, "a cylinder"), face_b.params, face_b.name).fit
        mid_a = ca.center + ca.axis * sum(ca.z_range) / 2
        mid_b = cb.center + cb.axis * sum(cb.z_range) / 2
        d1, d2 = _line_distance(mid_b, ca.center, ca.axis), _line_distance(mid_a, cb.center, cb.axis)
        value = (d1 + d2) / 2
        u = math.hypot(ca.lateral_u, cb.lateral_u)
        methods = {"least_squares": value, "a_to_b": d1, "b_to_a": d2,
                   "angle_deg": float(np.degrees(np.arccos(min(1.0, abs(float(np.dot(ca.axis, cb.axis)))))))}
        return Measurement(value, expanded(u, instrument), ca.n + cb.n, methods)
    plane_face, cyl_face = (face_a, face_b) if kinds[0] == "plane" else (face_b, face_a)
    sp = plane_surface(as_points(plane_face, 3, "a plane"), plane_face.params.get("normal"), plane_face.name)
    cy = cylinder_surface(as_points(cyl_face, 6, "a cylinder"), cyl_face.params, cyl_face.name).fit
    mid = cy.center + cy.axis * sum(cy.z_range) / 2
    value = abs(float(np.dot(sp.fit.normal, mid - sp.fit.centroid)))
    dc = mid - sp.fit.centroid
    lateral = dc - sp.fit.normal * np.dot(dc, sp.fit.normal)
    tilt = sp.fit.tilt_u
    u = math.sqrt(mean_u(sp.fit.sigma, sp.fit.n) ** 2 + cy.lateral_u ** 2
                  + (np.dot(lateral, sp.fit.e1) * tilt[0]) ** 2 + (np.dot(lateral, sp.fit.e2) * tilt[1]) ** 2)
    methods = {"least_squares": value,
               "angle_deg": float(np.degrees(np.arcsin(min(1.0, abs(float(np.dot(sp.fit.normal, cy.axis)))))))}
    return Measurement(value, expanded(u, instrument), sp.fit.n + cy.n, methods)

