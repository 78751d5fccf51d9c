"""Scan → CAD alignment without fixture or manual picking [thesis Ch. 5 §1.1, beyond it for the pose search].

Coarse: the segmentation's clusters are compared with the nominal faces. Candidate rotations map the scan's
IRS onto the nominal's dominant directions (the 24 signed axis permutations) and, for parts whose most
populated directions are not orthogonal, pairs of large clusters onto pairs of nominal directions with the
same angle. Each candidate is snapped onto the faces it matches (weighted Kabsch on the paired directions,
``snap_rotation``). For every rotation the translation is voted per nominal axis from plane offsets (along
the nominal normal, so drafted faces vote right) and cylinder axis positions, at the clusters' centroids. A pose scores the share of clustered points that land on a nominal face of the same type,
orientation and offset/radius, with the toleranced faces counting double (near-symmetric parts keep the pose
that explains what is measured). Fine: robust point-to-plane ICP (Tukey loss, shrinking correspondence
distance; open3d's algorithm, in numpy: ``icp_point_to_plane``) against samples of the nominal faces, its
residuals the exact distances to the faces' analytic surfaces (``surface_residuals``: the samples only say which
face a point is near — on a large part they lie millimetres apart) and each step kept within its window,
run on the best coarse poses; the pose leaving fewest points off the CAD once a smooth warp is removed wins,
(a winner leaving > 1 % off gets a translation multi-start first: a thin wall's two sides segmented as one
plane put the vote between them), then the best Tukey score at the noise σ̂ (never the segmentation's σ, which outliers inflate), then the
toleranced faces. The runner-up (the best *other* pose) is reported so a near-symmetry is never silent.

Robustness (issues #16, #12): ``screen_outliers`` estimates the scanner noise σ̂ from local plane fits,
pose-free, and drops isolated points when they are ≥ 1 % of the scan (10 % uniform outliers otherwise break
the segmentation); ``pose_quality`` judges the final pose by the *smoothness* of its residuals: a warped
good part leaves large residuals that a low-order displacement field explains (its amplitude is reported),
a wrong pose or another part leaves residuals no smooth field explains, or points off the CAD. The gates
themselves are ``inspect.pose_failure``.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from freecad_voxinspect.common.arrays import mad_scale
from freecad_voxinspect.common.errors import InspectionError
from freecad_voxinspect.nominal.faces import Nominal
from freecad_voxinspect.common.progress import ProgressFn, null_progress
from freecad_voxinspect.nominal.sampling import SurfaceSamples


@dataclass(frozen=True)
class Alignment:
    """The 4×4 scan → CAD transform, ICP rms and inlier fraction, and how sure the pose search was."""

    matrix: np.ndarray
    rms: float
    fitness: float
    score: float
    runner_up: float
    ambiguous: bool
    candidates: int
    notes: tuple = field(default_factory=tuple)
    quality: "PoseQuality | None" = None

    def to_json(self) -> dict:
        out = {"matrix": [[float(x) for x in row] for row in self.matrix], "rms": float(self.rms),
               "fitness": float(self.fitness), "score": float(self.score), "runner_up": float(self.runner_up),
               "ambiguous": bool(self.ambiguous), "candidates": int(self.candidates), "notes": list(self.notes)}
        if self.quality is not None:
            out.update(self.quality.to_json())
        return out


@dataclass(frozen=True)
class PoseQuality:
    """How well a pose explains the scan, judged by the residual's smoothness (see ``pose_quality``).

    ``noise_sigma``: the scanner noise σ̂ estimated from the scan itself (local plane fits, pose-free);
    ``residual_rms``: rms of the rigid residuals of the points near the CAD; ``smooth_residual``: the largest
    deviation (99.5th percentile) a smooth low-order displacement field of the part explains (warpage);
    ``residual_sigma``: robust σ of what that field leaves; ``explained``: share of the scan within 4σ̂ of the
    CAD once the field is removed; ``off_cad``: share farther than max(10σ̂, 0.1 mm) from it (or not near
    it at all)."""

    noise_sigma: float
    residual_rms: float
    smooth_residual: float
    residual_sigma: float
    explained: float
    off_cad: float
    method: str = "bestfit"

    def to_json(self) -> dict:
        return {"noise_sigma": float(self.noise_sigma), "residual_rms": float(self.residual_rms),
                "smooth_residual_mm": float(self.smooth_residual), "residual_sigma": float(self.residual_sigma),
                "smooth_fitness": float(self.explained), "off_cad": float(self.off_cad), "method": self.method}


@dataclass(frozen=True)
class _Feature:
    kind: str            # plane | cylinder
    direction: np.ndarray  # plane normal / cylinder axis (unit)
    point: np.ndarray    # plane point / point on axis
    radius: float
    weight: float
    name: str = ""


def _signed_permutations() -> list:
    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1, -1), repeat=3):
            m = np.zeros((3, 3))
            for r, (c, s) in enumerate(zip(perm, signs)):
                m[r, c] = s
            if np.linalg.det(m) > 0:
                mats.append(m)
    return mats


def nominal_features(nominal: Nominal) -> list:
    """Plane and cylinder faces of the nominal as alignment features (weight = area)."""
    feats = []
    for f in nominal.faces:
        if f.kind == "plane":
            feats.append(_Feature("plane", np.asarray(f.params["normal"], float), np.asarray(f.params["point"], float),
                                  0.0, float(f.area), f.name))
        elif f.kind == "cylinder":
            feats.append(_Feature("cylinder", np.asarray(f.params["axis"], float),
                                  np.asarray(f.params["center"], float), float(f.params["radius"]), float(f.area),
                                  f.name))
    return feats


def cluster_features(clusters, points: np.ndarray | None = None) -> list:
    """Segmentation clusters as alignment features (weight = points). With the scan ``points``, a feature's
    point is the foot of its points' centroid on the plane / axis — not the foot from the scan's origin, which
    can lie 100 mm away, where a 0.1° tilt between the fitted and the nominal face is a 0.2 mm offset."""
    feats = []
    for c in clusters:
        centre = None
        if points is not None and len(c.points):
            centre = np.asarray(points[np.asarray(c.points)], float).mean(axis=0)
        if c.type == "plane":
            n = np.asarray(c.normal, float)
            p = n * c.offset if centre is None else centre - (float(n @ centre) - c.offset) * n
            feats.append(_Feature("plane", n, p, 0.0, float(len(c.points)), str(c.id)))
        elif c.type == "cylinder":  # cones, spheres, tori, free form: not alignment features (yet)
            a, p = np.asarray(c.axis, float), np.asarray(c.axis_point, float)
            if centre is not None:
                p = p + float(a @ (centre - p)) / float(a @ a) * a
            feats.append(_Feature("cylinder", a, p, float(c.radius), float(len(c.points)), str(c.id)))
    return feats


def dominant_directions(features: list, cos_tol: float = np.cos(np.radians(2.0))) -> tuple:
    """Sign-free directions of planes and cylinder axes, merged within 2°, with summed weights (descending)."""
    dirs, weights = [], []
    for f in sorted(features, key=lambda f: -f.weight):
        for i, d in enumerate(dirs):
            if abs(float(d @ f.direction)) >= cos_tol:
                weights[i] += f.weight
                break
        else:
            dirs.append(f.direction / np.linalg.norm(f.direction))
            weights.append(f.weight)
    order = np.argsort(-np.asarray(weights))
    return np.array(dirs)[order] if dirs else np.zeros((0, 3)), np.asarray(weights)[order]


def frame_from_directions(dirs: np.ndarray) -> np.ndarray | None:
    """Rows: the first direction, the first one orthogonal to it (within ~6°), their cross product."""
    if len(dirs) == 0:
        return None
    x = dirs[0]
    for d in dirs[1:]:
        if abs(float(d @ x)) < 0.1:
            y = d - (d @ x) * x
            y /= np.linalg.norm(y)
            return np.vstack([x, y, np.cross(x, y)])
    return None


def _rotation_from_pairs(a1, a2, b1, b2) -> np.ndarray | None:
    """Rotation R with R·a ≈ b for two direction pairs (Kabsch on the pairs and their cross product)."""
    A = np.vstack([a1, a2, np.cross(a1, a2)])
    B = np.vstack([b1, b2, np.cross(b1, b2)])
    if np.linalg.norm(A[2]) < 0.1 or np.linalg.norm(B[2]) < 0.1:
        return None
    u, _, vt = np.linalg.svd(B.T @ A)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1, 1, d]) @ vt


def candidate_rotations(scan_irs: np.ndarray, scan_dirs: np.ndarray, nom_dirs: np.ndarray,
                        max_pairs: int = 4) -> list:
    """Scan → CAD rotations to try (deduplicated)."""
    cands = []
    nom_frame = frame_from_directions(nom_dirs)
    if nom_frame is not None:
        for P in _signed_permutations():
            cands.append(nom_frame.T @ P @ scan_irs)
    top_s, top_n = scan_dirs[:max_pairs], nom_dirs[: max_pairs + 2]
    for (i, j) in itertools.combinations(range(len(top_s)), 2):
        ang_s = abs(float(top_s[i] @ top_s[j]))
        for (k, l) in itertools.permutations(range(len(top_n)), 2):
            if abs(abs(float(top_n[k] @ top_n[l])) - ang_s) > 0.035:
                continue
            for s1, s2 in itertools.product((1, -1), repeat=2):
                R = _rotation_from_pairs(top_s[i], top_s[j], s1 * top_n[k], s2 * top_n[l])
                if R is not None and np.linalg.det(R) > 0:
                    cands.append(R)
    unique = []
    for R in cands:
        if not any(np.abs(R - U).max() < 1e-3 for U in unique):
            unique.append(R)
    return unique


def _rotation_onto(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a onto unit vector b."""
    v, c = np.cross(a, b), float(a @ b)
    if np.linalg.norm(v) < 1e-12:
        if c > 0:
            return np.eye(3)
        e1 = np.cross(a, [1.0, 0, 0] if abs(a[0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        return 2 * np.outer(e1, e1) - np.eye(3)
    k = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + k + k @ k / (1 + c)


def _about(axis: np.ndarray, theta: float) -> np.ndarray:
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(theta) * k + (1 - np.cos(theta)) * k @ k


def axisymmetric_rotations(scan_feats: list, nom_feats: list, scan_axis: np.ndarray, nom_axis: np.ndarray,
                           tol: float) -> list:
    """Rotations for parts with a single dominant direction (flanges, bushes): the axis is mapped both ways
    and the turn about it is taken from pairs of off-axis cylinders of equal radius (bolt holes)."""
    def main_cylinder(feats, axis):
        cyl = [f for f in feats if f.kind == "cylinder" and abs(float(f.direction @ axis)) > 0.999]
        return max(cyl, key=lambda f: f.weight, default=None)

    ms, mn = main_cylinder(scan_feats, scan_axis), main_cylinder(nom_feats, nom_axis)
    out = []
    for sign in (1.0, -1.0):
        R0 = _rotation_onto(scan_axis, sign * nom_axis)
        out.append(R0)
        if ms is None or mn is None:
            continue
        e1 = np.cross(nom_axis, [1.0, 0, 0] if abs(nom_axis[0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(nom_axis, e1)

        def polar(p, centre):
            d = p - centre
            d = d - (d @ nom_axis) * nom_axis
            return np.hypot(d @ e1, d @ e2), np.arctan2(d @ e2, d @ e1)

        scan_off = [f for f in scan_feats if f.kind == "cylinder" and f is not ms]
        nom_off = [f for f in nom_feats if f.kind == "cylinder" and f is not mn]
        for fs in scan_off:
            rs, phi = polar(R0 @ fs.point, R0 @ ms.point)
            if rs < tol:
                continue
            for fn in nom_off:
                rn, psi = polar(fn.point, mn.point)
                if abs(rs - rn) <= tol and abs(fs.radius - fn.radius) <= max(tol, 0.05 * fn.radius):
                    out.append(_about(nom_axis, psi - phi) @ R0)
    return out


def _dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """All dot products of the rows of ``a`` (m,3) with those of ``b`` (k,3): (m,k), summed x+y+z as ``a @ b``."""
    return a[:, None, 0] * b[None, :, 0] + a[:, None, 1] * b[None, :, 1] + a[:, None, 2] * b[None, :, 2]


@dataclass(frozen=True)
class _Table:
    """A feature list as arrays (the pose search compares every scan feature with every nominal one, for every
    candidate rotation: vectorised, not a Python double loop)."""

    plane: np.ndarray      # (m,) bool
    direction: np.ndarray  # (m,3)
    point: np.ndarray      # (m,3)
    radius: np.ndarray     # (m,)
    weight: np.ndarray     # (m,)

    @classmethod
    def of(cls, feats: list) -> "_Table":
        m = len(feats)
        return cls(np.array([f.kind == "plane" for f in feats], dtype=bool).reshape(m),
                   np.array([f.direction for f in feats], dtype=float).reshape(m, 3),
                   np.array([f.point for f in feats], dtype=float).reshape(m, 3),
                   np.array([f.radius for f in feats], dtype=float).reshape(m),
                   np.array([f.weight for f in feats], dtype=float).reshape(m))


def snap_rotation(R: np.ndarray, scan_feats: list, nom_feats: list, max_deg: float = 4.0,
                  rounds: int = 3) -> np.ndarray:
    """Refine a candidate rotation on the features themselves: each scan plane normal / cylinder axis, turned
    by R, is paired with the nearest nominal direction of the same kind (sign-free, within ``max_deg``) and R
    is re-solved by weighted Kabsch on those pairs. A candidate built from the segmentation's IRS or from two
    cluster directions inherits their errors (a drafted, filleted box: 2°, enough to throw the translation
    vote off by millimetres); the rotation fitted to all matched faces does not. Unchanged when the pairs do
    not span two directions."""
    cos_max = np.cos(np.radians(max_deg))
    S, N = _Table.of(scan_feats), _Table.of(nom_feats)
    same = S.plane[:, None] == N.plane[None, :]
    for _ in range(rounds):
        D = S.direction @ R.T
        dots = _dots(D, N.direction)
        c = np.where(same, np.abs(dots), -1.0)
        # the last nominal feature of the largest |cos| (≥ cos_max) is the scan feature's partner
        last = c.shape[1] - 1 - np.argmax(c[:, ::-1], axis=1) if c.size else np.zeros(len(D), dtype=int)
        rows = np.arange(len(D))
        hit = c[rows, last] >= cos_max if c.size else np.zeros(len(D), dtype=bool)
        if hit.sum() < 2:
            return R
        a = S.direction[hit]
        b = N.direction[last[hit]] * np.sign(dots[rows[hit], last[hit]])[:, None]
        w = S.weight[hit]
        H = (b * w[:, None]).T @ a
        sv = np.linalg.svd(H, compute_uv=False)
        if sv[1] < 1e-3 * sv[0]:  # all pairs parallel: the turn about them is not determined
            return R
        u, _, vt = np.linalg.svd(H)
        R_new = u @ np.diag([1, 1, np.sign(np.linalg.det(u @ vt))]) @ vt
        if np.abs(R_new - R).max() < 1e-9:
            return R_new
        R = R_new
    return R


def _same_orientation(a: _Feature, b: _Feature, cos_tol: float) -> bool:
    return a.kind == b.kind and abs(float(a.direction @ b.direction)) >= cos_tol


def _vote_translation(R: np.ndarray, scan_feats: list, nom_feats: list, frame: np.ndarray, tol: float,
                      cos_tol: float) -> np.ndarray:
    """Translation voted per frame axis from plane offsets and cylinder axis positions."""
    S, N = _Table.of(scan_feats), _Table.of(nom_feats)
    sd, sp = S.direction @ R.T, S.point @ R.T
    same = (S.plane[:, None] == N.plane[None, :]) & (np.abs(_dots(sd, N.direction)) >= cos_tol)
    near_radius = np.abs(S.radius[:, None] - N.radius[None, :]) <= np.maximum(tol, 0.1 * N.radius)[None, :]
    t = np.zeros(3)
    for e in frame:
        ne = N.direction @ e
        # the shift along e that puts the scan feature on the nominal one: along the nominal normal
        # (a drafted face's points are far apart along the face: e·Δp would be off by tan(draft)·Δ)
        plane_pair = same & S.plane[:, None] & (np.abs(ne) >= cos_tol)[None, :]
        cyl_pair = same & ~S.plane[:, None] & (np.abs(ne) < 0.05)[None, :] & near_radius
        si, ni = np.nonzero(plane_pair | cyl_pair)  # row-major: scan feature by scan feature
        if not len(si):
            continue
        delta = N.point[ni] - sp[si]
        nd = N.direction[ni]
        along = np.sum(nd * delta, axis=1)
        is_plane = S.plane[si]
        with np.errstate(divide="ignore", invalid="ignore"):
            plane_cand = along / ne[ni]
        cyl_cand = (delta - along[:, None] * nd) @ e
        cand = np.where(is_plane, plane_cand, cyl_cand)
        scores = np.zeros(len(cand))
        for o in np.unique(si):  # each scan feature counts once per shift, however many faces it fits
            mine = si == o
            hit = (np.abs(cand[:, None] - cand[mine][None, :]) <= tol).any(axis=1)
            scores += S.weight[o] * hit
        t += cand[int(np.argmax(scores))] * e
    return t


def pose_score(R: np.ndarray, t: np.ndarray, scan_feats: list, nom_feats: list, tol: float, cos_tol: float,
               toleranced: set) -> float:
    """Share of clustered points on a matching nominal face (toleranced faces weigh double)."""
    S, N = _Table.of(scan_feats), _Table.of(nom_feats)
    total = float(S.weight.sum()) or 1.0
    d, p = S.direction @ R.T, S.point @ R.T + t
    same = (S.plane[:, None] == N.plane[None, :]) & (np.abs(_dots(d, N.direction)) >= cos_tol)
    off = p[:, None, :] - N.point[None, :, :]                                   # (m,k,3)
    along = np.sum(off * N.direction[None, :, :], axis=2)                         # (m,k)
    plane_ok = np.abs(along) <= tol
    radial = np.linalg.norm(off - along[..., None] * N.direction[None, :, :], axis=2)
    cyl_ok = (radial <= tol) & (np.abs(S.radius[:, None] - N.radius[None, :])
                                <= np.maximum(tol, 0.05 * N.radius)[None, :])
    ok = same & np.where(S.plane[:, None], plane_ok, cyl_ok)
    value = np.array([2.0 if f.name in toleranced else 1.0 for f in nom_feats]).reshape(len(nom_feats))
    best = np.where(ok, value[None, :], 0.0).max(axis=1, initial=0.0)
    return float(np.sum(S.weight * best)) / total


def _rodrigues(w: np.ndarray) -> np.ndarray:
    """Rotation matrix exp([w]×)."""
    theta = float(np.linalg.norm(w))
    if theta < 1e-15:
        return np.eye(3)
    return _about(w / theta, theta)


TANGENT_REACH = 2.5  # × the samples' mean spacing: how far along the surface a point may lie from its nearest
#                     samples (random samples of density 1/s² leave no point farther than 2.5 s: P = e^(−6.25π) ≈ 3·10⁻⁹)
NEAREST = 4  # samples (hence candidate faces) looked at per point for its exact distance to the CAD


def surface_residuals(moved: np.ndarray, target: SurfaceSamples, reach: float | None = None, k: int = NEAREST) -> tuple:
    """Exact point-to-CAD residuals of points already in CAD coordinates: ``(res, dist, normal, exact)``.

    The ``k`` nearest samples within ``reach`` (default ``TANGENT_REACH`` × the samples' spacing; Euclidean)
    name the candidate faces; each point's residual is its signed distance to the *exact* surface of the candidate
    face it lies closest to (``Surfaces.signed_distance``), with that surface's outward normal there — not to the
    tangent plane of the nearest sample, which errs by h²/2R on a face of radius R (h: up to the sample
    spacing, millimetres on a large part) and leaves points between sparse samples "far from the CAD". A face
    without analytic surface (B-spline) falls back to the sample's tangent plane (``exact`` False there). Points
    with no sample within ``reach`` get ``res`` = inf. ``dist``: the distance to the nearest sample."""
    n = len(moved)
    spacing = target.spacing or (sample_spacing(target) / 0.47)  # median NN distance of random samples ≈ 0.47 s
    reach = TANGENT_REACH * spacing if reach is None else float(reach)
    k = max(1, min(int(k), len(target)))
    d, idx = target.tree.query(moved, k=k, distance_upper_bound=reach, workers=-1)
    d, idx = d.reshape(n, k), idx.reshape(n, k)
    found = np.isfinite(d)
    safe = np.where(found, idx, 0)
    q, qn = target.points[safe], target.normals[safe]
    plane_res = np.einsum("ijk,ijk->ij", moved[:, None, :] - q, qn)
    res, nrm, exact = plane_res, qn, np.zeros((n, k), dtype=bool)
    if target.surfaces is not None:
        er, en = target.surfaces.signed_distance(np.repeat(moved, k, axis=0), target.face[safe].reshape(-1))
        er, en = er.reshape(n, k), en.reshape(n, k, 3)
        exact = np.isfinite(er)
        res = np.where(exact, er, plane_res)
        nrm = np.where(exact[..., None], en, qn)
    score = np.where(found, np.abs(res), np.inf)
    best = np.argmin(score, axis=1)
    rows = np.arange(n)
    out = np.where(found[rows, best], res[rows, best], np.inf)
    return out, d[:, 0], nrm[rows, best], exact[rows, best] & found[rows, best]


def icp_point_to_plane(source: np.ndarray, target: SurfaceSamples, init: np.ndarray, distances: tuple,
                       max_iteration: int = 30, relative: float = 1e-7, exact: bool = False) -> np.ndarray:
    """Robust point-to-plane ICP: for each correspondence distance in turn, Gauss–Newton steps on the
    Tukey-weighted residuals (p − q)·n of nearest-sample pairs within that distance (Tukey's k = the
    distance), linearised in a small rotation ω and translation t: r + (p×n)·ω + n·t. The same algorithm as
    open3d's ``registration_icp`` with ``TukeyLoss`` (checked against it in the tests), in numpy on the
    samples' k-d tree: deterministic, and no 1 s open3d import on the inspection path.

    ``exact``: the residual is the point's distance to the exact surface of the face it lies on
    (``surface_residuals``: Gauss–Newton on the true point-to-CAD distance, whose gradient is that surface's
    normal), the correspondences searched within the distance + ``TANGENT_REACH`` sample spacings, so sparse
    samples of a large part (millimetres apart) neither bias the fit on curved faces nor starve the last, tight
    window of pairs; a step then never moves a point farther than twice the window (a trust region). Either way
    directions the pairs do not constrain (a near-singular system — all pairs on one plane, condition 10^21) are
    not moved at all, so the pose is never thrown 10^17 mm away."""
    T = np.array(init, dtype=np.float64)
    source = np.asarray(source, dtype=np.float64)
    if not len(source) or not np.all(np.isfinite(T)):
        return T
    box = np.stack([source.min(axis=0), source.max(axis=0)])  # a step moves no point farther than a corner
    corners = np.array([[box[(m >> a) & 1, a] for a in range(3)] for m in range(8)])
    spacing = target.spacing or (sample_spacing(target) / 0.47 if exact else 0.0)
    for dist in distances:
        prev = None
        window = dist + (TANGENT_REACH * spacing if exact else 0.0)
        for _ in range(max_iteration):
            moved = source @ T[:3, :3].T + T[:3, 3]
            if exact:
                r, dnn, n, _ = surface_residuals(moved, target, reach=window)
                ok = np.isfinite(r) & (np.abs(r) <= dist)
                if ok.sum() < 6:
                    break
                p, r, n = moved[ok], r[ok], n[ok]
                fitness = ok.mean()
            else:
                d, idx = target.tree.query(moved, k=1, distance_upper_bound=dist, workers=-1)
                ok = np.isfinite(d)
                if ok.sum() < 6:
                    break
                p, q, n = moved[ok], target.points[idx[ok]], target.normals[idx[ok]]
                r = np.einsum("ij,ij->i", p - q, n)
                fitness = ok.mean()
            w = np.clip(1.0 - (r / dist) ** 2, 0.0, None) ** 2
            a = np.hstack([np.cross(p, n), n])
            aw = a * w[:, None]
            h = aw.T @ a
            g = aw.T @ r
            if not (np.all(np.isfinite(h)) and np.all(np.isfinite(g))) or w.sum() <= 0:
                break
            lam, vec = np.linalg.eigh(h)
            if lam.min() > 1e-12 * max(lam.max(), 1e-300):
                x = -np.linalg.solve(h, g)
            else:  # (near) singular — e.g. every pair on one plane: move only along what the pairs constrain
                keep = lam > 1e-12 * max(lam.max(), 1e-300)
                x = -(vec[:, keep] @ ((vec[:, keep].T @ g) / lam[keep])) if keep.any() else np.zeros(6)
            if not np.all(np.isfinite(x)):  # degenerate: keep the last finite transform
                break
            step = np.eye(4)
            step[:3, :3], step[:3, 3] = _rodrigues(x[:3]), x[3:]
            if exact:  # beyond twice its window the linearisation means nothing: the step is scaled down
                c = corners @ T[:3, :3].T + T[:3, 3]
                motion = float(np.linalg.norm(c @ step[:3, :3].T + step[:3, 3] - c, axis=1).max())
                if motion > 2 * window:
                    x = x * (2 * window / motion)
                    step[:3, :3], step[:3, 3] = _rodrigues(x[:3]), x[3:]
            T = step @ T
            rmse = float(np.sqrt(np.mean(r ** 2)))
            if prev is not None and abs(fitness - prev[0]) <= relative * max(prev[0], 1e-300) \
                    and abs(rmse - prev[1]) <= relative * max(prev[1], 1e-300):
                break
            prev = (fitness, rmse)
    return T


def residuals(points: np.ndarray, target: SurfaceSamples, T: np.ndarray) -> tuple:
    """Residuals of transformed points against the CAD and the distance to the nearest nominal sample: exact
    (``surface_residuals``) where the samples carry their faces' surfaces, else point-to-plane against the nearest
    sample."""
    moved = points @ T[:3, :3].T + T[:3, 3]
    if target.surfaces is not None:
        res, dist, _, _ = surface_residuals(moved, target)
        return res, dist
    dist, idx = target.tree.query(moved, k=1, workers=-1)
    return np.einsum("ij,ij->i", moved - target.points[idx], target.normals[idx]), dist


@dataclass(frozen=True)
class Screening:
    """Pose-free look at the scan before segmentation: the scanner noise σ̂ (median rms of local plane fits on
    the k nearest neighbours of probe points), the share of isolated points (k-th neighbour farther than
    ``FAR_FACTOR`` × the median), and — when that share is ≥ ``MIN_ISOLATED`` — the mask of the points kept."""

    sigma: float
    isolated_share: float
    keep: np.ndarray | None
    spacing: float

    @property
    def removed(self) -> int:
        return 0 if self.keep is None else int(np.count_nonzero(~self.keep))


FAR_FACTOR = 4.0
MIN_ISOLATED = 0.01
MAX_TREE = 250_000  # the screening tree holds at most this many points (speed on dense scans)


def screen_outliers(points: np.ndarray, k: int = 12, probe: int = 5000, seed: int = 0) -> Screening:
    """See ``Screening``. Uniform outliers (stray reflections, dust) are isolated in 3-D while scan points lie
    on a surface: at 10 % of them the segmentation's voxel noise estimate (and with it every cluster) breaks,
    so the caller drops them; a clean scan (e.g. 0.15 % outliers) is left exactly as it is."""
    from scipy.spatial import cKDTree

    points = np.asarray(points, dtype=np.float64)
    n = len(points)
    if n < 4 * k:
        return Screening(0.0, 0.0, None, 0.0)
    rng = np.random.default_rng(seed)
    # beyond MAX_TREE points the tree holds a random MAX_TREE of them: distances grow by √(n/MAX_TREE) for
    # every point alike, so the isolation test is unchanged and the reported spacing is scaled back
    base = points if n <= MAX_TREE else points[np.sort(rng.choice(n, MAX_TREE, replace=False))]
    thin = float(np.sqrt(len(base) / n))
    tree = cKDTree(base)
    pick = np.sort(rng.choice(len(base), min(probe, len(base)), replace=False))
    d, idx = tree.query(base[pick], k=k + 1, workers=-1)
    dk = d[:, -1]
    med = float(np.median(dk))
    far = dk > FAR_FACTOR * med
    nb = base[idx[~far, 1:]]
    x = nb - nb.mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", x, x) / k
    lam = np.linalg.eigvalsh(cov)[:, 0]
    sigma = float(np.sqrt(max(float(np.median(lam)), 0.0) * k / (k - 3))) if len(lam) else 0.0
    share = float(far.mean())
    keep = None
    if share >= MIN_ISOLATED:
        keep = np.empty(n, dtype=bool)
        own = 1 if n <= MAX_TREE else 0  # a point of the tree finds itself first
        for lo in range(0, n, 1 << 20):
            dall, _ = tree.query(points[lo:lo + (1 << 20)], k=k + own, workers=-1)
            keep[lo:lo + len(dall)] = dall[:, -1] <= FAR_FACTOR * med
    return Screening(sigma, share, keep, med * thin / float(np.sqrt(k / np.pi)))


SMOOTH_DEGREE = 3  # a bow (x²), a twist (xy), one face bowed while its opposite stays flat (x²z)
SIGMA_FLOOR = 0.001   # mm: below this σ̂ the nominal samples' own discretisation dominates the residuals
OFF_CAD_SIGMAS = 10.0
OFF_CAD_MIN = 0.1     # mm: what a smooth field leaves of a local warp stays below this
SHIFT_SEARCH_OFF = 0.01  # a best pose leaving more than this share off the CAD gets a translation multi-start
SHIFT_ICP_STEPS = 10  # Gauss–Newton steps per window for each start of that search (a warped part never converges)


def _monomials(x: np.ndarray, degree: int) -> np.ndarray:
    cols = [np.ones(len(x))]
    for d in range(1, degree + 1):
        for combo in itertools.combinations_with_replacement(range(3), d):
            cols.append(np.prod(x[:, list(combo)], axis=1))
    return np.stack(cols, axis=1)


def sample_spacing(samples: SurfaceSamples, probes: int = 2000) -> float:
    """The typical distance between neighbouring nominal samples (median nearest-neighbour distance of a seeded
    subset)."""
    n = len(samples)
    if n < 2:
        return 0.0
    pick = np.random.default_rng(0).choice(n, size=min(probes, n), replace=False)
    d, _ = samples.tree.query(samples.points[pick], k=2)
    return float(np.median(d[:, 1]))


def pose_quality(points: np.ndarray, samples: SurfaceSamples, T: np.ndarray, sigma: float,
                 reach: float = 0.6, degree: int = SMOOTH_DEGREE, rounds: int = 8) -> PoseQuality:
    """Judge a pose by the smoothness of its residuals (``PoseQuality``).

    The signed residual r of a point to the CAD (its exact distance to the surface of the face it lies on,
    ``surface_residuals``; normal n) is modelled as n·u(x) + noise,
    u a smooth displacement field of the part (a polynomial of ``degree`` in the normalised CAD coordinates,
    per component: rigid motion is degree 1, a bow or twist degree 2), fitted by Tukey IRLS on the points
    within ``reach`` of the CAD. A warped good part leaves large but smooth residuals: the field explains
    them and leaves ~σ̂. A wrong pose or another part leaves large residuals no smooth field explains."""
    sigma = max(float(sigma), SIGMA_FLOOR)
    moved = points @ T[:3, :3].T + T[:3, 3]
    # exact distances to the faces' surfaces (``surface_residuals``): sparse samples of a large part (one every
    # ~2.5 mm on an 800 mm plate) neither leave points between them "off the CAD" nor err by h²/2R on curved
    # faces. Only where a face has no analytic surface (B-spline) is the residual the nearest sample's tangent
    # plane's, and there only points clearly beyond that error (half the sample spacing) are off the CAD.
    if samples.surfaces is not None:
        res, dist, nrm_all, exact = surface_residuals(moved, samples)
    else:
        dist, idx = samples.tree.query(moved, k=1, workers=-1)
        res = np.einsum("ij,ij->i", moved - samples.points[idx], samples.normals[idx])
        nrm_all, exact = samples.normals[idx], np.zeros(len(moved), dtype=bool)
        res = np.where(dist <= max(reach, 2.5 * sample_spacing(samples)), res, np.inf)
    near = np.isfinite(res) & (np.abs(res) <= reach)
    off_limit = np.full(len(points), max(OFF_CAD_SIGMAS * sigma, OFF_CAD_MIN))
    if not exact.all():
        off_limit[~exact] = max(off_limit[0], 0.5 * sample_spacing(samples))
    if near.sum() < 50:
        return PoseQuality(sigma, float("inf"), 0.0, float("inf"), 0.0, 1.0)
    x, r, nrm = moved[near], res[near], nrm_all[near]
    lo, hi = x.min(axis=0), x.max(axis=0)
    u = (x - (lo + hi) / 2) / np.maximum((hi - lo) / 2, 1e-9)
    phi = _monomials(u, degree)
    a = np.concatenate([phi * nrm[:, [k]] for k in range(3)], axis=1)
    coef = np.zeros(a.shape[1])
    e = r.copy()
    for _ in range(rounds):
        scale = max(mad_scale(e), sigma)
        c = 4.685 * scale
        w = np.clip(1.0 - (e / c) ** 2, 0.0, None) ** 2
        aw = a * w[:, None]
        try:
            coef = np.linalg.lstsq(aw.T @ a + 1e-12 * np.eye(a.shape[1]), aw.T @ r, rcond=None)[0]
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(coef)):
            coef = np.zeros(a.shape[1])
            break
        e = r - a @ coef
    field_r = a @ coef
    resid_sigma = mad_scale(e)
    ok = np.abs(e) <= 4 * sigma
    explained = float(ok.sum()) / len(points)
    # off the CAD: beyond the reach, or farther than OFF_CAD_SIGMAS·σ̂ (≥ OFF_CAD_MIN) from it once the smooth
    # field is removed — real surfaces where the CAD has none, not the noise's tail
    off = float(len(points) - np.count_nonzero(np.abs(e) <= off_limit[near])) / len(points)
    smooth = float(np.percentile(np.abs(field_r[ok]), 99.5)) if ok.any() else 0.0
    rms = float(np.sqrt(np.mean(r ** 2)))
    return PoseQuality(sigma, rms, smooth, resid_sigma, explained, off)


def align(points: np.ndarray, segmentation, nominal: Nominal, samples: SurfaceSamples,
          toleranced: set = frozenset(), seed: int = 0, tol: float | None = None, top: int = 3,
          sigma: float | None = None, progress: ProgressFn = null_progress) -> Alignment:
    """Find the rigid transform scan → CAD (see module docstring). ``sigma``: the scanner noise σ̂ (default:
    estimated from the scan, ``screen_outliers``); it sets the inlier window of the pose scores, not the
    segmentation's σ, which outliers can inflate."""
    nom_feats = nominal_features(nominal)
    scan_feats = cluster_features(segmentation.clusters, points)
    if not scan_feats:
        raise InspectionError("the segmentation found no plane or cylinder in the scan: nothing to align")
    if not nom_feats:
        raise InspectionError(f"{nominal.name} has no plane or cylinder face: nothing to align to")
    diag = float(np.linalg.norm(nominal.bbox[1] - nominal.bbox[0])) if np.any(nominal.bbox) else 100.0
    tol = tol if tol is not None else max(0.2, 0.005 * diag)
    cos_tol = np.cos(np.radians(2.0))
    nom_dirs, _ = dominant_directions(nom_feats)
    scan_dirs, _ = dominant_directions(scan_feats)
    frame = frame_from_directions(nom_dirs)
    if frame is None:
        frame = np.eye(3)
    rotations = candidate_rotations(np.asarray(segmentation.irs), scan_dirs, nom_dirs)
    if frame_from_directions(nom_dirs) is None and len(nom_dirs) and len(scan_dirs):
        rotations += axisymmetric_rotations(scan_feats, nom_feats, scan_dirs[0], nom_dirs[0], tol)
        e1 = np.cross(nom_dirs[0], [1.0, 0, 0] if abs(nom_dirs[0][0]) < 0.9 else [0, 1.0, 0])
        e1 /= np.linalg.norm(e1)
        frame = np.vstack([nom_dirs[0], e1, np.cross(nom_dirs[0], e1)])
    scored = []
    for R in rotations:
        R = snap_rotation(R, scan_feats, nom_feats)
        t = _vote_translation(R, scan_feats, nom_feats, frame, tol, cos_tol)
        scored.append((pose_score(R, t, scan_feats, nom_feats, tol, cos_tol, set(toleranced)), R, t))
    scored.sort(key=lambda x: -x[0])
    progress(0.4, "coarse alignment")
    rng = np.random.default_rng(seed)
    source = points if len(points) <= 20_000 else points[np.sort(rng.choice(len(points), 20_000, replace=False))]
    spacing = float(np.sqrt(sum(f.area for f in nominal.faces) / max(len(samples), 1)))
    if sigma is None or not np.isfinite(sigma) or sigma <= 0:
        sigma = screen_outliers(points, seed=seed).sigma or float(segmentation.sigma)
    sigma = float(sigma)
    inlier = max(3.0 * min(sigma, float(segmentation.sigma)), 0.01)
    step = max(1, len(samples) // 60_000)  # point-to-plane ICP needs normals, not density
    coarse = samples.every(step)
    if not coarse.spacing:
        coarse = SurfaceSamples(coarse.points, coarse.normals, coarse.face, coarse.surfaces, spacing * np.sqrt(step))
    coarse_spacing = spacing * np.sqrt(step)
    quick = source[:: max(1, len(source) // 5000)]  # candidates are told apart on 5 000 points

    def evaluate(T, pts):
        """(fitness, inlier rms, Tukey score): the score weighs every point by Tukey's biweight of its
        residual at the inlier window, so a pose is judged by how tightly it explains the scan, whatever the
        outliers do (they weigh 0), and a non-finite transform scores nothing."""
        if not np.all(np.isfinite(T)):
            return 0.0, float("inf"), 0.0
        res, dist = residuals(pts, samples, T)
        ok = (np.abs(res) <= inlier) & (dist <= max(3, TANGENT_REACH) * spacing + inlier)
        tukey = float(np.mean(np.where(ok, (1.0 - (res / inlier) ** 2) ** 2, 0.0)))
        return float(ok.mean()), (float(np.sqrt(np.mean(res[ok] ** 2))) if ok.any() else float("inf")), tukey

    def shift_search(r):
        """Multi-start along each frame axis for a winner that leaves points off the CAD: a thin wall's two
        sides segmented as one plane put the translation vote halfway between them, and the ICP then settles
        one wall thickness off (the 0.8 mm shell: 30 % of the points off). ICP from the pose shifted by
        ±2·tol … ±8·tol per axis (coordinate descent, two sweeps, the second only if the first moved the pose), each
        start judged after ``SHIFT_ICP_STEPS`` steps per window; a start is kept only when it leaves fewer points off
        the CAD. The gates judge the result as any other pose."""
        cur, unchanged = r, 0
        for e in [*frame, *frame]:  # twice: a greedy first step along one axis can be undone after the others
            if cur[6] <= SHIFT_SEARCH_OFF / 2 or unchanged == len(frame):
                break  # (a whole sweep that moved nothing would only repeat itself)
            here = cur
            for k in (1, 2, 3, 4):
                for sgn in (1.0, -1.0):
                    init = cur[3].copy()
                    init[:3, 3] += sgn * k * 2 * tol * e
                    # a start is judged, not finished: the winner is refined on the full subsample below
                    T = icp_point_to_plane(quick, coarse, init, (tol, 0.1), exact=True, max_iteration=SHIFT_ICP_STEPS)
                    if not np.all(np.isfinite(T)):
                        continue
                    off = pose_quality(quick, samples, T, sigma).off_cad
                    if off < here[6] - 0.005:
                        fitness, rms, tukey = evaluate(T, quick)
                        here = [fitness, -rms, cur[2], T, rms, tukey, off]
            unchanged = unchanged + 1 if here is cur else 0
            cur = here
        return cur

    results, seen = [], []
    for score, R, t in scored:
        if len(results) >= top or score <= 0:
            break
        if any(np.abs(R - S).max() < 1e-3 and np.linalg.norm(t - u) < tol for S, u in seen):
            continue
        seen.append((R, t))
        init = np.eye(4)
        init[:3, :3], init[:3, 3] = R, t
        # both fits from the candidate — exact distances and the nearest samples' tangent planes — and the one
        # leaving fewer points off the CAD is kept (the exact one needs a start within its window; the plain one
        # reaches farther on some axisymmetric parts, e.g. nist_ftc_11)
        tried = []
        for exact in (True, False):
            T = icp_point_to_plane(quick, coarse, init, (3 * tol, tol, 0.1), exact=exact)
            if np.all(np.isfinite(T)):
                tried.append((pose_quality(quick, samples, T, sigma).off_cad, not exact, T))
        if not tried:
            continue
        off, _, T = min(tried, key=lambda x: (x[0], x[1]))
        fitness, rms, tukey = evaluate(T, quick)
        results.append([fitness, -rms, score, T, rms, tukey, off])
    if results:
        # fewest points off the CAD once a smooth warp is removed (a 180° turn of the lever leaves its pins off:
        # ≥ 3 % against ≤ 1.3 % for the true pose, warped, scaled or not — where rigid scores can prefer the
        # turn), then the Tukey score at the noise σ̂ (outliers weigh nothing), then the toleranced faces for
        # near-symmetric parts; only the winner is refined on the full subsample
        rank = lambda r: (-round(r[6], 2), round(r[5], 2), r[2], r[5])  # noqa: E731
        results.sort(key=rank, reverse=True)
        if results[0][6] > SHIFT_SEARCH_OFF:
            results[0] = shift_search(results[0])
            results.sort(key=rank, reverse=True)
        best = results[0]
        best_quick, best_fit, best_T = best[5], best[0], best[3].copy()
        # the runner-up is the best *other* pose: candidates the ICP took to the winner's pose are one pose
        others = [r for r in results[1:] if np.abs(r[3][:3, :3] - best_T[:3, :3]).max() > 1e-2
                  or np.linalg.norm(r[3][:3, 3] - best_T[:3, 3]) > tol]
        before = evaluate(best[3], source)
        # the refinement is kept unless it explains clearly fewer points (it never trades a good pose for a worse
        # one): the exact fit first, else the plain one
        for exact in (True, False):
            refined = icp_point_to_plane(source, coarse, best[3], (0.1, max(0.03, 2 * coarse_spacing)), exact=exact)
            after = evaluate(refined, source) if np.all(np.isfinite(refined)) else (0.0, float("inf"), 0.0)
            if after[0] >= before[0] - 0.01:
                best[3] = refined
                before = after
                break
        best[0], best[4], best[5] = before
        best[1] = -best[4]
    if not results:
        raise InspectionError("no pose of the scan matches the CAD: is it a scan of this part?")
    fitness, _, score, T, rms, _, _ = results[0]
    quality = pose_quality(source, samples, T, sigma)
    runner = others[0][0] if others else 0.0
    notes = []
    ambiguous = bool(others) and others[0][5] >= best_quick - 0.01  # both on the same 5 000 points
    if ambiguous:
        notes.append(f"near-symmetric part: a second pose explains {runner:.1%} of the points "
                     f"against {best_fit:.1%}; the pose that best explains the toleranced faces was kept")
    progress(1.0, "fine alignment")
    return Alignment(T, rms, fitness, score, runner, ambiguous, len(rotations), tuple(notes), quality)
