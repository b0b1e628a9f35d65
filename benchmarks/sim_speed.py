"""Simulation speed.

1. A 5 s episode at 100 Hz control with every non-ideality on (``SimulatedArm.step`` per
   period from Python), against bare ``mj_step`` of the same model for the same number of
   physics steps, measured in the same run, interleaved, median of ``--repeats``. Targets:
   ratio <= 1.3 (issue 22; the whole control period runs compiled, Python is entered once per
   period) and an episode in <= 50 ms on one core (100x real time). Times are the CPU time of
   the measuring thread (``time.thread_time``: on a shared machine other processes' load
   inflates wall time, not this); ``episode_wall_s`` / ``bare_episode_wall_s`` / ``ratio_wall``
   are the same from wall-clock time.
2. Throughput of many independent closed-loop rollouts of the hitting trajectory (random
   parameters inside the bounds, as random search or a CMA-ES population would propose)
   through :class:`pamarm.control.batch.BatchRollout`, on one worker and on every core.
   Target: >= 1.8x from two cores.

    python benchmarks/sim_speed.py [--json] [--repeats N] [--episodes K] [--quick]
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import time

import mujoco
import numpy as np

from pamarm.control.batch import BatchRollout
from pamarm.control.params import load_control_config
from pamarm.robot.sim import SimulatedArm

EPISODE_S = 5.0


def time_episode(arm: SimulatedArm, commands: np.ndarray) -> tuple[float, float]:
    """(CPU, wall) time (s) of one episode driven by ``commands`` (N, 8) bar."""
    arm.reset()
    cpu, wall = time.thread_time(), time.perf_counter()
    for p in commands:
        arm.step(p)
    return time.thread_time() - cpu, time.perf_counter() - wall


def time_bare(model: mujoco.MjModel, n_steps: int) -> tuple[float, float]:
    """(CPU, wall) time (s) of ``n_steps`` bare ``mj_step`` calls on a fresh ``MjData``."""
    data = mujoco.MjData(model)
    cpu, wall = time.thread_time(), time.perf_counter()
    for _ in range(n_steps):
        mujoco.mj_step(model, data)
    return time.thread_time() - cpu, time.perf_counter() - wall


def measure(repeats: int = 7, seed: int = 0) -> dict[str, float]:
    """Median episode and bare times over ``repeats`` interleaved runs, and their ratio."""
    arm = SimulatedArm()
    arm.reset(seed=seed)
    n_control = round(EPISODE_S / arm.dt)
    rng = np.random.default_rng(seed)
    commands = arm.p_min + rng.uniform(0, 1, (n_control, 8)) * (arm.p_max - arm.p_min)
    time_episode(arm, commands[:10])  # compile and warm up
    episode, bare = [], []
    for _ in range(repeats):
        episode.append(time_episode(arm, commands))
        bare.append(time_bare(arm.model, n_control * arm.n_substeps))
    (e, e_wall), (b, b_wall) = np.median(episode, axis=0), np.median(bare, axis=0)
    return {
        "episode_s": float(e),
        "bare_episode_s": float(b),
        "ratio": float(e / b),
        "real_time_factor": float(EPISODE_S / e),
        "episode_wall_s": float(e_wall),
        "bare_episode_wall_s": float(b_wall),
        "ratio_wall": float(e_wall / b_wall),
    }


def throughput(n_episodes: int = 32, seed: int = 0) -> dict[str, float]:
    """Episodes per second of :class:`BatchRollout` on 1 worker and on every core."""
    cfg = load_control_config()
    lower, upper = cfg.bounds.arrays()
    rng = np.random.default_rng(seed)
    thetas = lower + rng.uniform(0, 1, (n_episodes, *lower.shape)) * (upper - lower)
    seeds = list(range(n_episodes))
    reference = cfg.hitting.reference(SimulatedArm().dt)
    rates = {}
    cores = os.cpu_count() or 1
    for workers in sorted({1, cores}):
        with BatchRollout(functools.partial(SimulatedArm, None), reference, workers=workers) as batch:
            batch.run(thetas[:workers], seeds[:workers])  # start and warm up every worker
            start = time.perf_counter()
            batch.run(thetas, seeds)
            rates[workers] = n_episodes / (time.perf_counter() - start)
    return {
        "episodes_per_s_1_core": rates[1],
        f"episodes_per_s_{cores}_cores": rates[cores],
        "parallel_speedup": rates[cores] / rates[1],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--repeats", type=int, default=7, help="interleaved repeats (median reported)")
    parser.add_argument("--episodes", type=int, default=32, help="rollouts in the throughput test")
    parser.add_argument("--quick", action="store_true", help="tiny run: 3 repeats, 4 rollouts")
    args = parser.parse_args()
    if args.quick:
        args.repeats, args.episodes = 3, 4
    result = measure(args.repeats) | throughput(args.episodes)
    if args.json:
        print(json.dumps(result))
    else:
        print(
            f"5 s episode: {result['episode_s'] * 1e3:.1f} ms ({result['real_time_factor']:.0f}x real time); "
            f"bare mj_step: {result['bare_episode_s'] * 1e3:.1f} ms; "
            f"ratio {result['ratio']:.2f} (target <= 1.3; wall clock {result['ratio_wall']:.2f})"
        )
        print(
            f"throughput: {result['episodes_per_s_1_core']:.1f} episodes/s on 1 core, "
            f"speedup {result['parallel_speedup']:.2f}x on {os.cpu_count()} cores (target >= 1.8x)"
        )


if __name__ == "__main__":
    main()
