"""The cavity-comparison report: summary statistics, figures, HTML/PDF and QIF results.

:func:`write_report` renders every figure once and writes it both as a PDF page and as an embedded PNG
of the HTML page, so a large plan costs one rendering pass.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

from freecad_voxinspect.report.summary import CavityOutcome, Summary, summarize, write_summary_csv

__all__ = ["CavityOutcome", "ReportMeta", "Summary", "summarize", "write_summary_csv", "write_report"]


@dataclass(frozen=True)
class ReportMeta:
    """Who/what/when of a campaign, printed at the top of the reports."""

    part: str = ""
    mould: str = ""
    date: str = ""
    note: str = ""
    cad: str = ""
    plan: str = ""
    #: the frame of the datum-referenced characteristics (``--align``); "" = not stated
    align: str = ""

    def lines(self, summary: Summary) -> list:
        n_ok = len(summary.cavities) - len(summary.errors)
        rejected = sum(1 for c in summary.cavity_stats if c.rejected)
        out = [f"part:            {self.part or summary.part}",
               f"mould:           {self.mould or '–'}",
               f"campaign:        {self.date or '–'}",
               f"note:            {self.note or '–'}",
               f"CAD:             {self.cad or '–'}",
               f"plan:            {self.plan or '(PMI of the CAD)'}",
               *([f"alignment:       {self.align}"] if self.align else []),
               f"cavities:        {len(summary.cavities)} ({n_ok} inspected, {len(summary.errors)} failed)",
               f"characteristics: {len(summary.characteristics)}",
               f"cavities with a rejected characteristic: {rejected}",
               f"undecided (further decision): {len(summary.further_decision)}",
               f"best cavity:     {summary.ranking[0] if summary.ranking else '–'}",
               f"worst cavity:    {summary.worst_cavity or '–'}"]
        for cav, err in summary.errors.items():
            out.append(f"FAILED {cav}: {err}")
        return out


def write_report(summary: Summary, out_dir: str | Path, meta: ReportMeta = ReportMeta(),
                 pdf_name: str = "report.pdf", html_name: str = "report.html") -> dict:
    """Write ``report.pdf`` and ``report.html`` into ``out_dir``; returns {"pdf": path, "html": path}."""
    from freecad_voxinspect.report import html, pdf, plots

    out_dir = Path(out_dir)
    lines = meta.lines(summary)
    images = []

    def tee():
        for section, fig in plots.report_figures(summary):
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=80)
            title = fig._suptitle.get_text() if fig._suptitle is not None else section
            images.append((section, title, buf.getvalue()))
            yield section, fig

    pdf_path = pdf.write_pdf(summary, out_dir / pdf_name, lines, figures=tee())
    html_path = html.write_html(summary, out_dir / html_name, lines, images)
    return {"pdf": pdf_path, "html": html_path}
