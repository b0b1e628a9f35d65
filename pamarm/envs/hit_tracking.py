"""``pamarm/HitTracking-v0`` and ``pamarm/HitTrackingResidual-v0``: the hitting motion as an MDP.

One step is one control period (``dt`` = 10 ms on the default arm) of the simulated arm along
the reference (default: the hitting motion of ``fig:botrack``, 5 s). The ticks are those of
:class:`~pamarm.control.rollout.ClosedLoop`, the body of :func:`~pamarm.control.rollout.rollout`:
the safety monitor checks every observation, the robot is stepped with the pressures the
action gives.

Observation (float64, physical units as the robot reports them): ``q`` (4, rad), ``dq``
(4, rad/s), measured ``p`` (8, bar), then the reference angles ``q_des`` (4 x (1 + preview),
rad) and velocities ``dq_des`` (4 x (1 + preview), rad/s) now and ``preview`` samples
``preview_stride`` ticks apart ahead (the last sample repeats past the end), each block
ordered sample by sample, DoF1..DoF4 within a sample.

Reward of the step from tick ``k`` to ``k + 1``: minus the per-sample tracking loss of tick
``k + 1`` summed over the DoFs, ``-(w_pos |e|² + w_vel |ė|² + w_act x)`` with
``e = q_des - q`` (``eq:lp``), ``ė = q̇_des - q̇`` (``eq:lv``) and ``x`` the command beyond its
bounds (``eq:la``): ``Σ max(|a| - 1, 0)`` of the action, plus, in the residual environment,
``Σ max(|u_raw| - 1, 0)`` of the PID output. Weights from ``[weights]`` of the control
configuration. The episode's return is minus the sum of the per-sample losses whose means
``pamarm.learning.losses`` takes.

Episode: from rest at ``q_des(0)`` to the reference's last sample (``N - 1`` steps,
``truncated``); it ``terminates`` early when the safety monitor aborts (``info["reason"]``),
after venting the robot.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from pamarm.control.cocontraction import adapted, sat
from pamarm.control.controller import PIDFF
from pamarm.control.params import ControlConfig, load_control_config
from pamarm.control.rollout import ClosedLoop
from pamarm.control.trajectories import Reference
from pamarm.robot.arm_config import ArmConfig
from pamarm.robot.interface import N_DOF, N_MUSCLES
from pamarm.robot.sim import SimulatedArm


def make_arm(config: ArmConfig | str | Path | None) -> SimulatedArm:
    """The simulated arm an environment drives (its noise is seeded through ``reset(seed=...)``)."""
    return SimulatedArm(config)


def _excess(x: np.ndarray) -> float:
    """``Σ max(|x| - 1, 0)``: how far a command lies beyond [-1, 1] (``eq:la``)."""
    return float(np.maximum(np.abs(x) - 1.0, 0.0).sum()) if np.abs(x).max() > 1.0 else 0.0


def _control(config: ControlConfig | str | Path | None) -> ControlConfig:
    return config if isinstance(config, ControlConfig) else load_control_config(config)


class HitTrackingEnv(gymnasium.Env):
    """Track the hitting motion by commanding the 8 desired pressures directly.

    Action: (8,) in [-1, 1], muscle order of :mod:`pamarm.robot.interface`; ``-1`` is ``p_min``,
    ``+1`` ``p_max`` of that muscle, linear in between; values outside are clipped (and their
    excess enters the reward's ``eq:la`` term). Everything else in the module docstring.

    Args:
        reference: the trajectory to track (its ``dt`` must be the arm's); None = the hitting
            motion of the control configuration.
        arm_config: :class:`ArmConfig`, TOML path or None (``pamarm/configs/arm.toml``).
        control_config: :class:`ControlConfig`, TOML path or None (``pamarm/configs/control.toml``):
            weights, safety monitor, hitting motion, ``θ_man``.
        preview: number of reference samples ahead in the observation, >= 0.
        preview_stride: ticks between preview samples, >= 1.
        render_mode: None, ``"rgb_array"`` or ``"human"``.
        width, height: size of ``rgb_array`` frames, pixels.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["human", "rgb_array"], "render_fps": 100}

    def __init__(
        self,
        reference: Reference | None = None,
        arm_config: ArmConfig | str | Path | None = None,
        control_config: ControlConfig | str | Path | None = None,
        preview: int = 5,
        preview_stride: int = 5,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
    ) -> None:
        if not (isinstance(preview, int) and preview >= 0):
            raise ValueError(f"preview must be an integer >= 0 (samples), got {preview!r}")
        if not (isinstance(preview_stride, int) and preview_stride >= 1):
            raise ValueError(f"preview_stride must be an integer >= 1 (ticks), got {preview_stride!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        control = _control(control_config)
        self.robot = make_arm(arm_config)
        self.reference = control.hitting.reference(self.robot.dt) if reference is None else reference
        self.weights = control.weights
        self.loop = ClosedLoop(
            self.robot, self._controller(control), self.reference, adapted, control.safety.monitor()
        )
        self.metadata = {**type(self).metadata, "render_fps": round(1.0 / self.robot.dt)}  # type: ignore[misc]
        self.render_mode = render_mode
        self._size = (width, height)
        self._renderer: Any = None
        self._viewer: Any = None
        self._last_frame_time = 0.0
        n = self.reference.t.size
        ahead = np.minimum(np.arange(n)[:, None] + np.arange(preview + 1) * preview_stride, n - 1)
        self._preview = np.concatenate(
            [self.reference.q[ahead].reshape(n, -1), self.reference.dq[ahead].reshape(n, -1)], axis=1
        )
        self._p_span = self.robot.p_max - self.robot.p_min
        self._done = True
        n_obs = 4 * N_DOF + 2 * N_DOF * (preview + 1)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(N_MUSCLES,), dtype=np.float32)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(n_obs,), dtype=np.float64)

    def _controller(self, control: ControlConfig) -> PIDFF | None:
        """The controller whose command the action corrects; None: the action is the command."""
        return None

    # ------------------------------------------------------------------ Gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict]:
        """Rest at the reference's first pose; ``seed`` restarts the arm's noise streams."""
        super().reset(seed=seed)
        obs = self.loop.reset(seed=seed)
        reason = self.loop.check()
        if reason:
            raise RuntimeError(f"the safety monitor refuses the start state: {reason}")
        self._done = False
        if self.render_mode == "human":
            self.render()
        return self._observation(obs), {"t": obs.t}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``action`` for one control period; see the module docstring for the reward."""
        if self._done:
            raise RuntimeError("the episode is over (or never started): call reset() first")
        a = self._check_action(action)
        p_des, excess, info = self._command(a)
        obs = self.loop.apply(p_des)
        k = self.loop.k
        e = self.reference.q[k] - obs.q
        de = self.reference.dq[k] - obs.dq
        w = self.weights
        reward = -float(w.w_pos * (e @ e) + w.w_vel * (de @ de) + w.w_act * excess)
        reason = self.loop.check()
        terminated = bool(reason)
        truncated = not terminated and k == self.loop.n - 1
        self._done = terminated or truncated
        info |= {"t": obs.t, "p_des": p_des}
        if reason:
            info["reason"] = reason
        if self.render_mode == "human":
            self.render()
        return self._observation(obs), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the arm's true pose, the desired one as a ghost and the time, (H, W, 3) uint8;
        ``human``: the same in MuJoCo's viewer, paced to real time."""
        if self.render_mode is None:
            gymnasium.logger.warn("render() without a render_mode: pass render_mode='rgb_array' or 'human'")
            return None
        q, q_des = self.robot.q_true, self.reference.q[min(self.loop.k, self.loop.n - 1)]
        if self.render_mode == "rgb_array":
            if self._renderer is None:
                from pamarm.robot.render import ArmRenderer

                self._renderer = ArmRenderer(*self._size)
            return self._renderer.render(q, q_des, float(self.robot.data.time))
        if self._viewer is None:
            from pamarm.robot.render import ArmViewer

            self._viewer = ArmViewer()
        wait = self.robot.dt - (time.perf_counter() - self._last_frame_time)
        if wait > 0.0:
            time.sleep(wait)
        self._viewer.show(q, q_des)
        self._last_frame_time = time.perf_counter()
        return None

    def close(self) -> None:
        for view in (self._renderer, self._viewer):
            if view is not None:
                view.close()
        self._renderer = self._viewer = None

    # ------------------------------------------------------------------ parts

    def _check_action(self, action: np.ndarray) -> np.ndarray:
        try:
            a = np.asarray(action, dtype=float)
        except (TypeError, ValueError) as err:
            raise ValueError(f"action must be {N_MUSCLES} numbers in [-1, 1], got {action!r}") from err
        if a.shape != (N_MUSCLES,):
            raise ValueError(
                f"action must have shape ({N_MUSCLES},) (one entry per muscle), got shape {a.shape}"
            )
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a))
            raise ValueError(
                f"action must be finite in [-1, 1]; non-finite at muscle(s) {bad.tolist()}: {a[bad]}"
            )
        return a

    def _command(self, a: np.ndarray) -> tuple[np.ndarray, float, dict[str, Any]]:
        """``(p_des (8,) bar, command excess over its bounds, info)`` for action ``a``."""
        excess = _excess(a)
        p_des = self.robot.p_min + 0.5 * (sat(a, -1.0, 1.0) + 1.0) * self._p_span
        return p_des, excess, {}

    def _observation(self, obs: Any) -> np.ndarray:
        return np.concatenate([obs.q, obs.dq, obs.p, self._preview[self.loop.k]])


