"""The aim's training reward (:class:`pamarm.envs.sb3.LandingReward`, ``[training] landing_scale_m``):
a touched ball's landing term steeper than the group's, every other reward unchanged; the outcome
:class:`pamarm.envs.sb3.SB3VecEnv` hands over per arm."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

import pamarm.envs
from pamarm.envs.muscle_start import load_return_env_config
from pamarm.envs.sb3 import LandingReward, SB3VecEnv

LAUNCHES = Path(__file__).parent / "data" / "ball-trajectories"


class Scripted(VecEnv):
    """Four arms: arm 0 going on, arm 1's touched ball landed 0.5 m from the target, arm 2's touched
    ball never landed, arm 3's ball not touched (minus its closest distance)."""

    def __init__(self) -> None:
        box = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
        super().__init__(4, box, box)

    def reset(self) -> np.ndarray:
        return np.zeros((4, 2), dtype=np.float32)

    def step_async(self, actions: np.ndarray) -> None:
        pass

    def step_wait(self):  # type: ignore[no-untyped-def]
        infos = [
            {},
            {"hit": True, "landing_error_m": 0.5},
            {"hit": True, "landing_error_m": math.nan},
            {"hit": False, "landing_error_m": math.nan},
        ]
        rewards = np.array([0.0, 1 - (0.5 / 3) ** 0.75, 0.0, -0.3], dtype=np.float32)
        return self.reset(), rewards, np.array([False, True, True, True]), infos

    def get_attr(self, attr_name, indices=None):  # type: ignore[no-untyped-def]
        return [None] * 4

    close = set_attr = env_method = env_is_wrapped = None  # type: ignore[assignment]


def test_the_landing_reward_is_steeper_for_touched_balls_only() -> None:
    training = load_return_env_config().training
    assert 0.0 < training.landing_scale_m < 3.0  # steeper than the group's 3 m
    env = LandingReward(Scripted(), training.landing_scale_m, training.landing_floor)
    env.reset()
    env.step_async(np.zeros((4, 2)))
    _, rewards, dones, _ = env.step_wait()
    expected = [0.0, 1 - (0.5 / training.landing_scale_m) ** 0.75, training.landing_floor, -0.3]
    np.testing.assert_allclose(rewards, np.array(expected, dtype=np.float32))
    assert rewards.dtype == np.float32 and dones.tolist() == [False, True, True, True]
    assert rewards[1] < 1 - (0.5 / 3) ** 0.75  # a return 0.5 m off pays less than the group's ...
    far = LandingReward(Scripted(), training.landing_scale_m, training.landing_floor)
    assert 1 - (1.0 / far.scale_m) ** 0.75 < 0.5 * rewards[1]  # ... and a miss 1 m off much less again
    for scale, floor in ((0.0, 0.0), (1.0, math.nan), ("1", 0.0)):
        with pytest.raises(ValueError, match=r"scale_m|floor"):
            LandingReward(Scripted(), scale, floor)  # type: ignore[arg-type]


def test_the_sb3_env_hands_each_balls_outcome_over() -> None:
    venv = SB3VecEnv.make(pamarm.envs.RETURN_ENV_IDS[0], n_envs=2, launches=str(LAUNCHES), parallel=False)
    venv.seed(0)
    venv.reset()
    ended = []
    for _ in range(400):
        venv.step_async(np.zeros((2, 8), dtype=np.float32))
        _, _, dones, infos = venv.step_wait()
        ended += [infos[i] for i in np.flatnonzero(dones)]
        if len(ended) >= 2:
            break
    played = venv.env.played
    assert len(ended) == len(played) >= 2
    for info, ball in zip(ended, played, strict=True):
        for key in ("hit", "returned", "aborted"):
            assert info[key] == ball[key]
        assert info["landing_error_m"] == ball["landing_error_m"] or (
            math.isnan(info["landing_error_m"]) and math.isnan(ball["landing_error_m"])
        )
    venv.close()
