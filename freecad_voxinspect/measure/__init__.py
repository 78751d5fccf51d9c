"""Measurement of one characteristic from the points of its faces (pure numpy/scipy).

Input: for every feature and datum, the points already selected for one nominal face (CAD coordinates)
plus that face's nominal parameters (``FacePoints``); output: a ``Measurement`` (value, expanded
uncertainty U (k = 2), points used, every method's result, or no value and the reason).
``measure_characteristic`` dispatches on the characteristic's kind to the modules below:

distance.py (Chapter 5 §2.1 methods) · depth.py (hole depth plane to drill point / countersink) · size.py
(ISO 14405-1; torus radius) · form.py (flatness, straightness,
roundness, cylindricity) · orientation.py (parallelism, perpendicularity, angularity, angle) ·
position.py (position, surface profile, coaxiality, runout) · uncertainty.py (the U model) — on top of fitting.py (LS
features), filtering.py (noise filter for zones) and zone.py (Chebyshev LP). extended.py dispatches symmetry.py,
line_profile.py, sphere_cone.py (spherical size, cone angle; primitive_fits.py: LS sphere/cone) and runout_ext.py
(runout of cones and planes); bonus.py adds the Ⓜ/Ⓛ bonus and datum shift to any result.
"""

from __future__ import annotations

import numpy as np

from freecad_voxinspect.common.vocabulary import ALIASES as _PLAN_ALIASES
from freecad_voxinspect.common.vocabulary import CHARACTERISTICS, LOOSE_ALIASES, normalise_kind
from freecad_voxinspect.measure.bonus import with_material_condition
from freecad_voxinspect.measure.depth import hole_depth
from freecad_voxinspect.measure.distance import distance
from freecad_voxinspect.measure.extended import dispatch as dispatch_extended
from freecad_voxinspect.measure.extended import dispatch_context
from freecad_voxinspect.measure.form import cylindricity, flatness, roundness, straightness
from freecad_voxinspect.measure.orientation import angle, orientation
from freecad_voxinspect.measure.position import coaxiality, position, profile, runout
from freecad_voxinspect.measure.result import FacePoints, Measurement, not_measured
from freecad_voxinspect.measure.size import size, torus_radius
from freecad_voxinspect.measure.sphere_cone import cone_diameter
from freecad_voxinspect.measure.uncertainty import INSTRUMENT_U

__all__ = ["FacePoints", "Measurement", "measure_characteristic", "KINDS", "INSTRUMENT_U"]

#: every kind a characteristic may have (the plan's, :mod:`freecad_voxinspect.common.vocabulary`); other
#: spellings — "circularity", "coaxiality", "profile", … — are folded onto them by :data:`ALIASES`
KINDS = CHARACTERISTICS
ALIASES = {**_PLAN_ALIASES, **LOOSE_ALIASES}

UNSUPPORTED = ()

_KIND_OF_FACE = {"diameter": "cylinder", "radius": "cylinder", "roundness": "cylinder", "cylindricity": "cylinder",
                 "flatness": "plane"}


def _normalise(kind: str) -> str:
    return normalise_kind(kind, loose=True)


def measure_characteristic(kind: str, features: list, datums: dict, nominal: float | None,
                           rng: np.random.Generator | None = None,
                           instrument: float = INSTRUMENT_U, material: dict | None = None) -> Measurement:
    """Measure one characteristic: ``features`` (FacePoints, in the plan's order), ``datums`` (label →
    FacePoints, in precedence order), ``nominal`` value (used to pick an angle's branch); ``material``
    (``bonus.material_condition``): Ⓜ/Ⓛ bonus and datum shift in ``methods``, composite position tiers."""
    m = dispatch_context(_normalise(kind), list(features or []), list((datums or {}).values()), material, instrument)
    m = m if m is not None else _measure(kind, features, datums, nominal, rng, instrument)
    return with_material_condition(m, _normalise(kind), list(features or []), datums, material, instrument)


def _measure(kind: str, features: list, datums: dict, nominal: float | None, rng, instrument) -> Measurement:
    k = _normalise(kind)
    features = list(features or [])
    dats = list((datums or {}).values())
    if k in UNSUPPORTED:
        return not_measured(f"not supported yet: {k}")
    if k not in KINDS:
        return not_measured(f"unknown characteristic '{kind}' (known: {', '.join(KINDS)})")
    if not features:
        return not_measured(f"{kind}: no feature face given")
    extended = dispatch_extended(k, features, dats, nominal, instrument)  # symmetry.py, line_profile.py, … (#11)
    if extended is not None:
        return extended
    first = features[0]
    if k in ("diameter", "radius") and first.kind == "cone":  # a taper's / countersink's Ø at its gauge plane
        return cone_diameter(first, nominal, k == "radius", instrument)
    if k == "radius" and first.kind == "torus":  # a fillet's or round's R: the tube radius
        return torus_radius(first, False, instrument)
    if k == "distance" and any(f.kind == "cone" for f in features) and any(f.kind == "plane" for f in features):
        return hole_depth(features, nominal, instrument)  # ↧ of a drill point / countersink from a plane
    want = _KIND_OF_FACE.get(k)
    if want and first.kind != want:
        return not_measured(f"{k} needs a {'cylindrical' if want == 'cylinder' else 'planar'} face "
                            f"({first.name} is a {first.kind})")
    if k in ("distance", "angle"):
        others = features[1:] + dats
        if not others:
            return not_measured(f"{k} needs two faces (got only {first.name})")
        if k == "distance":
            return distance(first, others[0], rng, instrument)
        return angle(first, others[0], nominal, instrument)
    if k in ("diameter", "radius"):
        return size(first, k == "radius", instrument)
    if k == "flatness":
        return flatness(first, instrument)
    if k == "straightness":
        return straightness(first, instrument)
    if k == "roundness":
        return roundness(first, instrument)
    if k == "cylindricity":
        return cylindricity(first, instrument)
    if k in ("parallelism", "perpendicularity", "angularity"):
        if not dats:
            return not_measured(f"{k} of {first.name} needs a datum")
        return orientation(k, first, dats, instrument)
    if k == "position":
        if not dats:
            return not_measured(f"position of {first.name} needs datums")
        return position(first, dats, instrument)
    if k == "surface_profile":
        return profile(first, dats, instrument)
    # concentricity (= coaxiality) / runout: relative to a datum cylinder (or a second feature)
    ref = dats[0] if dats else (features[1] if len(features) > 1 else None)
    if ref is None:
        return not_measured(f"{k} of {first.name} needs a datum axis")
    if k == "concentricity":  # ISO 1101 ◎: concentricity and coaxiality (an alias) alike
        return coaxiality(first, ref, instrument)
    return runout(first, ref, total=(k == "total_runout"), instrument=instrument)
