"""``rollout`` on an in-process ``SimulatedArm`` runs its ticks compiled (``compiled_loop.rollout_ticks``):
the trace, the controller's integral, the abort reason and vent, the divergence error and the arm's
state afterwards equal those of the Python loop, which a subclass of the arm still takes."""

import copy
from dataclasses import fields

import numpy as np
import pytest

from pamarm.control.cocontraction import adapted, symmetric
from pamarm.control.compiled_loop import runs_compiled
from pamarm.control.controller import KD, KI, KP, PIDFF
from pamarm.control.params import load_control_config
from pamarm.control.rollout import SafetyMonitor, rollout
from pamarm.control.trace import Status
from pamarm.robot.interface import RobotFault
from pamarm.robot.sim import SimulatedArm

CONTROL = load_control_config()
HIT = CONTROL.hitting.reference(0.01)


class PythonLoopArm(SimulatedArm):
    """The default arm; being a subclass, ``rollout`` steps it from Python."""


def _theta(case: str) -> np.ndarray:
    theta = CONTROL.manual.array()
    if case == "random":
        lower, upper = CONTROL.bounds.arrays()
        theta = lower + np.random.default_rng(4).uniform(0.0, 1.0, lower.shape) * (upper - lower)
    elif case == "flipped":
        theta[:, [KP, KD, KI]] *= -1.0
    elif case == "huge_kp":
        theta[:, KP] = 100.0
    return theta


def _monitor(case: str) -> SafetyMonitor:
    if case == "margin":  # the unstable gains run past a 30 deg margin
        return SafetyMonitor(margin=np.deg2rad(30.0))
    if case == "growing":  # a monitor that calls any growth of the oscillation's energy a runaway
        return SafetyMonitor(margin=np.deg2rad(5.0), growth=1.01, n_growing=1, floor=0.0)
    return CONTROL.safety.monitor()


def _both(theta, monitor, seed, feedforward=None):
    """The compiled and the Python rollout from the same arm state; their arms and controllers."""
    arms = (SimulatedArm(), PythonLoopArm())
    for arm in arms:  # a first rollout, so that seed=None continues a used noise stream
        rollout(arm, PIDFF(CONTROL.manual.array(), arm.dt), HIT, monitor=CONTROL.safety.monitor(), seed=9)
    controllers = (PIDFF(theta, HIT.dt), PIDFF(theta, HIT.dt))
    traces = [
        rollout(a, c, HIT, adapted, copy.deepcopy(monitor), seed, feedforward)
        for a, c in zip(arms, controllers, strict=True)
    ]
    return traces, arms, controllers


@pytest.mark.parametrize(
    ("theta_case", "monitor_case", "seed", "with_feedforward", "status"),
    [
        ("manual", "default", 0, False, Status.OK),
        ("random", "default", None, True, Status.OK),
        ("flipped", "margin", 3, False, Status.ABORTED),
        ("huge_kp", "growing", 3, False, Status.ABORTED),
    ],
)
def test_the_compiled_rollout_equals_the_python_loop(
    theta_case, monitor_case, seed, with_feedforward, status
):
    ff = np.random.default_rng(1).normal(0.0, 0.2, (HIT.t.size, 4)) if with_feedforward else None
    (compiled, python), arms, controllers = _both(_theta(theta_case), _monitor(monitor_case), seed, ff)
    assert compiled.status is status
    for f in fields(compiled):
        a, b = getattr(compiled, f.name), getattr(python, f.name)
        if isinstance(a, np.ndarray):
            assert a.shape == b.shape and np.array_equal(a, b, equal_nan=True), f.name
        else:
            assert a == b, f.name
    assert np.array_equal(controllers[0].integral, controllers[1].integral)
    assert arms[0].data.time == arms[1].data.time  # the abort's vent included
    after = [arm.step(arm.p_max) for arm in arms]  # the arm's state and noise stream carry on alike
    assert np.array_equal(after[0].q, after[1].q) and np.array_equal(after[0].p, after[1].p)


def test_a_diverging_arm_raises_the_arms_fault_in_both_loops():
    messages = []
    for arm in (SimulatedArm(), PythonLoopArm()):
        arm._plant["sonic_conductance"] = np.inf  # the chamber pressures become non-finite at once
        with pytest.raises(RobotFault, match="diverged") as raised:
            rollout(arm, PIDFF(CONTROL.manual.array(), arm.dt), HIT, monitor=CONTROL.safety.monitor(), seed=0)
        with pytest.raises(RobotFault) as again:
            arm.step(arm.p_min)
        messages.append((str(raised.value), str(again.value)))
    assert messages[0] == messages[1]


def test_only_a_plain_simulated_arm_with_the_adapted_map_runs_compiled():
    assert runs_compiled(SimulatedArm(), adapted)
    assert not runs_compiled(SimulatedArm(), symmetric)
    assert not runs_compiled(SimulatedArm(log_physics=True), adapted)
    assert not runs_compiled(PythonLoopArm(), adapted)
