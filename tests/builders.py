"""Builders shared by the tests: synthetic runs in the results schema, the simulation
spec (and the run) of a preset with overrides, and the child processes of a process.

``tests/`` is on ``sys.path`` (``pythonpath`` in ``pyproject.toml``), so any test module,
run by ``make test`` or alone, imports these as ``from builders import ...``.

A synthetic run is a rigid load moving at a constant twist: ``p_C(t) = p0 + v t``,
``theta(t) = theta0 + omega t`` (world frame, m, rad, s), the contacts fixed on the load
(body frame about C), and a reference ``x^d = x + e(t)`` whose error
``e(t) = e_0 exp(-rate max(t - t_c, 0))`` is constant before the control start ``t_c``
and decays after it; every derived quantity of the run (``e``, ``z_C``, ``z_i``,
outlines) is therefore known in closed form.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike

from coopmanip.results import RunResult

if TYPE_CHECKING:
    import os

    from coopmanip.sim.spec import SimSpec

__all__ = [
    "COM_OFFSET",
    "ERROR_DIRECTION",
    "HALF_SIDES",
    "perimeter_points",
    "preset_spec",
    "rectangle",
    "rot",
    "run_preset",
    "simulate_preset",
    "synthetic_run",
]

#: half sides (m) of the paper's 4.0 m x 2.2 m rectangular load
HALF_SIDES = (2.0, 1.1)
#: the CoM C relative to the rectangle's centre (m, body frame) of the default outline
COM_OFFSET = (0.25, 0.10)
#: a unit direction of the twist error (v_x, v_y, omega) with every kind of component
ERROR_DIRECTION = np.array([0.6, 0.0, 0.8])

#: an array, or a function of the sample times ``t`` (K,) giving one
Samples = ArrayLike | Callable[[np.ndarray], ArrayLike]


def rot(theta: ArrayLike) -> np.ndarray:
    """Rotation matrices ``R(theta)``: shape ``theta.shape + (2, 2)``."""
    c, s = np.cos(theta), np.sin(theta)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def rectangle(
    half: Sequence[float] = HALF_SIDES, com_offset: Sequence[float] = (0.0, 0.0)
) -> np.ndarray:
    """The (4, 2) outline (m, body frame about C, counter-clockwise) of a rectangle with
    half sides ``half`` whose centre is at ``-com_offset`` from C."""
    a, b = half
    return np.array([[-a, -b], [a, -b], [a, b], [-a, b]]) - np.asarray(com_offset, float)


def perimeter_points(outline: ArrayLike, n: int, start: float = 0.05) -> np.ndarray:
    """``n`` points (n, 2) on a 4-vertex outline at equal fractions of its vertex walk,
    from ``start`` (a fraction of the walk) on: contact points on the load's boundary."""
    outline = np.asarray(outline, dtype=float)
    s = np.linspace(0.0, 1.0, n, endpoint=False) + start
    corners = np.vstack([outline, outline[:1]])
    seg = (s * 4).astype(int)
    frac = (s * 4 - seg)[:, None]
    return corners[seg] + frac * (corners[seg + 1] - corners[seg])


