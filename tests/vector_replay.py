"""A vector env's arms replayed by single envs (``SAME_STEP`` autoreset), for the tests that check
a vector env arm for arm."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np


def vector_steps(venv: Any, actions: np.ndarray, seed: int) -> tuple[list[np.ndarray], list[tuple]]:
    """``venv`` reset with ``seed`` and stepped through ``actions`` (ticks, n, ...): its observations
    (ticks + 1 of (n, ...)) and each tick's ``(rewards, dones)`` ((n,) each)."""
    obs, _ = venv.reset(seed=seed)
    rows, steps = [obs], []
    for action in actions:
        obs, r, terminated, truncated, _ = venv.step(action)
        rows.append(obs)
        steps.append((r, terminated | truncated))
    assert any(done.any() for _, done in steps), "an arm finished an episode"
    return rows, steps


def assert_single_envs_replay(
    make: Callable[[], Any], actions: np.ndarray, seed: int, rows: list[np.ndarray], steps: list[tuple]
) -> None:
    """Arm ``i`` of :func:`vector_steps`' run is a single env ``make()`` reset with ``seed + i``: the
    same observations, rewards and ends, the arm's reset after an end taking that tick's action."""
    for i in range(actions.shape[1]):
        env = make()
        obs, _ = env.reset(seed=seed + i)
        assert np.array_equal(obs, rows[0][i])
        pending = False
        for k in range(actions.shape[0]):
            if pending:
                obs, _ = env.reset()
                r, done = 0.0, False
            else:
                obs, r, terminated, truncated, _ = env.step(actions[k, i])
                done = terminated or truncated
            assert np.array_equal(obs, rows[k + 1][i]), (i, k)
            assert r == steps[k][0][i] and done == steps[k][1][i], (i, k)
            pending = done
        env.close()
