"""Matplotlib figures without pyplot.

Each figure gets its own Agg canvas, so plotting never switches the user's backend (a
notebook keeps its inline backend), leaves no figure in pyplot's global registry and is
safe in worker processes. Figures are written with ``fig.savefig`` and need no closing.
"""

from __future__ import annotations

from typing import Any

__all__ = ["subplots"]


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
