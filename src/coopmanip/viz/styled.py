"""The figure class of :func:`coopmanip.viz.style.new_figure` (imports matplotlib)."""

from __future__ import annotations

from typing import Any

from matplotlib.figure import Figure

from coopmanip.viz.style import paper_style

__all__ = ["StyledFigure"]


class StyledFigure(Figure):
    """A matplotlib ``Figure`` that draws in the paper style (:func:`paper_style`) wherever
    it is drawn, saved or measured. matplotlib picks the fonts of a text, and makes the
    tick labels, when it draws, and a PDF embeds its fonts (as TrueType, ``pdf.fonttype``
    42, in the style) when it is written; a plain figure built in the style but saved
    outside it would draw its labels in the default fonts. So
    ``twist_figure(run).savefig(path)`` gives the figure ``plot_twist`` writes."""

    def savefig(self, *args: Any, **kwargs: Any) -> None:
        with paper_style():
            super().savefig(*args, **kwargs)

    def draw(self, renderer: Any) -> None:
        with paper_style():
            super().draw(renderer)

    def draw_artist(self, a: Any) -> None:
        with paper_style():
            super().draw_artist(a)

    def get_tightbbox(self, renderer: Any = None, *args: Any, **kwargs: Any) -> Any:
        with paper_style():
            return super().get_tightbbox(renderer, *args, **kwargs)
