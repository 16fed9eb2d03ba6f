"""Matplotlib figures in the project style, for experiment runs and reports.

Style: every axis is labelled with its unit (``"distance [m]"``, time is ``"time [s]"``),
bounds (d_safe, joint limits, ...) are dashed grey lines, compared cases share one plot and
always get the same colours as in the 3D replays (:data:`CASE_COLORS`, by case order).
Figures are plain :class:`matplotlib.figure.Figure` objects rendered with Agg: no pyplot
state, no display, safe in tests and worker threads. PNGs are saved at :data:`DPI`.

>>> import numpy as np
>>> t = np.linspace(0, 1, 11)
>>> ax = plot_timeseries("/tmp/wbcvfi_doctest.png", t, {"QP": t, "CQP": t ** 2},
...                      ylabel="distance [m]", limit=0.22)
>>> ax.get_xlabel(), [x.get_text() for x in ax.get_legend().get_texts()]
('time [s]', ['QP', 'CQP', 'limit'])
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Union

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from wbcvfi.viz import CASE_COLORS, case_color

#: Resolution of saved PNGs (dots per inch): readable on screen and in reports.
DPI = 150
TIME_LABEL = "time [s]"
LIMIT_STYLE = {"color": "0.35", "linestyle": "--", "linewidth": 1.0}
#: Phase boundaries and other events: dotted vertical lines in the case's colour.
EVENT_STYLE = {"linestyle": ":", "linewidth": 1.2, "alpha": 0.9}

Series = Union[Mapping[str, Any], np.ndarray, Sequence[float]]
Limit = Union[float, Sequence[float], Mapping[str, float], None]
Events = Union[Mapping[str, Sequence[tuple[float, str]]], None]  # case -> [(time [s], label)]
Target = Union[Axes, str, "os.PathLike[str]"]

__all__ = ["CASE_COLORS", "DPI", "EVENT_STYLE", "LIMIT_STYLE", "TIME_LABEL", "Panel", "case_colors", "draw_events",
           "draw_limits",
           "new_figure", "plot_bars", "plot_panels", "plot_timeseries", "save_figure"]


def case_colors(names: Sequence[str]) -> dict[str, str]:
    """Case name -> colour, by position (the same as in the replays)."""
    return {str(n): case_color(i) for i, n in enumerate(names)}


def new_figure(nrows: int = 1, ncols: int = 1, *, width: float = 6.4, row_height: float = 2.8,
               sharex: bool = True) -> tuple[Figure, np.ndarray]:
    """A figure with an (nrows, ncols) array of axes (inches; constrained layout)."""
    fig = Figure(figsize=(width, max(2.2, row_height * nrows)), layout="constrained")
    axes = fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
    return fig, axes


def save_figure(fig: Figure, path: str | os.PathLike[str], *, dpi: int = DPI) -> Path:
    """Save ``fig`` (PNG unless the suffix says otherwise), creating parent directories."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return out


def _named(series: Series) -> dict[str | None, np.ndarray]:
    if isinstance(series, Mapping):
        return {str(k): np.asarray(v, dtype=float) for k, v in series.items()}
    return {None: np.asarray(series, dtype=float)}


def _limits(limit: Limit, label: str) -> list[tuple[float, str]]:
    if limit is None:
        return []
    if isinstance(limit, Mapping):
        return [(float(v), str(k)) for k, v in limit.items()]
    values = np.atleast_1d(np.asarray(limit, dtype=float))
    return [(float(v), label if i == 0 else "_nolegend_") for i, v in enumerate(values)]


def draw_limits(ax: Axes, limit: Limit, label: str = "limit") -> None:
    """Dashed horizontal lines at ``limit`` (a value, several values, or label -> value)."""
    for value, text in _limits(limit, label):
        if np.isfinite(value):
            ax.axhline(value, label=text, **LIMIT_STYLE)


def draw_events(ax: Axes, events: Events, colors: Mapping[str, str], *, names: bool = True) -> None:
    """Dotted vertical lines at each case's event times (e.g. phase starts), labelled at the top if ``names``."""
    for i, (case, items) in enumerate((events or {}).items()):
        color = colors.get(case, "0.3")
        for time, text in items:
            ax.axvline(time, color=color, **EVENT_STYLE)
            if names and text:  # each case's labels a little further right: shared times stay readable
                ax.annotate(text, (time, 1.0), xycoords=("data", "axes fraction"), xytext=(2 + 8 * i, -2),
                            textcoords="offset points", rotation=90, va="top", ha="left", fontsize="x-small",
                            color=color)


