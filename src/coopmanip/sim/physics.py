"""The one interface between the robots and a physics backend (Fig. 2, the load box).

Two roles, each a :class:`typing.Protocol`:

- a :class:`Team` is the robots as the physics sees them: given the load state at step
  ``k`` it returns the wrenches they apply over that step (sensing, messages, every
  ``robot_step`` and the logs happen inside). ``sim.engine.EngineRun`` is the in-process
  team; ``runtime.world_node.RemoteTeamRun`` (an ``EngineRun``) exchanges packets with one
  process per robot instead.
- a :class:`Physics` integrates the load: it advances to step ``k1`` by asking its team
  for wrenches and integrating them. The built-in compiled loop (``EngineRun.advance``,
  which is its own team), MuJoCo (``sim.mujoco_backend.MujocoRun``) and the networked
  world's step-by-step loop all implement it, and ``sim.engine.run_in_chunks`` drives any
  of them (chunks, progress, interrupts, divergence checks).

States are ``q = (x, y, theta, v_x, v_y, omega)`` of the CoM (world frame, m, rad, m/s,
rad/s); wrenches ``(n, 3)`` rows ``(f_x, f_y, tau)`` per robot (world frame, N, N m),
applied at the robots' body-frame contact points ``contacts_body`` (n, 2), m.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = ["Physics", "Team"]


class Team(Protocol):
    """The robots seen from the physics: wrenches for a load state, and the logs."""

    contacts_body: np.ndarray  #: (n, 2) contact points in the body (CoM) frame, m

    def control(self, k: int, q: np.ndarray) -> np.ndarray:
        """The ``(n, 3)`` wrenches the robots apply over step ``k`` from load state ``q``."""
        ...

    def check_divergence(self) -> bool:
        """True (and the run ends) once the logged state stopped being finite."""
        ...

    def arrays(self) -> dict[str, np.ndarray]:
        """The run so far in the results schema (``coopmanip.results``)."""
        ...

    def close_draws(self) -> None:
        """Wait for random draws still being made for steps the run did not reach."""
        ...


class Physics(Protocol):
    """A physics backend: integrates the load under its team's wrenches."""

    k: int  #: the next control step to run (0-based); ``k == n_steps + 1`` when done

    def advance(self, k1: int) -> None:
        """Run control steps ``k .. k1 - 1``: ask the team, integrate, log."""
        ...

    def check_divergence(self) -> bool:
        """True once the state stopped being finite (see :meth:`Team.check_divergence`)."""
        ...

    def arrays(self) -> dict[str, np.ndarray]:
        """The run so far in the results schema, plus this backend's extras."""
        ...
