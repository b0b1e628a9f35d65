"""Stable-Baselines3's ``VecEnv`` over a native vector environment (:mod:`pamarm.envs.vector`).

SB3 resets an environment within the step that ends its episode and hands the last observation
over as ``infos[i]["terminal_observation"]``, with ``infos[i]["TimeLimit.truncated"]`` for a
time-limit end; that is Gymnasium's ``SAME_STEP`` autoreset, which :class:`SB3VecEnv` asks for::

    from pamarm.envs.sb3 import SB3VecEnv
    venv = SB3VecEnv.make("pamarm/HitTrackingResidual-v0", n_envs=16)
    model = PPO("MlpPolicy", VecNormalize(venv), ...)

``seed(s)`` (SB3's convention) gives arm ``i`` the seed ``s + i`` at the next reset.

:class:`BaseActions` trains a correction of a fixed policy: the learner's action ``a`` is sent as
``clip(a_base(obs) + a, -1, 1)`` (:func:`pamarm.envs.policy.on_base`), so that a correction starting
at zero starts where the base policy is.

:class:`AbortPenalty` is a learner's training reward: the env's minus a penalty on the step that ends
an episode the safety monitor aborted (``infos[i]["reason"]`` not empty); :class:`LandingReward`
one whose landing term is steeper than the group's. The env's own reward and log (``played``) are
unchanged. :class:`SB3VecEnv` hands a ball's outcome (``hit``, ``returned``, ``landing_error_m``,
``ball_speed_out_mps``, ``aborted``, where the native env reports it) over in ``infos[i]`` of the
step that ends it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices, VecEnvWrapper

from pamarm.envs.policy import Act, on_base
from pamarm.envs.vector import HitTrackingVectorEnv

OUTCOME_KEYS = ("hit", "returned", "landing_error_m", "ball_speed_out_mps", "aborted")
"""A ball's outcome in the return env's ``info`` (:class:`~pamarm.envs.table_tennis.
TableTennisReturnVectorEnv`), handed over per arm."""


class SB3VecEnv(VecEnv):
    """``env`` (a native vector env in ``SAME_STEP`` autoreset mode) as an SB3 ``VecEnv``."""

    def __init__(self, env: HitTrackingVectorEnv) -> None:
        if env.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError(f"SB3VecEnv needs autoreset_mode SAME_STEP, got {env.autoreset_mode}")
        self.env = env
        self._actions = np.zeros((env.num_envs, *env.single_action_space.shape), dtype=np.float32)
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)

    @classmethod
    def make(cls, env_id: str, n_envs: int, **kwargs: Any) -> SB3VecEnv:
        """``gym.make_vec(env_id, n_envs, vector_entry_point, autoreset SAME_STEP, **kwargs)`` for SB3."""
        env = gym.make_vec(
            env_id,
            num_envs=n_envs,
            vectorization_mode="vector_entry_point",
            autoreset_mode=AutoresetMode.SAME_STEP,
            **kwargs,
        )
        return cls(env.unwrapped)  # type: ignore[arg-type]

    def reset(self) -> np.ndarray:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        obs, _ = self.env.reset(seed=seeds)
        self._reset_seeds()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, terminated, truncated, info = self.env.step(self._actions)
        dones = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            infos[i]["terminal_observation"] = info["final_obs"][i]
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
            if terminated[i]:
                infos[i]["reason"] = info["reason"][i]
            for key in OUTCOME_KEYS:
                if info.get(f"_{key}") is not None and info[f"_{key}"][i]:
                    infos[i][key] = info[key].tolist()[i]
        return obs, rewards.astype(np.float32), dones, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.env, attr_name)] * len(self._get_indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        raise AttributeError(f"SB3VecEnv's arms share one vector env: cannot set {attr_name!r} per arm")

    def env_method(
        self, method_name: str, *args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        raise AttributeError(f"SB3VecEnv's arms are not separate envs: no per-arm {method_name!r}")

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False] * len(self._get_indices(indices))

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [self.env.render()]


class BaseActions(VecEnvWrapper):
    """``venv`` stepped with ``clip(base(obs) + a, -1, 1)`` for the learner's actions ``a`` (N, 8), ``base``
    the fixed policy's ``act`` of the observations it last returned (raw, as the base policy observes
    them; the next episode's first after an autoreset)."""

    def __init__(self, venv: VecEnv, base: Act) -> None:
        super().__init__(venv)
        self.base = base
        self._obs: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        self._obs = self.venv.reset()
        return self._obs

    def step_async(self, actions: np.ndarray) -> None:
        if self._obs is None:
            raise RuntimeError("BaseActions: reset() before the first step")
        self.venv.step_async(on_base(self.base(self._obs), actions))

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        self._obs = obs
        return obs, rewards, dones, infos


class AbortPenalty(VecEnvWrapper):
    """``venv``'s rewards ``r`` (N,) as a learner trains on them: ``r_i - penalty`` on the step that
    ends arm ``i``'s episode where the safety monitor aborted it (:class:`SB3VecEnv`'s
    ``infos[i]["reason"]`` not empty), ``r_i`` otherwise; ``penalty`` >= 0 (reward units,
    ``[training] abort_penalty`` of ``return_env.toml``)."""

    def __init__(self, venv: VecEnv, penalty: float) -> None:
        if not (isinstance(penalty, int | float) and math.isfinite(penalty) and penalty >= 0.0):
            raise ValueError(f"penalty must be a finite number >= 0, got {penalty!r}")
        super().__init__(venv)
        self.penalty = float(penalty)

    def reset(self) -> np.ndarray:
        return self.venv.reset()

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        aborted = np.array([bool(info.get("reason")) for info in infos])
        return obs, (rewards - self.penalty * aborted).astype(rewards.dtype), dones, infos


class LandingReward(VecEnvWrapper):
    """``venv``'s rewards as a learner trains on them: on the step that ends a touched ball
    (:class:`SB3VecEnv`'s ``infos[i]["hit"]``), the group's reward of it, ``max(1 - (d / 3 m)^0.75,
    -0.2)`` (:func:`pamarm.learning.returns.reward`, not smash), replaced by

        max(1 - (d / scale_m)^0.75, floor),

    ``d`` the landing point's distance to the target (m; a ball that never landed: ``floor``); the
    rewards of every other step (a ball not touched: minus its closest distance) unchanged.
    ``scale_m`` > 0 and ``floor`` (``[training] landing_scale_m``, ``landing_floor`` of
    ``return_env.toml``)."""

    def __init__(self, venv: VecEnv, scale_m: float, floor: float) -> None:
        for name, value in (("scale_m", scale_m), ("floor", floor)):
            if not (isinstance(value, int | float) and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number, got {value!r}")
        if scale_m <= 0.0:
            raise ValueError(f"scale_m must be > 0 m, got {scale_m!r}")
        super().__init__(venv)
        self.scale_m, self.floor = float(scale_m), float(floor)

    def reset(self) -> np.ndarray:
        return self.venv.reset()

    def step_wait(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        out = rewards.copy()
        for i, info in enumerate(infos):
            if dones[i] and info.get("hit"):
                d = float(info["landing_error_m"])
                out[i] = (
                    self.floor if not math.isfinite(d) else max(1.0 - (d / self.scale_m) ** 0.75, self.floor)
                )
        return obs, out, dones, infos
