"""The report's figures (matplotlib, Agg backend): one generator per kind, yielding A4-landscape pages.

- the colour-coded characteristic × cavity matrix (green accept, red reject, orange undecided, grey not
  measured; cell text = measured value; right margin = accepted/rejected/undecided counts and the mean of
  the rejected cavities, as the thesis' PDM asks);
- the heat map of the position in the tolerance band (±1 = the limits) with the verdicts marked;
- per-characteristic bar charts of the cavities with the tolerance band, ±U error bars and the nominal;
- deviation histograms (all measurements by band position, then per characteristic value − nominal).

Pages are generated lazily so a plan with hundreds of characteristics never holds all figures at once;
the caller saves and closes each one (see :func:`freecad_voxinspect.report.write_report`).
"""

from __future__ import annotations

import math
from typing import Iterator

import matplotlib

matplotlib.use("Agg", force=False)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap, TwoSlopeNorm  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from freecad_voxinspect.common.outputs import display_text  # noqa: E402
from freecad_voxinspect.common.vocabulary import DECIDED  # noqa: E402
from freecad_voxinspect.report.summary import VERDICTS, Summary  # noqa: E402

COLOURS = {"accept": "#2e9e44", "reject": "#d62728", "undecided": "#ff9800", "not measured": "#9e9e9e",
           "info": "#9ec7e6"}
PAGE = (11.69, 8.27)  # A4 landscape, inches
_VCODE = {v: i for i, v in enumerate(VERDICTS)}


def _label(ch) -> str:
    """A characteristic's label as drawn: control characters shown, cut to fit (ids may be 5000 characters)."""
    return display_text(ch.label, 48)


def _cav(name: str) -> str:
    return display_text(name, 32)


def _part(summary: Summary) -> str:
    return display_text(summary.part, 60)


def _figure() -> Figure:
    return plt.figure(figsize=PAGE)


def _chunks(seq, size: int):
    for i in range(0, len(seq), size):
        yield seq[i:i + size]


def _page_title(base: str, page: int, pages: int) -> str:
    return base if pages <= 1 else f"{base} ({page}/{pages})"


def _value_text(v: float | None) -> str:
    if v is None:
        return "n/m"
    return f"{v:.4g}" if abs(v) >= 100 else f"{v:.3f}"


def matrix_figures(summary: Summary, rows_per_page: int = 40) -> Iterator[Figure]:
    """The verdict matrix: rows = characteristics, columns = cavities, colour = verdict, text = value."""
    chars, cavs = list(summary.characteristics), list(summary.cavities)
    if not chars or not cavs:
        return
    cmap = ListedColormap([COLOURS[v] for v in VERDICTS])
    pages = math.ceil(len(chars) / rows_per_page)
    for page, block in enumerate(_chunks(chars, rows_per_page), 1):
        fig = _figure()
        ax = fig.add_axes([0.22, 0.08, 0.62, 0.82])
        codes = np.array([[_VCODE[summary.measurement(c, ch.id).verdict] for c in cavs] for ch in block])
        ax.imshow(codes, cmap=cmap, vmin=-0.5, vmax=len(VERDICTS) - 0.5, aspect="auto", interpolation="nearest")
        ax.set_xticks(range(len(cavs)))
        ax.set_xticklabels([_cav(c) for c in cavs], rotation=60, ha="right", fontsize=7 if len(cavs) > 12 else 9)
        ax.xaxis.tick_top()
        ax.set_yticks(range(len(block)))
        ax.set_yticklabels([_label(ch) for ch in block], fontsize=7 if len(block) > 20 else 9)
        ax.set_xticks(np.arange(-0.5, len(cavs)), minor=True)
        ax.set_yticks(np.arange(-0.5, len(block)), minor=True)
        ax.grid(which="minor", color="white", linewidth=1.0)
        ax.tick_params(which="minor", length=0)
        if len(cavs) <= 20 and len(block) <= 45:
            size = 7 if len(cavs) > 10 or len(block) > 25 else 8
            for i, ch in enumerate(block):
                for j, c in enumerate(cavs):
                    ax.text(j, i, _value_text(summary.measurement(c, ch.id).value), ha="center", va="center",
                            fontsize=size, color="white" if codes[i, j] in (1, 3) else "black")
        for i, ch in enumerate(block):
            text = f"✓{len(ch.accepted)} ✗{len(ch.rejected)} ?{len(ch.undecided)}"
            if ch.rejected:
                vals = [summary.measurement(c, ch.id).value for c in ch.rejected]
                text += f"  mean✗ {np.mean(vals):.4g}"
            ax.text(len(cavs) - 0.3, i, text, ha="left", va="center", fontsize=7,
                    color=COLOURS[ch.worst_verdict] if ch.worst_verdict != "accept" else "black")
        handles = [plt.Rectangle((0, 0), 1, 1, color=COLOURS[v]) for v in VERDICTS]
        fig.legend(handles, VERDICTS, loc="lower center", ncol=4, frameon=False, fontsize=9)
        fig.suptitle(_page_title(f"{_part(summary)} — verdict matrix, characteristic × cavity", page, pages),
                     fontsize=12, x=0.02, ha="left")
        yield fig


