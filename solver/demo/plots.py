"""Inline SVG figures of the report (matplotlib, Agg canvas, SVG output).

Figures are built on `matplotlib.figure.Figure` objects with an explicit Agg canvas, not pyplot
and not `matplotlib.use("Agg")`: no global backend switch (a caller's interactive session keeps
its backend) and no pyplot figure registry. The rc settings used (text stays text in the SVG,
ids salted deterministically, so a report is byte-for-byte reproducible) are global in
matplotlib, so rendering is serialized by a lock: the service may call it from several threads.
"""

from __future__ import annotations

import io
import re
import threading
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from solver.transforms import Array

_RC: Any = {"svg.fonttype": "none", "svg.hashsalt": "vecomp-report", "font.size": 9.0}
_XML_PROLOGUE = re.compile(r"^.*?(?=<svg)", re.S)
MAX_PLOT_POINTS = 2000  # per curve; longer curves are drawn as bucket maxima (keeps SVGs small)
_LOCK = threading.RLock()  # rcParams are process-global; rc_context is not thread-safe
COLORS = {"regular": "#c0392b", "optimized": "#1f6fb2", "regular5": "#7f8c8d"}


@dataclass(frozen=True)
class Series:
    """One curve: values (M,) against the plot's x; a matplotlib line style and colour."""

    label: str
    values: Array
    style: str = "-"
    color: str | None = None
    marker: str | None = None


def envelope(x: Array, y: Array, max_points: int = MAX_PLOT_POINTS) -> tuple[Array, Array]:
    """(x, y) reduced to at most `max_points` buckets: first x and largest y of each (NaN only if
    the whole bucket is). Maxima, not samples: a spike of a ratio must stay visible."""
    x = np.asarray(x, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(x) <= max_points:
        return x, y
    edges = np.linspace(0, len(x), max_points + 1).astype(int)
    starts = edges[:-1]
    filled = np.where(np.isnan(y), -np.inf, y)
    top = np.maximum.reduceat(filled, starts)
    return x[starts], np.where(np.isneginf(top), np.nan, top)


def to_svg(fig: Figure) -> str:
    """The figure as an inline <svg> element (no XML prologue or doctype)."""
    FigureCanvasAgg(fig)
    buf = io.StringIO()
    with _LOCK, matplotlib.rc_context(_RC):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    return _XML_PROLOGUE.sub("", buf.getvalue(), count=1)


def line_plot(
    title: str,
    x: Array,
    xlabel: str,
    ylabel: str,
    series: Sequence[Series],
    log: bool = False,
    hline: tuple[float, str] | None = None,
    overlay: tuple[str, Array] | None = None,
    width: float = 7.0,
) -> str:
    """A line plot as SVG. `hline` (value, label): a dashed threshold; `overlay` (label, values):
    a grey curve on a second y axis (e.g. the B angle along the path, deg)."""
    with _LOCK, matplotlib.rc_context(_RC):
        fig = Figure(figsize=(width, 3.2))
        # fixed margins: "tight" layouts draw the figure twice, which doubles the render time
        fig.subplots_adjust(left=0.09, right=0.70 if overlay is None else 0.63, top=0.9,
                            bottom=0.15)  # fmt: skip
        ax = fig.add_subplot()
        reduced = len(x) > MAX_PLOT_POINTS
        for s in series:
            xs, y = envelope(x, s.values)
            if log:
                # zeros and NaNs (undefined ratios) leave gaps instead of breaking the log axis
                y = np.where(y > 0, y, np.nan)
            ax.plot(xs, y, s.style, label=s.label, color=s.color, marker=s.marker, markersize=3,
                    linewidth=1.2)  # fmt: skip
        if hline is not None:
            ax.axhline(hline[0], color="#444", linestyle=":", linewidth=1.0, label=hline[1])
        if log:
            ax.set_yscale("log")
        ax.set_title(title + (f" (maxima of {len(x) // MAX_PLOT_POINTS}+ points)" if reduced
                              else ""))  # fmt: skip
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)
        ax.grid(True, which="major", alpha=0.3)
        handles, labels = ax.get_legend_handles_labels()
        if overlay is not None:
            ax2 = ax.twinx()
            ax2.plot(*envelope(x, overlay[1]), color="#999", linewidth=0.8, linestyle="--",
                     label=overlay[0])  # fmt: skip
            ax2.set_ylabel(overlay[0], color="#777")
            ax2.tick_params(axis="y", colors="#777")
            h2, l2 = ax2.get_legend_handles_labels()
            handles, labels = handles + h2, labels + l2
        if handles:
            # outside the axes: loc="best" scans every data point and costs seconds
            fig.legend(handles, labels, fontsize=7, loc="center right", frameon=False)
        return to_svg(fig)
