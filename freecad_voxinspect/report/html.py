"""``report.html``: one self-contained page (CSS inline, figures as embedded PNG) a mould maker can mail.

Sections: campaign, errors, cavity ranking, the colour-coded characteristic × cavity matrix as an HTML
table (value in each cell, counts and the mean of rejected cavities per row), characteristic statistics,
the orange "further decision" list, die corrections, then the matplotlib figures.
"""

from __future__ import annotations

import base64
import html
from pathlib import Path
from typing import Sequence

from freecad_voxinspect.common.outputs import write_text, xml_text
from freecad_voxinspect.report.plots import COLOURS
from freecad_voxinspect.report.summary import (
    Summary,
    cavity_table,
    characteristic_table,
    correction_table,
    further_decision_table,
)

_CSS = f"""
body {{ font-family: DejaVu Sans, Arial, sans-serif; font-size: 13px; margin: 1.5em; color: #222; }}
h1 {{ font-size: 20px; }} h2 {{ font-size: 16px; margin-top: 1.6em; border-bottom: 1px solid #ccc; }}
table {{ border-collapse: collapse; margin: 0.5em 0; }}
th, td {{ border: 1px solid #bbb; padding: 2px 6px; text-align: left; }}
th {{ background: #eee; }}
td.accept {{ background: {COLOURS['accept']}; color: white; }}
td.reject {{ background: {COLOURS['reject']}; color: white; }}
td.undecided {{ background: {COLOURS['undecided']}; }}
td.notmeasured {{ background: {COLOURS['not measured']}; color: white; }}
td.info {{ background: {COLOURS['info']}; }}
td.num {{ text-align: right; font-family: DejaVu Sans Mono, monospace; }}
.error {{ color: {COLOURS['reject']}; }}
img {{ max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }}
"""


def _esc(x) -> str:
    return html.escape(xml_text(x), quote=True)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]], css: dict | None = None) -> str:
    out = ["<table>", "<tr>" + "".join(f"<th>{_esc(h)}</th>" for h in header) + "</tr>"]
    for r in rows:
        cells = []
        for i, v in enumerate(r):
            cls = (css or {}).get(v) if i in (css or {}).get("_cols", ()) else None
            cells.append(f'<td class="{cls}">{_esc(v)}</td>' if cls else f"<td>{_esc(v)}</td>")
        out.append("<tr>" + "".join(cells) + "</tr>")
    out.append("</table>")
    return "\n".join(out)


def matrix_html(summary: Summary) -> str:
    """The characteristic × cavity matrix as a colour-coded HTML table."""
    cls = {"accept": "accept", "reject": "reject", "undecided": "undecided", "not measured": "notmeasured",
           "info": "info"}
    head = "<tr><th>characteristic</th>" + "".join(f"<th>{_esc(c)}</th>" for c in summary.cavities) + \
           "<th>accept / reject / undecided</th><th>mean of rejected</th></tr>"
    rows = [head]
    for ch in summary.characteristics:
        cells = [f"<td>{_esc(ch.label)}</td>"]
        for c in summary.cavities:
            m = summary.measurement(c, ch.id)
            text = "n/m" if m.value is None else f"{m.value:.4f}"
            tip = f"{m.verdict}; U={m.uncertainty}" + (f"; {m.reason}" if m.reason else "")
            cells.append(f'<td class="{cls[m.verdict]} num" title="{_esc(tip)}">{_esc(text)}</td>')
        mean_rej = ""
        if ch.rejected:
            vals = [summary.measurement(c, ch.id).value for c in ch.rejected]
            mean_rej = f"{sum(vals) / len(vals):.4f}"
        cells.append(f"<td>{len(ch.accepted)} / {len(ch.rejected)} / {len(ch.undecided)}</td>")
        cells.append(f'<td class="num">{mean_rej}</td>')
        rows.append("<tr>" + "".join(cells) + "</tr>")
    return "<table>\n" + "\n".join(rows) + "\n</table>"


def write_html(summary: Summary, path: str | Path, meta_lines: Sequence[str] = (),
               images: Sequence[tuple] = ()) -> Path:
    """Write ``report.html``; ``images`` are ``(section, title, png_bytes)`` embedded in order."""
    path = Path(path)
    parts = ["<!DOCTYPE html>", '<html lang="en"><head><meta charset="utf-8">',
             f"<title>VoxInspect cavity comparison — {_esc(summary.part)}</title>",
             f"<style>{_CSS}</style></head><body>",
             f"<h1>VoxInspect cavity comparison — {_esc(summary.part)}</h1>",
             "<pre>" + _esc("\n".join(meta_lines)) + "</pre>"]
    if summary.errors:
        parts.append("<h2>Cavities that could not be inspected</h2><ul>")
        parts += [f'<li class="error"><b>{_esc(c)}</b>: {_esc(e)}</li>' for c, e in summary.errors.items()]
        parts.append("</ul>")
    parts.append("<h2>Cavity ranking (1 = best)</h2>")
    parts.append(_table(*cavity_table(summary)))
    parts.append("<h2>Verdict matrix: characteristic × cavity</h2>")
    parts.append(matrix_html(summary))
    parts.append("<h2>Characteristics across cavities</h2>"
                 "<p>dir: + the mean lies above the middle of the tolerance band (reduce), − below (increase); "
                 "correction = middle − mean. Cp/Cpk across cavities (sample standard deviation).</p>")
    parts.append(_table(*characteristic_table(summary)))
    parts.append("<h2>Further decision necessary (orange)</h2>")
    h, rows = further_decision_table(summary)
    parts.append(_table(h, rows) if rows else "<p>none</p>")
    parts.append("<h2>Die correction: rejected and undecided measurements</h2>")
    h, rows = correction_table(summary)
    css = {"reject": "reject", "undecided": "undecided", "_cols": (3,)}
    parts.append(_table(h, rows, css) if rows else "<p>none</p>")
    parts.append("<h2>Figures</h2>")
    for section, title, png in images:
        data = base64.b64encode(png).decode("ascii")
        parts.append(f'<figure><img alt="{_esc(title)}" data-section="{_esc(section)}" '
                     f'src="data:image/png;base64,{data}"></figure>')
    parts.append("</body></html>")
    write_text(path, "\n".join(parts))  # atomic: the page appears whole or not at all
    return path
