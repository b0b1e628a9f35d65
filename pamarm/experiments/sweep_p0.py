"""Hitting-motion tracking error against the co-contraction ``p0`` (paper ``eq:dpcorr``, ``fig:pareto``).

The fast hitting trajectory (``[hitting]`` of ``pamarm/configs/control.toml``) is tracked with the
manual parameters θ_man (``[manual]``) under the adapted map ``eq:dpcorr``, with ``p0`` of all
four DoFs set together to each value of a grid in [0.05, 0.95] (default 19 points); every
other parameter stays θ_man's. Per DoF, the grid point of least RMSE is reported, and whether
it is interior (not at either end of the grid).

What shapes the curve (the transmission, ``docs/calibration.md``): at low ``p0`` the minimum pressures leave
DoF2-4's muscles slack, so a pressure change first takes up slack (up to ``p0`` = 0.15 those
joints do not follow at all; without slack, ``nonideal.tendon_slack = false``, their RMSE
at 0.2 falls from 17, 30, 18 to 10, 15, 5 deg). Towards high ``p0`` the pairs stiffen and the
authority ``c`` of ``eq:dpcorr`` shrinks (it does towards both ends); the capstan friction,
which grows with the tendon tension, adds little on this arm (without it,
``nonideal.bowden_friction = false``, the RMSE at 0.8-0.95 drops by at most about 10 %).

Result: ``p0`` (G,), ``rmse_deg`` (G lists of 4), ``status`` (G), ``argmin_p0`` (4),
``interior`` (4 bools), ``n_interior``; aborted rollouts (none with θ_man) do not count for
the argmin. The reference is sampled at the robot's control period; only the
:class:`~pamarm.robot.interface.Robot` protocol is used.

Seeds: with a run seed ``s`` the rollout of grid point ``k`` restarts the noise streams with
``derived_seed(s, k)``, so the grid points are independent rollouts: the command line runs them
through :class:`~pamarm.control.batch.BatchRollout` (``--backend``, ``--workers``), with the same
results as :func:`run_sweep_p0` on one robot.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.control.batch import BatchRollout
from pamarm.control.cocontraction import adapted
from pamarm.control.controller import P0, PIDFF
from pamarm.control.params import ControlConfig, load_control_config
from pamarm.control.rollout import SafetyMonitor, rollout
from pamarm.control.trace import Status, Trace
from pamarm.control.trajectories import Reference
from pamarm.experiments.common import (
    add_backend_options,
    add_common,
    add_number,
    arm_config,
    bounded_int,
    check_backend_options,
    control_config,
    prepare_out,
    robot_factory,
)
from pamarm.learning.losses import rmse_deg
from pamarm.learning.seeding import derived_seed
from pamarm.plots import DOF_LABELS, new_figure, save
from pamarm.robot.interface import Robot

P0_RANGE = (0.05, 0.95)


@dataclass(frozen=True)
class Sweep:
    """RMSE per grid point: ``p0`` (G,), ``rmse_deg`` (G, 4) deg, ``status`` (G,) of each rollout."""

    p0: np.ndarray
    rmse_deg: np.ndarray
    status: list[Status]

    @property
    def argmin(self) -> np.ndarray:
        """(4,) grid index of least RMSE per DoF, over the rollouts that ran to the end."""
        ok = np.array([s is Status.OK for s in self.status])
        if not ok.any():
            raise ValueError("every rollout of the sweep was aborted")
        return np.where(ok[:, None], self.rmse_deg, np.inf).argmin(axis=0)

    @property
    def interior(self) -> np.ndarray:
        """(4,) bool, True where the argmin is neither end of the grid."""
        return (self.argmin > 0) & (self.argmin < self.p0.size - 1)

    def summary(self) -> dict[str, Any]:
        """The JSON figures of the sweep (module docstring)."""
        return {
            "p0": self.p0,
            "rmse_deg": self.rmse_deg,
            "status": [str(s) for s in self.status],
            "argmin_p0": self.p0[self.argmin],
            "interior": self.interior,
            "n_interior": int(self.interior.sum()),
        }


def grid(points: int) -> np.ndarray:
    """``points`` equally spaced ``p0`` values over :data:`P0_RANGE`, (points,)."""
    if points < 3:
        raise ValueError(f"the p0 grid needs at least 3 points to have an interior, got {points}")
    return np.round(np.linspace(*P0_RANGE, points), 12)


def grid_thetas(theta: np.ndarray, p0_grid: np.ndarray) -> list[np.ndarray]:
    """``theta`` (4, 7) with every DoF's ``p0`` set to each grid value: G arrays (4, 7)."""
    thetas = []
    for p0 in p0_grid:
        th = np.array(theta, dtype=float)
        th[:, P0] = p0
        thetas.append(th)
    return thetas


