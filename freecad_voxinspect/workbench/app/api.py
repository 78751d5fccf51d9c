"""The scripting API of the workbench (the GUI commands, the batch macro and acceptance checks call exactly this).

``inspect(doc, nominal_obj, scan_path, plan=None)`` runs the whole chain on a part of the document and writes the
results back (one transaction); ``export_drawing(doc, pdf_path, svg_path=None)`` writes the annotated drawing
(needs the GUI). The plan is resolved as: a file path (protocol CSV/TXT/XLSX/XLSM, plan.json, AP242 STEP, …) →
that file, read by the CLI's loader (:func:`freecad_voxinspect.plan.load.load_plan`, see :func:`plan_from_file`);
``None`` → the document's inspection plan group, else the PMI of the STEP the part was loaded from (``load_part``
records it).

The task panels call only the public functions here and those of the other app modules (``objects``,
``plan_objects``, ``scanplan_doc``, ``segmentation_doc``, ``importer``); what the GUI adds after a write (view
providers, the surface map, the results mode) comes back through :mod:`~freecad_voxinspect.workbench.app.viewhooks`,
so this module never imports the gui.
"""

from __future__ import annotations

import os
from pathlib import Path

import FreeCAD

from freecad_voxinspect.common.errors import InputError, VoxInspectError
from freecad_voxinspect.workbench.app import drawing, importer, objects, transaction, viewhooks
from freecad_voxinspect.common.progress import ProgressFn, null_progress, scaled

SOURCE_PROP = "VoxInspectSource"


def load_part(doc, path, name: str | None = None):
    """Add the solid of a STEP/FCStd/BREP/IGES file as a ``Part::Feature``, remembering the file (for its PMI)."""
    from freecad_voxinspect.workbench.app.shapes import load_shape

    path = Path(path)
    shape = load_shape(path)
    with transaction(doc, f"VoxInspect: load {path.name}"):
        obj = doc.addObject("Part::Feature", name or "Part")
        obj.Label = path.stem
        obj.Shape = shape
        obj.addProperty("App::PropertyString", SOURCE_PROP, "VoxInspect", "CAD file the part was loaded from (PMI)")
        setattr(obj, SOURCE_PROP, str(path.resolve()))
        doc.recompute()
    return obj


def source_file(nominal_obj) -> str:
    """The CAD file a part came from ('' if unknown)."""
    for prop in (SOURCE_PROP, "SourceFile"):
        value = getattr(nominal_obj, prop, "")
        if value:
            return str(value)
    return ""


def _face_count(nominal_obj) -> int:
    return len(nominal_obj.Shape.Faces)


def plan_from_file(path, nominal_obj):
    """The plan in a file — protocol (.csv/.txt/.xlsx/.xlsm), plan.json, AP242 STEP or whatever else
    :func:`freecad_voxinspect.plan.load.load_plan` reads (the CLI's reader) — checked against the faces of
    ``nominal_obj``. InputError for a missing or unreadable file."""
    from freecad_voxinspect.plan.load import load_plan

    path = Path(path)
    if not path.exists():
        raise InputError("plan file not found", path=path)
    try:
        return load_plan(source_file(nominal_obj) or None, path, faces=_face_count(nominal_obj))
    except InputError as exc:
        if "unknown plan format" not in str(exc):
            raise
        err = InputError(str(exc).replace("unknown plan format", "unsupported plan file", 1))  # the API's words
        err.path, err.line, err.field = exc.path, exc.line, exc.field
        raise err from None


def export_protocol(plan, path) -> Path:
    """Write ``plan`` as a protocol CSV/XLSX (by the suffix of ``path``); returns the path."""
    from freecad_voxinspect.plan.protocol import write_protocol

    return write_protocol(plan, Path(path))


def _document_plan(doc, nominal_obj):
    try:
        from freecad_voxinspect.workbench.app import plan_objects
    except ImportError:
        return None
    owner = plan_objects.nominal_object(doc)
    if owner is not None and owner != nominal_obj:
        return None  # the plan belongs to another part of the document
    plan = plan_objects.read_plan(doc)
    if plan is None or not plan.characteristics:
        return None
    return plan


def resolve_plan(doc, nominal_obj, plan=None):
    """The :class:`~freecad_voxinspect.plan.model.Plan` to inspect with (see the module doc for the order)."""
    if plan is not None and hasattr(plan, "characteristics"):
        return plan
    if plan is not None:
        return plan_from_file(Path(plan), nominal_obj)
    found = _document_plan(doc, nominal_obj)
    if found is not None:
        return found
    src = source_file(nominal_obj)
    if src and Path(src).suffix.lower() in (".step", ".stp"):
        return plan_from_file(Path(src), nominal_obj)
    raise VoxInspectError(f"no inspection plan for {nominal_obj.Label}: the document has no inspection plan group "
                          "and the part was not loaded from an AP242 STEP; give a protocol CSV/XLSX or plan.json")


