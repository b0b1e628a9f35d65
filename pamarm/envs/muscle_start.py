"""The muscle-space return env's start: a posture facing the balls and the pressures that hold it.

In ``pamarm/TableTennisReturn-v0`` the action is the 8 normalized pressures. By default the arm starts
in the stroke's ready pose and the zero action is every muscle at mid pressure, under which the arm
sags to about (0, -10, -10, 0) deg, its racket about 0.9 m from the balls' paths (median over the
training flights, ``docs/results/returns/ppo/README.md``): a policy near its start touches no ball.
With ``start_posture`` (:class:`MuscleStart`, ``[start]`` of ``pamarm/configs/return_env.toml``) the
arm starts at rest in ``posture_deg``, the pose the safety monitor checks is that posture held, and
the action's zero is the normalized pressures ``c`` (8,) holding it (:func:`holding_pressures`).
The action ``a`` in [-1, 1] is then the change of each muscle's normalized pressure from it
(:func:`centred`)::

    u = clip(c + a, -1, 1)        (-1: p_min, +1: p_max)

linear, so that exploration noise of mean zero about ``a = 0`` leaves the mean pressure at ``c``
(a map keeping ``a = -1`` at ``p_min`` and ``+1`` at ``p_max``, ``c + a (1 - c)`` above zero and
``c + a (1 + c)`` below, has slopes 0.18 and 1.82 where ``c = 0.82``: noise of std 0.135 lowered
DoF2's agonists and raised its antagonists on average and the arm sagged off the balls, touches
152 of 320 balls under the zero action, 0 under the noise, ``docs/results/returns/ppo/README.md``).
Each muscle reaches the bound on its holding side and ``1 - |c|`` of its range past ``c`` on the
other (``|c|`` at most 0.82 at the packaged posture, DoF3).
"""

from __future__ import annotations

import dataclasses
import typing
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.config import load, param
from pamarm.control.controller import PIDFF
from pamarm.control.rollout import rollout
from pamarm.control.trajectories import via_points
from pamarm.envs.ball_estimate import BallEstimate
from pamarm.envs.limit_shield import LimitShield
from pamarm.robot.interface import N_DOF
from pamarm.robot.sim import SimulatedArm

_CHOSEN = (
    "chosen from the training flights' paths: of the postures held within 0.85 of the pressures' range, "
    "the one whose static blade centre passes within its radius of the most, 56 % "
    "(docs/results/returns/ppo/probes/start_posture.py)"
)


@dataclasses.dataclass(frozen=True)
class MuscleStart:
    """The start posture and how its holding pressures are found (module docstring)."""

    posture_deg: tuple[float, ...] = param(
        (45.0, 55.0, 60.0, 15.0), unit="deg", lo=-80.0, hi=80.0, length=N_DOF, source=_CHOSEN
    )
    hold_s: float = param(
        2.0,
        unit="s",
        lo=0.1,
        hi=10.0,
        source="choice: θ_man holds DoF2-DoF4 within 0.7 deg by then, DoF1 (with the racket) in a bounded "
        "oscillation of -15..+10 deg",
    )
    average_s: float = param(
        0.5,
        unit="s",
        lo=0.01,
        hi=10.0,
        source="choice: the mean over the command's last 0.5 s, DoF1's cycles",
    )

    @property
    def posture(self) -> np.ndarray:
        """(4,) the posture, rad."""
        return np.deg2rad(self.posture_deg)


