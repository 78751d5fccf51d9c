"""The project's words, defined once: characteristic kinds, their other spellings, the verdicts and their order.

Depends only on the standard library (like the rest of ``common/``), so every stage — plan readers, measurement,
decision, reports, the workbench — can import it without a cycle.

Characteristic kinds
    :data:`DIMENSIONS` carry a nominal and deviations from it; :data:`GEOMETRIC` tolerances carry a zone width
    (nominal 0, no lower deviation). :data:`CHARACTERISTICS` is every kind a plan may hold and a measurement
    can be asked for.

Other spellings
    :data:`ALIASES` maps AP242 dimension kinds, OCCT/QIF names and ISO words onto those kinds. Coaxiality is
    *concentricity*: ISO 1101 gives the two one symbol (◎, "concentricity (for centre points) and coaxiality
    (for axes)") and one tolerance zone (a circle / cylinder of diameter t about the datum point / axis); the
    plan readers have always stored an AP242 ``COAXIALITY_TOLERANCE`` or an XCAF ``Coaxiality`` as
    ``concentricity`` (with the modifier ``coaxiality``) and the measurement evaluates both the same way
    (``measure.position.coaxiality``: the feature axis against the datum axis). The measurement dispatcher
    used to keep a second table with ``coaxiality`` as a kind of its own; it now reads this one.
    :data:`LOOSE_ALIASES` holds the one spelling only ``measure_characteristic`` accepts: a bare "profile"
    (taken as a surface profile there, as before). A plan refuses it — in a protocol it may as well mean a
    line profile, and a wrong reading is worse than an error.

Verdicts
    :data:`VERDICTS` in the order reports list them; :data:`SEVERITY` orders them for colouring a face
    (reject > undecided > not measured > accept; info below all: it decides nothing);
    :data:`DECIDED` carry a conformance decision. :data:`VERDICT_MARKS` is the one-character mark of each.

The instrument term
    :data:`INSTRUMENT_U`, the scanner's expanded uncertainty every verdict's U includes by default (the model is
    ``measure.uncertainty``, which re-exports it). It lives here, free of numpy/scipy, so the command line can
    show it as its default without importing the measurement package.

>>> normalise_kind("Profile of a surface"), normalise_kind("COAXIALITY"), normalise_kind("circularrunout")
('surface_profile', 'concentricity', 'circular_runout')
>>> normalise_kind("profile"), normalise_kind("profile", loose=True)
('profile', 'surface_profile')
>>> sorted(VERDICTS, key=SEVERITY.get)
['info', 'accept', 'not measured', 'undecided', 'reject']
"""

from __future__ import annotations

import re

# ------------------------------------------------------------------------------------------- characteristic kinds
DIMENSIONS = ("distance", "diameter", "radius", "angle")
GEOMETRIC = ("flatness", "straightness", "roundness", "cylindricity", "parallelism", "perpendicularity",
             "angularity", "position", "concentricity", "symmetry", "circular_runout", "total_runout",
             "line_profile", "surface_profile")
CHARACTERISTICS = DIMENSIONS + GEOMETRIC
FORM = ("flatness", "straightness", "roundness", "cylindricity")

#: Other spellings (AP242 dimension kinds, OCCT/QIF names, ISO words) → our characteristic names.
#: AP242 ``linear distance``/``curved distance``/sizes such as ``thickness``, ``length``, ``width`` are
#: distances; ``spherical diameter``/``toroidal … diameter`` are diameters (radius likewise), the kind
#: kept as a modifier by the reader; angular location/size are angles. Keys are folded (lower case, runs of
#: spaces and hyphens → ``_``); a key is also looked up without its underscores (``circularrunout``).
ALIASES = {
    "linear": "distance", "size": "distance", "length": "distance", "width": "distance", "height": "distance",
    "depth": "distance", "thickness": "distance", "location": "distance", "linear_distance": "distance",
    "distance_between": "distance", "curved_distance": "distance", "curve_length": "distance",
    "diam": "diameter", "dia": "diameter", "spherical_diameter": "diameter", "rad": "radius",
    "spherical_radius": "radius", "angular": "angle", "angular_location": "angle", "angular_size": "angle",
    "circularity": "roundness", "circularityorroundness": "roundness", "planarity": "flatness",
    "parallel": "parallelism", "perpendicular": "perpendicularity",
    "coaxiality": "concentricity", "coaxial": "concentricity",
    "runout": "circular_runout", "circularrunout": "circular_runout", "totalrunout": "total_runout",
    "profile_of_line": "line_profile", "profile_of_a_line": "line_profile", "profileofline": "line_profile",
    "lineprofile": "line_profile",
    "profile_of_surface": "surface_profile", "profile_of_a_surface": "surface_profile",
    "profileofsurface": "surface_profile", "surfaceprofile": "surface_profile",
}
#: Spellings accepted by ``measure_characteristic`` only (never by a plan reader): see the module docstring.
LOOSE_ALIASES = {"profile": "surface_profile"}


def fold_kind(name) -> str:
    """``name`` folded for lookup: stripped, lower case, runs of white space and hyphens → ``_``."""
    return re.sub(r"[\s\-]+", "_", str(name).strip().lower())


def normalise_kind(name, loose: bool = False) -> str:
    """Our kind for ``name`` (case, spaces and aliases folded); an unknown name is returned folded.
    ``loose`` also accepts :data:`LOOSE_ALIASES` (the measurement API's shorthand)."""
    key = fold_kind(name)
    table = {**ALIASES, **LOOSE_ALIASES} if loose else ALIASES
    return table.get(key, table.get(key.replace("_", ""), key))


def is_geometric(kind: str) -> bool:
    """True for a geometric tolerance (a zone width), False for a dimension (``kind`` already normalised)."""
    return kind in GEOMETRIC


# --------------------------------------------------------------------------------------------------- verdicts
ACCEPT, REJECT, UNDECIDED, NOT_MEASURED, INFO = "accept", "reject", "undecided", "not measured", "info"
#: the verdict vocabulary, in the order reports list it
VERDICTS = (ACCEPT, REJECT, UNDECIDED, NOT_MEASURED, INFO)
#: colouring order (``decide.worst_verdict``); INFO ranks below everything (it only shows when alone)
SEVERITY = {INFO: -1, ACCEPT: 0, NOT_MEASURED: 1, UNDECIDED: 2, REJECT: 3}
#: verdicts that carry a conformance decision (info and not measured do not)
DECIDED = (ACCEPT, REJECT, UNDECIDED)
#: one-character mark of each verdict (trend tables, annotations)
VERDICT_MARKS = {ACCEPT: "\u2713", REJECT: "\u2717", UNDECIDED: "?", NOT_MEASURED: "\u2013", INFO: "\u2139"}


# ---------------------------------------------------------------------------------------------- the U default
INSTRUMENT_U = 0.0039
"""Default instrument term: expanded uncertainty (k = 2) of the laser, mm (3.9 µm, the thesis' Nikon LC15Dx)."""

#: the frame datum-referenced characteristics are evaluated in (``voxinspect inspect --align``, ``api.inspect``):
#: "datums" — each in its own datum reference frame fitted to the scan; "bestfit" — the best-fit pose of the scan
ALIGN_MODES = ("datums", "bestfit")