def _scan_input(scan) -> tuple:
    """(points (N,3) mm, scan label) from a file path or a scan imported into the document."""
    if hasattr(scan, "TypeId"):
        if not importer.is_scan(scan) and not hasattr(scan, "Points"):
            raise InputError(f"{scan.Label} is not a scan (import one with VoxInspect → Import scan)")
        return importer.scan_points(scan), getattr(scan, "SourceFile", "") or scan.Label
    from freecad_voxinspect.cloud.io import read_cloud

    return read_cloud(Path(scan)), str(scan)


def _run(nominal_obj, scan, plan, seed: int, progress: ProgressFn, segment_options: dict | None = None,
         align: str = "datums") -> tuple:
    from freecad_voxinspect.workbench.app.settings import settings
    from freecad_voxinspect.workbench.app.shapes import nominal_from_shape
    from freecad_voxinspect.pipeline.inspection import inspect as core_inspect

    progress(0.0, "reading the scan")
    points, label = _scan_input(scan)
    progress(0.05, "nominal model")
    nominal = nominal_from_shape(nominal_obj.Shape, nominal_obj.Label)
    prefs = settings()
    defaults = {"voxels": prefs["voxels"], "l2": prefs["l2"], "bins": prefs["bins"]}
    unknown = set(segment_options or {}) - set(defaults)
    if unknown:
        raise InputError(f"unknown segmentation option(s) {', '.join(sorted(unknown))} (voxels, l2, bins)",
                         field="segment_options")
    segment_options = {**defaults, **(segment_options or {})}
    results = core_inspect(nominal, points, plan, seed=seed, instrument=prefs["instrument_u"], scan_name=str(label),
                           part_name=nominal_obj.Label, segment_options=segment_options, align=align,
                           progress=scaled(progress, 0.1, 0.95))
    results["scan"] = label
    results.setdefault("part", nominal_obj.Label)
    return results, points, nominal


def run_inspection(nominal_obj, scan, plan, *, seed: int = 0, align: str = "datums",
                   progress: ProgressFn = null_progress) -> dict:
    """The results dict (inspect format) for a part object, a scan (path or scan object) and a resolved plan."""
    return _run(nominal_obj, scan, plan, seed, progress, align=align)[0]


def segment_scan(scan, options: dict | None = None, *, seed: int = 0, progress: ProgressFn = null_progress) -> tuple:
    """``(points, Segmentation)`` of a scan object (or cloud file): the voxel segmentation with ``options``
    (voxels / l2 / bins; default: the preferences), as the Segment panel previews it."""
    from freecad_voxinspect.segment.pipeline import segment

    progress(0.0, "reading the cloud")
    points = importer.scan_points(scan) if hasattr(scan, "TypeId") else _scan_input(scan)[0]
    if options is None:
        from freecad_voxinspect.workbench.app.settings import settings

        prefs = settings()
        options = {"voxels": prefs["voxels"], "l2": prefs["l2"], "bins": prefs["bins"]}
    return points, segment(points, seed=seed, progress=progress, **options)


def deviations(nominal, points, results: dict) -> tuple | None:
    """(scan points in CAD coordinates, signed deviation per point) from the results' alignment, or None."""
    from freecad_voxinspect.workbench.app.deviation import signed_deviations, to_cad
    from freecad_voxinspect.pipeline.inspection import check_units

    matrix = (results.get("alignment") or {}).get("matrix")
    if matrix is None:
        return None
    mm, _ = check_units(points, nominal)
    cad = to_cad(mm, matrix)
    return cad, signed_deviations(nominal, cad)


