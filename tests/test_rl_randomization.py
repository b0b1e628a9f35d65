"""Randomized training's reward: each drawn arm normalized by the controller's own error on it."""

import gymnasium as gym
import numpy as np
import pytest

import pamarm.envs
from pamarm.control.params import load_control_config
from pamarm.envs.randomization import manual_rms_deg, relative_boxes
from pamarm.learning.identification_config import load_identification_config
from pamarm.robot.arm_config import load_arm_config
from pamarm.robot.sim import SimulatedArm

RESIDUAL = pamarm.envs.ENV_IDS[1]
OPTIONS = {"reward_scale": True, "error_obs": True, "time_obs": True}


def _zero_returns(n: int, **options) -> np.ndarray:
    env = gym.make_vec(
        RESIDUAL, num_envs=n, vectorization_mode="vector_entry_point", parallel=False, **options
    )
    env.reset(seed=list(range(n)))
    returns, running = np.zeros(n), np.ones(n, dtype=bool)
    while running.any():
        _, reward, terminated, truncated, _ = env.step(np.zeros((n, 8), dtype=np.float32))
        returns += np.where(running, reward, 0.0)
        running &= ~(terminated | truncated)
    env.close()
    return returns


def test_per_arm_scales_give_the_controller_the_same_return_on_every_arm_of_the_family() -> None:
    boxes = relative_boxes(load_arm_config(), load_identification_config().parameters, 0.4)
    shared = _zero_returns(6, arm_randomization=boxes, **OPTIONS)
    own = _zero_returns(6, arm_randomization=boxes, reward_per_arm=True, **OPTIONS)
    assert shared.max() / shared.min() < 0.2  # the default arm's scales: returns an order of magnitude apart
    n_ticks = load_control_config().hitting.reference(0.01).t.size - 1
    # θ_man scores about 1 per DoF and tick on each arm (its own noise draw against the measured one)
    np.testing.assert_allclose(own, -4 * n_ticks, rtol=0.1)
    default = _zero_returns(2, reward_per_arm=True, **OPTIONS)  # no randomization: the default scales
    np.testing.assert_array_equal(default, _zero_returns(2, **OPTIONS))


def test_the_manual_scale_is_the_controllers_rmse_and_per_arm_needs_the_normalized_reward() -> None:
    control = load_control_config()
    robot = SimulatedArm()
    rms = manual_rms_deg(
        robot, control.manual.array(), control.hitting.reference(robot.dt), control.safety.monitor()
    )
    np.testing.assert_allclose(rms, [1.43, 4.50, 4.29, 0.26], atol=0.05)  # RewardScale's defaults
    with pytest.raises(ValueError, match="reward_per_arm needs reward_scale"):
        gym.make(RESIDUAL, reward_per_arm=True)


def test_the_integral_observation_is_the_controllers_state_in_the_env_and_on_any_robot() -> None:
    from pamarm.control.trajectories import sine
    from pamarm.envs.policy import residual_rollout

    def act(obs: np.ndarray) -> np.ndarray:  # depends on the integral: a mismatch changes the motion
        return np.tanh(10.0 * obs[:, 16:24] + 50.0 * np.tile(obs[:, -4:], 2)).astype(np.float32)

    reference = sine(1.0, np.full(4, 0.2), np.zeros(4), 0.3, dt=0.01)
    control = load_control_config()
    env = gym.make(RESIDUAL, reference=reference, integral_obs=True, error_obs=True)
    obs, _ = env.reset(seed=9)
    assert env.observation_space.shape == (obs.size,) and np.array_equal(obs[-4:], np.zeros(4))
    observations = [obs]
    for _ in range(reference.t.size - 1):
        obs = env.step(act(obs[None])[0])[0]
        observations.append(obs)
    observations = np.array(observations)
    assert np.abs(observations[-1, -4:]).max() > 0.0
    trace, _ = residual_rollout(
        SimulatedArm(), act, control.manual.array(), reference, control, 5, 5, 0.1, 9, True, False, True
    )
    np.testing.assert_array_equal(trace.q, observations[:, :4])
    with pytest.raises(ValueError, match="integral_obs needs the residual env"):
        gym.make(pamarm.envs.ENV_IDS[0], integral_obs=True)


def test_one_vector_env_judges_many_arms_as_one_env_per_arm_does() -> None:
    from pamarm.envs.policy import evaluate
    from pamarm.learning.adapt import load_adapt_config, twin

    base = load_arm_config()
    other = twin(base, load_identification_config(), load_adapt_config().twins, 0)
    zero = lambda obs: np.zeros((obs.shape[0], 8), dtype=np.float32)  # noqa: E731
    both = evaluate(zero, RESIDUAL, [7, 7], arm_configs=[base, other], **OPTIONS)
    alone = evaluate(zero, RESIDUAL, [7], arm_config=other, **OPTIONS)
    np.testing.assert_array_equal(both.rmse_deg[1], alone.rmse_deg[0])
    np.testing.assert_array_equal(both.rmse_deg[0], evaluate(zero, RESIDUAL, [7], **OPTIONS).rmse_deg[0])
    with pytest.raises(ValueError, match="one configuration per seed"):
        evaluate(zero, RESIDUAL, [7, 8], arm_configs=[base], **OPTIONS)
