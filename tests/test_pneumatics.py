"""The valve's two flow paths (docs/calibration.md, Pneumatics: `sonic_conductance`, `exhaust_ratio`)."""

import dataclasses

import numpy as np

from pamarm.experiments.step_response import step_response
from pamarm.robot.arm_config import ArmConfig
from pamarm.robot.sim import SimulatedArm

MUSCLE = 4  # DoF3's agonist


def exhaust_arm(exhaust_ratio: float) -> SimulatedArm:
    cfg = ArmConfig()
    pn = dataclasses.replace(cfg.pneumatics, exhaust_ratio=exhaust_ratio)
    return SimulatedArm(dataclasses.replace(cfg, pneumatics=pn), log_physics=True)


def vent_time(arm: SimulatedArm, below_bar: float) -> float:
    """s from commanding ``p_min`` to DoF3's agonist, held at 3 bar, until it reads below ``below_bar``."""
    arm.reset(seed=0)
    p = arm.p_min.copy()
    p[MUSCLE] = 3.0
    for _ in range(50):
        arm.step(p)
    arm.clear_physics_log()
    for _ in range(50):
        arm.vent()
    log = arm.physics_log()
    return float(log.t[np.argmax(log.p[:, MUSCLE] < below_bar)] - log.t[0])


def test_a_faster_exhaust_vents_faster_and_leaves_filling_alone() -> None:
    assert ArmConfig().pneumatics.exhaust_ratio == 1.0  # the default valve is symmetric
    slow, fast = exhaust_arm(1.0), exhaust_arm(2.0)
    assert vent_time(fast, 1.5) < 0.8 * vent_time(slow, 1.5)
    filled_slow = step_response(slow, muscle=MUSCLE, target=3.0, seed=0).settling_time_5pct_s
    filled_fast = step_response(fast, muscle=MUSCLE, target=3.0, seed=0).settling_time_5pct_s
    assert abs(filled_fast - filled_slow) < 0.01  # the 0 -> 3 bar step is inflow (fig:step)
