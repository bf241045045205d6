"""Closed-loop analysis: classical margins of SISO loops, Nyquist plots, comparison tables."""

from .margins import (
    MarginError,
    comparison_table,
    loop_margins,
    loop_transfer,
    nyquist_data,
    plot_nyquist,
    sensitivity,
)

__all__ = [
    "MarginError",
    "comparison_table",
    "loop_margins",
    "loop_transfer",
    "nyquist_data",
    "plot_nyquist",
    "sensitivity",
]
