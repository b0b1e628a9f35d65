"""The reference rollout a Gymnasium environment's zero action must reproduce."""

from __future__ import annotations

import gymnasium as gym

from pamarm.control.controller import PIDFF
from pamarm.control.params import load_control_config
from pamarm.control.rollout import rollout
from pamarm.control.trace import Trace


def manual_trace(env: gym.Env, seed: int) -> Trace:
    """The rollout of ``θ_man`` (the safety monitor on) on ``env``'s arm and reference, noise ``seed``."""
    control = load_control_config()
    arm = env.unwrapped.robot
    return rollout(
        arm,
        PIDFF(control.manual.array(), arm.dt),
        env.unwrapped.reference,
        monitor=control.safety.monitor(),
        seed=seed,
    )
