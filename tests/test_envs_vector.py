"""The native vector environments: the same arms as the single env, Gymnasium 1.x conventions, SB3."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, VectorEnv

import pamarm.envs
from pamarm.control.params import ControlConfig, SafetyConfig
from pamarm.control.trajectories import sine
from pamarm.envs.sb3 import SB3VecEnv

DIRECT, RESIDUAL = pamarm.envs.ENV_IDS
ABORTING = ControlConfig(safety=SafetyConfig(margin_deg=45.0))  # abort beyond +-40 deg: the 46 deg sine
# below is aborted on some arms, runs to its end on others
PUSH = np.tile([1.0, -1.0], 4)  # every agonist full, antagonist empty: joints run to the margin


def _short() -> dict:
    return {"reference": sine(1.0, np.full(4, 0.8), np.zeros(4), 0.6, dt=0.01), "control_config": ABORTING}


def _vector(env_id: str, n: int, **kwargs) -> VectorEnv:
    return gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", **kwargs)


def _single_stream(env_id: str, seed: int, actions: np.ndarray, mode: AutoresetMode, **kwargs):
    """Observations and rewards of one single env driven as a vector env's arm (autoresets included)."""
    env = gym.make(env_id, **kwargs)
    obs, _ = env.reset(seed=seed)
    observations, rewards, ends, pending = [obs], [], 0, False
    for action in actions:
        if pending:
            obs, _ = env.reset()
            observations.append(obs)
            rewards.append(0.0)
            pending = False
            continue
        obs, reward, terminated, truncated, _ = env.step(action)
        rewards.append(reward)
        if terminated or truncated:
            ends += 1
            if mode == AutoresetMode.SAME_STEP:
                obs, _ = env.reset()
            else:
                pending = True
        observations.append(obs)
    return np.array(observations), np.array(rewards), ends


@pytest.mark.parametrize(
    ("env_id", "extra"),
    [(DIRECT, {}), (RESIDUAL, {}), (RESIDUAL, {"reward_scale": True, "error_obs": True})],
)
@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_arm_i_is_the_single_env_seeded_s_plus_i_through_aborts_and_autoresets(env_id, extra, mode) -> None:
    n, seed, ticks = 3, 21, 130  # episodes of at most 60 ticks: two ends or more per arm in the window
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1.2, 1.2, (ticks, n, 8))
    actions[:, 1] = PUSH  # arm 1 is aborted by the monitor, again and again
    options = _short() | {"arm_randomization": True} | extra
    envs = _vector(env_id, n, autoreset_mode=mode, **options)
    obs, _ = envs.reset(seed=seed)
    observations, rewards, aborts, truncations = [obs], [], 0, 0
    for t in range(ticks):
        obs, reward, terminated, truncated, info = envs.step(actions[t].astype(np.float32))
        observations.append(obs)
        rewards.append(reward)
        aborts, truncations = aborts + terminated.sum(), truncations + truncated.sum()
        if terminated.any():
            assert all("safety margin" in r for r in info["reason"][info["_reason"]])
    observations, rewards = np.array(observations), np.array(rewards)
    assert aborts >= 2 and truncations >= 1
    for i in range(n):
        single_obs, single_rewards, ends = _single_stream(
            env_id, seed + i, actions[:, i].astype(np.float32), mode, **options
        )
        assert ends >= 2
        np.testing.assert_array_equal(observations[:, i], single_obs)
        np.testing.assert_array_equal(rewards[:, i], single_rewards)


def test_vector_env_follows_gymnasium_conventions() -> None:
    envs = _vector(RESIDUAL, 4, **_short())
    single = gym.make(RESIDUAL, **_short())
    assert isinstance(envs.unwrapped, VectorEnv)
    assert envs.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert envs.single_observation_space == single.observation_space
    assert envs.single_action_space == single.action_space
    assert envs.observation_space.shape == (4, *single.observation_space.shape)
    obs, _ = envs.reset(seed=3)
    assert obs in envs.observation_space
    for _ in range(5):
        obs, reward, terminated, _, info = envs.step(np.zeros((4, 8), dtype=np.float32))
    assert reward.shape == terminated.shape == (4,) and info["p_des"].shape == (4, 8) and info["_p_des"].all()
    mask = np.array([False, True, False, False])
    again, _ = envs.reset(options={"reset_mask": mask})
    np.testing.assert_array_equal(again[~mask], obs[~mask])
    np.testing.assert_array_equal(again[1, :4], single.reset(seed=4)[0][:4])  # back at rest, tick 0
    with pytest.raises(ValueError, match=r"shape \(4, 8\)"):
        envs.step(np.zeros(8))
    with pytest.raises(ValueError, match="reset_mask"):
        envs.reset(options={"reset_mask": [True]})


def test_disabled_autoreset_resets_only_through_the_mask() -> None:
    envs = _vector(DIRECT, 2, autoreset_mode="Disabled", **_short())
    envs.reset(seed=0)
    actions = np.stack([PUSH, np.zeros(8)]).astype(np.float32)
    for _ in range(59):
        _, _, terminated, truncated, _ = envs.step(actions)
        if terminated[0]:
            break
    assert terminated[0] and not truncated[0]
    with pytest.raises(RuntimeError, match=r"arms \[0\] finished"):
        envs.step(actions)
    envs.reset(options={"reset_mask": np.array([True, False])})
    envs.step(actions)


