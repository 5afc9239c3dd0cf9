"""The report's plots, drawn with matplotlib's Agg canvas (no screen, no global pyplot state) and
returned as PNG bytes.

Every function takes plain arrays and lists of :class:`Series` (one per result: the primary
result, then the comparison) and draws the primary in ``COLORS[0]``, the comparison in
``COLORS[1]`` and the ground truth in black, dashed. Values are in display units (degrees,
millimetres), converted by the caller.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

__all__ = ["COLORS", "TRUTH_COLOR", "Series", "png_bytes", "time_series_grid", "grouped_bars", "joint_angles",
           "correlation_peaks"]

#: Line colours: the primary result, the comparison (matplotlib's C0 and C1).
COLORS = ("#1f77b4", "#ff7f0e")
TRUTH_COLOR = "#000000"
DPI = 80


@dataclass(frozen=True)
class Series:
    """One result's values over time: ``times`` (T,) s, ``values`` name -> (T,) array (NaN: no value)."""

    label: str
    times: np.ndarray
    values: Mapping[str, np.ndarray]


def png_bytes(fig: Figure) -> bytes:
    """The figure as PNG bytes (Agg)."""
    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI)
    return buf.getvalue()


def _figure(width_in: float, height_in: float) -> Figure:
    return Figure(figsize=(width_in, height_in), dpi=DPI)


def _margins(fig: Figure, rows: int, *, top_in: float = 0.35, bottom_in: float = 0.5, left_in: float = 0.75,
             right_in: float = 0.15, hspace_in: float = 0.5, wspace_in: float = 0.55, cols: int = 1) -> None:
    """Fixed margins in inches (much cheaper than constrained layout, which measures every label)."""
    w, h = fig.get_size_inches()
    panel_h = max((h - top_in - bottom_in - hspace_in * (rows - 1)) / rows, 0.1)
    panel_w = max((w - left_in - right_in - wspace_in * (cols - 1)) / cols, 0.1)
    fig.subplots_adjust(left=left_in / w, right=1 - right_in / w, bottom=bottom_in / h, top=1 - top_in / h,
                        hspace=hspace_in / panel_h, wspace=wspace_in / panel_w)


def _grid(n: int, cols: int) -> tuple[int, int]:
    cols = max(1, min(cols, n))
    return int(math.ceil(n / cols)), cols