def _samples(value: Samples | None, t: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    if callable(value):
        value = value(t)
    return np.broadcast_to(np.asarray(value, dtype=float), shape).copy()


def synthetic_run(
    n: int = 4,
    duration: float = 4.0,
    dt: float = 0.01,
    *,
    K: int | None = None,
    t0: float = 0.0,
    v: Sequence[float] = (0.2, 0.1),
    omega: float = 0.3,
    p0: Sequence[float] = (0.0, 0.0),
    theta0: float = 0.0,
    outline: ArrayLike | None = None,
    contacts_body: ArrayLike | None = None,
    forces: Samples | None = None,
    torques: Samples = 0.0,
    ref_error: Sequence[float] = (0.0, 0.0, 0.0),
    ref_rate: float = 0.0,
    t_control: float | None = None,
    phase: int | Samples | None = None,
    estimates: bool = False,
    all_fields: bool = False,
    seed: int = 0,
    mass: float = 50.0,
    inertia: float = 86.91,
) -> RunResult:
    """A validated synthetic :class:`RunResult` of ``n`` robots (see the module docstring).

    Samples: ``K`` (default ``round(duration / dt) + 1``) at ``t = t0 + k dt`` (rounded to
    12 decimals). Twist ``v`` (m/s, world) and ``omega`` (rad/s) from the pose ``p0``,
    ``theta0``. ``outline``: body-frame polygon (m, about C; default the 4.0 m x 2.2 m
    rectangle with C at :data:`COM_OFFSET` from its centre); ``contacts_body``: (n, 2)
    (default :func:`perimeter_points` of the outline). ``forces`` (N, world; default robot
    ``i`` pushes ``(i + 1) (1, -0.5)``) and ``torques`` (N m) broadcast to (K, n, 2) and
    (K, n), or are functions of ``t`` giving them. The reference is the twist plus
    ``e(t) = ref_error exp(-ref_rate max(t - t_control, 0))`` (``t_control`` None: from
    ``t0``). Edges: the line graph 0-1-...-(n-1). ``mass`` (kg), ``inertia`` (kg m^2).

    Optional fields: ``phase`` (paper step index per sample and robot): an int ``q``
    gives ``min(k // q, 3)`` for every robot, else an array (or function of ``t``) of
    shape (K, n). ``estimates``: ``m_hat``, ``J_hat``, ``z_C_hat``, ``z_i_hat``,
    ``v_C_hat``, ``omega_hat``, converging to the truth as ``exp(-(t - t0) / 1 s)`` (plus
    noise of the generator seeded with ``seed``), robot 1 without a mass estimate (NaN)
    over the first 20 samples. ``all_fields``: also ``v_meas`` (noisy contact
    velocities), ``z_C``, ``z_i`` (the truths), ``G_hat`` (identity), ``saturated``,
    ``x_hat``, ``dt``, ``log_every = 10``, ``seed`` and the extra array
    ``debug_counter``.
    """
    K = int(round(duration / dt)) + 1 if K is None else K
    t = np.round(t0 + dt * np.arange(K), 12)
    v = np.asarray(v, dtype=float)
    p_C = np.asarray(p0, dtype=float) + np.outer(t, v)
    theta = theta0 + omega * t
    outline = rectangle(com_offset=COM_OFFSET) if outline is None else np.asarray(outline)
    if contacts_body is None:
        contacts_body = perimeter_points(outline, n)
    contacts_body = np.asarray(contacts_body, dtype=float)
    contacts = p_C[:, None, :] + np.einsum("kab,nb->kna", rot(theta), contacts_body)
    if forces is None:
        forces = np.arange(1.0, n + 1)[:, None] * [1.0, -0.5]
    tc = t0 if t_control is None else t_control
    e = np.asarray(ref_error, float) * np.exp(-ref_rate * np.clip(t - tc, 0.0, None))[:, None]
    run = RunResult(
        t=t,
        p_C=p_C,
        theta=theta,
        v_C=np.tile(v, (K, 1)),
        omega=np.full(K, float(omega)),
        contacts=contacts,
        forces=_samples(forces, t, (K, n, 2)),
        torques=_samples(torques, t, (K, n)),
        v_C_ref=v + e[:, :2],
        omega_ref=omega + e[:, 2],
        mass=mass,
        inertia=inertia,
        outline_body=outline,
        contacts_body=contacts_body,
        edges=np.column_stack([np.arange(n - 1), np.arange(1, n)]),
        t_control=t_control,
    )
    rng = np.random.default_rng(seed)
    if isinstance(phase, int):
        run.phase = np.repeat(np.minimum(np.arange(K) // phase, 3)[:, None], n, axis=1)
    elif phase is not None:
        run.phase = np.asarray(phase(t) if callable(phase) else phase, dtype=np.int64)
    if estimates:
        _add_estimates(run, t - t0, rng)
    if all_fields:
        _add_all_fields(run, dt, seed, rng)
    return run.validate()


def _add_estimates(run: RunResult, age: np.ndarray, rng: np.random.Generator) -> None:
    K, n = run.K, run.n
    decay = np.exp(-age / 1.0)[:, None]
    run.m_hat = run.mass + 5.0 * decay * rng.normal(size=(1, n))
    run.m_hat[:20, 0] = np.nan  # robot 1 has no estimate at first
    run.J_hat = run.inertia + 3.0 * decay + np.zeros((1, n))
    run.z_C_hat = run.z_C_true[:, None, :] + 0.1 * decay[..., None] + np.zeros((1, n, 1))
    run.z_i_hat = run.z_i_true + 0.05 * decay[..., None]
    run.v_C_hat = run.v_C[:, None, :] + 0.01 * rng.normal(size=(K, n, 2))
    run.omega_hat = run.omega[:, None] + 0.001 * rng.normal(size=(K, n))


def _add_all_fields(run: RunResult, dt: float, seed: int, rng: np.random.Generator) -> None:
    K, n = run.K, run.n
    lever = run.contacts - run.p_C[:, None, :]  # world, m
    v_contacts = run.v_C[:, None, :] + run.omega[:, None, None] * lever[..., ::-1] * [-1, 1]
    run.v_meas = v_contacts + 0.01 * rng.normal(size=(K, n, 2))
    run.z_C = run.z_C_true.copy()
    run.z_i = run.z_i_true.copy()
    run.G_hat = np.tile(np.eye(3), (K, 1, 1))
    run.saturated = rng.random((K, n)) < 0.1
    run.x_hat = run.x[:, None, :] + 0.01 * rng.normal(size=(K, n, 3))
    run.dt = dt
    run.log_every = 10
    run.seed = seed
    run.extras = {"debug_counter": np.arange(K, dtype=np.int32)}


def preset_spec(preset: str, overrides: Sequence[str] = ()) -> SimSpec:
    """The simulation spec of ``preset`` with ``overrides`` (``"key=value"`` items), built
    from the typed scenario as every command builds it."""
    from coopmanip.scenario.build import build_spec
    from coopmanip.scenario.loader import load_scenario

    return build_spec(load_scenario(preset, list(overrides)))


def simulate_preset(preset: str, overrides: Sequence[str] = ()) -> tuple[dict, bool]:
    """The built-in engine's run of ``preset`` with ``overrides``: (arrays, completed)."""
    from coopmanip.sim.engine import simulate

    return simulate(preset_spec(preset, overrides))


def run_preset(
    preset: str, overrides: Sequence[str] = (), out: str | os.PathLike | None = None
) -> RunResult:
    """``preset`` with ``overrides`` run end to end as ``coopmanip run --no-plots`` runs it
    (metrics attached); the run directory is written to ``out`` if given."""
    from coopmanip.runner import run_scenario
    from coopmanip.scenario.loader import load_scenario

    return run_scenario(load_scenario(preset, list(overrides)), out, plots=False)


def child_pids(pid: int) -> list[int]:
    """The process ids of ``pid``'s children (Linux ``/proc``; empty elsewhere, or once
    ``pid`` is gone)."""
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            return [int(x) for x in fh.read().split()]
    except OSError:
        return []
