"""Rollout aborts and the safety monitor on the default simulated arm (unstable gains on the hit)."""

import numpy as np
import pytest

from pamarm.control.cocontraction import adapted
from pamarm.control.controller import KD, KI, KP, PIDFF
from pamarm.control.params import load_control_config
from pamarm.control.rollout import SafetyMonitor, rollout
from pamarm.control.trace import Status
from pamarm.robot.interface import Observation
from pamarm.robot.sim import SimulatedArm

CONTROL = load_control_config()


class VentSpy(SimulatedArm):
    """The default arm, recording when :meth:`vent` is called (simulated time, s)."""

    def __init__(self) -> None:
        super().__init__(log_physics=True)
        self.vented_at: list[float] = []

    def vent(self) -> Observation:
        self.vented_at.append(float(self.data.time))
        return super().vent()


def flipped_sign(theta: np.ndarray) -> np.ndarray:
    theta[:, [KP, KD, KI]] *= -1.0
    return theta


def huge_kp(theta: np.ndarray) -> np.ndarray:
    theta[:, KP] = 100.0  # ten times θ_lim's upper end
    return theta


@pytest.mark.parametrize("unstable", [flipped_sign, huge_kp])
def test_unstable_gains_on_the_hit_abort_vent_and_leave_the_joints_inside_their_limits(unstable):
    # The default 5 deg margin lets these instabilities run (the pretensioned muscles bound them,
    # ssec:pid, see the next test); a 30 deg margin makes the monitor stop them.
    arm = VentSpy()
    theta = unstable(CONTROL.manual.array())
    hit = CONTROL.hitting.reference(arm.dt)
    trace = rollout(arm, PIDFF(theta, hit.dt), hit, adapted, SafetyMonitor(margin=np.deg2rad(30.0)))
    assert trace.status is Status.ABORTED and "safety margin" in trace.reason
    assert trace.t.size < hit.t.size
    assert arm.vented_at == [pytest.approx(trace.t[-1] + arm.dt)]  # right after the last tick

    p_abort = arm.physics_log().p[-arm.n_substeps - 1]
    for _ in range(round(1.0 / arm.dt)):
        arm.vent()
    log = arm.physics_log()
    after = log.after(arm.vented_at[0]).p
    assert np.all(after <= p_abort + 0.05)  # no muscle refills after the abort
    high = p_abort - arm.p_min > 0.2
    assert high.any()
    assert np.all((after[-1] - arm.p_min)[high] < 0.5 * (p_abort - arm.p_min)[high])
    assert np.all(after[-1] - arm.p_min < 0.25)
    assert np.all(np.abs(log.q) < arm.q_max)


def test_flipped_sign_with_the_default_monitor_is_a_bounded_instability():
    arm = SimulatedArm(log_physics=True)
    theta = flipped_sign(CONTROL.manual.array())
    hit = CONTROL.hitting.reference(arm.dt)
    trace = rollout(arm, PIDFF(theta, arm.dt), hit, adapted, CONTROL.safety.monitor())
    assert trace.status is Status.OK
    q = arm.physics_log().q
    assert np.abs(q).max() > np.deg2rad(55.0)  # driven far out ...
    assert np.all(np.abs(q) < arm.q_max - np.deg2rad(5.0))  # ... but decelerated before the limit
