"""Rollout and safety monitor, on toy robots that implement the Robot protocol."""

import numpy as np
import pytest
from toy_robot import ScriptedArm, ToyArm

from pamarm.control.cocontraction import adapted, symmetric
from pamarm.control.controller import PIDFF
from pamarm.control.params import ControlConfig
from pamarm.control.rollout import rollout
from pamarm.control.safety import SafetyConfig, SafetyMonitor
from pamarm.control.trace import Status
from pamarm.control.trajectories import Reference, sine
from pamarm.learning.losses import rmse_deg
from pamarm.robot.interface import Robot

DT = 0.01


def still(duration: float, angle_deg: float = 0.0) -> Reference:
    return sine(0.1, np.zeros(4), np.full(4, np.deg2rad(angle_deg)), duration, DT)


def oscillation(amplitude, frequency: float):
    """Motion ``amplitude(t) * sin(2π f t)`` on every DoF, angles in deg."""

    def motion(t: float) -> tuple[np.ndarray, np.ndarray]:
        w = 2 * np.pi * frequency
        return np.full(4, np.deg2rad(amplitude(t) * np.sin(w * t))), np.full(4, np.deg2rad(amplitude(t) * w))

    return motion


def test_toy_robots_implement_the_protocol():
    assert isinstance(ToyArm(), Robot) and isinstance(
        ScriptedArm(lambda t: (np.zeros(4), np.zeros(4))), Robot
    )


def test_rollout_tracks_a_slow_sine_and_records_every_tick():
    ref = sine(0.1, np.deg2rad([30.0, 25.0, 30.0, 30.0]), np.zeros(4), 10.0, DT)
    robot = ToyArm()
    theta = ControlConfig().manual.array()
    trace = rollout(robot, PIDFF(theta, DT), ref)
    n = ref.t.size
    assert trace.status is Status.OK and trace.reason == "" and not trace.aborted
    for name, cols in (("q", 4), ("dq", 4), ("u_raw", 4), ("u", 4), ("p_des", 8), ("p", 8)):
        assert getattr(trace, name).shape == (n, cols)
    np.testing.assert_array_equal(trace.t, ref.t)
    np.testing.assert_array_equal(trace.q_des, ref.q)
    np.testing.assert_array_equal(trace.ddq_des, ref.ddq)
    np.testing.assert_allclose(trace.q[0], ref.q[0])  # reset to the reference's start
    np.testing.assert_array_equal(trace.u, np.clip(trace.u_raw, -1.0, 1.0))
    for k in (0, 17, n - 1):
        np.testing.assert_array_equal(
            trace.p_des[k], adapted(trace.u[k], theta[:, 6], robot.p_min, robot.p_max)
        )
    # The toy's pressures follow commands instantly: the measured p of row k is the command of row k-1.
    np.testing.assert_array_equal(trace.p[1:], trace.p_des[:-1])
    np.testing.assert_array_equal(trace.p[0], robot.p_min)
    assert np.all(trace.p_des >= robot.p_min) and np.all(trace.p_des <= robot.p_max)
    assert np.all(rmse_deg(trace) < 3.0)
    assert robot.vented == 0


def test_symmetric_map_is_selectable():
    cfg = ControlConfig()
    robot = ToyArm()
    theta = cfg.slow_tracking.pid.array()
    ref = cfg.slow_tracking.references(DT)["ramp_10s"]
    trace = rollout(robot, PIDFF(theta, DT), ref, cocontraction=symmetric)
    assert trace.status is Status.OK
    for k in (0, 400, 900):
        np.testing.assert_array_equal(
            trace.p_des[k], symmetric(trace.u[k], theta[:, 6], robot.p_min, robot.p_max)
        )


def test_clipping_keeps_pressures_inside_limits_for_huge_gains():
    theta = np.tile([1e6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5], (4, 1))
    robot = ToyArm(gain=0.3)
    trace = rollout(robot, PIDFF(theta, DT), still(2.0, 10.0))
    assert np.abs(trace.u_raw).max() > 1e3
    assert np.all(np.abs(trace.u) <= 1.0)
    assert np.all(trace.p_des >= robot.p_min) and np.all(trace.p_des <= robot.p_max)


def test_dt_mismatch_is_refused():
    with pytest.raises(ValueError, match="dt"):
        rollout(ToyArm(), PIDFF(np.zeros((4, 7)), 0.02), still(1.0))


@pytest.mark.parametrize("frequency", [0.7, 2.0, 3.3, 5.0])
def test_steady_bounded_oscillation_runs_to_the_end(frequency):
    robot = ScriptedArm(oscillation(lambda t: 60.0, frequency))
    trace = rollout(robot, PIDFF(np.zeros((4, 7)), DT), still(8.0))
    assert trace.status is Status.OK, trace.reason
    assert trace.t.size == 801 and robot.vented == 0


