"""Many independent rollouts at once, spread over worker processes.

Tuners that propose several parameter sets at a time (random search, CMA-ES populations)
hand them to :class:`BatchRollout`, which runs one :func:`~pamarm.control.rollout.rollout`
per parameter set on a robot per worker process. Each rollout is seeded
(``rollout(..., seed=...)`` restarts the robot's noise streams), so the traces do not depend
on how jobs are spread over the workers: ``workers=1`` (in-process) and ``workers=n`` give
bit-identical results.

Worker processes are started with ``spawn`` by default: a fresh interpreter that inherits no
threads or locks of the parent (``fork`` after torch or numba started threads can deadlock),
available on every platform. Everything handed to the workers must therefore be picklable.
"""

from __future__ import annotations

import functools
import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from pamarm.control.cocontraction import CoContraction, adapted
from pamarm.control.controller import PIDFF
from pamarm.control.rollout import SafetyMonitor, rollout
from pamarm.control.trace import Trace
from pamarm.control.trajectories import Reference
from pamarm.robot.interface import Robot

BACKENDS = ("process", "ray")
"""Where :class:`BatchRollout` runs its rollouts."""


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


_PROCESS_WORKER: list[_Worker] = []  # the worker of this process, in a pool's child process


def _init_process(*args: object) -> None:
    _PROCESS_WORKER.append(_Worker(*args))  # type: ignore[arg-type]


def _run_in_process(theta: np.ndarray, seed: int) -> Trace:
    return _PROCESS_WORKER[0].run(theta, seed)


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
        self.workers = (os.cpu_count() or 1) if workers is None else workers
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        if start_method not in mp.get_all_start_methods():
            methods = mp.get_all_start_methods()
            raise ValueError(f"start_method must be one of {methods} on this platform, got {start_method!r}")
        if backend not in BACKENDS:
            raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
        init_args = (robot_factory, reference, cocontraction, monitor_factory)
        self._pool: ProcessPoolExecutor | None = None
        self._local: _Worker | None = None
        self._ray = None
        if backend == "ray":
            from pamarm.control.ray_backend import RayRollouts

            self._ray = RayRollouts(functools.partial(_Worker, *init_args), self.workers, ray_address)
        elif self.workers == 1:
            self._local = _Worker(*init_args)
        else:
            self._pool = ProcessPoolExecutor(
                self.workers,
                mp_context=mp.get_context(start_method),
                initializer=_init_process,
                initargs=init_args,
            )

    def run(self, thetas: np.ndarray | Sequence[np.ndarray], seeds: Sequence[int]) -> list[Trace]:
        """One trace per parameter set ``thetas[k]`` (4, 7), rolled out with noise seed ``seeds[k]``."""
        thetas = [np.asarray(t, dtype=float) for t in thetas]
        if len(thetas) != len(seeds):
            raise ValueError(f"got {len(thetas)} parameter sets but {len(seeds)} seeds")
        if self._ray is not None:
            return self._ray.run(thetas, seeds)
        if self._local is not None:
            return [self._local.run(t, s) for t, s in zip(thetas, seeds, strict=True)]
        if self._pool is None:
            raise RuntimeError("BatchRollout was closed")
        return list(self._pool.map(_run_in_process, thetas, seeds))

    def close(self) -> None:
        """Shut the worker processes (or Ray actors) down."""
        if self._ray is not None:
            self._ray.close()
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self) -> BatchRollout:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
