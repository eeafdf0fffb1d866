"""Figures and animations of a run.

- :mod:`coopmanip.viz.style`: the paper look and the helpers every figure shares;
  :mod:`coopmanip.viz.styled`: the figure class that keeps that look when it is saved;
- :mod:`coopmanip.viz.plots`: twist (Figs. 4-5), whole run (Fig. 3), estimates, G-hat;
- :mod:`coopmanip.viz.topview`: the top view of the load and the team;
- :mod:`coopmanip.viz.figures`: every figure of a run at once (``coopmanip plot``);
- :mod:`coopmanip.viz.animate`: ``coopmanip animate`` (:func:`~coopmanip.viz.animate.animate_run`);
- :mod:`coopmanip.viz.frames`: frame times and what both animation views share;
- :mod:`coopmanip.viz.follow` (default view, raster) and :mod:`coopmanip.viz.whole`
  (``--view whole``, matplotlib) with :mod:`coopmanip.viz.raster` (pixel drawing helpers);
- :mod:`coopmanip.viz.video`: the GIF and MP4 writers.

Nothing here imports matplotlib at import time. The ``*_figure`` functions return a
:class:`~coopmanip.viz.styled.StyledFigure`, which draws in the paper style wherever it
is saved: ``fig.savefig(path)`` gives the pixels of the matching ``plot_*`` function.
"""
