"""Matplotlib figures without pyplot.

Each figure gets its own Agg canvas, so plotting never switches the user's backend (a
notebook keeps its inline backend), leaves no figure in pyplot's global registry and is
safe in worker processes. Figures are written with ``fig.savefig`` (atomically, :func:`save`)
and need no closing.

Every plot function of mackopt (``plot_*``) follows one contract:

* ``ax`` (keyword, optional): a matplotlib ``Axes``, or for a function that draws several
  panels a sequence of Axes (a list or an array from ``fig.subplots``; each function says
  how many and in which order). Given, the function draws into it and leaves the rest of
  the caller's figure alone (no ``tight_layout``, no ``suptitle``; a colour bar takes its
  room from its own Axes, as ``Figure.colorbar`` does). Absent, it makes a new Figure on a
  private canvas (:func:`subplots`, never pyplot).
* ``path`` (optional): given, the figure is saved there as PNG (``fig.savefig`` at the
  function's dpi; with ``ax``, the caller's whole figure); None: no file is written.
* returns the :class:`~matplotlib.figure.Figure` drawn on (with ``ax``: the caller's, the
  root figure of ``ax``); a function that finds nothing to plot says so in its docstring,
  draws nothing and returns None.

:func:`panels` and :func:`save` implement it.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mackopt.jsonio import atomic_open

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["finish", "panels", "save", "subplots"]


def subplots(
    nrows: int = 1,
    ncols: int = 1,
    *,
    figsize: tuple[float, float] | None = None,
    constrained_layout: bool = False,
    **kw: Any,
):
    """``(fig, axes)`` as :func:`matplotlib.pyplot.subplots` returns them (same keywords:
    ``sharex``, ``sharey``, ``squeeze``, ``gridspec_kw``...), on a private Agg canvas."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize, layout="constrained" if constrained_layout else None)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(nrows, ncols, **kw)


def panels(
    ax: Axes | Sequence[Axes] | None,
    n: int = 1,
    nrows: int | None = None,
    ncols: int = 1,
    *,
    what: str = "this plot",
    **kw: Any,
) -> tuple[Figure, list[Axes], bool]:
    """``(fig, axes, own)`` for a plot of ``n`` panels: the caller's ``ax`` (one Axes when
    ``n == 1``, else a sequence of exactly ``n``; all on one figure) or, when ``ax`` is None,
    a new figure of ``nrows x ncols`` Axes (default ``n x 1``) from :func:`subplots` with
    ``kw``. ``axes``: a flat list (row by row); ``own``: whether the figure is new (then the
    caller may lay it out). ``what`` names the plot in the error messages."""
    if ax is None:
        fig, grid = subplots(n if nrows is None else nrows, ncols, squeeze=False, **kw)
        return fig, list(grid.ravel()), True
    from matplotlib.axes import Axes

    try:
        axes = [ax] if isinstance(ax, Axes) else list(ax.ravel() if hasattr(ax, "ravel") else ax)
    except TypeError:
        axes = [ax]
    if not all(isinstance(a, Axes) for a in axes):
        raise TypeError(f"{what}: ax must be a matplotlib Axes or a sequence of Axes")
    if len(axes) != n:
        raise ValueError(f"{what} draws {n} panel(s): got {len(axes)} Axes")
    figs = [_root(a) for a in axes]
    if any(f is not figs[0] for f in figs[1:]):
        raise ValueError(f"{what}: the Axes must belong to one figure")
    return figs[0], axes, False


def _root(ax: Axes) -> Figure:
    fig = ax.figure
    while fig.figure is not fig:  # an Axes in a SubFigure: its root figure
        fig = fig.figure
    return fig


def finish(fig: Figure, own: bool, path: str | Path | None, dpi: float) -> Figure:
    """The end of every plot function: the layout of a figure it made itself (``own``; a
    caller's figure is left as it is), the file when ``path`` is given, the figure."""
    if own:
        fig.tight_layout()
    save(fig, path, dpi=dpi)
    return fig


def save(fig: Figure, path: str | Path | None, dpi: float, **kw: Any) -> None:
    """``fig.savefig(path, dpi=dpi, **kw)`` unless ``path`` is None, written atomically
    (:func:`mackopt.jsonio.atomic_open`; the format from the file's suffix, PNG without
    one)."""
    if path is not None:
        path = Path(path)
        kw.setdefault("format", path.suffix.lstrip(".").lower() or "png")
        with atomic_open(path) as fh:
            fig.savefig(fh, dpi=dpi, **kw)