def heatmap_figures(summary: Summary, rows_per_page: int = 40) -> Iterator[Figure]:
    """Heat map of the band position (−1/+1 = limits, zones 0…1), ✗ rejected, ? undecided."""
    chars, cavs = list(summary.characteristics), list(summary.cavities)
    if not chars or not cavs:
        return
    pages = math.ceil(len(chars) / rows_per_page)
    cmap = plt.get_cmap("RdBu_r").copy()
    cmap.set_bad("#d0d0d0")
    for page, block in enumerate(_chunks(chars, rows_per_page), 1):
        fig = _figure()
        ax = fig.add_axes([0.22, 0.08, 0.64, 0.82])
        t = np.full((len(block), len(cavs)), np.nan)
        for i, ch in enumerate(block):
            for j, c in enumerate(cavs):
                p = summary.measurement(c, ch.id).band_position
                if p is not None:
                    t[i, j] = max(-2.0, min(2.0, p))
        im = ax.imshow(np.ma.masked_invalid(t), cmap=cmap, norm=TwoSlopeNorm(0.0, -2.0, 2.0), aspect="auto",
                       interpolation="nearest")
        for i, ch in enumerate(block):
            for j, c in enumerate(cavs):
                v = summary.measurement(c, ch.id).verdict
                mark = {"reject": "✗", "undecided": "?", "not measured": "–"}.get(v)
                if mark:
                    ax.text(j, i, mark, ha="center", va="center", fontsize=9, fontweight="bold",
                            color="black" if v != "reject" else "#ffffff" if abs(t[i, j]) > 1.2 else "black")
        ax.set_xticks(range(len(cavs)))
        ax.set_xticklabels([_cav(c) for c in cavs], rotation=60, ha="right", fontsize=7 if len(cavs) > 12 else 9)
        ax.xaxis.tick_top()
        ax.set_yticks(range(len(block)))
        ax.set_yticklabels([_label(ch) for ch in block], fontsize=7 if len(block) > 20 else 9)
        cax = fig.add_axes([0.89, 0.08, 0.015, 0.82])
        cb = fig.colorbar(im, cax=cax)
        cb.set_label("position in the tolerance band (±1 = limit; zone: 1 = limit)", fontsize=8)
        fig.suptitle(_page_title(f"{_part(summary)} — verdict heat map (✗ reject, ? undecided, – not measured)",
                                 page, pages), fontsize=12, x=0.02, ha="left")
        yield fig


def _bar_axes(ax, summary: Summary, ch) -> None:
    cavs = list(summary.cavities)
    ms = [summary.measurement(c, ch.id) for c in cavs]
    x = np.arange(len(cavs))
    lo, hi = ch.lower_limit, ch.upper_limit
    band_lo = lo if lo is not None else (0.0 if hi is not None else None)
    vals = [m.value for m in ms if m.measured]
    refs = vals + [v for v in (band_lo, hi, ch.nominal) if v is not None]
    if not refs:
        ax.text(0.5, 0.5, "not measured in any cavity", ha="center", va="center", transform=ax.transAxes)
        ax.set_title(_label(ch), fontsize=9)
        return
    ymin, ymax = min(refs), max(refs)
    span = max(ymax - ymin, 1e-6)
    if band_lo is not None and hi is not None:
        ax.axhspan(band_lo, hi, color="#2e9e44", alpha=0.12, zorder=0)
        ax.axhline(band_lo, color="#2e9e44", lw=1, ls="-")
        ax.axhline(hi, color="#2e9e44", lw=1, ls="-")
    elif hi is not None:
        ax.axhline(hi, color="#2e9e44", lw=1)
    if ch.nominal is not None and not ch.is_zone:
        ax.axhline(ch.nominal, color="black", lw=0.8, ls="--")
    # bars start at the band's lower edge (or just below the data) so small deviations stay visible
    base = ymin - 0.15 * span
    for xi, m in zip(x, ms):
        if not m.measured:
            ax.text(xi, base + 0.05 * span, "n/m", ha="center", va="bottom", fontsize=7, color=COLOURS["not measured"])
            continue
        ax.bar(xi, m.value - base, bottom=base, color=COLOURS[m.verdict], width=0.7, zorder=2)
        if m.uncertainty:
            ax.errorbar(xi, m.value, yerr=m.uncertainty, color="black", capsize=2, lw=0.8, zorder=3)
    ax.set_ylim(base, ymax + 0.15 * span)
    ax.set_xticks(x)
    ax.set_xticklabels([_cav(c) for c in cavs], rotation=60, ha="right", fontsize=6 if len(cavs) > 12 else 7)
    ax.tick_params(axis="y", labelsize=7)
    extra = ""
    if ch.mean is not None:
        extra = f"\nmean={ch.mean:.4f}  s={'–' if ch.std is None else f'{ch.std:.4f}'}  " \
                f"Cpk={'–' if ch.cpk is None else f'{ch.cpk:.2f}'}"
    ax.set_title(_label(ch) + extra, fontsize=8)


