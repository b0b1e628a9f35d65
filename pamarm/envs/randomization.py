"""Domain randomization of the arm: each reset draws the fittable constants from boxes.

The boxes default to the ``[parameters]`` of ``pamarm/configs/identification.toml`` (each the
default arm's value +-40 % or a physical range, docs/identification.md), so a policy trained on
the family contains the arms an identification would consider, the perturbed twin of
``benchmarks/identify.py`` among them. Every constant is drawn uniformly in its box,
independently, from the environment's generator; a draw that the stability check refuses
(:func:`pamarm.robot.stability.check_stability`) is drawn again. :func:`relative_boxes` gives
narrower boxes: each constant within a fraction of the default arm's value (inside its box).

Across such a family the hitting error under one controller spans orders of magnitude (``θ_man``'s
RMSE sum on arms within 40 % of the default: 10-70 deg, docs/results/rl/README.md), so a reward
normalized by the default arm's error weighs the hardest arms a thousandfold.
:func:`manual_rms_deg` measures a drawn arm's own scale (the envs' ``reward_per_arm``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pamarm.config import ConfigError
from pamarm.control.controller import PIDFF
from pamarm.control.rollout import rollout
from pamarm.control.safety import SafetyMonitor
from pamarm.control.trajectories import Reference
from pamarm.learning.identification_config import (
    Parameter,
    get_value,
    load_identification_config,
    with_values,
)
from pamarm.learning.losses import rmse_deg
from pamarm.robot.arm_config import ArmConfig
from pamarm.robot.interface import Robot


def relative_boxes(
    base: ArmConfig, parameters: Sequence[Parameter], fraction: float
) -> dict[str, tuple[float, float]]:
    """``{name: (lo, hi)}``: each parameter's value in ``base`` times ``1 -+ fraction``, clipped to the
    parameter's own box (a JSON-serializable ``arm_randomization=``)."""
    if not 0.0 < fraction < 1.0:
        raise ValueError(f"fraction must lie in (0, 1), got {fraction!r}")
    boxes = {}
    for p in parameters:
        value = get_value(base, p.name)
        lo, hi = sorted((value * (1.0 - fraction), value * (1.0 + fraction)))
        boxes[p.name] = (float(np.clip(lo, p.lo, p.hi)), float(np.clip(hi, p.lo, p.hi)))
    return boxes


MAX_DRAWS = 100
"""Draws tried before a box is declared to hold no stable arm."""


@dataclass(frozen=True)
class ArmRandomization:
    """Boxes of the constants drawn at every reset (name ``SECTION.KEY[i]``, ``lo``, ``hi``, own unit)."""

    parameters: tuple[Parameter, ...]

    @classmethod
    def of(
        cls, spec: bool | str | Path | Mapping[str, tuple[float, float]] | Sequence[Parameter]
    ) -> ArmRandomization:
        """From ``True`` (the boxes of ``identification.toml``), a path to such a file, a mapping
        ``name -> (lo, hi)`` or :class:`Parameter` records."""
        if spec is True:
            parameters = load_identification_config().parameters
        elif isinstance(spec, str | Path):
            parameters = load_identification_config(spec).parameters
        elif isinstance(spec, Mapping):
            parameters = tuple(Parameter(name, float(lo), float(hi), "") for name, (lo, hi) in spec.items())
        else:
            parameters = tuple(spec)
        if not parameters:
            raise ValueError("arm_randomization needs at least one parameter box")
        for p in parameters:
            if not (np.isfinite(p.lo) and np.isfinite(p.hi) and p.lo <= p.hi):
                raise ValueError(f"arm_randomization: {p.name} needs finite lo <= hi, got [{p.lo}, {p.hi}]")
        return cls(tuple(parameters))

    def check(self, base: ArmConfig) -> None:
        """Refuse a name that ``base`` has not (``ConfigError`` naming it)."""
        for p in self.parameters:
            get_value(base, p.name)

    def draw(
        self, base: ArmConfig, rng: np.random.Generator, configure: Callable[[ArmConfig], None]
    ) -> ArmConfig:
        """``base`` with every constant drawn uniformly in its box, handed to ``configure`` (an
        arm's :meth:`~pamarm.robot.sim.SimulatedArm.configure`), drawn again while it refuses it."""
        names = [p.name for p in self.parameters]
        lo = np.array([p.lo for p in self.parameters])
        hi = np.array([p.hi for p in self.parameters])
        for _ in range(MAX_DRAWS):
            arm = with_values(base, names, lo + rng.random(lo.size) * (hi - lo))
            try:
                configure(arm)
            except ConfigError:
                continue
            return arm
        raise ConfigError(f"arm_randomization: no stable arm in {MAX_DRAWS} draws from the boxes {names}")


def manual_rms_deg(
    robot: Robot, theta: np.ndarray, reference: Reference, monitor: SafetyMonitor
) -> np.ndarray:
    """(4,) RMSE per DoF (deg) of the controller ``theta`` (4, 7) alone tracking ``reference`` on ``robot``:
    one rollout, the robot's noise streams continued (an aborted rollout: over its ticks)."""
    return rmse_deg(rollout(robot, PIDFF(theta, robot.dt), reference, monitor=monitor))
