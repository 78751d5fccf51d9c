"""The inspection pipeline: a raw scan in any pose + the nominal + the plan → a verdict per characteristic.

units check → segment (segment.py) → align (align.py: coarse pose search + robust ICP) → match faces and
select their points (match.py) → measure (measure/) → decide (decide.py, ISO 14253-1) → the ``results.json``
document. Nothing is guessed silently: a scan in metres is detected and scaled with a warning, a scan that does
not fit the part (another part, 90 % outliers) leaves every characteristic "not measured" with the reason.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from freecad_voxinspect.register.align import align as align_scan
from freecad_voxinspect.register.align import screen_outliers
from freecad_voxinspect.measure.decide import INFO, NOT_MEASURED, SEVERITY, decide_characteristic, worst_verdict
from freecad_voxinspect.common.errors import InputError, InspectionError, VoxInspectError
from freecad_voxinspect.common.vocabulary import ALIGN_MODES
from freecad_voxinspect.register.match import match_faces
from freecad_voxinspect.measure import INSTRUMENT_U, FacePoints, measure_characteristic
from freecad_voxinspect.measure.bonus import material_condition, zone_limit
from freecad_voxinspect.measure.depth import hole_depth_instance
from freecad_voxinspect.measure.features import (
    ANGLE_TOL,
    DRAFT,
    LENGTH_TOL,
    drafted_distance,
    group_features,
    nominal_distance,
    nominal_size,
    opposite_planes,
    same_surface,
)
from freecad_voxinspect.nominal.faces import Nominal
from freecad_voxinspect.plan.model import absolute_limits, is_face_name, parse_datum_ref
from freecad_voxinspect.common.progress import ProgressFn, null_progress, scaled
from freecad_voxinspect.nominal.sampling import sample_surface
from freecad_voxinspect.segment.pipeline import segment

MIN_FITNESS = 0.5  # below this share of scan points on the CAD after ICP, the scan is not of this part
MAX_RESIDUAL_SIGMAS = 4.0  # a pose whose residuals (less a smooth warp) spread wider than this × σ̂ is no pose
MAX_OFF_CAD = 0.03  # more than this share of the (outlier-screened) scan off the CAD: another part, or a
#                    180° turn of a near-symmetric part (the lever turned leaves its pins off: 3.7–5 %)


MAX_BAND = 2.4  # mm: the widest match band a face that deviates beyond the default band is matched with


def widen_clipped(matches: dict, toleranced, warnings: list, rematch, band: float) -> dict:
    """Faces the match band cut off (``FaceMatch.clipped``: a tilted, shifted or bent face whose points lie
    beyond the band) matched again with the band doubled, up to :data:`MAX_BAND`; one still cut off is not
    measured (its kept points would understate its error: a wrong accept, or a Ⓜ bonus without a mating size)."""
    clipped = sorted(k for k, m in matches.items() if k in toleranced and not m.reason and m.clipped())
    if not clipped:
        return matches
    matches = dict(matches)
    b = band
    while clipped and b < MAX_BAND:
        b = min(2 * b, MAX_BAND)
        wider = rematch(b)
        for k in clipped:
            matches[k] = wider[k]
        warnings.append(f"{', '.join(clipped)} deviate(s) beyond the ±{b / 2:.2g} mm match band: matched with "
                        f"±{b:.2g} mm")
        clipped = [k for k in clipped if not wider[k].reason and wider[k].clipped()]
    for k in clipped:
        m = matches[k]
        matches[k] = type(m)(k, np.zeros(0, dtype=np.int64), m.clusters,
                             f"{k} deviates from the CAD by more than the widest match band (±{b:.2g} mm): not "
                             "measured", m.beyond)
    return matches


def pose_failure(alignment) -> str:
    """'' when the pose can be measured from, else why not (the gates of the alignment quality)."""
    q = alignment.quality
    if q is None:
        return "" if alignment.fitness >= MIN_FITNESS else (
            f"only {alignment.fitness:.0%} of the scan lies on the CAD after alignment: the scan is not of "
            "this part, or is mostly outliers")
    if not np.all(np.isfinite(alignment.matrix)):
        return "the alignment gave a non-finite transform: no pose"
    if not np.isfinite(q.residual_sigma) or q.residual_sigma > MAX_RESIDUAL_SIGMAS * q.noise_sigma:
        return (f"no reliable pose: the residuals spread {q.residual_sigma * 1000:.1f} µm (after removing a "
                f"smooth warp) against a scanner noise of {q.noise_sigma * 1000:.1f} µm — a wrong pose, or a scan "
                "of another part")
    if q.explained < MIN_FITNESS:
        return (f"only {q.explained:.0%} of the scan lies on the CAD after alignment: the scan is not of "
                "this part, or is mostly outliers")
    if q.off_cad > MAX_OFF_CAD:
        return (f"the scan does not match the CAD ({q.off_cad:.0%} of the points off the CAD): a scan of another "
                "part, or that many outliers")
    return ""


def check_units(points: np.ndarray, nominal: Nominal, scan_units: str = "auto") -> tuple:
    """(points in mm, warning or ''): scale a scan declared in metres or inches; in ``auto`` mode convert one that
    is 1/1000 of the CAD's size (metres), refuse one of 1/25.4 (inches: declare them) and sizes that match no
    unit. The size comparison is :func:`freecad_voxinspect.cloud.units.check_units`."""
    from freecad_voxinspect.cloud import units as scan_units_mod

    if scan_units in ("m", "in"):
        return (points * scan_units_mod.FACTORS[scan_units],
                f"scan converted from {scan_units_mod.NAMES[scan_units]} to millimetres (--scan-units {scan_units})")
    if scan_units not in ("auto", "mm"):
        raise VoxInspectError(f"unknown scan units '{scan_units}' (use mm, m, in or auto)")
    chk = scan_units_mod.check_units(points, nominal.bbox[1] - nominal.bbox[0])
    ext, cad = chk.scan_size, chk.part_size if chk.part_size is not None else 0.0
    if chk.units == "mm":
        return points, ""
    if chk.units == "m":
        if scan_units == "auto":
            return points * 1000.0, (f"the scan is about 1/1000 of the CAD's size ({ext:.4g} vs "
                                     f"{cad:.4g}): read as metres and converted to millimetres")
        raise InspectionError(f"the scan is about 1/1000 of the CAD's size ({ext:.4g} vs {cad:.4g} mm):"
                              " it looks like metres — use --scan-units m")
    if chk.units == "in":
        raise InspectionError(f"the scan is about 1/25.4 of the CAD's size ({ext:.4g} vs {cad:.4g} mm):"
                              " it looks like inches — use --scan-units in")
    raise InspectionError(f"the scan's size ({ext:.4g}) does not match the CAD's ({cad:.4g} mm) in "
                          "mm, m or inches: wrong units, or a scan of another part")


def _finite_or_none(x):
    return None if x is None or (isinstance(x, float) and math.isinf(x)) else x


def not_measured_entry(ch, reason: str = "") -> dict:
    """The results.json entry of a characteristic before (or instead of) its measurement."""
    lo, hi = absolute_limits(ch)
    return {"id": ch.id, "characteristic": ch.characteristic, "features": list(ch.features),
            "datums": list(ch.datums), "nominal": ch.nominal, "lower": ch.lower, "upper": ch.upper,
            "lower_limit": _finite_or_none(lo), "upper_limit": _finite_or_none(hi), "value": None,
            "uncertainty": None, "verdict": NOT_MEASURED, "reason": reason, "methods": {}, "points_used": 0,
            "label": ch.label}


def _face_points(nominal: Nominal, name: str, matches: dict, cad_points: np.ndarray) -> FacePoints | None:
    face = nominal.face(name)
    m = matches.get(name)
    if m is None or m.reason:
        return None
    return FacePoints(name, face.kind, face.params, cad_points[m.points])


def on_nominal_surface(fp: FacePoints) -> FacePoints:
    """The datum feature at its CAD place (``--align bestfit``): its points projected onto the nominal plane or
    cylinder (a pattern's members each onto its own), so a datum frame built from them is the CAD frame of the
    best-fit pose. Other kinds unchanged (a datum frame takes planes, cylinders and patterns only)."""
    pts = np.asarray(fp.points, dtype=np.float64)
    if fp.kind == "pattern":  # each member onto its own nominal cylinder
        idx = np.asarray(fp.params["index"])
        pts = pts.copy()
        for i, m in enumerate(fp.params["members"]):
            pts[idx == i] = on_nominal_surface(FacePoints(fp.name, "cylinder", m, pts[idx == i])).points
        return FacePoints(fp.name, fp.kind, fp.params, pts)
    if fp.kind == "plane":
        n = np.asarray(fp.params["normal"], float)
        n = n / np.linalg.norm(n)
        pts = pts - np.outer((pts - np.asarray(fp.params["point"], float)) @ n, n)
    elif fp.kind == "cylinder":
        a = np.asarray(fp.params["axis"], float)
        a = a / np.linalg.norm(a)
        c = np.asarray(fp.params["center"], float)
        foot = c + np.outer((pts - c) @ a, a)
        radial = pts - foot
        r = np.linalg.norm(radial, axis=1)
        ok = r > 1e-12
        pts = pts.copy()
        pts[ok] = foot[ok] + radial[ok] * (float(fp.params["radius"]) / r[ok])[:, None]
    return FacePoints(fp.name, fp.kind, fp.params, pts)


# ------------------------------------------------------------------------------------ feature instances
def _groups(nominal: Nominal, names) -> list:
    return group_features([(n, nominal.face(n).kind, nominal.face(n).params) for n in names])


def _window(ch, lo: float, hi: float) -> tuple:
    """Where the CAD's own value of a dimension must lie for a feature (pair) to be the one the callout means:
    within the limits (or at the nominal), plus a modelling slack."""
    slack = max(0.005, 1e-4 * abs(ch.nominal))
    lo = lo if math.isfinite(lo) else ch.nominal
    hi = hi if math.isfinite(hi) else ch.nominal
    return min(lo, ch.nominal) - slack, max(hi, ch.nominal) + slack


def _fmt_groups(groups) -> str:
    return ", ".join("+".join(g) for g in groups)


def _pairs(ch, nominal: Nominal, lo: float, hi: float) -> tuple:
    """(instances, reason, ignored) of a distance or an angle: each instance the two features measured against
    each other. With the sides the STEP names, side 1 against side 2; otherwise the characteristic's features
    grouped into features and paired. A distance keeps only the pairs whose CAD distance is the dimension's
    (so a callout is never evaluated on two pieces of one plane, or on the wrong faces)."""
    kind = ch.characteristic
    if kind == "distance" and ch.sides:  # a hole's depth: a plane to its drill point / countersink (measure/depth.py)
        depth = hole_depth_instance([_groups(nominal, s) for s in ch.sides], nominal.face, _window(ch, lo, hi))
        if depth is not None:
            return depth
    if ch.sides:
        s1, s2 = _groups(nominal, ch.sides[0]), _groups(nominal, ch.sides[1])
        cands = [(a, b) for a in s1 for b in s2]
        reuse = (len(s1) == 1, len(s2) == 1)
    else:
        gs = _groups(nominal, ch.features)
        if len(gs) < 2:
            return [], (f"{kind} needs two features: {_fmt_groups(gs)} lie(s) on one surface"), []
        cands = [(gs[i], gs[j]) for i in range(len(gs)) for j in range(i + 1, len(gs))]
        reuse = (False, False)
    if kind == "angle":
        return [cands[0]], "", []
    face = nominal.face
    lo_w, hi_w = _window(ch, lo, hi)
    scored, seen = [], []
    for a, b in cands:
        fa, fb = face(a[0]), face(b[0])
        if same_surface(fa.kind, fa.params, fb.kind, fb.params):
            continue
        d = nominal_distance(fa.kind, fa.params, fb.kind, fb.params)
        if d is None and fa.kind == fb.kind == "plane":
            d = drafted_distance(fa.params, fa.bbox.mean(axis=0), fb.params, fb.bbox.mean(axis=0))
        if not ch.sides and len(cands) > 1 and fa.kind == fb.kind == "plane" \
                and not opposite_planes(fa.params, fb.params, DRAFT):
            continue  # a size (width, thickness) of several faces: the two sides face away from each other
        seen.append((a, b, d))
        if d is None:  # not parallel, or a surface kind without a single distance: nothing sound to measure
            continue
        if lo_w <= d <= hi_w:
            scored.append((abs(d - ch.nominal), a, b))
    if not scored:
        if not seen:
            return [], f"{kind} needs two features: its faces lie on one surface ({_fmt_groups(cands[0])})", []
        shown = "; ".join(f"{'+'.join(a)} to {'+'.join(b)}: " + ("no single CAD distance" if d is None
                                                                 else f"{d:.6g} mm") for a, b, d in seen[:4])
        if all(d is None for _, _, d in seen):
            return [], (f"{kind} between features without a single CAD distance (not parallel, or not "
                        f"planes/axes): {shown}"), []
        return [], (f"no pair of its features is {ch.nominal:.6g} mm apart in the CAD ({shown}"
                    f"{'; …' if len(seen) > 4 else ''}): not the features the dimension means"), []
    scored.sort(key=lambda t: t[0])
    used_a, used_b, out = set(), set(), []
    for _, a, b in scored:
        ka, kb = tuple(a), tuple(b)
        if (ka in used_a and not reuse[0]) or (kb in used_b and not reuse[1]):
            continue
        if not ch.sides and (ka in used_b or kb in used_a):
            continue
        used_a.add(ka)
        used_b.add(kb)
        out.append((a, b))
    used = {f for a, b in out for f in a + b}
    ignored = [f for f in ch.features if f not in used]
    return out, "", ignored


_NEEDS = {"diameter": ("cylinder", "sphere"), "radius": ("cylinder", "sphere"), "roundness": ("cylinder",),
          "cylindricity": ("cylinder",), "flatness": ("plane",)}


def characteristic_instances(ch, nominal: Nominal, lo: float, hi: float) -> tuple:
    """(instances, reason, ignored faces): each instance is the list of features (lists of face names) one
    evaluation of ``ch`` measures — one feature for a size, form, orientation or location tolerance, the two
    features of a distance or angle. Faces of one surface are one feature; a callout on n features is n
    instances. ``reason`` (no instance) says why nothing can be measured."""
    kind = ch.characteristic
    if kind == "angle" and not ch.sides and all(nominal.face(f).kind == "cone" for f in ch.features):
        return [[g] for g in _groups(nominal, ch.features)], "", []  # the angle of each cone (sphere_cone.py)
    if kind in ("distance", "angle"):
        pairs, reason, ignored = _pairs(ch, nominal, lo, hi)
        return [list(p) for p in pairs], reason, ignored
    gs = _groups(nominal, ch.features)
    if (kind in ("concentricity", "circular_runout", "total_runout") and not ch.datums) or kind == "symmetry":
        return [gs], "", []  # the first feature against the second, as before; symmetry: both sides at once
    ignored = []
    want = _NEEDS.get(kind)
    if want:
        fit = [g for g in gs if nominal.face(g[0]).kind in want]
        if fit and len(fit) < len(gs):
            ignored = [f for g in gs if g not in fit for f in g]
            gs = fit
    if kind in ("diameter", "radius") and nominal.face(gs[0][0]).kind in ("cylinder", "sphere"):
        lo_w, hi_w = _window(ch, lo, hi)
        sizes = [nominal_size(nominal.face(g[0]).kind, nominal.face(g[0]).params, kind == "radius") for g in gs]
        fit = [g for g, d in zip(gs, sizes) if d is not None and lo_w <= d <= hi_w]
        if not fit:
            return [], (f"no face of this {kind} has the nominal {ch.nominal:.6g} mm in the CAD ("
                        + ", ".join(f"{'+'.join(g)}: {d:.6g}" for g, d in zip(gs, sizes) if d is not None)
                        + "): not the feature the callout means"), []
        ignored += [f for g in gs if g not in fit for f in g]
        gs = fit
    return [[g] for g in gs], "", ignored


def _datum_feature(label: str, groups: list, nominal: Nominal, feature_points, common: bool = False) -> tuple:
    """(FacePoints of datum ``label``, reason): one feature (its faces' points together); the two opposite
    planes of a width or slot → their centre plane (each side's points moved onto it by its nominal half
    width, so the fitted plane is the mid-plane of the two sides); coaxial cylinders (a common datum axis A-B,
    ISO 5459 / ASME Y14.5 §7.12, or one datum on coaxial pieces) → one common axis (:func:`_common_axis`);
    parallel cylinders of one datum label (a pattern of holes as a datum feature, ASME Y14.5-2018 §7.8 / ISO 5459
    collection) → a ``"pattern"`` datum fitted as one rigid pattern by ``position.datum_frame``. Coplanar pieces of
    a common plane A-B are one feature already (``_groups``). Anything else (a V of two planes, parallel axes
    named as a common datum, mixed kinds) is not evaluated — an unsupported datum must not produce a wrong
    reference frame. ``common``: the features come from several datum labels (``A-B``)."""
    faces = [nominal.face(g[0]) for g in groups]
    kinds = sorted({f.kind for f in faces})
    width = (not common and len(groups) == 2 and kinds == ["plane"]
             and opposite_planes(faces[0].params, faces[1].params))
    what = "common datum" if common else "datum"
    if len(groups) > 1 and not width:
        if kinds != ["cylinder"]:
            if common and kinds == ["plane"]:
                return None, (f"common datum {label}: its planes ({_fmt_groups(groups)}) are not coplanar in the "
                              "CAD: a common datum of separate planes is not supported yet")
            if kinds == ["plane"]:
                return None, (f"datum {label} is made of {len(groups)} planes ({_fmt_groups(groups)}) that are "
                              "neither coplanar nor the two sides of a width (a V, or a step): a datum from several "
                              "planes is not supported yet")
            return None, (f"{what} {label} is made of {len(groups)} features ({_fmt_groups(groups)}; "
                          f"{', '.join(kinds)}): a datum from several surfaces of these kinds is not supported yet")
        axes = [np.asarray(f.params["axis"], float) / np.linalg.norm(f.params["axis"]) for f in faces]
        if any(abs(float(axes[0] @ a)) < 1 - ANGLE_TOL for a in axes[1:]):
            return None, (f"{what} {label}: the axes of its cylinders ({_fmt_groups(groups)}) are not parallel in "
                          "the CAD: not supported")
        off = [_off_axis(f.params["center"], faces[0].params["center"], axes[0]) for f in faces[1:]]
        coaxial = max(off) <= LENGTH_TOL  # split pieces of one axis agree far better than this in a CAD
        if not coaxial and common:
            return None, (f"common datum {label}: its axes ({_fmt_groups(groups)}) are parallel but not coaxial in "
                          f"the CAD ({max(off):.4g} mm apart): a common datum of separate axes is not supported yet")
    sides = [feature_points(g) for g in groups]
    unseen = [why for fp, why, _ in sides if fp is None]
    if unseen:
        return None, f"{what} {label}: " + "; ".join(unseen)
    if len(groups) > 1 and not width:
        fps = [fp for fp, _, _ in sides]
        try:
            return (_common_axis(label, fps) if coaxial else _pattern(label, fps)), ""
        except VoxInspectError as exc:
            return None, f"{what} {label}: {exc}"
    if not width:
        fp = sides[0][0]
        return FacePoints(label, fp.kind, fp.params, fp.points), ""
    (a, _, _), (b, _, _) = sides
    n = np.asarray(faces[0].params["normal"], float)
    n = n / np.linalg.norm(n)
    pa, pb = np.asarray(faces[0].params["point"], float), np.asarray(faces[1].params["point"], float)
    c = (pa + pb) / 2
    pts = np.vstack([a.points - n * float(n @ (pa - c)), b.points - n * float(n @ (pb - c))])
    return FacePoints(label, "plane", {"normal": n, "point": c, "offset": float(n @ c)}, pts), ""


def _off_axis(p, c, a) -> float:
    q = np.asarray(p, float) - np.asarray(c, float)
    return float(np.linalg.norm(q - a * float(q @ a)))


def _common_axis(label: str, fps: list) -> FacePoints:
    """One cylinder FacePoints whose LS axis is the common axis of coaxial cylinders of any radii (ISO 5459 common
    datum axis: the cylinders fitted together with one axis, each with its own radius): each cylinder is fitted on
    its own (robust LS), its inlier points moved radially (about its own fitted axis) by the first's nominal radius
    less its fitted radius, so every point lies on one cylinder about the common axis — a consumer's single
    cylinder fit of them is the joint fit, unbiased by the sizes' own errors (partial arcs of a hole or shaft)."""
    from freecad_voxinspect.measure.fitting import cylinder_surface

    r0 = float(fps[0].params["radius"])
    moved = []
    for fp in fps:
        s = cylinder_surface(np.asarray(fp.points, float), fp.params, fp.name)
        cy, pts = s.fit, s.points
        q = pts - cy.center
        radial = q - np.outer(q @ cy.axis, cy.axis)
        r = np.linalg.norm(radial, axis=1)
        ok = r > 1e-9
        moved.append(pts[ok] + radial[ok] * ((r0 - cy.radius) / r[ok])[:, None])
    params = dict(fps[0].params)
    params["radius"] = r0
    return FacePoints(label, "cylinder", params, np.vstack(moved))


def _pattern(label: str, fps: list) -> FacePoints:
    """A pattern of parallel holes (or pins) as one datum feature: kind ``"pattern"``, its points all members'
    together; ``params``: the nominal common ``axis``, the pattern's ``center`` (mean of the members' axis
    points), ``members`` (each member's nominal cylinder) and ``index`` (the member of each point). The frame it
    gives (direction, origin at the pattern's centre, clocking) is fitted in ``position.datum_frame``."""
    a0 = np.asarray(fps[0].params["axis"], float)
    a0 = a0 / np.linalg.norm(a0)
    members = []
    for fp in fps:
        m = dict(fp.params)
        if float(np.asarray(m["axis"], float) @ a0) < 0:
            m["axis"] = -np.asarray(m["axis"], float)
        members.append(m)
    centres = np.array([np.asarray(m["center"], float) for m in members])
    index = np.concatenate([np.full(len(fp.points), i) for i, fp in enumerate(fps)])
    return FacePoints(label, "pattern", {"axis": a0, "center": centres.mean(axis=0), "members": members,
                                         "index": index}, np.vstack([fp.points for fp in fps]))


def _datum_compartments(ch, plan) -> list:
    """[(label, [face names], common)] of a characteristic's datum reference frame, in precedence order: one entry
    per compartment — a common datum ``A-B`` is one datum made of A's and B's features together."""
    out = []
    for comp in ch.datums:
        labels = [label for label, _mods in parse_datum_ref(comp)]
        faces, missing = [], []
        for label in labels:
            if is_face_name(label):
                faces.append(label)
                continue
            try:
                got = list(plan.datum(label).features)
            except KeyError:
                got = []
            if not got:
                missing.append(label)
            faces += got
        out.append(("-".join(labels), [] if missing else list(dict.fromkeys(faces)), len(labels) > 1))
    return out


def _datum_target_dimension(ch, plan) -> tuple:
    """(target name, why) when a basic distance that names no measurable pair of features is a size of a datum
    target area (ASME Y14.5 §7.24: a basic dimension locating or sizing a target on a datum feature — CTC-05's
    31.75 × 50.8 rectangles C1 and D1, dimensioned on their own face, or from the face beside them), else ('', ''):
    the target is theoretically exact, nothing on the part to measure; the entry reports the defined size, "info"."""
    if ch.characteristic != "distance" or not ch.informational:
        return "", ""
    faces = set(ch.features) | {f for side in (ch.sides or ()) for f in side}
    for d in getattr(plan, "datums", ()):
        for t in d.targets:
            on = faces & set(t.features or d.features)
            if on and any(abs(s - ch.nominal) <= 1e-3 for s in t.size):
                size = " × ".join(f"{s:g}" for s in t.size)
                return t.name, (f"defines datum target {t.name} ({t.kind} {size} mm on {', '.join(sorted(on))}): a "
                                "theoretically exact size of the target area, nothing on the part to measure")
    # a distance between two targets, one on each side (FTC-06's (1.106) between the target lines J1, J2 on the
    # faces of a V): the targets' basic locations, the gauge's, not the part's (ASME Y14.5 §7.24.6)
    sides = [set(side) for side in (ch.sides or ())]
    tg = [t for d in getattr(plan, "datums", ()) for t in d.targets if t.point is not None]
    for a in (t for t in tg if len(sides) == 2 and sides[0] & set(t.features)):
        for b in (t for t in tg if sides[1] & set(t.features) and t is not a):
            if abs(math.dist(a.point, b.point) - ch.nominal) <= 1e-3:
                return f"{a.name}-{b.name}", (f"locates datum targets {a.name} and {b.name} ({a.kind}s on "
                                              f"{', '.join(sorted(sides[0] | sides[1]))}) {ch.nominal:g} mm apart: "
                                              "theoretically exact target locations, nothing on the part to measure")
    return "", ""


def _badness(ch, value: float, lo: float, hi: float) -> float:
    """How far a value is from the middle of its tolerance (larger = worse), to pick the worst instance."""
    if ch.is_geometric:
        return value
    if math.isfinite(lo) and math.isfinite(hi) and hi > lo:
        return abs(value - (lo + hi) / 2) / ((hi - lo) / 2)
    if math.isfinite(hi):
        return value - hi
    if math.isfinite(lo):
        return lo - value
    return abs(value - ch.nominal)


def measure_plan(plan, nominal: Nominal, matches: dict, cad_points: np.ndarray, seed: int = 0,
                 instrument: float = INSTRUMENT_U, align: str = "datums") -> list:
    """Measure and decide every characteristic; returns the results.json characteristic entries.

    A characteristic on n features (an n× pattern, both sides of a width) is evaluated per feature instance
    (:func:`characteristic_instances`): with more than one, the entry lists them under ``instances`` and its
    own value/verdict are the worst instance's (reject > undecided > not measured > accept). A characteristic
    without limits (basic, reference, no deviation) gets the verdict "info"."""
    names = set(nominal.face_names)
    out = []
    memo: dict = {}
    datum_memo: dict = {}

    def face_points(name):  # one gather per face, however many characteristics use it
        if name not in memo:
            memo[name] = _face_points(nominal, name, matches, cad_points)
        return memo[name]

    def feature_points(group) -> tuple:
        """(FacePoints of one feature — its faces' points together — or None, reason, unseen faces)."""
        pts = [(f, face_points(f)) for f in group]
        seen = [p for _, p in pts if p is not None]
        unseen = [f for f, p in pts if p is None]
        if not seen:
            why = "; ".join(getattr(matches.get(f), "reason", "") or f"{f}: no scan points" for f in group)
            return None, why, unseen
        first = seen[0]
        if len(seen) == 1:
            return first, "", unseen
        return FacePoints("+".join(p.name for p in seen), first.kind, first.params,
                          np.vstack([p.points for p in seen])), "", unseen

    for k, ch in enumerate(plan.characteristics):
        rng = np.random.default_rng([seed, k])
        lo, hi = absolute_limits(ch)
        entry = not_measured_entry(ch)
        missing = [f for f in ch.features if f not in names]
        reasons = []
        datums = {}
        for label, faces, common in _datum_compartments(ch, plan):
            bad = [f for f in faces if f not in names]
            if not faces or bad:
                reasons.append(f"datum {label} has no valid face in the CAD" + (f" ({', '.join(bad)})" if bad else ""))
                continue
            if label not in datum_memo:
                fp, why = _datum_feature(label, _groups(nominal, faces), nominal, feature_points, common)
                if fp is not None and align == "bestfit":
                    fp = on_nominal_surface(fp)
                datum_memo[label] = fp, why
            fp, why = datum_memo[label]
            if fp is None:
                reasons.append(why)
            else:
                datums[label] = fp
        if missing:
            entry["reason"] = (f"face(s) {', '.join(missing)} not in the CAD (valid: Face1 … "
                               f"Face{len(nominal.faces)})")
            out.append(entry)
            continue
        if reasons:
            entry["reason"] = "; ".join(reasons)
            out.append(entry)
            continue
        material = material_condition(ch, plan)  # Ⓜ/Ⓛ bonus, datum shift, composite tier (measure/bonus.py)
        instances, why, ignored = characteristic_instances(ch, nominal, lo, hi)
        if instances and len(instances) > 1 and ch.characteristic == "position" and material and material.get("tier"):
            instances = [[g for inst in instances for g in inst]]  # a composite tier evaluates the whole pattern
        if not instances:
            target, target_why = _datum_target_dimension(ch, plan)
            if target:
                entry.update(value=ch.nominal, uncertainty=0.0, verdict=INFO, reason=target_why,
                             methods={"datum_target": target})
            else:
                entry["reason"] = why
            out.append(entry)
            continue
        lo_d = None if ch.is_geometric else _finite_or_none(lo)
        hi_d = _finite_or_none(hi)
        results = []
        for inst in instances:
            fps, why, unseen = [], [], []
            for group in inst:
                fp, r, u = feature_points(group)
                unseen += u
                if fp is None:
                    why.append(r)
                else:
                    fps.append(fp)
            faces = [f for g in inst for f in g]
            if why:
                results.append(dict(features=faces, value=None, uncertainty=None, verdict=NOT_MEASURED,
                                    reason="; ".join(why), methods={}, points_used=0, unseen=unseen))
                continue
            m = measure_characteristic(ch.characteristic, fps, datums, ch.nominal, rng, instrument, material)
            verdict = NOT_MEASURED
            if m.value is not None:  # the zone applied: tolerance + bonus under Ⓜ/Ⓛ
                verdict = decide_characteristic(m.value, m.uncertainty, lo_d, zone_limit(m, hi_d), ch.informational)
            results.append(dict(features=faces, value=m.value, uncertainty=m.uncertainty, verdict=verdict,
                                reason=m.reason, methods=m.methods, points_used=m.points_used, unseen=unseen))
        verdict = worst_verdict(r["verdict"] for r in results)
        measured = [r for r in results if r["value"] is not None]
        worst = max(measured, key=lambda r: (SEVERITY[r["verdict"]], _badness(ch, r["value"], lo, hi)),
                    default=None)
        methods = dict(worst["methods"]) if worst is not None else {}
        if datums:
            methods["alignment"] = align  # the frame it was evaluated in: its own DRF, or the best-fit pose
        unseen = sorted({f for r in results for f in r["unseen"]}, key=lambda n: int(n[4:]))
        if unseen:
            methods["unseen_faces"] = unseen
        if ignored:
            methods["ignored_faces"] = list(ignored)
        bad = [r for r in results if r["verdict"] == NOT_MEASURED]
        reason = "; ".join(dict.fromkeys(
            (f"{'+'.join(r['features'])}: " if len(results) > 1 else "") + (r["reason"] or "not measured")
            for r in bad))
        entry.update(value=worst["value"] if worst is not None else None,
                     uncertainty=worst["uncertainty"] if worst is not None else None,
                     methods=methods, points_used=int(sum(r["points_used"] for r in results)),
                     reason=reason, verdict=verdict)
        if len(results) > 1:
            entry["instances"] = [{key: r[key] for key in ("features", "value", "uncertainty", "verdict",
                                                           "points_used")}
                                  | ({"reason": r["reason"]} if r["reason"] else {}) for r in results]
        out.append(entry)
    return out


def inspect(nominal: Nominal, points: np.ndarray, plan, *, seed: int = 0, instrument: float = INSTRUMENT_U,
            band: float | None = None, edge_margin: float = 0.15, scan_units: str = "auto", scan_name: str = "",
            part_name: str | None = None, segment_options: dict | None = None, align: str = "datums",
            progress: ProgressFn = null_progress) -> dict:
    """Inspect one scan against the nominal and the plan; returns the ``results.json`` document.

    ``align`` (:data:`ALIGN_MODES`): "datums" evaluates every datum-referenced characteristic in its own datum
    reference frame fitted to the scan's datum features (ISO 5459, what GD&T asks for); "bestfit" evaluates
    everything in the best-fit alignment of the whole scan to the CAD (the datum features taken at their CAD
    place). The scan is best-fit aligned in both modes; ``alignment.method`` in the results says which frame
    the characteristics were evaluated in."""
    from freecad_voxinspect.common.options import check_number

    if align not in ALIGN_MODES:
        raise InputError(f"unknown alignment '{align}' (use {' or '.join(ALIGN_MODES)})", field="align")
    instrument = check_number(instrument, "instrument", min=0)  # NaN/negative U would accept anything
    edge_margin = check_number(edge_margin, "edge_margin", min=0)
    if band is not None:
        band = check_number(band, "band", min=0, min_inclusive=False)
    t0 = time.perf_counter()
    timings, warnings = {}, []

    def lap(name, t):
        timings[name] = round(time.perf_counter() - t, 4)
        return time.perf_counter()

    points = np.asarray(points, dtype=np.float64)
    points, note = check_units(points, nominal, scan_units)
    if note:
        warnings.append(note)
    t = time.perf_counter()
    screening = screen_outliers(points, seed=seed)
    n_read = len(points)
    if screening.keep is not None:
        points = points[screening.keep]
        warnings.append(f"{screening.removed} isolated points ({screening.removed / n_read:.1%} of the scan) "
                        "dropped as outliers before segmentation")
    t = lap("screen", t)
    progress(0.0, "segment")
    seg = segment(points, seed=seed, progress=scaled(progress, 0.0, 0.45), **(segment_options or {}))
    t = lap("segment", t)
    progress(0.45, "sample nominal")
    area = sum(f.area for f in nominal.faces)
    spacing = max(0.03, float(np.sqrt(area / 120_000)))
    samples = sample_surface(nominal, spacing=spacing, rng=np.random.default_rng(seed))
    t = lap("nominal_samples", t)
    toleranced = set(plan.faces()) if plan is not None else set()
    result = {"part": part_name or nominal.name, "scan": scan_name, "points": int(n_read),
              "units": "mm", "warnings": warnings}
    if screening.keep is not None:
        result["outliers_removed"] = screening.removed
    try:
        alignment = align_scan(points, seg, nominal, samples, toleranced, seed=seed, sigma=screening.sigma or None,
                          progress=scaled(progress, 0.45, 0.75))
    except InspectionError as exc:
        alignment = None
        failure = str(exc)
    t = lap("align", t)
    if alignment is not None and pose_failure(alignment):
        failure = pose_failure(alignment)
        warnings.append(failure)
        alignment_ok = False
    else:
        alignment_ok = alignment is not None
    if alignment is not None:
        result["alignment"] = alignment.to_json()
        warnings.extend(alignment.notes)
    else:
        result["alignment"] = {"matrix": None, "rms": None, "notes": [failure]}
        warnings.append(failure)
    result["alignment"]["method"] = align  # the frame of the datum-referenced characteristics (--align)
    result["alignment"]["pose"] = "bestfit"  # how the scan was put on the CAD: always the best fit of the whole scan
    progress(0.75, "match")
    clusters_json = [c.to_json() for c in seg.clusters]
    if alignment_ok:
        T = alignment.matrix
        cad_points = points @ T[:3, :3].T + T[:3, 3]
        warp = alignment.quality.smooth_residual if alignment.quality is not None else 0.0
        band_used = band if band is not None else max(0.3, 5 * alignment.rms, 1.5 * warp)
        matches, cluster_face = match_faces(cad_points, nominal, samples, seg.clusters, band=band_used,
                                            edge_margin=edge_margin, order=seg.grid.order,
                                            scan_spacing=screening.spacing or None)
        matches = widen_clipped(matches, toleranced, warnings, lambda b: match_faces(
            cad_points, nominal, samples, seg.clusters, band=b, edge_margin=edge_margin, order=seg.grid.order,
            scan_spacing=screening.spacing or None)[0], band_used)
        for cj, name in zip(clusters_json, cluster_face):
            cj["face"] = name
        t = lap("match", t)
        progress(0.85, "measure")
        chars = measure_plan(plan, nominal, matches, cad_points, seed, instrument, align=align) if plan is not None else []
        result["faces"] = {k: {"points": int(len(m.points)), "clusters": list(m.clusters), "reason": m.reason}
                           for k, m in matches.items()}
    else:
        for cj in clusters_json:
            cj["face"] = None
        chars = [not_measured_entry(ch, failure) for ch in (plan.characteristics if plan is not None else ())]
    t = lap("measure", t)
    result["segmentation"] = {"voxels": list(seg.grid.shape), "noise_sigma": seg.sigma,
                              "clusters": len(seg.clusters), "timings": seg.timings}
    result["clusters"] = clusters_json
    result["characteristics"] = chars
    timings["total"] = round(time.perf_counter() - t0, 4)
    result["timings"] = timings
    progress(1.0, "done")
    return result


def _read_plan(cad_path, plan_path):
    """The plan without re-reading the CAD: a protocol or plan.json as written (faces the CAD lacks are reported
    per characteristic by ``measure_plan``, not fatal); without ``plan_path`` the CAD's own PMI / plan group."""
    from freecad_voxinspect.plan import load_plan

    return load_plan(cad_path, plan_path, faces=None)


def inspect_files(cad_path, scan_path, plan_path=None, *, seed: int = 0, progress: ProgressFn = null_progress,
                  **options) -> dict:
    """File-level entry (CLI, batch): read the CAD (a ``.npz`` nominal, or any format whose reader is registered in
    :mod:`freecad_voxinspect.nominal.readers` — the FreeCAD shell's, which the CLI and the workbench load), the
    scan and the plan."""
    from freecad_voxinspect.cloud.io import read_cloud
    from freecad_voxinspect.nominal.readers import load_nominal
    from freecad_voxinspect.plan.model import face_range_text, unknown_faces

    nominal = load_nominal(cad_path)
    plan = _read_plan(cad_path, plan_path)
    points = read_cloud(scan_path)
    result = inspect(nominal, points, plan, seed=seed, scan_name=str(scan_path), part_name=Path(cad_path).stem,
                     progress=progress, **options)
    bad = unknown_faces(plan.faces(), nominal.face_names)
    if bad:
        result["warnings"].append(f"the plan names face(s) {', '.join(bad)} that {Path(cad_path).name} does not "
                                  f"have (valid: {face_range_text(nominal.face_names)}): not measured")
    return result