def test_limit_cycle_building_up_inside_the_limits_runs_to_the_end():
    robot = ScriptedArm(oscillation(lambda t: 50.0 / (1.0 + 49.0 * np.exp(-2.0 * t)), 3.0))
    trace = rollout(robot, PIDFF(np.zeros((4, 7)), DT), still(8.0))
    assert trace.status is Status.OK, trace.reason


def test_closed_loop_bounded_instability_is_not_aborted():
    """High gain, delayed feedback, saturated u: a limit cycle of tens of degrees (ssec:pid)."""
    theta = np.tile([10.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5], (4, 1))
    trace = rollout(ToyArm(delay=3, zeta=0.2, gain=0.4), PIDFF(theta, DT), still(10.0, 5.0))
    assert trace.status is Status.OK, trace.reason
    assert np.rad2deg(np.abs(trace.q_des[-300:] - trace.q[-300:]).max()) > 20.0


def test_exponentially_growing_oscillation_is_aborted_before_the_margin():
    # Amplitude doubles every 0.5 s: 80 deg (the margin) would be reached at t = 3.16 s.
    robot = ScriptedArm(oscillation(lambda t: 2.0 ** (2.0 * t), 3.0))
    ref = still(8.0)
    trace = rollout(robot, PIDFF(np.zeros((4, 7)), DT), ref)
    assert trace.status is Status.ABORTED
    assert "growing" in trace.reason
    assert robot.vented == 1
    assert trace.t.size < ref.t.size and trace.t[-1] < 3.16
    assert np.all(np.abs(np.rad2deg(trace.q)) < 80.0)
    for name in ("q", "dq", "q_des", "u_raw", "u", "p_des", "p"):
        assert getattr(trace, name).shape[0] == trace.t.size
        assert np.isfinite(getattr(trace, name)).all()


def test_runaway_past_the_margin_is_aborted():
    robot = ScriptedArm(lambda t: (np.array([0.0, np.deg2rad(-41.0 * t), 0.0, 0.0]), np.zeros(4)))
    trace = rollout(robot, PIDFF(np.zeros((4, 7)), DT), still(5.0))
    assert trace.status is Status.ABORTED and robot.vented == 1
    assert "DoF2 at" in trace.reason and "safety margin" in trace.reason
    # -41 deg/s crosses -80 deg at t = 1.951 s, seen at 1.96 s; the trace ends on the tick before.
    assert "t=1.960 s" in trace.reason
    assert trace.t[-1] == pytest.approx(1.95)


def test_non_finite_observation_is_aborted():
    robot = ScriptedArm(lambda t: (np.array([0.0, 0.0, np.nan if t >= 1.0 else 0.0, 0.0]), np.zeros(4)))
    trace = rollout(robot, PIDFF(np.zeros((4, 7)), DT), still(3.0))
    assert trace.status is Status.ABORTED and "non-finite q at DoF3" in trace.reason
    assert robot.vented == 1
    assert trace.t.size == 100 and np.isfinite(trace.q).all()


def test_margin_is_configurable():
    robot = ScriptedArm(lambda t: (np.full(4, np.deg2rad(70.0)), np.zeros(4)))
    assert rollout(robot, PIDFF(np.zeros((4, 7)), DT), still(1.0)).status is Status.OK
    monitor = SafetyMonitor(margin=np.deg2rad(20.0))
    trace = rollout(robot, PIDFF(np.zeros((4, 7)), DT), still(1.0), monitor=monitor)
    assert trace.status is Status.ABORTED and trace.t.size == 0


def test_hitting_trajectory_is_not_aborted_on_the_toy_arm():
    cfg = ControlConfig()
    trace = rollout(
        ToyArm(), PIDFF(cfg.manual.array(), DT), cfg.hitting.reference(DT), monitor=cfg.safety.monitor()
    )
    assert trace.status is Status.OK, trace.reason


def test_monitor_settings_are_validated():
    with pytest.raises(ValueError, match="growth > 1"):
        SafetyMonitor(growth=1.0)


def test_rollout_passes_its_seed_to_the_robots_reset():
    robot = ToyArm()
    for seed in (7, None, 0):
        rollout(robot, PIDFF(np.zeros((4, 7)), DT), still(0.1), seed=seed)
    assert robot.seeds == [None, 7, None, 0]  # construction, then one reset per rollout


def test_monitor_defaults_are_the_configured_ones():
    cfg, monitor = SafetyConfig(), SafetyMonitor()
    assert monitor.margin == pytest.approx(np.deg2rad(cfg.margin_deg))
    assert monitor.floor == pytest.approx(np.deg2rad(cfg.floor_deg))
    assert (monitor.window, monitor.growth, monitor.n_growing) == (cfg.window_s, cfg.growth, cfg.n_growing)
    settings = ("margin", "window", "growth", "n_growing", "floor")
    assert [getattr(cfg.monitor(), k) for k in settings] == [getattr(monitor, k) for k in settings]
