"""One parallel map: jobs in this process, on spawned worker processes, or on Ray.

A :class:`WorkerPool` builds one worker state per worker with ``setup()`` (a picklable
zero-argument callable: a robot, a fit problem) and runs jobs ``fn(state, item)`` on its workers,
returning the results in the order of ``items``. :func:`parallel_map` is the one-shot form for
jobs without a state, ``fn(item)`` (a study's seeds).

Bit-identical to a loop: a job must be seeded (every random stream it draws is derived from its
item, e.g. ``rollout(..., seed=...)`` restarts a robot's noise streams) and must not depend on
what its worker ran before. Then the results do not depend on how the jobs are spread, and
``workers=1`` (a plain loop in this process), ``workers=n`` and either backend return the same
values bit for bit.

Backends (:data:`BACKENDS`):

* ``"process"``: one worker runs in this process; more are worker processes started with
  ``spawn`` by default, a fresh interpreter that inherits no threads or locks of the parent
  (``fork`` after torch or numba started threads can deadlock), available on every platform.
  Everything handed to the workers (``setup``, ``fn``, items, results) must be picklable.
* ``"ray"``: ``workers`` Ray actors (even for 1), each holding one state; each actor has at most
  :data:`IN_FLIGHT` jobs queued, the next goes to whichever finishes first. An actor whose
  process dies (killed, out of memory, its node lost) is restarted by Ray (up to
  :data:`MAX_RESTARTS` times; the restart runs ``setup()`` afresh) and the jobs it held are
  retried on it (up to :data:`MAX_TASK_RETRIES` times): a seeded job returns the same result
  again. An exception raised by a job itself is not retried: it propagates. :func:`parallel_map`
  runs Ray tasks of one CPU each instead (on a cluster, every free CPU takes one).
  Without an address a local Ray instance is started (``num_cpus = workers``, no dashboard, Ray's
  logging quiet) and shut down at :meth:`WorkerPool.close`; with ``address`` (``HOST:PORT`` of a
  cluster's head, or ``"auto"``) the cluster is joined and left running. If this process is
  connected to Ray already (``ray.init`` called before), that connection is used and left open.
"""

from __future__ import annotations

import functools
import logging
import multiprocessing as mp
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from types import ModuleType
from typing import Any

from pamarm.errors import require

BACKENDS = ("process", "ray")
"""Where a :class:`WorkerPool` runs its jobs."""
IN_FLIGHT = 2
"""Jobs queued per Ray actor at once (one running, one waiting: no idle round trip)."""
MAX_RESTARTS = 3
"""How often Ray restarts an actor whose process died."""
MAX_TASK_RETRIES = 3
"""How often a job held by a dead actor (or a dead task) is retried."""

Job = Callable[[Any, Any], Any]
"""``fn(state, item) -> result``: a picklable module-level function (or partial of one)."""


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


_STATE: list[Any] = []  # the worker state of this process, in a pool's child process


def _init_process(setup: Callable[[], Any] | None) -> None:
    _STATE[:] = [None if setup is None else setup()]


def _run_in_process(fn: Job, item: Any) -> Any:
    return fn(_STATE[0], item)


class _Actor:
    """A Ray actor's body: one worker state and its process id."""

    def __init__(self, setup: Callable[[], Any] | None) -> None:
        self.state = None if setup is None else setup()

    def run(self, fn: Job, item: Any) -> Any:
        return fn(self.state, item)

    def pid(self) -> int:
        """The process id of this actor (tests kill it to check the retries)."""
        return os.getpid()


class RayActors:
    """``workers`` Ray actors, each holding the state ``setup()`` builds, running jobs dynamically."""

    def __init__(self, setup: Callable[[], Any] | None, workers: int, address: str | None = None) -> None:
        self._ray = import_ray()
        self._owns_ray = connect(address, workers)
        actor = self._ray.remote(num_cpus=1, max_restarts=MAX_RESTARTS, max_task_retries=MAX_TASK_RETRIES)(
            _Actor
        )
        self.actors = [actor.remote(setup) for _ in range(workers)]

    def pids(self) -> list[int]:
        """The process id of every actor, in order."""
        return self._ray.get([a.pid.remote() for a in self.actors])

    def run(self, fn: Job, items: Sequence[Any]) -> list[Any]:
        """``[fn(state, item) for item in items]``, in order."""
        jobs = iter(enumerate(items))
        results: list[Any] = [None] * len(items)
        pending: dict[Any, tuple[int, Any]] = {}

        def submit(actor: Any) -> None:
            job = next(jobs, None)
            if job is not None:
                k, item = job
                pending[actor.run.remote(fn, item)] = (k, actor)

        for _ in range(IN_FLIGHT):
            for actor in self.actors:
                submit(actor)
        while pending:
            (done,), _ = self._ray.wait(list(pending), num_returns=1)
            k, actor = pending.pop(done)
            results[k] = self._ray.get(done)
            submit(actor)
        return results

    def close(self) -> None:
        """Stop the actors; shut Ray down if it was started here."""
        for actor in self.actors:
            self._ray.kill(actor)
        self.actors = []
        if self._owns_ray:
            self._ray.shutdown()
            self._owns_ray = False