class HitTrackingResidualEnv(HitTrackingEnv):
    """The same task; the action corrects the PID + feedforward command under ``theta``.

    Each step the controller (``eq:compfb``, ``eq:compff``; ``eq:dpcorr``) proposes ``p_pid``
    (8,) as in :func:`~pamarm.control.rollout.rollout`; the robot gets
    ``clip(p_pid + residual_scale (p_max - p_min) clip(a, -1, 1), p_min, p_max)``. The zero
    action therefore reproduces ``rollout()`` of ``theta`` exactly. ``info["u_raw"]`` is the
    controller's output, ``info["p_pid"]`` its pressures.

    Args:
        theta: (4, 7) controller parameters; None = ``θ_man`` of the control configuration.
        residual_scale: largest correction as a fraction of each muscle's pressure range, (0, 1].
        **kwargs: those of :class:`HitTrackingEnv`.
    """

    def __init__(self, theta: np.ndarray | None = None, residual_scale: float = 0.1, **kwargs: Any) -> None:
        if not (isinstance(residual_scale, int | float) and 0.0 < residual_scale <= 1.0):
            raise ValueError(
                f"residual_scale must lie in (0, 1] (fraction of p_max - p_min), got {residual_scale!r}"
            )
        self._theta = theta
        self.residual_scale = float(residual_scale)
        super().__init__(**kwargs)

    def _controller(self, control: ControlConfig) -> PIDFF:
        theta = control.manual.array() if self._theta is None else self._theta
        return PIDFF(theta, self.robot.dt)

    def _command(self, a: np.ndarray) -> tuple[np.ndarray, float, dict[str, Any]]:
        u_raw, _, p_pid = self.loop.control()
        excess = _excess(a) + _excess(u_raw)
        correction = self.residual_scale * self._p_span * sat(a, -1.0, 1.0)
        p_des = np.minimum(np.maximum(p_pid + correction, self.robot.p_min), self.robot.p_max)
        return p_des, excess, {"u_raw": u_raw, "p_pid": p_pid}
