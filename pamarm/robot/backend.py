"""What the robot server drives: a :class:`Backend` (a hardware driver or the simulator).

A backend is the arm as the server sees it. The server owns the clock and calls the backend
from one thread only:

* ``reset(seed=..., q0=...)`` once per episode: bring the arm to rest (at ``q0``, rad, if given)
  with every muscle at ``p_min``; a simulator restarts its noise streams from ``seed`` (``None``:
  they continue); hardware ignores ``seed``. Returns the first :class:`Observation`.
* ``step(p_des)`` once per control period ``dt`` (s): hand the (8,) desired gauge pressures (bar,
  already validated and inside ``[p_min, p_max]``) to the low-level pressure loop, which holds
  them until the next call, and return the latest measurements. In realtime mode the server
  calls it every ``dt`` against the wall clock, so a hardware driver must return quickly (well
  under ``dt``; the server's own work is about a tenth of a millisecond) and never sleep to pace
  itself. A simulator advances its time by exactly ``dt`` per call.
* ``vent()``: the safe state, every muscle commanded to ``p_min``, for one period.
* ``describe()``: a JSON-able description (backend name and configuration, and for the simulator what
  the hand holds) for the logs and the clients.

Units everywhere: pressures in bar (gauge), angles in rad, velocities in rad/s, time in s.
Muscle ``2*i`` is DoF ``i``'s agonist, ``2*i + 1`` its antagonist (0-based arrays).
``simulated`` says whether time is the backend's own (lockstep is then allowed) or the wall
clock's (hardware: realtime only). A backend that cannot continue raises; the server reports
the exception's message to the client and vents.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from pamarm.config import to_dict
from pamarm.robot.arm_config import ArmConfig, load_arm_config
from pamarm.robot.interface import Observation
from pamarm.robot.model import Geom
from pamarm.robot.sim import SimulatedArm


@runtime_checkable
class Backend(Protocol):
    """The arm behind the server (module docstring: calls, units, rate).

    Attributes:
        name: short backend name for logs, e.g. ``"sim"``.
        simulated: True when the backend keeps its own time (lockstep allowed).
        dt: control period, s.
        p_min, p_max: (8,) pressure limits, bar (gauge).
        q_min, q_max: (4,) joint hard limits, rad.
    """

    name: str
    simulated: bool
    dt: float
    p_min: np.ndarray
    p_max: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray

    def reset(self, *, seed: int | None = None, q0: np.ndarray | None = None) -> Observation:
        """Bring the arm to rest (at ``q0`` (4,) rad if given), every muscle at ``p_min``."""
        ...

    def step(self, p_des: np.ndarray) -> Observation:
        """Apply (8,) desired pressures (bar, inside the limits) until the next call; observe."""
        ...

    def vent(self) -> Observation:
        """Command every muscle to ``p_min`` for one period; observe."""
        ...

    def describe(self) -> dict[str, Any]:
        """JSON-able ``{"backend": name, "arm_config": {...}, "arm_config_hash": sha256, ...}``."""
        ...


def config_hash(config: dict[str, Any]) -> str:
    """SHA-256 of a configuration dict's canonical JSON (sorted keys), hex."""
    return hashlib.sha256(json.dumps(config, sort_keys=True).encode("utf-8")).hexdigest()


def build_simulated_arm(
    config: ArmConfig, seed: int, end_effector: Sequence[Geom] | None = None
) -> SimulatedArm:
    """The simulated arm of configuration ``config`` holding ``end_effector`` (None: ``arm.xml``'s box)
    with its noise streams seeded with ``seed``."""
    arm = SimulatedArm(config, end_effector=end_effector)
    arm.reset(seed=seed)
    return arm


def describe_end_effector(end_effector: Sequence[Geom] | None) -> list[dict[str, Any]] | None:
    """``end_effector`` as :meth:`SimBackend.describe` reports it: None for ``arm.xml``'s box, else
    each part's fields (:class:`~pamarm.robot.model.Geom`) as JSON gives them back (tuples as lists)."""
    if end_effector is None:
        return None
    return json.loads(json.dumps([dataclasses.asdict(g) for g in end_effector]))


class SimBackend:
    """:class:`SimulatedArm` as a :class:`Backend` (lockstep or realtime).

    The physics kernel is run once at construction (then the arm is reset with ``seed``), so
    the first served step does not pay for loading the compiled code.

    Args:
        config: an :class:`ArmConfig`, a TOML path, or ``None`` for the packaged default.
        seed: seed of the arm's noise streams at start (later ``reset(seed=...)`` reseeds).
        end_effector: the parts on the hand (:func:`pamarm.robot.model.load_model`), e.g. the
            table-tennis racket (:func:`pamarm.world.racket.racket_geoms`); None: ``arm.xml``'s box.
            :meth:`describe` reports them (``end_effector``), so a client can check what the arm holds.
    """

    name = "sim"
    simulated = True

    def __init__(
        self,
        config: ArmConfig | str | Path | None = None,
        seed: int = 0,
        end_effector: Sequence[Geom] | None = None,
    ) -> None:
        self.config = config if isinstance(config, ArmConfig) else load_arm_config(config)
        self.seed = seed
        self.end_effector = None if end_effector is None else tuple(end_effector)
        self.arm = build_simulated_arm(self.config, seed, self.end_effector)
        self.arm.step(self.arm.p_min)
        self.arm.reset(seed=seed)
        self.dt = self.arm.dt
        self.p_min, self.p_max = self.arm.p_min, self.arm.p_max
        self.q_min, self.q_max = self.arm.q_min, self.arm.q_max

    def reset(self, *, seed: int | None = None, q0: np.ndarray | None = None) -> Observation:
        return self.arm.reset(seed=seed, q0=q0)

    def step(self, p_des: np.ndarray) -> Observation:
        return self.arm.step(p_des)

    def vent(self) -> Observation:
        return self.arm.vent()

    def describe(self) -> dict[str, Any]:
        config = to_dict(self.config)
        return {
            "backend": self.name,
            "arm_config": config,
            "arm_config_hash": config_hash(config),
            "initial_seed": self.seed,
            "end_effector": describe_end_effector(self.end_effector),
        }
