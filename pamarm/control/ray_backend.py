"""The Ray backend of :class:`~pamarm.control.batch.BatchRollout`: rollouts on Ray actors.

Each of ``workers`` Ray actors holds one robot (built once by the robot factory) and runs
rollouts on it, like one worker process of the process backend; since every rollout is seeded
(``rollout(..., seed=...)``), the traces equal the in-process ones bit for bit wherever the
actors run. Jobs are handed out dynamically: each actor has at most :data:`IN_FLIGHT` rollouts
queued, the next goes to whichever actor finishes first.

Faults: an actor whose process dies (killed, out of memory, its node lost) is restarted by Ray
(up to :data:`MAX_RESTARTS` times; the restart builds a fresh robot) and the rollouts it held are
retried on it (up to :data:`MAX_TASK_RETRIES` times). A rollout is a pure function of its
parameters and seed, so a retry returns the same trace; a killed worker costs only the
rollouts it held. An exception raised by a rollout itself is not retried: it propagates.

Without an address a local Ray instance is started (``num_cpus = workers``, no dashboard, Ray's
logging quiet) and shut down by :meth:`RayRollouts.close`; with ``address`` (``HOST:PORT`` of
a cluster's head, or ``"auto"``) the cluster is joined and left running. If this process is
already connected to Ray (``ray.init`` called before), that connection is used and left open.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Any

import numpy as np

from pamarm.control.trace import Trace
from pamarm.errors import require

IN_FLIGHT = 2
"""Rollouts queued per actor at once (one running, one waiting: no idle round trip)."""
MAX_RESTARTS = 3
"""How often Ray restarts an actor whose process died."""
MAX_TASK_RETRIES = 3
"""How often a rollout held by a dead actor is retried on its restart."""


def import_ray() -> ModuleType:
    """The ``ray`` module; :class:`pamarm.errors.MissingDependencyError` naming the extra if it is missing."""
    return require("ray", "ray")


def connect(address: str | None, num_cpus: int) -> bool:
    """Connect this process to Ray; True if a local instance was started here (to shut down).

    ``address`` None: a new local instance with ``num_cpus`` CPUs, unless this process is
    connected already. Otherwise the cluster at ``address`` is joined.
    """
    ray = import_ray()
    if ray.is_initialized():
        return False
    quiet: dict[str, Any] = {"logging_level": logging.WARNING, "log_to_driver": False}
    if address is None:
        ray.init(address="local", num_cpus=num_cpus, include_dashboard=False, **quiet)
        return True
    ray.init(address=address, **quiet)
    return False


class _RolloutActor:
    """A Ray actor's body: one batch worker (one robot) and its process id."""

    def __init__(self, worker_factory: Callable[[], Any]) -> None:
        self.worker = worker_factory()

    def run(self, theta: np.ndarray, seed: int) -> Trace:
        return self.worker.run(theta, seed)

    def pid(self) -> int:
        """The process id of this actor (tests kill it to check the retries)."""
        return os.getpid()


class RayRollouts:
    """``workers`` Ray actors, each running rollouts on the worker ``worker_factory()`` builds.

    Args:
        worker_factory: picklable zero-argument callable building the object whose
            ``run(theta (4, 7), seed) -> Trace`` does one rollout (one robot per actor).
        workers: number of actors, >= 1 (each reserves one CPU of the cluster).
        address: Ray cluster address; None starts (and :meth:`close` stops) a local instance.
    """

    def __init__(self, worker_factory: Callable[[], Any], workers: int, address: str | None = None) -> None:
        self._ray = import_ray()
        self._owns_ray = connect(address, workers)
        actor = self._ray.remote(num_cpus=1, max_restarts=MAX_RESTARTS, max_task_retries=MAX_TASK_RETRIES)(
            _RolloutActor
        )
        self.actors = [actor.remote(worker_factory) for _ in range(workers)]

    def pids(self) -> list[int]:
        """The process id of every actor, in order."""
        return self._ray.get([a.pid.remote() for a in self.actors])

    def run(self, thetas: Sequence[np.ndarray], seeds: Sequence[int]) -> list[Trace]:
        """One trace per ``(thetas[k], seeds[k])``, in order."""
        if not self.actors:
            raise RuntimeError("BatchRollout was closed")
        jobs = iter(enumerate(zip(thetas, seeds, strict=True)))
        results: list[Trace | None] = [None] * len(thetas)
        pending: dict[Any, tuple[int, Any]] = {}

        def submit(actor: Any) -> None:
            job = next(jobs, None)
            if job is not None:
                k, (theta, seed) = job
                pending[actor.run.remote(theta, int(seed))] = (k, actor)

        for _ in range(IN_FLIGHT):
            for actor in self.actors:
                submit(actor)
        while pending:
            (done,), _ = self._ray.wait(list(pending), num_returns=1)
            k, actor = pending.pop(done)
            results[k] = self._ray.get(done)
            submit(actor)
        return results  # type: ignore[return-value]

    def close(self) -> None:
        """Stop the actors; shut Ray down if it was started here."""
        for actor in self.actors:
            self._ray.kill(actor)
        self.actors = []
        if self._owns_ray:
            self._ray.shutdown()
            self._owns_ray = False


def _apply(fn: Callable[[Any], Any], item: Any) -> Any:
    """The body of a :func:`map_tasks` task (any picklable callable, not only a function)."""
    return fn(item)


def map_tasks(
    fn: Callable[[Any], Any], items: Sequence[Any], workers: int, address: str | None = None
) -> list[Any]:
    """``[fn(item) for item in items]`` as Ray tasks of one CPU each, on a local instance or ``address``.

    Without ``address`` a local instance of ``workers`` CPUs is started and shut down afterwards
    (so at most ``workers`` tasks run at once); on a cluster every free CPU takes one. A task
    whose process dies is retried (up to :data:`MAX_TASK_RETRIES` times): ``fn`` must be safe to
    run again on the same item (a tuning run resumes from its stored trials).
    """
    ray = import_ray()
    owns = connect(address, workers)
    try:
        task = ray.remote(num_cpus=1, max_retries=MAX_TASK_RETRIES)(_apply)
        return ray.get([task.remote(fn, item) for item in items])
    finally:
        if owns:
            ray.shutdown()
