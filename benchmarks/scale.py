"""Scaling out: rollouts per second on Ray actors against worker processes, in the same run.

Many independent closed-loop rollouts of the hitting trajectory (random parameters inside the
bounds, as a population of a tuner would propose; rollout ``k`` seeded with ``k``) through
:class:`pamarm.control.batch.BatchRollout`: on the process backend with 2 workers, then on the
Ray backend with 1 and 2 actors (a local Ray instance of 2 CPUs, or the cluster at
``--ray-address``). Every worker is warmed up (robot built, kernels compiled) before the clock
starts. ``task_overhead_ms`` is the median round trip of a trivial Ray task (submit, run, get).
``results_identical``: every configuration returned the same traces bit for bit.

Targets: ``ray_vs_process`` (Ray with 2 actors / processes with 2 workers) >= 0.85;
``ray_speedup_2_workers`` (Ray 2 actors / 1 actor) >= 1.7 (Ray's own processes share the cores).

    python benchmarks/scale.py [--json] [--rollouts K] [--ray-address HOST:PORT] [--quick]
"""

from __future__ import annotations

import argparse
import functools
import json
import time

import numpy as np

from pamarm.control.batch import BatchRollout
from pamarm.control.params import load_control_config
from pamarm.control.trace import Trace
from pamarm.control.trajectories import Reference
from pamarm.parallel import connect, import_ray
from pamarm.robot.sim import SimulatedArm

WORKERS = 2


def jobs(n: int, seed: int = 0) -> tuple[np.ndarray, list[int]]:
    """``n`` parameter sets (n, 4, 7) uniform inside the bounds, and their noise seeds."""
    lower, upper = load_control_config().bounds.arrays()
    rng = np.random.default_rng(seed)
    return lower + rng.uniform(0, 1, (n, *lower.shape)) * (upper - lower), list(range(n))


def rate(
    reference: Reference, thetas: np.ndarray, seeds: list[int], workers: int, **backend: str | None
) -> tuple[float, list[Trace]]:
    """``(rollouts per second, traces)`` of one BatchRollout configuration, after a warm-up."""
    with BatchRollout(functools.partial(SimulatedArm, None), reference, workers=workers, **backend) as batch:
        batch.run(thetas[: 2 * workers], seeds[: 2 * workers])  # every worker built and compiled
        start = time.perf_counter()
        traces = batch.run(thetas, seeds)
        return len(seeds) / (time.perf_counter() - start), traces


def _noop() -> None:
    return None


def task_overhead_ms(repeats: int) -> float:
    """Median wall time (ms) of one trivial Ray task, submitted and waited for one at a time."""
    ray = import_ray()
    task = ray.remote(num_cpus=1)(_noop)
    ray.get(task.remote())  # a worker process is ready
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        ray.get(task.remote())
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def _same(a: list[Trace], b: list[Trace]) -> bool:
    return all(np.array_equal(x.q, y.q) and np.array_equal(x.p, y.p) for x, y in zip(a, b, strict=True))


def measure(rollouts: int, ray_address: str | None, overhead_repeats: int) -> dict[str, float | bool]:
    """The figures of the module docstring, from one run."""
    reference = load_control_config().hitting.reference(SimulatedArm().dt)
    thetas, seeds = jobs(rollouts)
    process, by_process = rate(reference, thetas, seeds, WORKERS, backend="process")
    ray = import_ray()
    owns = connect(ray_address, WORKERS)
    try:
        ray_1, by_ray_1 = rate(reference, thetas, seeds, 1, backend="ray")
        ray_2, by_ray_2 = rate(reference, thetas, seeds, WORKERS, backend="ray")
        overhead = task_overhead_ms(overhead_repeats)
    finally:
        if owns:
            ray.shutdown()
    return {
        "rollouts": rollouts,
        "process_rollouts_per_s": process,
        "ray_rollouts_per_s_1": ray_1,
        "ray_rollouts_per_s_2": ray_2,
        "ray_vs_process": ray_2 / process,
        "ray_speedup_2_workers": ray_2 / ray_1,
        "task_overhead_ms": overhead,
        "results_identical": _same(by_process, by_ray_1) and _same(by_process, by_ray_2),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--rollouts", type=int, default=64, help="rollouts timed per configuration")
    parser.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDRESS",
        help="HOST:PORT of a Ray cluster's head (default: a local Ray instance of 2 CPUs)",
    )
    parser.add_argument("--quick", action="store_true", help="tiny run: 8 rollouts, 20 trivial tasks")
    args = parser.parse_args()
    if args.rollouts < 1:
        parser.error(f"--rollouts must be >= 1, got {args.rollouts}")
    rollouts, repeats = (8, 20) if args.quick else (args.rollouts, 200)
    result = measure(rollouts, args.ray_address, repeats)
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"{rollouts} rollouts: processes x{WORKERS} {result['process_rollouts_per_s']:.1f}/s, "
            f"Ray x1 {result['ray_rollouts_per_s_1']:.1f}/s, "
            f"x{WORKERS} {result['ray_rollouts_per_s_2']:.1f}/s"
        )
        print(
            f"Ray/processes {result['ray_vs_process']:.2f} (target >= 0.85), Ray speedup "
            f"{result['ray_speedup_2_workers']:.2f}x (target >= 1.7), task overhead "
            f"{result['task_overhead_ms']:.2f} ms, identical results: {result['results_identical']}"
        )


if __name__ == "__main__":
    main()
