"""The per-DoF normalized reward and the tracking-error observation (pamarm/envs/reward.py)."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from manual_rollout import manual_trace
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import pamarm.envs
from pamarm.control.params import ControlConfig, SafetyConfig, load_control_config
from pamarm.envs.policy import evaluate
from pamarm.envs.reward import RewardScale

DIRECT, RESIDUAL = pamarm.envs.ENV_IDS
OPTIONS = {"reward_scale": True, "error_obs": True}


def test_the_reward_scale_is_the_manual_controllers_error_on_the_hit() -> None:
    zero = lambda obs: np.zeros((obs.shape[0], 8), dtype=np.float32)  # noqa: E731
    rmse = evaluate(zero, RESIDUAL, range(5)).rmse_deg.mean(axis=0)
    np.testing.assert_allclose(rmse, RewardScale().rms_deg, rtol=0.02)


def test_normalized_reward_and_error_observation_of_the_manual_rollout() -> None:
    control = load_control_config()
    env = gym.make(RESIDUAL, **OPTIONS)
    obs, _ = env.reset(seed=5)
    observations, rewards = [obs], []
    for _ in range(env.unwrapped.reference.t.size - 1):
        obs, reward, _, _, _ = env.step(np.zeros(8))
        observations.append(obs)
        rewards.append(reward)
    observations = np.array(observations)
    trace = manual_trace(env, seed=5)
    np.testing.assert_array_equal(observations[:, :4], trace.q)
    np.testing.assert_allclose(observations[:, -8:-4], trace.q_des - trace.q, rtol=0, atol=1e-15)
    np.testing.assert_allclose(observations[:, -4:], trace.dq_des - trace.dq, rtol=0, atol=1e-12)
    s = np.deg2rad(RewardScale().rms_deg) ** 2
    w = control.weights
    per_dof = w.w_pos * (trace.q - trace.q_des) ** 2 / s
    excess = np.maximum(np.abs(trace.u_raw) - 1.0, 0.0).sum(1)
    expected = per_dof.sum(1)[1:] + w.w_act * excess[:-1] / s.mean()
    np.testing.assert_allclose(-np.array(rewards), expected, rtol=1e-12)
    # every DoF's position term averages about 1 per tick under θ_man (the scale's meaning)
    position = (trace.q - trace.q_des) ** 2 / s
    np.testing.assert_allclose(position.mean(0), 1.0, rtol=0.1)
    with_velocity = gym.make(RESIDUAL, reward_scale=RewardScale(w_vel=w.w_vel))
    with_velocity.reset(seed=5)
    velocity = w.w_vel * ((trace.dq - trace.dq_des) ** 2 / s).sum(1)
    rewards = [with_velocity.step(np.zeros(8))[1] for _ in range(199)]
    np.testing.assert_allclose(-np.array(rewards), expected[:199] + velocity[1:200], rtol=1e-12)


def test_options_keep_the_checkers_clean_and_bad_values_are_refused() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the unbounded observation box
        for env_id in pamarm.envs.ENV_IDS:
            env = gym.make(env_id, **OPTIONS).unwrapped
            check_env(env, skip_render_check=True)
            sb3_check_env(env)
            assert env.observation_space.shape == (16 + 8 * 6 + 8,)
    doubled = tuple(2.0 * r for r in RewardScale().rms_deg)
    rewards = []
    for scale in (True, doubled):
        env = gym.make(RESIDUAL, reward_scale=scale)
        env.reset(seed=0)
        rewards.append([env.step(np.zeros(8))[1] for _ in range(200)])  # at rest for 1 s first
    np.testing.assert_allclose(rewards[0][1:], 4.0 * np.array(rewards[1][1:]), rtol=1e-12)
    assert min(rewards[0]) < 0.0
    with pytest.raises(ValueError, match="reward_scale must be True"):
        gym.make(DIRECT, reward_scale=(1.0, 2.0))
    with pytest.raises(ValueError, match="reward_scale must be True"):
        gym.make(DIRECT, reward_scale=(1.0, 2.0, 0.0, 1.0))
    with pytest.raises(ValueError, match="error_obs must be True or False"):
        gym.make(DIRECT, error_obs="yes")


def test_an_episode_ended_early_is_charged_for_the_ticks_it_leaves_out() -> None:
    aborting = ControlConfig(safety=SafetyConfig(margin_deg=45.0))  # abort beyond +-40 deg
    push = np.tile([1.0, -1.0], 4)  # every agonist full: the joints run to the margin
    rewards = {}
    for scale in (True, RewardScale(abort_cost=0.0)):
        env = gym.make(DIRECT, control_config=aborting, reward_scale=scale)
        env.reset(seed=0)
        ticks = 0
        terminated = False
        while not terminated and ticks < 400:
            _, reward, terminated, _, _ = env.step(push)
            ticks += 1
        assert terminated
        rewards[scale is True] = reward
    left = env.unwrapped.reference.t.size - 1 - ticks
    assert rewards[True] == pytest.approx(rewards[False] - RewardScale().abort_cost * left, rel=1e-12)


def test_a_mapping_of_fields_is_a_reward_scale_and_unknown_fields_are_refused() -> None:
    env = gym.make(RESIDUAL, reward_scale={"rms_deg": [2.0, 2.0, 2.0, 2.0], "abort_cost": 3.0})
    assert env.unwrapped._readout.reward_scale == RewardScale(rms_deg=(2.0, 2.0, 2.0, 2.0), abort_cost=3.0)
    with pytest.raises(ValueError, match=r"reward_scale takes the fields .* got \['w_res'\]"):
        gym.make(RESIDUAL, reward_scale={"w_res": 1.0})
    with pytest.raises(ValueError, match="abort_cost"):
        gym.make(RESIDUAL, reward_scale={"abort_cost": -1.0})


def test_the_time_observation_is_the_elapsed_fraction_of_the_episode() -> None:
    env = gym.make(RESIDUAL, time_obs=True, error_obs=True)
    base = gym.make(RESIDUAL, error_obs=True)
    assert env.observation_space.shape == (base.observation_space.shape[0] + 1,)
    obs, _ = env.reset(seed=2)
    plain, _ = base.reset(seed=2)
    n = env.unwrapped.reference.t.size
    times = [obs[-1]]
    for _ in range(n - 1):
        obs, _, _, truncated, _ = env.step(np.zeros(8))
        plain = base.step(np.zeros(8))[0]
        times.append(obs[-1])
    assert truncated
    np.testing.assert_array_equal(obs[:-1], plain)  # the rest of the row is untouched
    np.testing.assert_allclose(times, np.arange(n) / (n - 1), rtol=0, atol=1e-15)
    vector = gym.make_vec(
        RESIDUAL, num_envs=2, vectorization_mode="vector_entry_point", time_obs=True, error_obs=True
    )
    rows, _ = vector.reset(seed=2)
    assert rows.shape == (2, env.observation_space.shape[0]) and np.all(rows[:, -1] == 0.0)
    with pytest.raises(ValueError, match="time_obs must be True or False"):
        gym.make(RESIDUAL, time_obs=1)