def plot_timeseries(target: Target, t: Any, series: Series, *, ylabel: str, xlabel: str = TIME_LABEL,
                    limit: Limit = None, limit_label: str = "limit", title: str | None = None,
                    colors: Mapping[str, str] | None = None, component_labels: Sequence[str] | None = None,
                    legend: bool = True, events: Events = None, event_names: bool = True, dpi: int = DPI) -> Axes:
    """Plot time series of compared cases into one axes.

    Args:
        target: an :class:`~matplotlib.axes.Axes`, or a file path (a new figure is saved there).
        t: time (T,) shared by every case, or case -> time.
        series: case -> values (T,) or (T, k), or a bare array (one unnamed series). With one
            case, the k components get their own colours (``component_labels``); with several
            cases, all components of a case share its colour.
        ylabel: quantity and unit, e.g. ``"distance [m]"``.
        limit: bound(s) drawn dashed: a value, several values or label -> value.
        colors: case -> colour (default :func:`case_colors` by order).
        events: case -> [(time [s], label)], e.g. phase starts: dotted lines in the case's colour
            (labels written at the top when ``event_names``).

    Returns the axes (``ax.figure`` is the figure; it is already saved when a path was given).
    """
    path = None if isinstance(target, Axes) else target
    ax = new_figure()[1][0, 0] if path is not None else target
    named = _named(series)
    colors = dict(colors or case_colors([n for n in named if n is not None]))
    for name, y in named.items():
        tt = np.asarray(t[name] if isinstance(t, Mapping) else t, dtype=float).reshape(-1)
        y2 = y.reshape(len(tt), -1)
        several = len(named) > 1 or y2.shape[1] == 1
        for k in range(y2.shape[1]):
            if several:
                label = (name if name is not None else "_nolegend_") if k == 0 else "_nolegend_"
                color = colors.get(name, case_color(0)) if name is not None else case_color(0)
            else:
                label = component_labels[k] if component_labels is not None else f"{name or ''}[{k}]".lstrip()
                color = case_color(k)
            ax.plot(tt, y2[:, k], color=color, label=label, linewidth=1.4)
    draw_limits(ax, limit, limit_label)
    draw_events(ax, events, colors, names=event_names)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    handles, _ = ax.get_legend_handles_labels()
    if legend and handles and (len(handles) > 1 or None not in named):
        ax.legend(fontsize="small", frameon=False)
    if path is not None:
        save_figure(ax.figure, path, dpi=dpi)
    return ax


@dataclass
class Panel:
    """One panel of :func:`plot_panels`: arguments of :func:`plot_timeseries` for one axes."""

    series: Series
    ylabel: str
    limit: Limit = None
    limit_label: str = "limit"
    title: str | None = None
    t: Any = None  # overrides the figure's shared time
    component_labels: Sequence[str] | None = None


def plot_panels(target: str | os.PathLike[str] | None, t: Any, panels: Sequence[Panel | Mapping[str, Any]], *,
                title: str | None = None, ncols: int = 1, xlabel: str = TIME_LABEL, width: float = 6.4,
                row_height: float = 2.4, events: Events = None, dpi: int = DPI) -> Figure:
    """Several time-series panels in one figure (shared time axis), saved to ``target`` if given.

    ``panels``: :class:`Panel` objects or dicts with the same keys. Only the bottom row gets the
    time label; a legend is drawn in each panel. ``events`` (case -> [(time, label)]) are marked in
    every panel, labelled in the first one.
    """
    specs = [p if isinstance(p, Panel) else Panel(**p) for p in panels]
    if not specs:
        raise ValueError("plot_panels needs at least one panel")
    nrows = -(-len(specs) // ncols)
    fig, axes = new_figure(nrows, ncols, width=width, row_height=row_height)
    for i, ax in enumerate(axes.flat):
        if i >= len(specs):
            ax.set_visible(False)
            continue
        p = specs[i]
        bottom = i + ncols >= len(specs)
        plot_timeseries(ax, t if p.t is None else p.t, p.series, ylabel=p.ylabel, limit=p.limit,
                        limit_label=p.limit_label, title=p.title, component_labels=p.component_labels,
                        xlabel=xlabel if bottom else "", events=events, event_names=i == 0)
    if title:
        fig.suptitle(title)
    if target is not None:
        save_figure(fig, target, dpi=dpi)
    return fig


def plot_bars(target: Target, values: Mapping[str, float], *, ylabel: str, title: str | None = None,
              limit: Limit = None, fmt: str = "{:.3g}", dpi: int = DPI) -> Axes:
    """Bar chart of one scalar per case (e.g. control effort), values written on the bars."""
    path = None if isinstance(target, Axes) else target
    ax = new_figure(width=max(3.2, 1.1 * len(values) + 1.5))[1][0, 0] if path is not None else target
    names = [str(n) for n in values]
    heights = [float(values[n]) for n in values]
    bars = ax.bar(names, heights, color=[case_color(i) for i in range(len(names))])
    ax.bar_label(bars, labels=[fmt.format(h) for h in heights], fontsize="small")
    draw_limits(ax, limit)
    ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    if path is not None:
        save_figure(ax.figure, path, dpi=dpi)
    return ax
