"""One cavity's report from the workbench (api.export_report): the batch report's PDF, HTML and CSV, written
headless from a result group of the document — what the Inspect panel's "Export report…" button calls."""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest

from freecad_voxinspect.workbench.app import import_freecad

FreeCAD = import_freecad()
import Part  # noqa: E402,F401

sys.path.insert(0, str(Path(__file__).resolve().parent / "gui"))
import cases  # noqa: E402

from freecad_voxinspect.common.errors import VoxInspectError  # noqa: E402
from freecad_voxinspect.workbench.app import api, document  # noqa: E402

pytestmark = pytest.mark.freecad  # needs FreeCAD (the shell's readers, Part, a document)


@pytest.fixture()
def plate_doc():
    doc = FreeCAD.newDocument("ReportPlate")
    plate = doc.addObject("Part::Feature", "Plate")
    plate.Shape = cases.pin_plate()
    doc.recompute()
    document.write_results(doc, plate, cases.synthetic_results(plate.Shape, scan="cavity_3.ply"))
    yield doc
    FreeCAD.closeDocument(doc.Name)


def test_export_report_writes_pdf_html_and_csv_of_the_cavity(plate_doc, tmp_path):
    out = api.export_report(plate_doc, tmp_path / "cavity_3_report")
    assert set(out) == {"pdf", "html", "csv"}
    assert out["pdf"] == tmp_path / "cavity_3_report.pdf" and out["pdf"].read_bytes()[:5] == b"%PDF-"
    html = out["html"].read_text()
    for ident in ("T", "D1", "H1", "F1", "P1"):
        assert f">{ident}<" in html
    assert "cavity_3" in html
    assert "not recorded with these results" in html and "PMI of the CAD" not in html  # no invented plan source
    rows = list(csv.reader(out["csv"].open()))
    text = "\n".join(",".join(r) for r in rows)
    assert "D1" in text and "reject" in text and "cavity_3" in text


def test_export_report_without_results_is_a_clear_error(tmp_path):
    doc = FreeCAD.newDocument("NoResults")
    try:
        with pytest.raises(VoxInspectError, match="no inspection results"):
            api.export_report(doc, tmp_path / "r.pdf")
    finally:
        FreeCAD.closeDocument(doc.Name)
    assert not list(tmp_path.iterdir())


def test_export_report_into_a_missing_folder_is_refused(plate_doc, tmp_path):
    with pytest.raises(VoxInspectError, match="no such folder"):
        api.export_report(plate_doc, tmp_path / "missing" / "r.pdf")