def inspect(doc, nominal_obj, scan_path, plan=None, *, name: str | None = None, seed: int = 0,
            deviation: bool = True, segment_options: dict | None = None, align: str = "datums",
            progress: ProgressFn = null_progress) -> list:
    """Inspect ``nominal_obj`` against the scan and write everything into ``doc``; returns the result objects.

    ``scan_path``: a cloud file (or a scan object imported by the workbench); ``plan``: protocol CSV/XLSX path,
    plan.json path, a Plan, or None (document plan, else the STEP's PMI); ``name``: the result group (default: the
    scan's file stem, e.g. the cavity); ``deviation``: also add the scan coloured by deviation;
    ``segment_options``: voxels / l2 / bins for the segmentation (default: the preferences), e.g. the values
    tuned in the Segment panel; ``align``: "datums" (each datum-referenced characteristic in its own datum
    reference frame fitted to the scan) or "bestfit" (in the best-fit alignment), as ``voxinspect inspect --align``."""
    if doc is None or nominal_obj is None or nominal_obj.Document != doc:
        raise VoxInspectError("inspect: give the document and a part object of that document")
    if not hasattr(nominal_obj, "Shape") or nominal_obj.Shape.isNull():
        raise VoxInspectError(f"{nominal_obj.Label} has no shape to inspect")
    resolved = resolve_plan(doc, nominal_obj, plan)
    results, points, nominal = _run(nominal_obj, scan_path, resolved, seed, scaled(progress, 0.0, 0.9),
                                    segment_options, align=align)
    results.setdefault("plan", _plan_label(doc, nominal_obj, plan))
    progress(0.9, "deviation map")
    dev = deviations(nominal, points, results) if deviation else None
    default = scan_path.Label if hasattr(scan_path, "TypeId") else Path(str(scan_path)).stem
    progress(0.95, "writing the results")
    objs = objects.write_results(doc, nominal_obj, results, name=name or default, deviation=dev)
    if FreeCAD.GuiUp:  # the surface map and the results mode: the GUI's decorator (headless: nothing)
        viewhooks.call("inspection", doc, nominal_obj, name or default, nominal, dev, results, progress)
    progress(1.0, "results written")
    return objs


def _plan_label(doc, nominal_obj, plan) -> str:
    """Where the plan of an inspection came from, as the report prints it."""
    if isinstance(plan, (str, os.PathLike)):
        return str(plan)
    if plan is not None:
        return f"{getattr(plan, 'source', 'plan')} plan"
    if _document_plan(doc, nominal_obj) is not None:
        return "the document's inspection plan"
    return f"AP242 PMI of {source_file(nominal_obj) or nominal_obj.Label}"


def export_report(doc, path, *, group=None) -> dict:
    """The batch report for one cavity, from a result group (the newest, or ``group``): ``path`` names the PDF
    (``report.pdf``); the HTML page and the summary CSV are written beside it with the same stem. Works headless.
    Returns {"pdf": path, "html": path, "csv": path}."""
    import json

    from freecad_voxinspect.report import CavityOutcome, ReportMeta, summarize, write_report, write_summary_csv

    groups = objects.result_groups(doc) if doc is not None else []
    group = group if group is not None else (groups[-1] if groups else None)
    if group is None:
        raise VoxInspectError("no inspection results in the document to report")
    results = json.loads(group.ResultsJson or "{}")
    if "characteristics" not in results:
        raise VoxInspectError(f"{group.Label}: its results are not readable (no characteristics)")
    path = Path(os.fspath(path))
    if path.suffix.lower() != ".pdf":
        path = path.with_suffix(".pdf")
    if not path.parent.is_dir():
        raise InputError(f"{path.parent}: no such folder for the report")
    outcome = CavityOutcome(cavity=group.ResultName, scan=group.Scan or group.ResultName, results=results)
    summary = summarize([outcome], part=group.Part or results.get("part") or "")
    meta = ReportMeta(part=group.Part or "", cad=source_file(group.Nominal) if group.Nominal else "",
                      plan=str(results.get("plan") or "not recorded with these results"))
    written = write_report(summary, path.parent, meta, pdf_name=path.name, html_name=path.with_suffix(".html").name)
    written["csv"] = write_summary_csv(summary, path.with_suffix(".csv"))
    return {k: Path(v) for k, v in written.items()}


def export_drawing(doc, pdf_path, svg_path=None, *, group=None, sheet=None):
    """Build the annotated TechDraw page(s) of the newest (or the given) result group and export them to PDF (and
    SVG). ``sheet``: "auto" / None (chosen from the part's extent and its balloons) or ``A4`` … ``A0``; a table
    too long for the sheet continues on further sheets (pages of the PDF; ``x_sheet2.svg``, …). Needs the GUI:
    headless it raises :class:`VoxInspectError`. Returns the first page."""
    if sheet is not None and str(sheet).strip().lower() != "auto":
        drawing.get_sheet(sheet)  # a bad size is named before anything is built
    if not FreeCAD.GuiUp:
        raise VoxInspectError(drawing.GUI_NEEDED)
    page = drawing.build_page(doc, group, sheet=sheet)
    drawing.export_page(page, os.fspath(pdf_path), None if svg_path is None else os.fspath(svg_path))
    return page
