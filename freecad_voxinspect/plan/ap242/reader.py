"""Reading a STEP AP242 file's semantic PMI into a :class:`~freecad_voxinspect.plan.model.Plan`:
:mod:`.brep` (OCCT's B-rep) and :mod:`.semantics` (the PMI) put together, faces named ``FaceN``,
characteristics numbered ``D1…``/``T1…``, errors as the project's one-line ``VoxInspectError`` family."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

from freecad_voxinspect.common.errors import InputError, VoxInspectError
from freecad_voxinspect.plan.ap242.brep import _Geometry
from freecad_voxinspect.plan.ap242.semantics import LOCATION_TYPES, SIZE_TYPES, TOLERANCE_TYPES, _clean, _Semantics
from freecad_voxinspect.plan.model import Characteristic, Plan
from freecad_voxinspect.plan.p21 import P21File

log = logging.getLogger(__name__)


@dataclass
class Ap242Read:
    """Everything :func:`read_ap242_detailed` found: the plan plus facts for reports and cross-checks
    (``entities``: characteristic id → STEP entity number; ``skipped``: ``(entity, why)``;
    ``xcaf_list``: OCCT's own tolerances as ``(name, value, label, face indices)``)."""

    plan: Plan
    schema: str
    length_unit: str
    n_faces: int
    xcaf_tolerances: dict = field(default_factory=dict)
    xcaf_dimensions: int = 0
    skipped: list = field(default_factory=list)
    entities: dict = field(default_factory=dict)
    xcaf_list: list = field(default_factory=list)
    seconds: float = 0.0
    geometry: object = None


def has_semantic_pmi(p: P21File) -> bool:
    """True if the file has any semantic dimension, geometric tolerance or datum entity."""
    return any(p.count(t) for t in (*SIZE_TYPES, *LOCATION_TYPES, *TOLERANCE_TYPES, "DATUM"))


def _part_name(p: P21File) -> str:
    for i in p.ids_of("PRODUCT"):
        a = p.args(i, "PRODUCT")
        for x in a[:2]:
            if isinstance(x, str) and x.strip():
                return x.strip()
    return ""


def _no_pmi(path) -> VoxInspectError:
    return VoxInspectError(f"no semantic PMI in {path} (only graphical presentation / geometry)")


def read_ap242_detailed(path, keep_geometry: bool = False) -> Ap242Read:
    """Read the semantic PMI of ``path`` (see :func:`read_ap242`) with the facts behind it; with
    ``keep_geometry`` the OCCT reading (root shape, ``face_map``) is kept in ``.geometry``."""
    t0 = time.perf_counter()
    fpath = Path(path)
    if not fpath.is_file():
        raise InputError("no such file", path=path)
    p = P21File(fpath)
    if not has_semantic_pmi(p):
        raise _no_pmi(path)
    from freecad_voxinspect.common.cadguard import guard

    guard(fpath, "xcaf", p)  # a file that would end this process in OCCT's reader: an InputError instead
    geo = _Geometry(fpath, p)
    if geo.n_faces == 0:
        raise InputError("the STEP file has no B-rep faces to attach PMI to", path=path)
    sem = _Semantics(p, geo)
    xcaf_counts, xcaf_ndim, xcaf_tols = geo.xcaf()
    chars = []
    entities: dict = {}
    used_xcaf = set()
    dims = [(eid, rec) for eid, rec in sem.dimensions()]
    tols = [(eid, rec) for eid, rec in sem.tolerances()]
    for eid, rec in tols:
        if not rec["features"]:
            for j, (name, value, label, faces) in enumerate(xcaf_tols):
                if (j not in used_xcaf and faces and label and label == rec["label"]
                        and name == rec["characteristic"] and abs(value - rec["upper"]) < 1e-9):
                    used_xcaf.add(j)
                    rec["features"] = tuple(f"Face{i}" for i in faces)
                    break
    for prefix, records in (("D", dims), ("T", tols)):
        k = 0
        for eid, rec in records:
            if not rec["features"]:
                sem.skipped.append((eid, f"{rec['characteristic']}: no face found"))
                continue
            k += 1
            for key in ("nominal", "lower", "upper"):
                rec[key] = _clean(rec[key])
            chars.append(Characteristic(id=f"{prefix}{k}", **rec))
            entities[f"{prefix}{k}"] = eid
    datums = sem.datums()
    if not chars and not datums:
        raise _no_pmi(path)
    for eid, why in sem.skipped:
        log.info("%s: #%d skipped: %s", path, eid, why)
    plan = Plan(source="AP242", units="mm", characteristics=tuple(chars), datums=tuple(datums),
                part=_part_name(p))
    return Ap242Read(plan=plan, schema=p.schema, length_unit=sem.units.global_length[1], n_faces=geo.n_faces,
                     xcaf_tolerances=xcaf_counts, xcaf_dimensions=xcaf_ndim, skipped=sem.skipped,
                     entities=entities, xcaf_list=xcaf_tols, seconds=time.perf_counter() - t0,
                     geometry=geo if keep_geometry else None)


def read_ap242(path) -> Plan:
    """The inspection plan in a STEP AP242 file's semantic PMI, faces named ``FaceN`` (FreeCAD order),
    lengths in mm. Raises InputError for a missing/non-STEP/truncated file and VoxInspectError
    ``no semantic PMI in FILE (…)`` when the file holds only geometry or graphical PMI."""
    try:
        return read_ap242_detailed(path).plan
    except (ValueError, IndexError, KeyError, TypeError, AttributeError) as exc:
        # an instance whose arguments are not what AP242 prescribes (a damaged or hand-edited file): one line
        log.debug("reading the PMI of %s failed", path, exc_info=True)
        raise InputError(f"cannot interpret the PMI in this STEP file: an entity has unexpected arguments "
                         f"({type(exc).__name__}: {exc})", path=path) from None