def point_seeds(seed: int, points: int) -> list[int]:
    """Noise seed of each grid point's rollout for the run seed ``seed`` (module docstring)."""
    return [derived_seed(seed, k) for k in range(points)]


def from_traces(p0_grid: np.ndarray, traces: Sequence[Trace]) -> Sweep:
    """The :class:`Sweep` of one trace per grid point."""
    return Sweep(
        p0=np.asarray(p0_grid, dtype=float),
        rmse_deg=np.array([rmse_deg(t) for t in traces]),
        status=[t.status for t in traces],
    )


def sweep(
    robot: Robot,
    theta: np.ndarray,
    reference: Reference,
    p0_grid: np.ndarray,
    monitor: SafetyMonitor,
    seeds: Sequence[int] | None = None,
) -> Sweep:
    """Track ``reference`` with ``theta`` (4, 7) under ``eq:dpcorr``, all DoFs' ``p0`` at each grid value.

    ``seeds`` (G,): the noise seed of each point's rollout; None lets the noise streams continue.
    """
    point_seed = [None] * len(p0_grid) if seeds is None else list(seeds)
    traces = [
        rollout(robot, PIDFF(th, reference.dt), reference, adapted, monitor, seed=s)
        for th, s in zip(grid_thetas(theta, p0_grid), point_seed, strict=True)
    ]
    return from_traces(p0_grid, traces)


def plot(s: Sweep, out_dir: str | Path) -> Path:
    """RMSE against ``p0``, one line per DoF, its minimum marked."""
    fig, ax = new_figure(width=7, height=4.5)
    for i in range(s.rmse_deg.shape[1]):
        (line,) = ax.plot(s.p0, s.rmse_deg[:, i], "o-", ms=3, label=DOF_LABELS[i])
        k = s.argmin[i]
        ax.plot(s.p0[k], s.rmse_deg[k, i], "*", ms=12, color=line.get_color())
    ax.set(
        xlabel="co-contraction $p_0$ (eq:dpcorr)",
        ylabel="RMSE [deg]",
        title="Hitting trajectory with θ_man: RMSE vs $p_0$ (★ minimum)",
    )
    ax.legend()
    return save(fig, out_dir, "sweep_p0")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_common(parser, "results/sweep_p0", control=True)
    add_number(parser, "--points", bounded_int(3, 1000), 19, f"p0 grid points over {list(P0_RANGE)}")
    add_backend_options(parser, workers=1)


def run_sweep_p0(
    robot: Robot,
    *,
    out_dir: str | Path,
    control: ControlConfig | None = None,
    points: int = 19,
    seed: int | None = None,
) -> dict[str, Any]:
    """The co-contraction sweep on ``robot`` over a ``points``-point grid, figure in ``out_dir``.

    Args:
        robot: any robot; the hitting reference is sampled at its ``dt``.
        out_dir: folder of ``sweep_p0.png``.
        control: control configuration (default: the packaged ``pamarm/configs/control.toml``).
        points: grid points over :data:`P0_RANGE`, >= 3.
        seed: run seed of the grid points' noise (module docstring; None: the streams continue).

    Returns:
        :meth:`Sweep.summary` (module docstring) and ``figure`` (path).
    """
    control = load_control_config() if control is None else control
    p0_grid = grid(points)
    seeds = None if seed is None else point_seeds(seed, points)
    reference, monitor = control.hitting.reference(robot.dt), control.safety.monitor()
    s = sweep(robot, control.manual.array(), reference, p0_grid, monitor, seeds)
    return {**s.summary(), "figure": plot(s, out_dir)}


def run(args: argparse.Namespace) -> dict[str, Any]:
    check_backend_options(args)
    out = prepare_out(args.out, args.command, args.force)
    control = control_config(args)
    p0_grid = grid(args.points)
    reference = control.hitting.reference(arm_config(args).physics.control_period)
    with BatchRollout(
        robot_factory(args),
        reference,
        monitor_factory=control.safety.monitor,
        workers=args.workers,
        backend=args.backend,
        ray_address=args.ray_address,
    ) as batch:
        traces = batch.run(grid_thetas(control.manual.array(), p0_grid), point_seeds(args.seed, args.points))
    s = from_traces(p0_grid, traces)
    return {**s.summary(), "figure": plot(s, out)}