def time_series_grid(series: Sequence[Series], names: Sequence[str], *, ylabel: str, title: str = "",
                     truth: Series | None = None, cols: int = 3, panel_height: float = 1.9,
                     width: float = 11.0) -> bytes:
    """One panel per ``names`` entry, each with every series' curve over time (and the truth dashed)."""
    names = list(names)
    if not names:
        raise ValueError("names: expected at least one panel")
    rows, cols = _grid(len(names), cols)
    fig = _figure(width, panel_height * rows + 0.6)
    _margins(fig, rows, cols=cols, top_in=0.6)
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
    for k, name in enumerate(names):
        ax = axes[k // cols][k % cols]
        for s, color in zip(series, COLORS):
            if name in s.values:
                ax.plot(s.times, s.values[name], "-", color=color, lw=1.4, label=s.label)
        if truth is not None and name in truth.values:
            ax.plot(truth.times, truth.values[name], "--", color=TRUTH_COLOR, lw=1.1, label=truth.label, zorder=3)
        ax.set_title(name, fontsize=10)
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=8)
        if k % cols == 0:
            ax.set_ylabel(ylabel, fontsize=9)
        if k // cols == rows - 1 or k + cols >= len(names):
            ax.set_xlabel("time, s", fontsize=9)
            ax.tick_params(labelbottom=True)
    for k in range(len(names), rows * cols):
        axes[k // cols][k % cols].set_visible(False)
    handles, labels = axes[0][0].get_legend_handles_labels()
    _legend_title(fig, handles, labels, title, min_labels=2)
    return png_bytes(fig)


def _legend_title(fig: Figure, handles, labels, title: str, *, min_labels: int = 1) -> None:
    if len(labels) >= min_labels:
        fig.legend(handles, labels, loc="upper right", ncols=len(labels), fontsize=9, frameon=False)
    if title:
        fig.text(0.01, 1 - 0.08 / fig.get_size_inches()[1], title, fontsize=11, va="top", ha="left")


def grouped_bars(categories: Sequence[str], values: Sequence[Sequence[float | None]], labels: Sequence[str], *,
                 ylabel: str, title: str = "", width: float = 11.0) -> bytes:
    """Vertical bars, one group per category, one bar per result (None / NaN: no bar)."""
    categories = list(categories)
    if not categories:
        raise ValueError("categories: expected at least one")
    n = max(1, len(values))
    fig = _figure(width, 3.4)
    _margins(fig, 1, top_in=0.4, bottom_in=0.95)
    ax = fig.subplots()
    x = np.arange(len(categories))
    w = 0.8 / n
    for k, (vals, label) in enumerate(zip(values, labels)):
        v = np.array([np.nan if x is None else float(x) for x in vals])
        ax.bar(x - 0.4 + w * (k + 0.5), np.nan_to_num(v, nan=0.0), width=w, color=COLORS[k % len(COLORS)],
               label=label)
    ax.set_xticks(x, categories, fontsize=8, rotation=45, ha="right", rotation_mode="anchor")
    ax.set_xlim(-0.6, len(categories) - 0.4)
    ax.set_ylabel(ylabel, fontsize=9)
    ax.grid(True, axis="y", alpha=0.3)
    ax.tick_params(labelsize=8)
    if len(labels) > 1:
        ax.legend(fontsize=9)
    if title:
        ax.set_title(title, fontsize=11)
    return png_bytes(fig)


def joint_angles(series: Sequence[Series], truth: Series | None, layout: Sequence[Sequence[str | None]], *,
                 title: str = "") -> bytes:
    """Joint angles (degrees) over time on a grid of DoF names (rows x columns, None: empty panel)."""
    rows, cols = len(layout), max((len(r) for r in layout), default=0)
    if rows == 0 or cols == 0:
        raise ValueError("layout: expected at least one DoF")
    fig = _figure(11.0, 1.8 * rows + 0.6)
    _margins(fig, rows, cols=cols, top_in=0.6)
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
    for r, row in enumerate(layout):
        for c in range(cols):
            ax = axes[r][c]
            name = row[c] if c < len(row) else None
            if name is None:
                ax.set_visible(False)
                continue
            for s, color in zip(series, COLORS):
                if name in s.values:
                    ax.plot(s.times, s.values[name], "-", color=color, lw=1.4, label=s.label)
            if truth is not None and name in truth.values:  # on top: visible where a result matches it
                ax.plot(truth.times, truth.values[name], "--", color=TRUTH_COLOR, lw=1.1, label=truth.label, zorder=3)
            ax.set_title(name, fontsize=10)
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=8, labelbottom=True)
            if c == 0:
                ax.set_ylabel("deg", fontsize=9)
            if r == rows - 1:
                ax.set_xlabel("time, s", fontsize=9)
    handles: list = []
    labels: list[str] = []
    for ax in axes.flat:
        h, lab = ax.get_legend_handles_labels()
        if len(lab) > len(labels):
            handles, labels = h, lab
    _legend_title(fig, handles, labels, title)
    return png_bytes(fig)


def correlation_peaks(curves: Sequence[tuple[str, np.ndarray, np.ndarray, float]], *, zoom_s: float = 0.02) -> bytes:
    """Audio cross-correlation against the reference camera, one row per camera: ``(name, offsets
    (n,) s, correlation (n,), stored offset s)``; left the whole range, right +-``zoom_s`` around
    the stored offset (a red line)."""
    if not curves:
        raise ValueError("curves: expected at least one camera")
    fig = _figure(11.0, 1.9 * len(curves) + 0.3)
    _margins(fig, len(curves), cols=2, top_in=0.3)
    axes = fig.subplots(len(curves), 2, squeeze=False)
    for r, (name, lag, corr, offset) in enumerate(curves):
        peak = float(np.max(np.abs(corr))) or 1.0
        y = corr / peak
        for c, ax in enumerate(axes[r]):
            sel = slice(None) if c == 0 else (np.abs(lag - offset) <= zoom_s)
            ax.plot(lag[sel], y[sel], "-", color=COLORS[0], lw=1.0)
            ax.axvline(offset, color="#d62728", lw=1.0, ls="--")
            ax.grid(True, alpha=0.3)
            ax.tick_params(labelsize=8)
            ax.set_title(f"{name}: offset {offset:+.4f} s" + (" (zoom)" if c else ""), fontsize=10)
            ax.set_xlabel("offset, s", fontsize=9)
        axes[r][0].set_ylabel("correlation", fontsize=9)
    return png_bytes(fig)
