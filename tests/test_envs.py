"""The Gymnasium environments: API checks, exact residual rollout, seeding, errors, vector envs."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker
from manual_rollout import manual_trace
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import pamarm.envs
from pamarm.control.params import ControlConfig, SafetyConfig, load_control_config
from pamarm.control.trajectories import sine
from pamarm.robot.render import has_display

DIRECT, RESIDUAL = pamarm.envs.ENV_IDS


def _episode(env: gym.Env, actions, seed: int) -> tuple[np.ndarray, list[float], dict]:
    obs, _ = env.reset(seed=seed)
    observations, rewards = [obs], []
    for action in actions:
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        rewards.append(reward)
        if terminated or truncated:
            break
    return np.array(observations), rewards, info


@pytest.mark.parametrize("env_id", pamarm.envs.ENV_IDS)
def test_environments_pass_the_gymnasium_and_sb3_checkers(env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter(
            "ignore", UserWarning
        )  # the unbounded observation box, as in Gymnasium's MuJoCo envs
        check_env(gym.make(env_id).unwrapped, skip_render_check=not has_display())
        sb3_check_env(gym.make(env_id).unwrapped)
    env = gym.make(env_id, render_mode="rgb_array", width=160, height=120)
    env.reset(seed=0)
    env_render_passive_checker(env)
    assert env.render().shape == (120, 160, 3)
    env.close()


def test_zero_residual_reproduces_the_manual_rollout_exactly() -> None:
    control = load_control_config()
    env = gym.make(RESIDUAL)
    n = env.unwrapped.reference.t.size
    observations, rewards, info = _episode(env, [np.zeros(8)] * n, seed=5)
    assert len(rewards) == n - 1
    trace = manual_trace(env, seed=5)
    np.testing.assert_array_equal(observations[:, :4], trace.q)
    np.testing.assert_array_equal(observations[:, 4:8], trace.dq)
    np.testing.assert_array_equal(observations[:, 8:16], trace.p)
    # Step k -> k+1 scores the errors of row k+1 and the PID output of row k.
    w = control.weights
    errors = w.w_pos * ((trace.q - trace.q_des) ** 2).sum(1) + w.w_vel * ((trace.dq - trace.dq_des) ** 2).sum(
        1
    )
    excess = w.w_act * np.maximum(np.abs(trace.u_raw) - 1.0, 0.0).sum(1)
    np.testing.assert_allclose(-np.array(rewards), errors[1:] + excess[:-1], rtol=1e-12)
    assert "reason" not in info


def test_a_residual_changes_the_pressures_within_its_bound() -> None:
    env = gym.make(RESIDUAL, residual_scale=0.2)
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.ones(8))
    span = env.unwrapped.robot.p_max - env.unwrapped.robot.p_min
    expected = np.minimum(info["p_pid"] + 0.2 * span, env.unwrapped.robot.p_max)
    np.testing.assert_allclose(info["p_des"], expected)
    assert np.any(info["p_des"] > info["p_pid"])


def test_same_seed_and_actions_give_identical_observations_and_other_seeds_differ() -> None:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1.0, 1.0, (30, 8))
    env = gym.make(DIRECT)
    a, ra, _ = _episode(env, actions, seed=11)
    b, rb, _ = _episode(env, actions, seed=11)
    c, _, _ = _episode(gym.make(DIRECT), actions, seed=12)
    np.testing.assert_array_equal(a, b)
    assert ra == rb
    assert not np.array_equal(a[:, 8:16], c[:, 8:16])  # pressure-sensor noise


def test_direct_action_maps_linearly_onto_the_pressure_range() -> None:
    env = gym.make(DIRECT)
    env.reset(seed=0)
    arm = env.unwrapped.robot
    for action, expected in (
        (-np.ones(8), arm.p_min),
        (np.ones(8), arm.p_max),
        (np.zeros(8), (arm.p_min + arm.p_max) / 2),
    ):
        _, _, _, _, info = env.step(action)
        np.testing.assert_allclose(info["p_des"], expected)


@pytest.mark.parametrize(
    ("action", "message"),
    [
        (np.zeros(7), r"shape \(8,\)"),
        (np.array([0.0] * 7 + [np.nan]), r"non-finite at muscle\(s\) \[7\]"),
        ("x", "8 numbers"),
    ],
)
def test_bad_actions_are_refused(action, message: str) -> None:
    env = gym.make(DIRECT).unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match=message):
        env.step(action)


def test_episode_ends_with_the_reference_and_step_after_it_is_refused() -> None:
    ref = sine(0.5, np.zeros(4), np.zeros(4), 0.2, dt=0.01)
    env = gym.make(RESIDUAL, reference=ref, preview=2, preview_stride=3)
    obs, _ = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape == (16 + 2 * 4 * 3,)
    flags = [env.step(np.zeros(8))[2:4] for _ in range(ref.t.size - 1)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(8))


def test_the_safety_monitor_terminates_with_its_reason() -> None:
    control = ControlConfig(safety=SafetyConfig(margin_deg=45.0))  # abort beyond +-40 deg
    env = gym.make(DIRECT, control_config=control)
    env.reset(seed=0)
    push = np.tile([1.0, -1.0], 4)  # every agonist full, antagonist empty: joints run to the margin
    for _ in range(400):
        _, _, terminated, truncated, info = env.step(push)
        if terminated or truncated:
            break
    assert terminated and "safety margin" in info["reason"]


def test_arm_and_control_configuration_come_through_make(tmp_path) -> None:
    toml = tmp_path / "arm.toml"
    toml.write_text("[physics]\ncontrol_period = 0.02\n")
    env = gym.make(DIRECT, arm_config=toml)
    assert env.unwrapped.robot.dt == 0.02 and env.unwrapped.reference.dt == pytest.approx(0.02)
    assert env.unwrapped.metadata["render_fps"] == 50
    with pytest.raises(ValueError, match="residual_scale"):
        gym.make(RESIDUAL, residual_scale=2.0)


def test_environments_run_in_an_async_vector_env() -> None:
    envs = gym.vector.AsyncVectorEnv([lambda: gym.make(RESIDUAL)] * 2)
    try:
        obs, _ = envs.reset(seed=[1, 2])
        assert obs.shape == (2, *gym.make(RESIDUAL).observation_space.shape)
        for _ in range(3):
            obs, reward, terminated, truncated, _ = envs.step(np.zeros((2, 8), dtype=np.float32))
        assert reward.shape == (2,) and not terminated.any() and not truncated.any()
        assert not np.array_equal(obs[0, 8:16], obs[1, 8:16])
    finally:
        envs.close()


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"width": 17.5}, "width and height"),
        ({"height": 10}, r"\[16, 4096\]"),
        ({"preview": 10**7}, r"preview must lie in \[0, 500\]"),
        ({"preview": -1}, "preview must be an integer"),
        ({"preview_stride": 0}, "preview_stride"),
    ],
)
def test_construction_options_are_checked_before_anything_is_built(options: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        gym.make(DIRECT, **options)
