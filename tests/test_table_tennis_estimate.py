"""``ball_estimate=True`` of ``pamarm/TableTennisReturn-v0`` (issue 34): the ball world's filter from the
tracker's rows as features, causal and never the true ball; the default observation unchanged; both
checkers; the vector env arm for arm."""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from vector_replay import assert_single_envs_replay, vector_steps

import pamarm.envs
from pamarm.control.tasks.table_tennis_return import ESTIMATE_FEATURES
from pamarm.envs.ball_estimate import BallEstimate

DIRECT, RESIDUAL = pamarm.envs.RETURN_ENV_IDS
LAUNCHES = Path(__file__).parent / "data" / "ball-trajectories"
START = 16 + 21  # q, dq, p, then the tracker's rows and the time: the estimate follows


def _episode(env, seed):  # type: ignore[no-untyped-def]
    """The observations of one episode of ``env`` (unwrapped) under the zero action, reset with ``seed``."""
    obs, _ = env.reset(seed=seed)
    rows = [obs]
    while True:
        obs, _, terminated, truncated, _ = env.step(np.zeros(8))
        rows.append(obs)
        if terminated or truncated:
            return np.array(rows)


def test_the_estimate_is_the_filters_state_from_the_rows_available_by_then() -> None:
    env = gym.make(DIRECT, launches=LAUNCHES, start_posture=True, ball_estimate=True).unwrapped
    plain = gym.make(DIRECT, launches=LAUNCHES, start_posture=True).unwrapped
    assert env.observation_space.shape == (plain.observation_space.shape[0] + ESTIMATE_FEATURES,)
    for seed in (0, 3):
        rows = _episode(env, seed)
        np.testing.assert_array_equal(rows[:, :START], _episode(plain, seed))  # the rest unchanged
        item, t_hit = env._resets.current[0], float(env.loops.task.state[0]["t_hit"])
        dt = env.robot.dt
        ready = 0
        for k, obs in enumerate(rows):
            f = obs[START:]
            try:
                state = env.setup.balls.estimate(item, min(k * dt, t_hit))
            except RuntimeError:  # fewer than two rows: no state yet
                assert f.tolist() == [0.0] * ESTIMATE_FEATURES
                continue
            ready += 1
            np.testing.assert_array_equal(f[:6], state[:6])
            assert f[6] == 1.0
        assert ready > 50
        # never the true ball: the filter's positions are not the path's
        truth = item.states[:, :3]
        gaps = np.min(np.linalg.norm(rows[20:, START : START + 3][:, None] - truth[None], axis=2), axis=1)
        assert gaps.max() > 0.0


def test_the_predicted_crossing_lands_near_the_true_ball_and_counts_down() -> None:
    settings = BallEstimate()
    env = gym.make(DIRECT, launches=LAUNCHES, start_posture=True, ball_estimate=True).unwrapped
    rows = _episode(env, 1)
    item = env._resets.current[0]
    y = item.states[:, 1]
    k = int(np.flatnonzero(y <= settings.hit_plane_y_m)[0])  # the true ball's crossing
    f = (y[k - 1] - settings.hit_plane_y_m) / (y[k - 1] - y[k])
    true_x, true_z = item.states[k - 1, [0, 2]] + f * (item.states[k, [0, 2]] - item.states[k - 1, [0, 2]])
    true_t = item.t[k - 1] + f * (item.t[k] - item.t[k - 1])
    dt = env.robot.dt
    late = [(j, obs[START:]) for j, obs in enumerate(rows) if 0.15 < true_t - j * dt < 0.3]
    assert late
    for j, feature in late:
        assert feature[10] == 1.0
        assert abs(feature[7] - true_x) < 0.05 and abs(feature[8] - true_z) < 0.05  # m
        assert abs(j * dt + feature[9] - true_t) < 0.02  # s: the time to the crossing counts down
    after = [obs[START:] for j, obs in enumerate(rows) if j * dt > true_t + 0.1]
    assert after and all(feature[10] == 0.0 for feature in after)  # the ball is past the plane


def test_the_env_with_the_estimate_passes_both_checkers() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the unbounded observation box
        env = gym.make(DIRECT, launches=LAUNCHES, start_posture=True, ball_estimate=True).unwrapped
        check_env(env, skip_render_check=True)
        sb3_check_env(env)


def test_the_vector_env_with_the_estimate_is_the_single_env_arm_for_arm() -> None:
    n, seed, ticks = 2, 3, 200
    actions = np.random.default_rng(1).uniform(-0.3, 0.3, (ticks, n, 8))
    options = {"launches": LAUNCHES, "start_posture": True, "ball_estimate": True}
    venv = gym.make_vec(DIRECT, num_envs=n, vectorization_mode="vector_entry_point", **options)
    rows, steps = vector_steps(venv, actions, seed)
    assert_single_envs_replay(lambda: gym.make(DIRECT, **options), actions, seed, rows, steps)
    venv.close()


def test_a_bad_estimate_option_is_refused_naming_it(tmp_path: Path) -> None:
    from pamarm.config import ConfigError

    with pytest.raises(ValueError, match="ball_estimate"):
        gym.make(DIRECT, launches=LAUNCHES, ball_estimate=3)
    bad = tmp_path / "return_env.toml"
    bad.write_text("[estimate]\nhit_plane_y_m = 9.0\n")
    with pytest.raises(ConfigError, match="hit_plane_y_m"):
        gym.make(DIRECT, launches=LAUNCHES, ball_estimate=bad)