@dataclasses.dataclass(frozen=True)
class TrainingReward:
    """What a learner's training reward changes from the group's (:class:`pamarm.envs.sb3.
    AbortPenalty`, :class:`pamarm.envs.sb3.LandingReward`): the env's reward, the one reported and
    logged, stays the group's."""

    abort_penalty: float = param(
        1.0,
        unit="1 (reward)",
        lo=0.0,
        hi=10.0,
        source="choice: about the span of the group's reward of a touched ball (1 down to -0.2), so "
        "that an aborted ball pays less than any ball that lands; the group's reward pays an aborted "
        "ball as any other (docs/results/returns/ppo/README.md, the aborts)",
    )
    landing_scale_m: float = param(
        1.5,
        unit="m",
        lo=0.1,
        hi=10.0,
        source="choice: half the group's 3 m, so that a return landing 0.5 m from the target pays 0.56 "
        "against 0.26 for a miss 1 m off (the group's: 0.74 against 0.56; pamarm.envs.sb3.LandingReward)",
    )
    landing_floor: float = param(
        0.0,
        unit="1 (reward)",
        lo=-1.0,
        hi=1.0,
        source="choice: a touched ball pays at least what the closest miss without a touch does (0), so "
        "that the steeper term never makes touching worse than not (the group's floor: -0.2)",
    )


@dataclasses.dataclass(frozen=True)
class ReturnEnvConfig:
    """``pamarm/configs/return_env.toml``: the muscle-space return env's setup (its start, the ball's
    estimate as features, the limit shield), and its learners' training reward."""

    start: MuscleStart = dataclasses.field(default_factory=MuscleStart)
    training: TrainingReward = dataclasses.field(default_factory=TrainingReward)
    estimate: BallEstimate = dataclasses.field(default_factory=BallEstimate)
    shield: LimitShield = dataclasses.field(default_factory=LimitShield)


def load_return_env_config(path: str | Path | None = None) -> ReturnEnvConfig:
    """Load ``path`` (default ``pamarm/configs/return_env.toml``)."""
    return load(ReturnEnvConfig, path, "return_env.toml")


def holding_pressures(arm: SimulatedArm, theta: np.ndarray, start: MuscleStart) -> np.ndarray:
    """(8,) the normalized pressures (-1 ``p_min``, +1 ``p_max``) holding ``start``'s posture: the mean
    over the last ``average_s`` of the pressures θ (``theta`` (4, 7), PID + feedforward, ``eq:compfb``,
    ``eq:compff``) commands holding it for ``hold_s`` from rest there (noise seed 0; ``arm`` is reset)."""
    if start.average_s > start.hold_s:
        raise ValueError(f"average_s ({start.average_s} s) must not exceed hold_s ({start.hold_s} s)")
    q = np.array([start.posture, start.posture])
    reference = via_points(np.array([0.0, round(start.hold_s / arm.dt) * arm.dt]), q, arm.dt)
    trace = rollout(arm, PIDFF(theta, arm.dt), reference, seed=0)
    if trace.aborted:
        raise ValueError(f"start posture {start.posture_deg} deg: holding it aborted ({trace.reason})")
    last = max(1, round(start.average_s / arm.dt))
    p = trace.p_des[-last:].mean(axis=0)
    return 2.0 * (p - arm.p_min) / (arm.p_max - arm.p_min) - 1.0


def centred(actions: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """(N, 8) the normalized pressures ``clip(c + clip(a, -1, 1), -1, 1)`` the actions ``a`` (N, 8)
    command about ``centre`` ``c`` (8,) in [-1, 1] (module docstring)."""
    return np.clip(centre + np.clip(actions, -1.0, 1.0), -1.0, 1.0)


def env_option(option: str, value: Any, section: str) -> Any:
    """The return env's option ``option`` (``start_posture``, ``ball_estimate``, ``limit_shield``) as
    the record of ``[section]`` of ``return_env.toml`` it names: False or None (off: None), True (the
    packaged section), the section's record itself, or a ``return_env.toml`` path (its section).

    Raises:
        ValueError: any other value.
    """
    kind = typing.get_type_hints(ReturnEnvConfig)[section]
    if value is None or value is False:
        return None
    if value is True:
        return getattr(load_return_env_config(), section)
    if isinstance(value, kind):
        return value
    if isinstance(value, str | Path):
        return getattr(load_return_env_config(value), section)
    raise ValueError(
        f"{option} must be True, False, a {kind.__name__} or a return_env.toml path, got {value!r}"
    )
