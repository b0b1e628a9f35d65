"""Ballistic movements (paper ``ssec:maxvelacc``, ``fig:highvelacc``).

DoF2's and DoF3's muscles are switched between their minimum and maximum pressures: the
arm first rests with both joints at their negative extreme (antagonists at ``p_max``,
agonists at ``p_min``), then both pairs switch at once to the positive extreme, then back.
DoF1 and DoF4 stay at their minimum pressures. Peaks are taken from the true simulated
state at the physics rate on a :class:`~pamarm.robot.sim.SimulatedArm` (the real robot read
its encoders at 100 kHz), and from the observations at the control rate on any other robot
(:mod:`pamarm.experiments.simulation`), skipping the first second (the move from the reset pose
to the first extreme). The tool-point velocity is ``J(q) dq``; its acceleration, and at the
control rate the joints' too, are differentiated at the sample rate.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.experiments.common import add_common, make_robot, prepare_out
from pamarm.experiments.simulation import physics_logging
from pamarm.plots import DOF_LABELS, new_figure, save
from pamarm.robot.interface import Robot
from pamarm.robot.kinematics import forward, tool_velocity

HOLD_S = 1.5  # s at each extreme
SKIP_S = 1.0  # s skipped at the start (reset pose to the first extreme)
SWITCHED_DOFS = (1, 2)  # DoF2 and DoF3 (0-based)


@dataclass(frozen=True)
class Ballistic:
    """Physics-rate record: ``t`` (N,) s; ``q``, ``dq``, ``ddq`` (N, 4) in rad, rad/s, rad/s²;
    tool position ``x`` (m), velocity ``v`` (m/s), acceleration ``a`` (m/s²), each (N, 3)."""

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    x: np.ndarray
    v: np.ndarray
    a: np.ndarray
    joint_limit: float

    def summary(self) -> dict[str, Any]:
        """The JSON figures of the experiment (degrees, m/s, m/s²); per-joint lists are DoF1..DoF4."""
        return {
            "ee_speed_peak_mps": float(np.linalg.norm(self.v, axis=1).max()),
            "ee_accel_peak_mps2": float(np.linalg.norm(self.a, axis=1).max()),
            "joint_speed_peak_degps": np.degrees(np.abs(self.dq).max(axis=0)).tolist(),
            "joint_accel_peak_degps2": np.degrees(np.abs(self.ddq).max(axis=0)).tolist(),
            "max_abs_q_deg": np.degrees(np.abs(self.q).max(axis=0)).tolist(),
            "hit_joint_limit": bool(np.abs(self.q).max() >= self.joint_limit - 1e-9),
            "sample_rate_hz": float(1.0 / (self.t[1] - self.t[0])),
        }


def switch_pattern(arm: Robot, sign: int) -> np.ndarray:
    """(8,) pressures with DoF2 and DoF3 at their ``sign`` extreme, all else at ``p_min``."""
    p = arm.p_min.copy()
    for j in SWITCHED_DOFS:
        m = 2 * j if sign > 0 else 2 * j + 1
        p[m] = arm.p_max[m]
    return p


def ballistic(robot: Robot, switches: int = 2, seed: int | None = None) -> Ballistic:
    """Hold the negative extreme, then switch ``switches`` times, ``HOLD_S`` per phase.

    ``seed`` restarts the robot's noise streams (None: they continue).
    """
    arm = physics_logging(robot)
    robot.reset(seed=seed)
    observed = []
    sign = -1
    for _ in range(switches + 1):
        p = switch_pattern(robot, sign)
        observed += [robot.step(p) for _ in range(round(HOLD_S / robot.dt))]
        sign = -sign
    if arm is not None:
        log = arm.physics_log().after(SKIP_S)
        t, q, dq, ddq = log.t, log.q, log.dq, log.ddq
    else:
        kept = [o for o in observed if o.t > SKIP_S]
        t = np.array([o.t for o in kept])
        q, dq = np.array([o.q for o in kept]), np.array([o.dq for o in kept])
        ddq = np.gradient(dq, t, axis=0)
    v = tool_velocity(q, dq)
    return Ballistic(
        t=t, q=q, dq=dq, ddq=ddq, x=forward(q), v=v, a=np.gradient(v, t, axis=0), joint_limit=robot.q_max[0]
    )


def plot(b: Ballistic, out_dir: str | Path) -> Path:
    """``fig:highvelacc``: tool path, speed and acceleration; DoF2's and DoF3's speed, acceleration, angle."""
    fig, ax = new_figure(2, 3, width=14, height=7)
    ax = ax.ravel()
    ax[0].plot(b.x[:, 0], b.x[:, 2])
    ax[0].set(xlabel="x [m]", ylabel="z [m]", title="(a) tool path", aspect="equal")
    ax[1].plot(b.t, np.linalg.norm(b.v, axis=1))
    ax[1].set(xlabel="t [s]", ylabel="speed [m/s]", title="(b) tool speed")
    ax[2].plot(b.t, np.linalg.norm(b.a, axis=1))
    ax[2].set(xlabel="t [s]", ylabel="acceleration [m/s²]", title="(c) tool acceleration")
    for j in SWITCHED_DOFS:
        ax[3].plot(b.t, np.degrees(b.dq[:, j]), label=DOF_LABELS[j])
        ax[4].plot(b.t, np.degrees(b.ddq[:, j]), label=DOF_LABELS[j])
        ax[5].plot(b.t, np.degrees(b.q[:, j]), label=DOF_LABELS[j])
    ax[3].set(xlabel="t [s]", ylabel="deg/s", title="(d) joint speed")
    ax[4].set(xlabel="t [s]", ylabel="deg/s²", title="(e) joint acceleration")
    ax[5].axhline(np.degrees(b.joint_limit), color="k", ls="--", lw=0.8, label="hard limit")
    ax[5].axhline(-np.degrees(b.joint_limit), color="k", ls="--", lw=0.8)
    ax[5].set(xlabel="t [s]", ylabel="deg", title="joint angle")
    for a in ax[3:]:
        a.legend()
    return save(fig, out_dir, "ballistic")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_common(parser, "results/ballistic")


def run_ballistic(
    robot: Robot, *, out_dir: str | Path, switches: int = 2, seed: int | None = None
) -> dict[str, Any]:
    """The ballistic experiment on ``robot``, its figure in ``out_dir``.

    Returns:
        :meth:`Ballistic.summary` and ``figure`` (path).
    """
    b = ballistic(robot, switches, seed)
    return {**b.summary(), "figure": plot(b, out_dir)}


def run(args: argparse.Namespace) -> dict[str, Any]:
    out = prepare_out(args.out, args.command, args.force)
    return run_ballistic(make_robot(args), out_dir=out)
