"""``report.pdf`` through matplotlib's PdfPages: text pages (campaign, ranking, characteristic statistics,
the orange list, die corrections) followed by the figure pages of :mod:`freecad_voxinspect.report.plots`.

Tables are drawn with ``Axes.table`` and split over pages; verdict cells are coloured like the GUI.
"""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

from matplotlib.backends.backend_pdf import PdfPages

from freecad_voxinspect.common.outputs import atomic_path, display_text, xml_text
from freecad_voxinspect.report import plots
from freecad_voxinspect.report.summary import (
    Summary,
    cavity_table,
    characteristic_table,
    correction_table,
    further_decision_table,
)

_ROWS_PER_PAGE = 28


def _table_pages(title: str, header: Sequence[str], rows: Sequence[Sequence[str]], colour_col: int | None = None,
                 colours: dict | None = None, font: float = 8.5):
    """Figures holding ``rows`` as a table, ``_ROWS_PER_PAGE`` rows a page."""
    chunks = [rows[i:i + _ROWS_PER_PAGE] for i in range(0, len(rows), _ROWS_PER_PAGE)] or [[]]
    for k, chunk in enumerate(chunks, 1):
        fig = plots._figure()
        ax = fig.add_axes([0.02, 0.02, 0.96, 0.88])
        ax.axis("off")
        suffix = f" ({k}/{len(chunks)})" if len(chunks) > 1 else ""
        fig.suptitle(title + suffix, fontsize=12, x=0.02, ha="left")
        if not chunk:
            ax.text(0.0, 0.95, "none", fontsize=10, va="top")
            yield fig
            continue
        cells = [[display_text(c, 60) for c in r] for r in chunk]
        table = ax.table(cellText=cells, colLabels=list(header), loc="upper left", cellLoc="left")
        table.auto_set_font_size(False)
        table.set_fontsize(font)
        table.auto_set_column_width(list(range(len(header))))
        for (r, c), cell in table.get_celld().items():
            cell.set_height(0.029)
            if r == 0:
                cell.set_facecolor("#e8e8e8")
                cell.set_text_props(fontweight="bold")
            elif colour_col is not None and c == colour_col and colours:
                colour = colours.get(chunk[r - 1][c])
                if colour:
                    cell.set_facecolor(colour)
        yield fig


def _lines_page(title: str, lines: Sequence[str]):
    fig = plots._figure()
    fig.suptitle(title, fontsize=14, x=0.02, ha="left")
    fig.text(0.03, 0.9, "\n".join(display_text(line, 150) for line in lines), va="top", ha="left", fontsize=10,
             family="DejaVu Sans Mono")
    return fig


def text_pages(summary: Summary, meta_lines: Sequence[str]):
    """The text part of the report as figures, in reading order."""
    yield _lines_page(f"VoxInspect cavity comparison — {display_text(summary.part, 60)}", meta_lines)
    h, rows = cavity_table(summary)
    yield from _table_pages("Cavity ranking (1 = best)", h, rows, font=9)
    h, rows = characteristic_table(summary)
    yield from _table_pages("Characteristics across cavities (dir: + above / − below the band middle)", h, rows,
                            font=8)
    h, rows = further_decision_table(summary)
    yield from _table_pages("Further decision necessary (orange: value ± U straddles a limit)", h, rows, font=9)
    h, rows = correction_table(summary)
    pale = {"reject": "#f4b6b6", "undecided": "#ffd699"}
    yield from _table_pages("Die correction: rejected and undecided measurements", h, rows, colour_col=3,
                            colours=pale, font=9)


def write_pdf(summary: Summary, path: str | Path, meta_lines: Sequence[str] = (), figures=None) -> Path:
    """Write ``report.pdf``; ``figures`` (iterable of (section, Figure)) defaults to all report plots.
    Written into a temporary file renamed at the end: a failure on page k leaves no k-page PDF behind."""
    path = Path(path)
    figures = plots.report_figures(summary) if figures is None else figures
    with atomic_path(path) as tmp:
        with PdfPages(tmp, metadata={"Title": f"VoxInspect cavity comparison — {xml_text(summary.part)[:200]}",
                                     "Creator": "voxinspect"}) as pdf:
            for fig in text_pages(summary, meta_lines):
                try:
                    pdf.savefig(fig)
                finally:
                    plots.close(fig)
            for _section, fig in figures:
                try:
                    pdf.savefig(fig)
                finally:
                    plots.close(fig)
    return path
