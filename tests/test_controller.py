"""PID + feedforward controller (eq:compfb, eq:compff) and the control configuration."""

import dataclasses
import tomllib

import numpy as np
import pytest

from pamarm.config import DEFAULTS, ConfigError, from_dict, to_dict
from pamarm.control.controller import PIDFF, THETA_NAMES, check_theta, control_law
from pamarm.control.params import ControlConfig, load_control_config

DT = 0.01
THETA = np.tile([2.0, 0.1, 5.0, 0.5, 0.02, 0.001, 0.5], (4, 1))
Z = np.zeros(4)


def test_hand_computed_step():
    ctrl = PIDFF(THETA, DT)
    q = np.array([0.1, 0.0, 0.3, 0.0])
    dq = np.array([0.5, 0.0, 0.0, 0.0])
    q_des = np.array([0.2, 0.0, 0.2, 0.0])
    dq_des = np.array([1.0, 0.0, 0.0, 0.0])
    ddq_des = np.array([10.0, 0.0, 0.0, 0.0])
    # DoF0: e = 0.1, de = 0.5, I = 0.01 * 0.1:
    #   2*0.1 + 0.1*0.5 + 5*0.001 + 0.5*0.2 + 0.02*1 + 0.001*10 = 0.385
    # DoF2: e = -0.1, I = -0.001: -0.2 - 0.005 + 0.5*0.2 = -0.105
    u = ctrl(q, dq, q_des, dq_des, ddq_des)
    np.testing.assert_allclose(u, [0.385, 0.0, -0.105, 0.0], atol=1e-12)
    np.testing.assert_allclose(ctrl.integral, [0.001, 0.0, -0.001, 0.0], atol=1e-15)
    # Second tick, same inputs: the integral (right-rectangle rule) has doubled.
    u = ctrl(q, dq, q_des, dq_des, ddq_des)
    np.testing.assert_allclose(u, [0.39, 0.0, -0.11, 0.0], atol=1e-12)


def test_positive_gains_push_towards_the_reference():
    ctrl = PIDFF(np.tile([1.0, 0.1, 1.0, 0.0, 0.0, 0.0, 0.5], (4, 1)), DT)
    u = ctrl(np.array([-0.1, 0.1, 0.0, 0.0]), np.array([0.0, 0.0, -1.0, 1.0]), Z, Z, Z)
    assert u[0] > 0 and u[1] < 0 and u[2] > 0 and u[3] < 0


def test_control_law_is_the_sum_of_feedback_and_feedforward():
    rng = np.random.default_rng(1)
    theta = rng.uniform(0.0, 1.0, (4, 7))
    e, de, ie, qd, dqd, ddqd = rng.normal(size=(6, 4))
    expected = (theta[:, :6] * np.stack([e, de, ie, qd, dqd, ddqd], axis=1)).sum(axis=1)
    np.testing.assert_allclose(control_law(theta, e, de, ie, qd, dqd, ddqd), expected)


def test_integral_accumulates_and_reset_clears_it():
    theta = np.zeros((4, 7))
    theta[:, 2] = 10.0
    ctrl = PIDFF(theta, DT)
    q_des = np.array([0.05, -0.05, 0.0, 0.02])
    for k in range(1, 4):
        u = ctrl(Z, Z, q_des, Z, Z)
        np.testing.assert_allclose(u, 10.0 * k * DT * q_des, atol=1e-15)
    ctrl.reset()
    np.testing.assert_array_equal(ctrl.integral, Z)
    np.testing.assert_allclose(ctrl(Z, Z, q_des, Z, Z), 10.0 * DT * q_des, atol=1e-15)


def test_anti_windup_freezes_integral_when_saturated_towards_the_error():
    ctrl = PIDFF(THETA, DT)
    q_des = np.array([1.0, -1.0, 0.0, 0.0])
    for _ in range(100):
        u = ctrl(Z, Z, q_des, Z, Z)
    # DoF0: 2*1 + 0.5*1 = 2.5 > 1 in the error's direction: no integration at all.
    np.testing.assert_array_equal(ctrl.integral[:2], [0.0, 0.0])
    np.testing.assert_allclose(u[:2], [2.5, -2.5])
    # As soon as the error reverses, the integral is not wound up: the output follows immediately.
    u = ctrl(np.array([1.1, -1.1, 0.0, 0.0]), Z, q_des, Z, Z)
    np.testing.assert_allclose(u[:2], [2 * -0.1 + 5 * DT * -0.1 + 0.5, -(2 * -0.1 + 5 * DT * -0.1 + 0.5)])