def bar_figures(summary: Summary, per_page: int = 6) -> Iterator[Figure]:
    """Per characteristic: the value of every cavity (bar, coloured by verdict, ±U) against the band."""
    chars = list(summary.characteristics)
    if not chars:
        return
    cols = 3 if per_page >= 3 else per_page
    rows = math.ceil(per_page / cols)
    pages = math.ceil(len(chars) / per_page)
    for page, block in enumerate(_chunks(chars, per_page), 1):
        fig = _figure()
        axes = fig.subplots(rows, cols, squeeze=False)
        for ax, ch in zip(axes.flat, block):
            _bar_axes(ax, summary, ch)
        for ax in list(axes.flat)[len(block):]:
            ax.set_visible(False)
        fig.suptitle(_page_title(f"{_part(summary)} — cavities per characteristic (band = tolerance, "
                                 f"bars ± U)", page, pages), fontsize=12, x=0.02, ha="left")
        fig.subplots_adjust(left=0.06, right=0.98, bottom=0.1, top=0.88, wspace=0.25, hspace=0.75)
        yield fig


def histogram_figures(summary: Summary, per_page: int = 12) -> Iterator[Figure]:
    """Deviation histograms: first all measurements by band position, then value − nominal per characteristic."""
    ms = [m for m in summary.measurements if m.band_position is not None]
    chars = list(summary.characteristics)
    if not chars:
        return
    fig = _figure()
    ax = fig.add_subplot(1, 1, 1)
    if ms:
        bins = np.linspace(-2.0, 2.0, 41)
        data = [[max(-2.0, min(2.0, m.band_position)) for m in ms if m.verdict == v] for v in DECIDED]
        ax.hist(data, bins=bins, stacked=True, color=[COLOURS[v] for v in DECIDED], label=DECIDED)
        ax.axvline(-1, color="black", ls="--", lw=1)
        ax.axvline(1, color="black", ls="--", lw=1)
        ax.legend(fontsize=9)
    ax.set_xlabel("position in the tolerance band (−1 / +1 = limits; clipped at ±2)")
    ax.set_ylabel("cavity × characteristic")
    ax.set_title(f"{_part(summary)} — distribution of all {len(ms)} measurements in their tolerance bands")
    yield fig
    cols = 4
    rows = math.ceil(per_page / cols)
    pages = math.ceil(len(chars) / per_page)
    for page, block in enumerate(_chunks(chars, per_page), 1):
        fig = _figure()
        axes = fig.subplots(rows, cols, squeeze=False)
        for ax, ch in zip(axes.flat, block):
            devs = [summary.measurement(c, ch.id).deviation for c in summary.cavities]
            devs = [d for d in devs if d is not None]
            nom = ch.nominal or 0.0
            if devs:
                ax.hist(devs, bins=max(3, min(12, len(devs))), color="#4a78b0")
            for lim in (ch.lower_limit, ch.upper_limit):
                if lim is not None:
                    ax.axvline(lim - nom, color="#d62728", lw=1)
            ax.set_title(_label(ch), fontsize=8)
            ax.tick_params(labelsize=6)
            ax.set_xlabel("value − nominal", fontsize=7)
        for ax in list(axes.flat)[len(block):]:
            ax.set_visible(False)
        fig.suptitle(_page_title(f"{_part(summary)} — deviation histograms (red = limits)", page, pages),
                     fontsize=12, x=0.02, ha="left")
        fig.subplots_adjust(left=0.05, right=0.98, bottom=0.08, top=0.9, wspace=0.3, hspace=0.6)
        yield fig


def report_figures(summary: Summary) -> Iterator[tuple]:
    """Every report page as ``(section, figure)``: matrix, heat map, bar charts, histograms."""
    for name, gen in (("matrix", matrix_figures), ("heatmap", heatmap_figures), ("bars", bar_figures),
                      ("histograms", histogram_figures)):
        for fig in gen(summary):
            yield name, fig


def close(fig: Figure) -> None:
    """Release a figure made here."""
    plt.close(fig)
