"""What the world and the robots derive alike from a resolved scenario."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from coopmanip.robot.layout import layout_hash
from coopmanip.runtime import MODES
from coopmanip.runtime.wire import hash_to_int
from coopmanip.scenario.loader import scenario_hash
from coopmanip.scenario.models import Scenario
from coopmanip.sim.engine import SimSpec

__all__ = ["Identity", "MODES", "RobotFault", "identity", "log_index"]


class RobotFault(RuntimeError):
    """A robot stopped answering (dead, hung or disconnected) during a run."""

    def __init__(self, robots: list[int], message: str) -> None:
        self.robots = robots
        super().__init__(message)


@dataclass(frozen=True)
class Identity:
    """The two hashes a node announces: record layout and scenario (with its seed)."""

    layout: str
    scenario: str

    @property
    def layout_int(self) -> int:
        return hash_to_int(self.layout)

    @property
    def scenario_int(self) -> int:
        return hash_to_int(self.scenario)


def identity(scenario: Scenario, spec: SimSpec) -> Identity:
    """The :class:`Identity` of this program running ``scenario``."""
    return Identity(layout_hash(), scenario_hash(scenario, int(spec.seed)))


def log_index(spec: SimSpec) -> np.ndarray:
    """State indices of the run's logged fields, in the order the engine logs them."""
    idx: list[int] = []
    for start, width in spec.log_fields.values():
        idx.extend(range(start, start + width))
    return np.array(idx, dtype=np.int64)


def warm_kernels(spec: SimSpec, *, robot: bool = True) -> None:
    """Call once, on scratch copies, every compiled kernel a node calls from Python (so
    they are loaded from the on-disk cache, or compiled, before the first tick); the
    robot's step (estimator and controller) only with ``robot``."""
    from coopmanip.model.load import load_step
    from coopmanip.robot import layout as L
    from coopmanip.robot.step import robot_step
    from coopmanip.sim.control_step import log_step, sense_step
    from coopmanip.sim.engine import EngineRun
    from coopmanip.sim.reference import eval_reference

    run = EngineRun(spec)
    s = spec
    run._draws(0)
    run.close_draws()  # (a scratch run: no thread left behind)
    sense_step(0, run.clock, run.q, run.sensors, run.team, run.ref, run.noise_buf[0])
    log_step(0, run.clock, run.q, run.team, run.ref, run.logs)
    load_step(
        run.q, run.contacts_body, run.wrench, float(s.load.mass), float(s.load.inertia),
        float(s.dt), int(s.substeps), run.load_anchors,
    )  # fmt: skip
    task = np.zeros(L.NTASK)
    eval_reference(run.ref_terms, run.ref_tt, run.ref_tx, float(s.t0), task, run.ref_anchors)
    if not robot:
        return
    robot_step(
        float(s.t0), task, run.cfg[0].copy(), run.state[0].copy(), run.meas[0].copy(),
        run.inbox[0].copy(), int(run.n_in[0]), np.zeros(3), np.zeros(int(s.msg_width)),
    )  # fmt: skip
