"""Static behavior of each antagonistic pair (paper ``ssec:pam``, ``ssec:pidtracking``).

For one DoF at a time (the others held at equal mid-range pressures):

- equal pressures in the pair bring the joint back near its neutral angle (from +-30 deg);
- a slow, quasi-static sweep of the pressure difference up and back down (``eq:dp`` with
  ``p0 = 0.5``: ``p_a = p_mid + d h``, ``p_b = p_mid - d h``, ``d`` from -1 to 1 and back)
  gives a static angle that rises monotonically with the difference, and a hysteresis loop
  from the pressure-dependent Bowden and joint friction; its width is the largest angle gap
  between the rising and falling branch at the same difference.

Only the :class:`~pamarm.robot.interface.Robot` protocol is used: angles are the observed
(encoder) angles at the control rate, as on the real arm.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.experiments.common import add_common, add_number, bounded_float, make_robot, prepare_out
from pamarm.plots import DOF_LABELS, new_figure, save
from pamarm.robot.interface import N_DOF, Robot
from pamarm.robot.remote import end_motion

SWEEP_S = 20.0  # s per branch of the sweep
BRANCH_S_RANGE = (1.0, 600.0)  # s, allowed branch lengths: at least 10 samples, at most 10 min
SETTLE_S = 2.0  # s to settle at each equal-pressure level
EQUAL_LEVELS = (0.25, 0.5, 0.75)  # equal pressures, fraction of [p_min, p_max]
START_DEG = 30.0  # deg, start offset for the equal-pressure test


@dataclass(frozen=True)
class Sweep:
    """One DoF's sweep: difference ``d`` (N,) in [-1, 1] and observed angle ``q`` (N,) rad."""

    d: np.ndarray
    q: np.ndarray

    def branches(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(d_grid, q_up, q_down)`` on a common grid of differences (rad)."""
        half = self.d.size // 2
        grid = np.linspace(-0.95, 0.95, 39)
        up = np.interp(grid, self.d[:half], self.q[:half])
        down = np.interp(grid, self.d[half:][::-1], self.q[half:][::-1])
        return grid, up, down

    @property
    def hysteresis_deg(self) -> float:
        """Largest angle gap between the rising and falling branch at the same difference, deg."""
        _, up, down = self.branches()
        return float(np.degrees(np.abs(up - down).max()))

    @property
    def monotonic(self) -> bool:
        """Whether each branch's static angle rises with the difference (to 0.2 deg)."""
        _, up, down = self.branches()
        tol = np.radians(0.2)
        return bool(np.all(np.diff(up) > -tol) and np.all(np.diff(down) > -tol))


def _pair(arm: Robot, dof: int, d: float, base: np.ndarray) -> np.ndarray:
    p = base.copy()
    a, b = 2 * dof, 2 * dof + 1
    mid = 0.5 * (arm.p_min + arm.p_max)
    half = 0.5 * (arm.p_max - arm.p_min)
    p[a] = mid[a] + d * half[a]
    p[b] = mid[b] - d * half[b]
    return p


def _held(arm: Robot) -> np.ndarray:
    return 0.5 * (arm.p_min + arm.p_max)


def equal_pressure_angles(arm: Robot, dof: int) -> np.ndarray:
    """Settled observed angles (rad) of ``dof`` (0-based) under equal pair pressures, (len(EQUAL_LEVELS), 2).

    Column 0 starts the joint at ``+START_DEG``, column 1 at ``-START_DEG``: the two
    settled angles bracket the neutral angle by the friction band.
    """
    angles = np.empty((len(EQUAL_LEVELS), 2))
    for i, level in enumerate(EQUAL_LEVELS):
        for k, sign in enumerate((1.0, -1.0)):
            q0 = np.zeros(N_DOF)
            q0[dof] = sign * np.radians(START_DEG)
            obs = arm.reset(q0=q0)
            p = _held(arm)
            for m in (2 * dof, 2 * dof + 1):
                p[m] = arm.p_min[m] + level * (arm.p_max[m] - arm.p_min[m])
            for _ in range(round(SETTLE_S / arm.dt)):
                obs = arm.step(p)
            angles[i, k] = obs.q[dof]
    return angles


def sweep(arm: Robot, dof: int, branch_s: float = SWEEP_S) -> Sweep:
    """Sweep ``dof``'s (0-based) pressure difference from -1 to 1 and back in ``branch_s`` s per branch."""
    arm.reset()
    n = round(branch_s / arm.dt)
    d = np.concatenate([np.linspace(-1, 1, n), np.linspace(1, -1, n)])
    base = _held(arm)
    for _ in range(round(SETTLE_S / arm.dt)):
        arm.step(_pair(arm, dof, d[0], base))
    q = np.empty(d.size)
    for k, dk in enumerate(d):
        q[k] = arm.step(_pair(arm, dof, dk, base)).q[dof]
    return Sweep(d=d, q=q)


def plot(sweeps: list[Sweep], out_dir: str | Path) -> Path:
    """Static angle against the pressure difference, rising and falling branch, one panel per DoF."""
    fig, axes = new_figure(1, N_DOF, width=14, height=3.8)
    for j, (ax, s) in enumerate(zip(axes, sweeps, strict=True)):
        half = s.d.size // 2
        ax.plot(s.d[:half], np.degrees(s.q[:half]), label="rising")
        ax.plot(s.d[half:], np.degrees(s.q[half:]), label="falling")
        ax.set(
            xlabel="pressure difference d",
            ylabel="angle [deg]",
            title=f"{DOF_LABELS[j]}: {s.hysteresis_deg:.1f}°",
        )
        ax.legend()
    return save(fig, out_dir, "static_hysteresis")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_common(parser, "results/static")
    add_number(
        parser, "--branch-s", bounded_float(*BRANCH_S_RANGE, "s"), SWEEP_S, "length of each sweep branch"
    )


def run_static(
    robot: Robot, *, out_dir: str | Path, branch_s: float = SWEEP_S, seed: int | None = None
) -> dict[str, Any]:
    """The static experiment on ``robot`` for every DoF, its figure in ``out_dir``.

    ``seed`` restarts the robot's noise streams once at the start (None: they continue).

    Returns:
        ``equal_pressure_levels``, ``equal_pressure_angle_deg`` (per DoF, per level, the settled
        angles from +30 and -30 deg), ``hysteresis_width_deg``, ``monotonic``, ``static_range_deg``
        (per DoF ``[min, max]``), lists DoF1..DoF4, and ``figure`` (path).
    """
    if not branch_s > 0:
        raise ValueError(f"branch_s must be > 0 s, got {branch_s}")
    robot.reset(seed=seed)
    sweeps = [sweep(robot, j, branch_s) for j in range(N_DOF)]
    equal = [np.degrees(equal_pressure_angles(robot, j)).tolist() for j in range(N_DOF)]
    end_motion(robot)  # a realtime served arm rests vented while the figure is drawn
    return {
        "equal_pressure_levels": list(EQUAL_LEVELS),
        "equal_pressure_angle_deg": equal,
        "hysteresis_width_deg": [s.hysteresis_deg for s in sweeps],
        "monotonic": [s.monotonic for s in sweeps],
        "static_range_deg": [[float(np.degrees(s.q.min())), float(np.degrees(s.q.max()))] for s in sweeps],
        "figure": plot(sweeps, out_dir),
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    out = prepare_out(args.out, args.command, args.force)
    return run_static(make_robot(args), out_dir=out, branch_s=args.branch_s)
