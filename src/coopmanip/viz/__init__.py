"""Visualization beyond the static figures: the load-following animation renderer
(:mod:`coopmanip.viz.follow`)."""