def test_render_draws_the_chosen_arm_and_options_are_checked() -> None:
    envs = _vector(DIRECT, 2, render_mode="rgb_array", render_arm=1, width=32, height=24)
    envs.reset(seed=0)
    assert envs.render().shape == (24, 32, 3)
    envs.close()
    with pytest.raises(ValueError, match="render_arm"):
        _vector(DIRECT, 2, render_arm=2)
    with pytest.raises(ValueError, match="autoreset_mode"):
        _vector(DIRECT, 2, autoreset_mode="sometimes")
    with pytest.raises(ValueError, match="num_envs"):
        _vector(DIRECT, 0)


def test_randomization_draws_each_arm_its_own_constants_from_the_seed() -> None:
    envs = _vector(DIRECT, 3, arm_randomization={"pneumatics.loop_kp": (0.3, 2.0)}).unwrapped
    envs.reset(seed=5)
    gains = [arm.config.pneumatics.loop_kp for arm in envs.loops.arms]
    assert len(set(gains)) == 3 and all(0.3 <= g <= 2.0 for g in gains)
    envs.reset(seed=5)
    assert [arm.config.pneumatics.loop_kp for arm in envs.loops.arms] == gains
    envs.reset()  # unseeded: the generators continue
    assert [arm.config.pneumatics.loop_kp for arm in envs.loops.arms] != gains
    with pytest.raises(Exception, match="nomatch"):
        _vector(DIRECT, 1, arm_randomization={"muscle.nomatch": (0.0, 1.0)})


def test_sb3_adapter_hands_over_terminal_observations_and_time_limits() -> None:
    venv = SB3VecEnv.make(RESIDUAL, n_envs=2, reference=sine(1.0, np.full(4, 0.2), np.zeros(4), 0.6, dt=0.01))
    venv.seed(7)
    obs = venv.reset()
    assert obs.shape == (2, venv.observation_space.shape[0])
    for _ in range(60):
        obs, _, dones, infos = venv.step(np.zeros((2, 8), dtype=np.float32))
    assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)
    assert all(info["terminal_observation"].shape == obs.shape[1:] for info in infos)
    np.testing.assert_array_equal(obs[:, 4:8], 0.0)  # reset: at rest again


@pytest.mark.parametrize(("error_obs", "time_obs"), [(False, False), (True, False), (True, True)])
def test_a_policy_on_the_closed_loop_of_any_robot_is_its_episode_in_the_env(
    error_obs: bool, time_obs: bool
) -> None:
    from pamarm.control.params import load_control_config
    from pamarm.envs.policy import residual_rollout
    from pamarm.robot.sim import SimulatedArm

    def act(obs: np.ndarray) -> np.ndarray:
        return np.tanh(10.0 * obs[:, 16:24] - obs[:, :8] + obs[:, -8:]).astype(np.float32)

    reference = sine(1.0, np.full(4, 0.2), np.zeros(4), 0.3, dt=0.01)
    control = load_control_config()
    env = gym.make(RESIDUAL, reference=reference, error_obs=error_obs, time_obs=time_obs)
    obs, _ = env.reset(seed=9)
    observations = [obs]
    for _ in range(reference.t.size - 1):
        obs = env.step(act(obs[None])[0])[0]
        observations.append(obs)
    trace, shown = residual_rollout(
        SimulatedArm(),
        act,
        control.manual.array(),
        reference,
        control,
        5,
        5,
        0.1,
        seed=9,
        error_obs=error_obs,
        time_obs=time_obs,
    )
    np.testing.assert_array_equal(trace.q, np.array(observations)[:, :4])
    np.testing.assert_array_equal(trace.p, np.array(observations)[:, 8:16])
    assert shown.shape == trace.q.shape and not np.array_equal(shown, trace.q)  # true pose, not the encoders'


def test_relative_boxes_lie_around_the_default_arm_inside_the_identification_boxes() -> None:
    from pamarm.envs.randomization import relative_boxes
    from pamarm.learning.identification_config import Parameter, get_value
    from pamarm.robot.arm_config import load_arm_config

    base = load_arm_config()
    kp = get_value(base, "pneumatics.loop_kp")
    parameters = [Parameter("pneumatics.loop_kp", 0.0, 10.0, "1/bar"), Parameter("muscle.k", 0.7, 0.8, "1")]
    boxes = relative_boxes(base, parameters, 0.25)
    assert boxes["pneumatics.loop_kp"] == pytest.approx((0.75 * kp, 1.25 * kp))
    assert boxes["muscle.k"] == (0.7, 0.8)  # clipped to its own box
    envs = _vector(RESIDUAL, 2, arm_randomization=boxes)
    envs.reset(seed=0)
    gains = [arm.config.pneumatics.loop_kp for arm in envs.loops.arms]
    assert all(0.75 * kp <= g <= 1.25 * kp for g in gains) and gains[0] != gains[1]
    with pytest.raises(ValueError, match="fraction must lie in"):
        relative_boxes(base, parameters, 1.0)
