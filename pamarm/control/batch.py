"""Many independent rollouts at once, spread over worker processes or Ray actors.

Tuners that propose several parameter sets at a time (random search, CMA-ES populations)
hand them to :class:`BatchRollout`, which runs one :func:`~pamarm.control.rollout.rollout`
per parameter set on a robot per worker (:class:`pamarm.parallel.WorkerPool`: one robot per
worker process or Ray actor, built once). Each rollout is seeded (``rollout(..., seed=...)``
restarts the robot's noise streams), so the traces do not depend on how jobs are spread over
the workers: ``workers=1`` (in-process), ``workers=n`` and the Ray backend give bit-identical
results. Everything handed to the workers must be picklable (``spawn`` by default).
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from pamarm.control.cocontraction import CoContraction, adapted
from pamarm.control.controller import PIDFF
from pamarm.control.rollout import SafetyMonitor, rollout
from pamarm.control.trace import Trace
from pamarm.control.trajectories import Reference
from pamarm.parallel import RayActors, WorkerPool
from pamarm.robot.interface import Robot


class _Worker:
    """One robot and what every rollout on it shares."""

    def __init__(
        self,
        robot_factory: Callable[[], Robot],
        reference: Reference,
        cocontraction: CoContraction,
        monitor_factory: Callable[[], SafetyMonitor],
    ) -> None:
        self.robot = robot_factory()
        self.reference = reference
        self.cocontraction = cocontraction
        self.monitor_factory = monitor_factory

    def run(self, theta: np.ndarray, seed: int) -> Trace:
        controller = PIDFF(theta, self.reference.dt)
        return rollout(
            self.robot, controller, self.reference, self.cocontraction, self.monitor_factory(), seed=seed
        )


def _run(worker: _Worker, job: tuple[np.ndarray, int]) -> Trace:
    theta, seed = job
    return worker.run(theta, seed)


class BatchRollout:
    """Run ``rollout`` for many parameter sets on ``workers`` processes.

    Args:
        robot_factory: picklable zero-argument callable building one robot per worker (e.g.
            ``functools.partial(SimulatedArm, config)``).
        reference: the trajectory every rollout tracks.
        cocontraction: the co-contraction map (``adapted``: ``eq:dpcorr``).
        monitor_factory: builds a fresh safety monitor per rollout.
        workers: number of processes; 1 runs in this process; ``None`` uses every core.
        start_method: how worker processes start (``"spawn"``, ``"forkserver"`` or ``"fork"``,
            as this platform offers them).
        backend: ``"process"`` (worker processes) or ``"ray"`` (``workers`` Ray actors, even for 1).
        ray_address: the Ray cluster to use (``HOST:PORT``); None starts a local instance.
    """

    def __init__(
        self,
        robot_factory: Callable[[], Robot],
        reference: Reference,
        cocontraction: CoContraction = adapted,
        monitor_factory: Callable[[], SafetyMonitor] = SafetyMonitor,
        workers: int | None = 1,
        start_method: str = "spawn",
        backend: str = "process",
        ray_address: str | None = None,
    ) -> None:
        setup = functools.partial(_Worker, robot_factory, reference, cocontraction, monitor_factory)
        self._pool = WorkerPool(setup, workers, backend, start_method, ray_address)
        self.workers = self._pool.workers

    @property
    def _ray(self) -> RayActors | None:
        """The Ray actors (backend ``"ray"``), else None."""
        return self._pool.ray

    def run(self, thetas: np.ndarray | Sequence[np.ndarray], seeds: Sequence[int]) -> list[Trace]:
        """One trace per parameter set ``thetas[k]`` (4, 7), rolled out with noise seed ``seeds[k]``."""
        thetas = [np.asarray(t, dtype=float) for t in thetas]
        if len(thetas) != len(seeds):
            raise ValueError(f"got {len(thetas)} parameter sets but {len(seeds)} seeds")
        jobs: list[Any] = [(t, int(s)) for t, s in zip(thetas, seeds, strict=True)]
        return self._pool.map(_run, jobs)

    def close(self) -> None:
        """Shut the worker processes (or Ray actors) down."""
        self._pool.close()

    def __enter__(self) -> BatchRollout:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
