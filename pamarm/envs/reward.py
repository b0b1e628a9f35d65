"""The per-DoF normalized tracking reward and the tracking-error observation of the hitting envs.

The plain reward of :mod:`pamarm.envs.hit_tracking` is minus the per-sample loss summed over the
DoFs, ``-(w_pos Σ_j e_j² + w_vel Σ_j ė_j² + w_act x)``. On the hitting motion under ``θ_man``
the DoFs' squared errors differ by a factor of 300 (RMSE 1.4, 4.5, 4.3 and 0.26 deg), so that
sum is DoF2 and DoF3: a policy trained on it trades DoF1's and DoF4's accuracy for theirs
(docs/results/rl). The normalized reward divides each DoF's terms by that DoF's scale ``s_j``,
``θ_man``'s mean square angle error on the motion::

    r = -( Σ_j (w_pos e_j² + v ė_j²) / s_j  +  w_act x / mean_j(s_j) )

so every DoF's position term is 1 per tick at ``θ_man`` and a relative improvement counts the
same on every DoF. The velocity weight ``v`` is :class:`RewardScale`'s own (default 0): with
``eq:lv``'s ``w_vel`` the normalized velocity terms of DoF1 and DoF4 are 1.4 and 3.4 times their
position terms at ``θ_man`` (their velocity errors are large against their small angle errors),
and a pilot run spent its gains there (return +28 % in 150 000 steps, angle RMSE unchanged).
``eq:la``'s command-limit term ``x`` (``Σ max(|a| - 1, 0)`` of the action plus, in the residual
env, ``Σ max(|u_raw| - 1, 0)`` of the PID output) weighs against the tracking terms as in the
plain loss for DoFs of the mean scale. ``w_pos`` and ``w_act`` are the loss weights of the
control configuration. Step ``k -> k + 1`` scores the errors of tick ``k + 1`` and the commands
of tick ``k``, as the plain loss does.

Every reward is negative, so an episode the safety monitor ends early would collect less penalty
than one that runs to the end: the tick that ends it (``terminated``) is charged
``abort_cost`` for each tick it leaves out, and a tick where the simulation diverged (the plain
loss is infinite) gets only that charge (finite, for the learner's running statistics).

The tracking-error observation appends ``e = q_des - q`` (4, rad) and ``ė = q̇_des - q̇``
(4, rad/s) of the current tick to the observation: the same information as ``q`` and ``q_des``,
but at the scale of the error (a few degrees) rather than of the motion (tens of degrees), which
is what a residual policy corrects.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from pamarm.config import param, validate
from pamarm.robot.interface import N_DOF


@dataclass(frozen=True)
class RewardScale:
    """Per-DoF scales of the normalized reward (module docstring): ``s_j = rad(rms_deg_j)²``."""

    rms_deg: tuple[float, ...] = param(
        (1.430, 4.502, 4.285, 0.256),
        unit="deg",
        lo=1e-6,
        length=N_DOF,
        source="θ_man's RMSE per DoF on the hitting motion of control.toml, default arm, noise seeds "
        "0-4 (test_the_reward_scale_is_the_manual_controllers_error_on_the_hit re-measures it)",
    )
    abort_cost: float = param(
        8.0,
        unit="1",
        lo=0.0,
        source="choice: twice θ_man's normalized position error per tick (4 DoFs x 1), so that ending "
        "an episode early never pays",
    )
    w_vel: float = param(
        0.0,
        unit="s^2",
        lo=0.0,
        source="choice: position error only (module docstring); control.toml's w_vel = 0.001 restores eq:lv",
    )

    def __post_init__(self) -> None:
        validate(self)

    def weights(self) -> np.ndarray:
        """(4,) ``1 / s_j`` in 1/rad²."""
        return 1.0 / np.deg2rad(np.asarray(self.rms_deg, dtype=float)) ** 2


ScaleOption = RewardScale | Mapping[str, Any] | Sequence[float] | bool | None
"""What ``reward_scale=`` accepts (:func:`reward_scale_of`)."""


def reward_scale_of(value: ScaleOption) -> RewardScale | None:
    """``reward_scale=`` of the envs: None/False (the plain loss), True (:class:`RewardScale`'s
    defaults), a :class:`RewardScale`, a mapping of some of its fields (JSON-serializable, as a saved
    policy's env options must be) or the (4,) RMSE per DoF in degrees (the other fields' defaults)."""
    if value is None or value is False:
        return None
    if value is True:
        return RewardScale()
    if isinstance(value, RewardScale):
        return value
    if isinstance(value, Mapping):
        names = [f.name for f in fields(RewardScale)]
        unknown = sorted(set(value) - set(names))
        if unknown:
            raise ValueError(f"reward_scale takes the fields {names}, got {unknown}")
        return RewardScale(**{k: tuple(v) if k == "rms_deg" else v for k, v in value.items()})
    rms = np.asarray(value, dtype=float)
    if rms.shape != (N_DOF,) or not np.all(rms > 0.0) or not np.isfinite(rms).all():
        raise ValueError(
            f"reward_scale must be True, a RewardScale or {N_DOF} RMSE values > 0 (deg), got {value!r}"
        )
    return RewardScale(tuple(float(r) for r in rms))


def excess_of(x: np.ndarray) -> np.ndarray:
    """(N,) ``Σ max(|x| - 1, 0)`` over the last axis of (N, m) commands (``eq:la``)."""
    return np.maximum(np.abs(x) - 1.0, 0.0).sum(axis=1)


def normalized_reward(
    error: np.ndarray,
    excess: np.ndarray,
    loss_weights: np.ndarray,
    scale: RewardScale,
    dof_weights: np.ndarray | None = None,
) -> np.ndarray:
    """(N,) the normalized reward (module docstring) of (N, 8) errors ``[e, ė]`` (rad, rad/s) of the
    new tick and (N,) command excess ``x``; ``loss_weights`` ``[w_pos, w_vel, w_act]`` (those of
    :class:`~pamarm.control.params.LossWeights`; ``w_vel`` is replaced by ``scale.w_vel``);
    ``dof_weights`` (N, 4) ``1 / s_j`` of each arm in 1/rad² (None: ``scale.weights()`` for all)."""
    w_pos, _, w_act = loss_weights
    weights = np.broadcast_to(scale.weights() if dof_weights is None else dof_weights, error[:, :N_DOF].shape)
    e, de = error[:, :N_DOF], error[:, N_DOF:]
    tracking = ((w_pos * e * e + scale.w_vel * de * de) * weights).sum(axis=1)
    return -(tracking + w_act * excess / np.mean(1.0 / weights, axis=1))


def abort_charge(
    reward: np.ndarray, terminated: np.ndarray, left: np.ndarray, scale: RewardScale
) -> np.ndarray:
    """(N,) ``reward`` with the charge of the module docstring: ``abort_cost`` per tick ``left`` (N,)
    where ``terminated`` (N,) bool; a non-finite reward (diverged simulation) becomes that charge alone
    plus one tick's."""
    charge = scale.abort_cost * left
    reward = np.where(np.isfinite(reward), reward, -scale.abort_cost)
    return np.where(terminated, reward - charge, reward)


def tracking_errors(q: np.ndarray, dq: np.ndarray, q_des: np.ndarray, dq_des: np.ndarray) -> np.ndarray:
    """(N, 8) ``[q_des - q, q̇_des - q̇]`` (rad, rad/s) of (N, 4) measured and desired states."""
    return np.concatenate([q_des - q, dq_des - dq], axis=1)