def test_anti_windup_keeps_integrating_when_that_desaturates():
    theta = np.tile([1.0, 0.0, 10.0, 0.0, 0.0, 0.0, 0.5], (4, 1))
    ctrl = PIDFF(theta, DT)
    ctrl.integral = np.full(4, 0.5)  # ki * I = 5: saturated upwards
    u = ctrl(np.full(4, 0.1), Z, Z, Z, Z)  # error -0.1 pushes down
    np.testing.assert_allclose(ctrl.integral, 0.5 - DT * 0.1)
    np.testing.assert_allclose(u, -0.1 + 10.0 * (0.5 - DT * 0.1))


def test_anti_windup_integrates_normally_below_saturation():
    ctrl = PIDFF(THETA, DT)
    ctrl(np.full(4, -0.1), Z, Z, Z, Z)
    np.testing.assert_allclose(ctrl.integral, DT * 0.1)


def test_theta_is_validated():
    with pytest.raises(ValueError, match="shape"):
        PIDFF(np.zeros((4, 6)), DT)
    bad = THETA.copy()
    bad[2, 1] = np.nan
    with pytest.raises(ValueError, match="DoF3 kd"):
        check_theta(bad)
    bad = THETA.copy()
    bad[3, 6] = 1.5
    with pytest.raises(ValueError, match=r"p0 .* DoF4 got"):
        check_theta(bad)
    with pytest.raises(ValueError, match="dt"):
        PIDFF(THETA, 0.0)


def test_p0_comes_from_theta():
    np.testing.assert_array_equal(PIDFF(THETA, DT).p0, THETA[:, 6])


# --- configuration (pamarm/control/params.py, pamarm/configs/control.toml) ---


def test_config_file_loads_and_matches_the_defaults():
    cfg = load_control_config()
    assert cfg == ControlConfig()
    assert cfg.manual.array().shape == (4, 7)
    lower, upper = cfg.bounds.arrays()
    assert np.all(lower <= upper)
    assert np.all(lower >= 0.0)
    np.testing.assert_allclose(upper[0], [10.0, 0.5, 30.0, 1.5, 0.4, 0.02, 1.0])
    assert THETA_NAMES == ("kp", "kd", "ki", "kpos", "kvel", "kacc", "p0")
    check_theta(cfg.manual.array())
    check_theta(cfg.slow_tracking.pid.array())
    assert set(cfg.slow_tracking.references(DT)) == {"sine_0.05Hz", "sine_0.1Hz", "ramp_20s", "ramp_10s"}


def test_out_of_range_value_in_toml_is_refused(tmp_path):
    path = tmp_path / "control.toml"
    path.write_text("[manual]\np0 = [0.5, 1.5, 0.5, 0.5]\n")
    with pytest.raises(ConfigError, match=r"manual\.p0\[1\]: allowed range \[0\.0, 1\.0\] 1, got 1\.5"):
        load_control_config(path)
    path.write_text("[bounds.upper]\nkd = [0.5, -0.1, 0.5, 0.5]\n")
    with pytest.raises(
        ConfigError, match=r"bounds\.upper\.kd\[1\]: allowed range \[0\.0, 10\.0\] s/rad, got -0\.1"
    ):
        load_control_config(path)
    path.write_text("[hitting]\nend_deg = [20.0, 40.0, 75.0, 30.0]\n")
    with pytest.raises(
        ConfigError, match=r"hitting\.end_deg\[2\]: allowed range \[-60\.0, 60\.0\] deg, got 75\.0"
    ):
        load_control_config(path)


def test_inconsistent_tables_are_refused():
    with pytest.raises(
        ConfigError, match=r"bounds\.lower\.kp\[0\] = 20\.0 exceeds bounds\.upper\.kp\[0\] = 10\.0"
    ):
        from_dict(ControlConfig, {"bounds": {"lower": {"kp": [20.0, 0.0, 0.0, 0.0]}}})
    with pytest.raises(ConfigError, match="t_hit \\+ hit_duration <= t_return"):
        from_dict(ControlConfig, {"hitting": {"hit_duration": 1.0}})
    with pytest.raises(ConfigError, match="unknown key"):
        from_dict(ControlConfig, {"manual": {"kq": [0.0] * 4}})


def test_safety_config_builds_a_monitor_in_rad():
    cfg = dataclasses.replace(ControlConfig().safety, margin_deg=10.0)
    monitor = cfg.monitor()
    assert monitor.margin == pytest.approx(np.deg2rad(10.0))
    assert monitor.floor == pytest.approx(np.deg2rad(3.0))


def test_packaged_control_toml_holds_exactly_the_dataclass_defaults():
    """Every key of ControlConfig is in the packaged file with its default value, and nothing else:
    the file and the dataclasses cannot drift apart."""
    with (DEFAULTS / "control.toml").open("rb") as fh:
        packaged = tomllib.load(fh)
    assert packaged == to_dict(ControlConfig())
