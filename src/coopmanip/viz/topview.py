"""Top view of the load at one sample: outline, CoM C, contacts' centroid G, the robots at
their contacts (labelled 1..n), communication edges and the body x-axis; world frame, m.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from coopmanip.model.geometry import rot
from coopmanip.results import RunResult
from coopmanip.viz.style import new_figure, paper_style, robot_colors, save_figure

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = ["draw_topview", "plot_topview", "topview_figure"]


def _topview_geometry(obj: Any, k: int) -> dict[str, Any]:
    if isinstance(obj, RunResult):
        K = obj.K
        if not -K <= k < K:
            raise IndexError(f"sample k = {k} out of range for a run of K = {K} samples")
        theta = float(np.asarray(obj.theta)[k])
        p_C = np.asarray(obj.p_C, dtype=float)[k]
        contacts = np.asarray(obj.contacts, dtype=float)[k]
        return {
            "outline": p_C + rot(theta, np.asarray(obj.outline_body, float)),
            "contacts": contacts,
            "p_C": p_C,
            "theta": theta,
            "edges": np.asarray(obj.edges, dtype=int).reshape(-1, 2),
            "t": float(np.asarray(obj.t)[k]),
        }

    def get(name: str) -> Any:
        if isinstance(obj, Mapping):
            return obj.get(name)
        return getattr(obj, name, None)

    outline_body, contacts_body = get("outline_body"), get("contacts_body")
    if outline_body is None or contacts_body is None:
        raise ValueError(
            "plot_topview needs a RunResult or a geometry with 'outline_body' and "
            "'contacts_body' (and optionally 'edges', 'p_C', 'theta')"
        )
    p_C = np.zeros(2) if get("p_C") is None else np.asarray(get("p_C"), dtype=float)
    if p_C.ndim == 2:
        p_C = p_C[k]
    thetas = np.asarray(0.0 if get("theta") is None else get("theta"), dtype=float)
    theta = float(thetas[k] if thetas.ndim == 1 else thetas)
    contacts = get("contacts")
    if contacts is not None:
        contacts = np.asarray(contacts, dtype=float)
        contacts = contacts[k] if contacts.ndim == 3 else contacts
    else:
        contacts = p_C + rot(theta, np.asarray(contacts_body, dtype=float))
    edges = get("edges")
    edges = np.zeros((0, 2), int) if edges is None else np.asarray(edges, int).reshape(-1, 2)
    return {
        "outline": p_C + rot(theta, np.asarray(outline_body, dtype=float)),
        "contacts": contacts,
        "p_C": p_C,
        "theta": theta,
        "edges": edges,
        "t": None,
    }


def draw_topview(ax: Axes, run_or_geometry: Any, *, k: int = 0, legend: bool = True) -> Axes:
    """Draw the top view at sample ``k`` on ``ax``: load outline, CoM C (+), contacts'
    centroid G (x), contacts labelled 1..n, communication edges between contacts, body
    x-axis; equal aspect, metres. ``run_or_geometry``: a :class:`RunResult`, or a mapping /
    object with ``outline_body``, ``contacts_body`` and optionally ``edges``, ``p_C``,
    ``theta``, ``contacts`` (arrays over time are indexed by ``k``)."""
    from matplotlib.collections import LineCollection
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon

    g = _topview_geometry(run_or_geometry, k)
    outline, contacts, p_C, edges = g["outline"], g["contacts"], g["p_C"], g["edges"]
    n = contacts.shape[0]
    colors = robot_colors(n)
    p_G = contacts.mean(axis=0)

    ax.add_patch(
        Polygon(outline, closed=True, facecolor="0.92", edgecolor="0.15", lw=0.9, zorder=1)
    )
    handles: list[Any] = [
        Polygon([[0, 0]], facecolor="0.92", edgecolor="0.15", lw=0.9, label="load")
    ]
    if edges.shape[0]:
        segments = np.stack([contacts[edges[:, 0]], contacts[edges[:, 1]]], axis=1)
        ax.add_collection(
            LineCollection(list(segments), colors="C0", linestyles="--", linewidths=0.8, zorder=2),
            autolim=False,
        )
        handles.append(
            Line2D([], [], color="C0", linestyle="--", linewidth=0.8, label="comm. link")
        )
    ax.scatter(
        contacts[:, 0], contacts[:, 1], s=24, c=colors, edgecolors="k", linewidths=0.4, zorder=4
    )
    handles.append(
        Line2D(
            [], [], marker="o", linestyle="none", color="0.5", mec="k", mew=0.4, label="contacts"
        )
    )
    for i, (x, y) in enumerate(contacts):
        ax.annotate(
            str(i + 1), (x, y), xytext=(3, 3), textcoords="offset points", fontsize=7, zorder=5
        )
    ax.plot(*p_C, marker="+", ms=9, mew=1.2, color="k", linestyle="none", zorder=5)
    ax.plot(*p_G, marker="x", ms=6, mew=1.0, color="C3", linestyle="none", zorder=5)
    handles += [
        Line2D([], [], marker="+", ms=9, mew=1.2, color="k", linestyle="none", label="C (CoM)"),
        Line2D(
            [], [], marker="x", ms=6, mew=1.0, color="C3", linestyle="none", label="G (centroid)"
        ),
    ]

    pts = np.vstack([outline, contacts, p_C[None], p_G[None]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    span = max(float((hi - lo).max()), 1e-3)
    axis_len = 0.12 * span
    tip = p_C + axis_len * rot(g["theta"], np.array([1.0, 0.0]))
    ax.annotate(
        "",
        xy=tip,
        xytext=p_C,
        arrowprops={"arrowstyle": "-|>", "lw": 0.7, "color": "0.3", "mutation_scale": 7},
        zorder=4,
    )
    pad = 0.12 * span
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel(r"$x$ [m]")
    ax.set_ylabel(r"$y$ [m]")
    if g["t"] is not None:
        ax.set_title(rf"$t$ = {g['t']:.2f} s")
    if legend:
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), borderaxespad=0.0)
    return ax


def topview_figure(run_or_geometry: Any, *, k: int = 0) -> Figure:
    """Figure of :func:`plot_topview`."""
    g = _topview_geometry(run_or_geometry, k)
    pts = np.vstack([g["outline"], g["contacts"]])
    extent = np.maximum(pts.max(axis=0) - pts.min(axis=0), 1e-3)
    aspect = float(np.clip(extent[1] / extent[0], 0.3, 2.0))
    with paper_style():
        fig = new_figure(5.0, 0.9 + 3.4 * aspect, right=1.3, top=0.3)
        draw_topview(fig.subplots(), run_or_geometry, k=k)
    return fig


def plot_topview(
    run_or_geometry: Any,
    path_stem: str | os.PathLike,
    formats: tuple[str, ...] = ("png", "pdf"),
    *,
    k: int = 0,
) -> list[Path]:
    """Top view at sample ``k`` (see :func:`draw_topview`); writes ``.png`` and ``.pdf``,
    returns both paths."""
    return save_figure(topview_figure(run_or_geometry, k=k), path_stem, formats)