def check_options(workers: int, backend: str, start_method: str) -> None:
    """Refuse a worker count below 1, an unknown backend or a start method this platform lacks.

    Raises:
        ValueError: naming the option, what is allowed and what was given.
    """
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {list(BACKENDS)}, got {backend!r}")
    if start_method not in mp.get_all_start_methods():
        methods = mp.get_all_start_methods()
        raise ValueError(f"start_method must be one of {methods} on this platform, got {start_method!r}")


class WorkerPool:
    """Workers holding ``setup()``'s state that run ``fn(state, item)`` jobs (module docstring).

    Args:
        setup: picklable zero-argument callable building one worker's state (None: no state).
        workers: number of workers; 1 runs in this process (process backend); None: every core.
        backend: ``"process"`` or ``"ray"``.
        start_method: how worker processes start (``"spawn"``, ``"forkserver"`` or ``"fork"``).
        ray_address: the Ray cluster to use (``HOST:PORT``); None starts a local instance.
    """

    def __init__(
        self,
        setup: Callable[[], Any] | None,
        workers: int | None = 1,
        backend: str = "process",
        start_method: str = "spawn",
        ray_address: str | None = None,
    ) -> None:
        self.workers = (os.cpu_count() or 1) if workers is None else workers
        check_options(self.workers, backend, start_method)
        self.ray: RayActors | None = None
        self._pool: ProcessPoolExecutor | None = None
        self._local: list[Any] = []
        if backend == "ray":
            self.ray = RayActors(setup, self.workers, ray_address)
        elif self.workers == 1:
            self._local = [None if setup is None else setup()]
        else:
            self._pool = ProcessPoolExecutor(
                self.workers,
                mp_context=mp.get_context(start_method),
                initializer=_init_process,
                initargs=(setup,),
            )
        self._open = True

    def map(self, fn: Job, items: Sequence[Any]) -> list[Any]:
        """``[fn(state, item) for item in items]``, in the order of ``items``.

        Raises:
            RuntimeError: the pool was closed.
        """
        if not self._open:
            raise RuntimeError("the worker pool was closed")
        items = list(items)
        if self.ray is not None:
            return self.ray.run(fn, items)
        if self._pool is not None:
            return list(self._pool.map(_run_in_process, [fn] * len(items), items))
        return [fn(self._local[0], item) for item in items]

    def close(self) -> None:
        """Shut the worker processes (or Ray actors) down."""
        self._open = False
        if self.ray is not None:
            self.ray.close()
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _stateless(fn: Callable[[Any], Any], _state: None, item: Any) -> Any:
    return fn(item)


def _task(fn: Callable[[Any], Any], item: Any) -> Any:
    """The body of a :func:`parallel_map` Ray task (any picklable callable, not only a function)."""
    return fn(item)


def parallel_map(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    workers: int = 1,
    backend: str = "process",
    start_method: str = "spawn",
    ray_address: str | None = None,
) -> list[Any]:
    """``[fn(item) for item in items]`` on ``workers`` at once (module docstring), in order.

    Process backend: at most ``min(workers, len(items))`` processes (1: this process). Ray: tasks
    of one CPU each, on a local instance of ``workers`` CPUs (started and shut down here) or the
    cluster at ``ray_address``; a task whose process dies is retried (up to
    :data:`MAX_TASK_RETRIES` times), so ``fn`` must be safe to run again on the same item.
    """
    items = list(items)
    check_options(workers, backend, start_method)
    if not items:
        return []
    if backend == "ray":
        ray = import_ray()
        owns = connect(ray_address, workers)
        try:
            task = ray.remote(num_cpus=1, max_retries=MAX_TASK_RETRIES)(_task)
            return ray.get([task.remote(fn, item) for item in items])
        finally:
            if owns:
                ray.shutdown()
    with WorkerPool(None, min(workers, len(items)), start_method=start_method) as pool:
        return pool.map(functools.partial(_stateless, fn), items)
