"""Scenario sections that say how the team acts and how the run is computed:
controller (with the knowledge Sec. III grants), estimator (Sec. IV-A schedule), physics
(built-in or MuJoCo, friction, payload changes) and log. Re-exported by
:mod:`coopmanip.scenario.models`."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BeforeValidator, Field, WithJsonSchema

from coopmanip.scenario.fields import FrozenModel, Int, Vec2, integer, listlike, num, section

__all__ = [
    "Knowledge",
    "Controller",
    "Estimator",
    "Friction",
    "PayloadChange",
    "Mujoco",
    "Physics",
    "Log",
]


class Knowledge(FrozenModel):
    """Partial law (Sec. III): what the robots believe about the load (default: the truth)."""

    mass: float | None = num(None, "partial: the m robots believe", "kg", gt=0.0)
    inertia: float | None = num(None, "partial: the J robots believe", "kg m^2", gt=0.0)
    com: Vec2 | None = Field(None, description="partial: the CoM robots believe, shape frame [m]")


class Controller(FrozenModel):
    """The control law and its gains (Prop. III.1 partial, Prop. IV.1 robust)."""

    type: Literal["partial", "robust", "none"] = Field(
        "partial", description="control law: Prop. III.1 or Prop. IV.1"
    )
    kv: float = num(5.0, "k_v of eq. (5)", "1/s", gt=0.0)
    kw: float = num(5.0, "k_omega of eq. (6)", "1/s", gt=0.0)
    twist_source: Literal["exact", "sensors"] = Field(
        "exact", description="partial: where robots get v_C and omega"
    )
    start: float | None = num(
        None,
        "time the controller starts acting (default: 0, or estimator.t4 when the estimator runs)",
        "s",
        ge=0.0,
    )
    rho: float = num(0.5, "robust: constant part of rho (eq. 12)", "1/s^2 (x-dot units)", ge=0.0)
    rho_xd: float = num(0.0, "robust: rho(t) = rho + rho_xd |dx^d/dt|", ge=0.0)
    smoothing: Literal["none", "layer", "tanh"] = Field(
        "layer",
        description="robust: 'none' (the paper's rho e/|e|), boundary 'layer' "
        "rho e/max(|e|, delta), or 'tanh'",
    )
    delta: float = num(0.05, "robust: width of the smoothing layer (units of e)", gt=0.0)
    xhat_tau: float = num(0.05, "robust: low-pass time constant on x_hat (0: off)", "s", ge=0.0)
    force_limit: float = num(0.0, "per-robot |f_i| limit (0: none)", "N", ge=0.0)
    knowledge: Knowledge = section()


_ENABLED_SCHEMA = {
    "anyOf": [{"type": "boolean"}, {"const": "auto"}],
    "default": "auto",
    "description": "run the decentralized estimator of Sec. IV-A first: true, false, or "
    "'auto' (on for the robust law, off for the partial law)",
}


class Estimator(FrozenModel):
    """The decentralized estimator of Sec. IV-A (schedule and gains)."""

    enabled: Annotated[bool, WithJsonSchema(_ENABLED_SCHEMA)] = Field(
        False, description="resolved: 'auto' is on for the robust law"
    )
    t1: float = num(40.0, "end of Step 1 (z_ij)", "s", gt=0.0)
    t2: float = num(80.0, "end of Step 2 (z_i, S, J)", "s", gt=0.0)
    t3: float = num(115.0, "end of Step 3 (z_C)", "s", gt=0.0)
    t4: float = num(145.0, "end of Step 4 (v_C, m): estimation done", "s", gt=0.0)
    window: float = num(5.0, "duration of each consensus window", "s", gt=0.0)
    torque: float = num(0.2, "Step 1 excitation torque amplitude per robot", "N m", ge=0.0)
    kz: float = num(0.3, "Steps 2-3 excitation gain k_z", "N/m", ge=0.0)
    j_torque: float = num(
        1.0,
        "Step 2.3 local torque amplitude per robot (0: the paper's forces k_z z_i^perp)",
        "N m",
        ge=0.0,
    )
    nu: float = num(0.3141592653589793, "Steps 2-3 excitation frequency", "rad/s", gt=0.0)
    fbar: float = num(2.0, "Steps 3-4 common force per robot", "N", ge=0.0)
    gain_max: float = num(
        100.0,
        "largest factor by which the team may scale its excitation when the Step 1 probe sees "
        "too little rotation (1: no adaptation; forces also stay within controller.force_limit)",
        ge=1.0,
        le=1e6,
    )
    nuf: float = num(0.6283185307179586, "rotation rate of the common force", "rad/s", gt=0.0)
    filter_tau: float = num(
        -1.0, "Step 1 low-pass time constant (-1: 0.25 s with noise, 0 without)", "s", ge=-1.0
    )
    k1: float = num(2.0, "Step 3 observer gain k_1", "1/s", gt=0.0)
    c_obs: float = num(0.01, "Step 3 observer gain c", gt=0.0)
    attitude_tau: float = num(
        2.0,
        "time constant of the attitude correction from the edges' velocity directions (0: off)",
        "s",
        ge=0.0,
    )
    neighbour_gain: float = num(
        -1.0,
        "averaging of omega/v_C/psi with neighbours (-1: 0.5 with noise, 0 without)",
        ge=-1.0,
        le=1.0,
    )


class Friction(FrozenModel):
    """Floor friction of the MuJoCo backend."""

    model: Literal["joint"] = Field("joint", description="floor friction model")
    coulomb: float = num(0.0, "Coulomb floor friction per axis", "N", ge=0.0)
    coulomb_rot: float = num(0.0, "Coulomb floor friction torque", "N m", ge=0.0)
    viscous: float = num(0.0, "viscous floor friction", "N s/m", ge=0.0)
    viscous_rot: float = num(0.0, "viscous floor friction torque", "N m s", ge=0.0)


class PayloadChange(FrozenModel):
    """A step change of the load's mass and/or inertia at ``time`` (MuJoCo backend)."""

    time: float | None = num(None, "time of the step", "s", ge=0.0)
    mass: float | None = num(None, "mass after it", "kg", gt=0.0)
    inertia: float | None = num(None, "J after it", "kg m^2", gt=0.0)


Lag = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class Mujoco(FrozenModel):
    """Options of the MuJoCo backend; only with ``physics.engine = "mujoco"``."""

    integrator: Literal["RK4", "Euler", "implicitfast"] = Field(
        "RK4", description="MuJoCo integrator"
    )
    apply: Literal["xfrc", "actuators"] = Field(
        "xfrc",
        description="robot wrenches as one xfrc_applied about the CoM, or actuators at the "
        "contacts",
    )
    friction: Friction = section()
    actuator_lag: Lag | Annotated[tuple[Lag, ...], BeforeValidator(listlike)] = Field(
        0.0,
        description="first-order actuator time constant, one, or one per robot [s]",
        union_mode="left_to_right",
        json_schema_extra={"x-unit": "s"},
    )
    payload_change: PayloadChange = section()


class Physics(FrozenModel):
    """The physics backend."""

    engine: Literal["builtin", "mujoco"] = Field("builtin", description="physics backend")
    substeps: Int = integer(
        1, "RK4 substeps of the rotation (mujoco: mj_steps) per step", ge=1, le=1000
    )
    mujoco: Mujoco = section()


class Log(FrozenModel):
    """What the run keeps."""

    every: Int = integer(10, "steps between logged samples", ge=1)
