"""Slow tracking (``pamarm track``), the p0 sweep (``pamarm sweep-p0``) and aborts, on the default arm."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from pamarm.control.cocontraction import adapted
from pamarm.control.controller import KD, KI, KP, PIDFF
from pamarm.control.params import load_control_config
from pamarm.control.rollout import SafetyMonitor, rollout
from pamarm.control.trace import Status
from pamarm.experiments.slow_tracking import run_track, select_references, summarize, track
from pamarm.experiments.sweep_p0 import grid, run_sweep_p0, sweep
from pamarm.robot.arm_config import load_arm_config
from pamarm.robot.interface import Observation
from pamarm.robot.sim import SimulatedArm

CONTROL = load_control_config()
SLOW = CONTROL.slow_tracking
DT = 0.01  # s, the default arm's control period


def test_select_references_gives_the_paper_cases_and_refuses_options_that_do_not_apply():
    assert list(select_references(SLOW, DT)) == ["sine_0.05Hz", "sine_0.1Hz", "ramp_20s", "ramp_10s"]
    assert list(select_references(SLOW, DT, "sine")) == ["sine_0.05Hz", "sine_0.1Hz"]
    assert list(select_references(SLOW, DT, "ramp")) == ["ramp_20s", "ramp_10s"]
    (one,) = select_references(SLOW, DT, "ramp", duration=6.0).values()
    assert one.duration == pytest.approx(6.0)
    for kwargs in ({"frequency": 0.1}, {"duration": 5.0}):
        with pytest.raises(ValueError, match="need --reference"):
            select_references(SLOW, DT, **kwargs)
    with pytest.raises(ValueError, match="sine only"):
        select_references(SLOW, DT, "ramp", frequency=0.1)
    with pytest.raises(ValueError, match="sine_frequencies"):
        select_references(SLOW, DT, "sine", frequency=-1.0)
    assert [ref.dt for ref in select_references(SLOW, 0.005).values()] == pytest.approx([0.005] * 4)


def test_track_follows_a_short_sine_and_ramp_and_reports_the_worst_case():
    arm = SimulatedArm()
    refs = select_references(SLOW, arm.dt, "sine", frequency=0.1, duration=4.0)
    refs |= select_references(SLOW, arm.dt, "ramp", duration=4.0)
    traces = {name: track(arm, ref, SLOW.pid.array(), CONTROL.safety.monitor()) for name, ref in refs.items()}
    result = summarize(traces)
    assert set(result["cases"]) == {"sine_0.1Hz", "ramp_4s"}
    for case in result["cases"].values():
        assert case["status"] == "ok"
        assert np.all(np.isfinite(case["rmse_deg"])) and np.all(case["rmse_deg"] < 10.0)
    per_case = np.array([case["rmse_deg"] for case in result["cases"].values()])
    np.testing.assert_array_equal(result["rmse_deg"], per_case.max(axis=0))
    assert result["max_error_deg"].shape == (4,) and len(result["worst_case"]) == 4


def test_sweep_on_a_three_point_grid_returns_one_rmse_per_dof_and_point():
    p0 = grid(3)
    np.testing.assert_allclose(p0, [0.05, 0.5, 0.95])
    arm = SimulatedArm()
    hit, monitor = CONTROL.hitting.reference(arm.dt), CONTROL.safety.monitor()
    s = sweep(arm, CONTROL.manual.array(), hit, p0, monitor)
    assert s.rmse_deg.shape == (3, 4) and np.all(np.isfinite(s.rmse_deg))
    assert s.status == [Status.OK] * 3
    summary = s.summary()
    assert len(summary["argmin_p0"]) == 4 and len(summary["interior"]) == 4
    assert np.array(summary["rmse_deg"]).shape == (3, 4)
    # Both ends leave almost no authority (eq:dpcorr) and DoF2-4 slack at 0.05: the middle wins.
    assert summary["n_interior"] == 4
    with pytest.raises(ValueError, match="at least 3"):
        grid(2)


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


def test_track_and_sweep_take_the_control_period_from_the_robot(tmp_path: Path) -> None:
    config = load_arm_config()
    physics = dataclasses.replace(config.physics, control_period=0.005)
    arm = SimulatedArm(dataclasses.replace(config, physics=physics))
    assert arm.dt == 0.005
    tracked = run_track(arm, out_dir=tmp_path, kind="sine", frequency=0.1, duration=2.0, seed=0)
    (case,) = tracked["cases"].values()
    assert case["status"] == "ok" and case["duration_s"] == pytest.approx(2.0)
    assert np.all(np.asarray(tracked["rmse_deg"]) < 10.0)
    swept = run_sweep_p0(arm, out_dir=tmp_path, points=3, seed=0)
    assert swept["status"] == ["ok"] * 3 and np.asarray(swept["rmse_deg"]).shape == (3, 4)
    assert Path(tracked["figure"]).is_file() and Path(swept["figure"]).is_file()
