"""Pressure step response of one muscle (paper ``fig:step``, appendix ``ssec:software``).

One muscle's desired pressure steps from its minimum to ``target`` bar while its antagonist
stays at its minimum and the joint moves freely, as on the robot. The true chamber
pressure is read at the physics rate. The rise time is the time after the step from which
the pressure stays within 5 % of the target; the overshoot is the largest excess over the
target as a fraction of the step height.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

import numpy as np

from pamarm.experiments.common import add_common, make_arm
from pamarm.plots import new_figure, save
from pamarm.robot.sim import SimulatedArm

SETTLE_S = 0.5  # s at minimum pressure before the step
RECORD_S = 1.0  # s recorded after the step
BAND = 0.05  # settling band, fraction of the target


@dataclass(frozen=True)
class StepResponse:
    """Pressure of the stepped muscle after the step: ``t`` (N,) s, ``p`` (N,) bar."""

    t: np.ndarray
    p: np.ndarray
    p_start: float
    target: float

    @property
    def rise_time_s(self) -> float:
        outside = np.flatnonzero(np.abs(self.p - self.target) > BAND * self.target)
        if outside.size == 0:
            return 0.0
        if outside[-1] == self.t.size - 1:
            return float("inf")
        return float(self.t[outside[-1] + 1])

    @property
    def overshoot_frac(self) -> float:
        return float(max(self.p.max() - self.target, 0.0) / (self.target - self.p_start))


def step_response(arm: SimulatedArm, muscle: int = 4, target: float = 3.0) -> StepResponse:
    """Step ``muscle``'s desired pressure from ``p_min`` to ``target`` bar on ``arm``."""
    if not 0 <= muscle < arm.p_min.size:
        raise ValueError(f"muscle must be in [0, {arm.p_min.size - 1}], got {muscle}")
    if not arm.p_min[muscle] < target <= arm.p_max[muscle]:
        raise ValueError(
            f"target must be in ({arm.p_min[muscle]}, {arm.p_max[muscle]}] bar for muscle {muscle}, "
            f"got {target}"
        )
    arm.log_physics = True
    arm.reset()
    for _ in range(round(SETTLE_S / arm.dt)):
        arm.vent()
    arm.clear_physics_log()
    p_des = arm.p_min.copy()
    p_des[muscle] = target
    p_start = float(arm.pressures[muscle])
    for _ in range(round(RECORD_S / arm.dt)):
        arm.step(p_des)
    log = arm.physics_log()
    t = log.t - log.t[0] + arm.model.opt.timestep
    return StepResponse(t=t, p=log.p[:, muscle], p_start=p_start, target=target)


def plot(resp: StepResponse, out_dir, muscle: int):  # type: ignore[no-untyped-def]
    fig, ax = new_figure(width=6, height=4)
    ax.plot(resp.t, resp.p, label=f"muscle {muscle} pressure")
    ax.axhline(resp.target, color="k", lw=0.8, ls="--", label="desired")
    ax.axhspan(resp.target * (1 - BAND), resp.target * (1 + BAND), color="0.9", label="±5 %")
    ax.axvline(resp.rise_time_s, color="C3", lw=0.8, label=f"rise time {resp.rise_time_s:.3f} s")
    ax.set(
        xlabel="time after step [s]", ylabel="pressure [bar]", title="Pressure step response (paper fig:step)"
    )
    ax.legend(loc="lower right")
    return save(fig, out_dir, "step_response")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_common(parser, "results/step_response")
    parser.add_argument("--muscle", type=int, default=4, help="muscle index 0..7 (default 4: DoF3 agonist)")
    parser.add_argument("--target", type=float, default=3.0, help="step target, bar (default 3.0)")


def run(args: argparse.Namespace) -> dict:
    resp = step_response(make_arm(args), args.muscle, args.target)
    figure = plot(resp, args.out, args.muscle)
    return {
        "rise_time_s": resp.rise_time_s,
        "overshoot_frac": resp.overshoot_frac,
        "p_start_bar": resp.p_start,
        "figure": figure,
    }
