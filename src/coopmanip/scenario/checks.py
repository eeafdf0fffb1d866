"""Checks of a resolved scenario that need no simulation of the load: before a run (memory,
numerical stability), advice to print with a run (fields that change nothing, a control
phase that never starts, consensus windows too short for the graph), and the likely cause
when a run diverged anyway.

All take the typed :class:`~coopmanip.scenario.models.Scenario`. Errors are
:class:`coopmanip.errors.ScenarioError` naming the field to change and a value that works.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

from coopmanip.errors import ScenarioError
from coopmanip.scenario.models import EdgesGraph, RandomGraph, Scenario

if TYPE_CHECKING:
    import numpy as np

    from coopmanip.network.graph import CommGraph

__all__ = [
    "RunSize",
    "run_size",
    "available_memory",
    "consensus_advice",
    "consensus_failure",
    "check_resources",
    "check_stability",
    "loop_gains",
    "advisories",
    "divergence_cause",
    "preflight",
]

#: floats logged per sample for the load and the task (t, q, task) and per robot (wrench,
#: measurement); per-robot state fields logged: without / with the estimator
_LOG_FIELDS = {False: 4, True: 16}
#: bytes per robot outside the logs (configuration, state, messages, graph): a bound
_BYTES_PER_ROBOT = 8 * (64 + 528 + 8 * 64 + 64)


@dataclass(frozen=True)
class RunSize:
    """Estimated size of a run: ``samples`` logged (K), peak ``memory`` and the
    ``disk`` size of its run directory, bytes."""

    samples: int
    memory: int
    disk: int


def _n_steps(s: Scenario) -> int:
    return int(round(s.duration / s.dt))


def _samples(n_steps: int, every: int) -> int:
    return n_steps // every + 1 + (1 if n_steps % every else 0)


def _graph_edges(s: Scenario) -> int:
    n = s.team.n
    g = s.graph
    kind = g.kind
    if kind == "complete":
        return n * (n - 1) // 2
    if kind == "random":
        p = g.p if isinstance(g, RandomGraph) and g.p is not None else 1.0
        return int(p * n * (n - 1) / 2)
    if kind == "disk":
        return n * (n - 1) // 2  # as many as fit in the radius: bounded by complete
    if isinstance(g, EdgesGraph):
        return len(g.edges)
    return 2 * n


def _static_bytes(s: Scenario) -> int:
    """Bytes outside the logs: robots' records, the message history, the graph."""
    n = s.team.n
    history = 8 * 64 * n * (s.network.latency + 2)
    return n * _BYTES_PER_ROBOT + history + 32 * _graph_edges(s)


def _per_sample_floats(n: int, est: bool) -> tuple[int, int]:
    """(floats in memory, floats on disk) per logged sample."""
    nf = _LOG_FIELDS[est]
    logs = 13 + n * (5 + nf)  # the engine's log buffers
    out = 15 + n * (7 + nf + (2 if est else 0)) + (9 if est else 0)  # the result arrays
    return logs + 2 * out, out


def run_size(s: Scenario, *, log_every: int | None = None) -> RunSize:
    """Estimated samples, peak memory and disk size of running ``s`` (bytes)."""
    n = s.team.n
    est = bool(s.estimator.enabled)
    every = int(log_every if log_every is not None else s.log.every)
    K = _samples(_n_steps(s), every)
    mem_f, disk_f = _per_sample_floats(n, est)
    static = _static_bytes(s)
    return RunSize(samples=K, memory=8 * K * mem_f + static, disk=8 * K * disk_f + 64 * n)


def available_memory() -> int | None:
    """Memory available to a new allocation, bytes (``MemAvailable``), or None."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return int(os.sysconf("SC_AVPHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (OSError, ValueError, AttributeError):
        return None


def _gib(b: float) -> str:
    return f"{b / 2**30:.3g} GiB" if b >= 2**30 else f"{b / 2**20:.3g} MiB"


def check_resources(s: Scenario, *, memory: int | None = None) -> RunSize:
    """Refuse a run whose logs would not fit in memory (``memory`` bytes, default: what is
    available now), naming the ``log.every`` or ``duration`` that would fit; return its
    :class:`RunSize`."""
    size = run_size(s)
    limit = available_memory() if memory is None else memory
    if limit is None or size.memory <= limit:
        return size
    n = s.team.n
    est = bool(s.estimator.enabled)
    mem_f, _ = _per_sample_floats(n, est)
    static = _static_bytes(s)
    have = f"{_gib(limit)} of memory is available"
    k_fit = (limit - static) // (8 * mem_f) if limit > static else 0
    if k_fit < 3:
        n_fit = max(int(limit // (8 * 2 * 3 * (5 + _LOG_FIELDS[est]) + _BYTES_PER_ROBOT)), 0)
        raise ScenarioError(
            "team.n",
            f"{n} robots need about {_gib(static + 8 * 3 * mem_f)} even with the fewest "
            f"logged samples, but {have}; at most about {n_fit} robots fit",
        )
    history = 8 * 64 * n * (s.network.latency + 2)
    if history > limit // 2:
        raise ScenarioError(
            "network.latency",
            f"{s.network.latency} rounds of message history for {n} robots need "
            f"about {_gib(history)} but {have}",
        )
    steps = _n_steps(s)
    every_fit = max(1, math.ceil(steps / max(k_fit - 2, 1)))
    duration_fit = (k_fit - 2) * s.log.every * s.dt
    raise ScenarioError(
        "log.every",
        f"the run's logs need about {_gib(size.memory)} ({size.samples} samples x {n} "
        f"robots) but {have}; set log.every >= {every_fit} or duration <= "
        f"{duration_fit:.6g} s",
    )


def loop_gains(s: Scenario) -> list[tuple[str, float, str]]:
    """``(field, gain * dt, meaning)`` of the scenario's discrete loops: a first-order
    loop ``x_{k+1} = (1 - g dt) x_k`` is unstable for ``g dt >= 2``."""
    dt = s.dt
    c = s.controller
    out: list[tuple[str, float, str]] = []
    if c.type == "partial":
        ratio = 1.0
        kn = c.knowledge
        if kn.mass is not None:
            ratio = max(ratio, kn.mass / s.load.mass)
        scale = " x controller.knowledge.mass / load.mass" if ratio > 1.0 else ""
        out.append(("controller.kv", c.kv * dt * ratio, f"controller.kv * dt{scale}"))
        out.append(("controller.kw", c.kw * dt, "controller.kw * dt"))
    elif c.type == "robust" and c.smoothing != "none":
        out.append(("controller.rho", c.rho / c.delta * dt, "controller.rho / delta * dt"))
    e = s.estimator
    if e.enabled:
        out.append(("estimator.k1", e.k1 * dt, "estimator.k1 * dt"))
        for key in ("attitude_tau", "filter_tau"):
            tau = float(getattr(e, key))
            if tau > 0:
                out.append((f"estimator.{key}", dt / tau, f"dt / estimator.{key}"))
        out.append(("estimator.nu", e.nu * dt, "estimator.nu * dt (rad per step)"))
        out.append(("estimator.nuf", e.nuf * dt, "estimator.nuf * dt (rad per step)"))
    if c.type == "robust" and c.xhat_tau > 0:
        out.append(("controller.xhat_tau", dt / c.xhat_tau, "dt / controller.xhat_tau"))
    return out


def check_stability(s: Scenario) -> None:
    """Refuse a partial-law loop that is known to diverge: ``x_{k+1} = (1 - k dt) x_k``
    (eqs. 5-6 under a zero-order hold) grows for ``k dt >= 2``."""
    if s.controller.type != "partial":
        return
    for field, g, what in loop_gains(s)[:2]:
        if g >= 2.0:
            gain = float(getattr(s.controller, field.split(".")[1]))
            raise ScenarioError(
                field,
                f"{what} = {g:.4g} makes the sampled loop diverge (it must be < 2); "
                f"lower {field} below {gain * 2.0 / g:.4g} or dt below "
                f"{s.dt * 2.0 / g:.4g} s",
            )


def consensus_advice(s: Scenario, graph: CommGraph, contacts: np.ndarray) -> str | None:
    """One line when the estimator's consensus windows are too short for its graph
    (``coopmanip.estimation.windows``): Step 2.1's centroid iteration and the averaging of
    its window, run without noise or loss from the disagreement they meet (``contacts``
    (n, 2), the contact points in any frame of the load), leave more than
    ``MAX_RESIDUAL`` of it in ``estimator.window``; it names the window that would do.
    None when they do not, or when the run ends before Step 2 (``duration <= t1``)."""
    est = s.estimator
    if not est.enabled or s.duration <= est.t1 or s.team.n < 2:
        return None
    from coopmanip.estimation.windows import MAX_RESIDUAL, consensus_residuals, rounds_needed

    round_s = s.dt * s.network.period_steps
    rounds = max(int(round(est.window / round_s)), 1)
    res = consensus_residuals(graph, s.network.latency, rounds, contacts, stop_below=MAX_RESIDUAL)
    if max(res) <= MAX_RESIDUAL:
        return None
    need = rounds_needed(graph, s.network.latency, contacts, MAX_RESIDUAL, rounds, max(res))
    fix = (
        f"set estimator.window >= about {need * round_s:.3g} s (moving t1..t4 so that each "
        "step keeps its room)"
        if need is not None
        else f"a window much longer than {2 * rounds * round_s:.3g} s is needed"
    )
    return (
        f"estimator.window = {est.window:g} s ({rounds} rounds) is too short for consensus on "
        f"this graph ({s.graph.kind}, n = {s.team.n}): Step 2.1's centroid iteration leaves "
        f"{res.centroid:.1%} and its averaging {res.averaging:.1%} of the contact points' "
        f"initial disagreement (more than {MAX_RESIDUAL:.0%}): expect the estimates of z_i, "
        f"S, J, z_C and m to be off by as much; {fix}, or use a better-connected graph "
        "(graph.kind)"
    )


def divergence_cause(s: Scenario) -> str:
    """The likely cause of a diverged run, one line."""
    gains = sorted(loop_gains(s), key=lambda x: -x[1])
    if gains and gains[0][1] >= 0.5:
        field, g, what = gains[0]
        return (
            f"likely cause: {what} = {g:.3g} is large for a sampled loop (stable only "
            f"well below 2); lower {field} or dt = {s.dt:g} s"
        )
    ini = s.load.initial
    if max(abs(x) for x in (*ini.velocity, ini.omega)) > 1e6:
        return "likely cause: the initial velocity (load.initial) is extreme"
    return (
        f"likely cause: the step dt = {s.dt:g} s is too large for the dynamics or a "
        "parameter is extreme (load.mass, load.inertia, gains); try a smaller dt"
    )


@functools.lru_cache(maxsize=8)
def consensus_failure(s: Scenario) -> str | None:
    """:func:`consensus_advice` for the graph and contact points ``s`` builds (None without
    the estimator, before Step 2, or for a run too large to build, which
    :func:`check_resources` refuses). Kept for the last few scenarios: a run asks before
    (its warnings) and after (its verdict, ``coopmanip.runner``)."""
    if not (s.estimator.enabled and s.duration > s.estimator.t1 and _fits(s)):
        return None
    from coopmanip.scenario.build import build_graph_for, build_load

    built = build_load(s)
    return consensus_advice(s, build_graph_for(s, built.contacts_shape), built.contacts_shape)


def _fits(s: Scenario) -> bool:
    """Whether ``s`` passes :func:`check_resources` (a run that does not is refused with
    that error, and is not built for advice)."""
    try:
        check_resources(s)
    except ScenarioError:
        return False
    return True


def advisories(s: Scenario) -> list[str]:
    """Warnings for a run of ``s`` that would mislead without them (one line each): a
    control phase that never starts; sensor and network fields that have no effect because
    the chosen controller (the partial law on the exact twist) never reads them; consensus
    windows too short for the graph (:func:`consensus_advice`)."""
    out: list[str] = []
    line = consensus_failure(s)
    if line is not None:
        out.append(line)
    c = s.controller
    tc = (
        float(c.start)
        if c.start is not None
        else (float(s.estimator.t4) if s.estimator.enabled else 0.0)
    )  # as coopmanip.scenario.build.control_start
    if tc >= s.duration:
        what = "the estimation (estimator.t4)" if s.estimator.enabled else "controller.start"
        out.append(
            f"the run ends (duration = {s.duration:g} s) before the control starts at "
            f"t = {tc:g} s ({what}): no control phase; set duration > {tc:g} s"
        )
    c = s.controller
    exact = c.type == "partial" and not s.estimator.enabled
    if exact and c.twist_source == "exact":
        unused = [
            f"{k} = {v:g}"
            for k, v in (
                ("sensors.sigma", s.sensors.sigma),
                ("network.loss", s.network.loss),
                ("network.latency", s.network.latency),
            )
            if v != (1 if k == "network.latency" else 0)
        ]
        if unused:
            out.append(
                f"{', '.join(unused)} has no effect: controller.type = 'partial' with "
                "controller.twist_source = 'exact' gives every robot the exact twist; set "
                "controller.twist_source = 'sensors' to use the sensors and the network"
            )
    return out


def preflight(s: Scenario) -> RunSize:
    """Everything to refuse before simulating ``s``: resources and known instability."""
    size = check_resources(s)
    check_stability(s)
    return size
