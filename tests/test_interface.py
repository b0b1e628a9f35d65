"""Behavior every Robot must show (reset, step, vent, limits), on the simulated arm and the toy arm.

These exercise what the ``Robot`` protocol promises, not only that the attributes exist.
"""

from collections.abc import Callable

import numpy as np
import pytest
from toy_robot import ToyArm

from pamarm.robot.interface import N_DOF, N_MUSCLES, Observation, Robot
from pamarm.robot.sim import SimulatedArm

ROBOTS: dict[str, Callable[[], Robot]] = {"simulated": SimulatedArm, "toy": ToyArm}


@pytest.fixture(params=sorted(ROBOTS))
def robot(request: pytest.FixtureRequest) -> Robot:
    return ROBOTS[request.param]()


def check_observation(obs: Observation, robot: Robot) -> None:
    assert obs.q.shape == (N_DOF,) and obs.dq.shape == (N_DOF,)
    assert obs.p.shape == (N_MUSCLES,) and obs.p_des.shape == (N_MUSCLES,)
    assert obs.clipped.shape == (N_MUSCLES,) and obs.clipped.dtype == bool
    for name in ("q", "dq", "p", "p_des"):
        assert np.all(np.isfinite(getattr(obs, name))), name
    assert np.all((obs.p_des >= robot.p_min) & (obs.p_des <= robot.p_max))


def test_limits_are_per_joint_and_per_muscle_and_ordered(robot: Robot) -> None:
    assert robot.dt > 0.0
    assert robot.q_min.shape == robot.q_max.shape == (N_DOF,) and np.all(robot.q_min < robot.q_max)
    assert robot.p_min.shape == robot.p_max.shape == (N_MUSCLES,) and np.all(robot.p_min < robot.p_max)
    assert np.all(robot.q_max <= np.pi) and np.all(robot.p_max <= 10.0)  # rad and bar, not deg or Pa


def test_reset_puts_the_arm_at_rest_at_q0_with_minimum_pressures(robot: Robot) -> None:
    q0 = np.array([0.2, -0.3, 0.1, 0.0])
    obs = robot.reset(seed=3, q0=q0)
    check_observation(obs, robot)
    assert obs.t == 0.0
    np.testing.assert_allclose(obs.q, q0, atol=np.radians(0.1))  # within an encoder count
    np.testing.assert_array_equal(obs.dq, np.zeros(N_DOF))
    np.testing.assert_array_equal(obs.p_des, robot.p_min)
    np.testing.assert_allclose(obs.p, robot.p_min, atol=0.1)
    assert not obs.clipped.any()


def test_step_advances_one_period_and_clips_and_flags_out_of_range_commands(robot: Robot) -> None:
    robot.reset(seed=0)
    p = (robot.p_min + robot.p_max) / 2
    p[1], p[6] = robot.p_max[1] + 5.0, robot.p_min[6] - 1.0
    obs = robot.step(p)
    check_observation(obs, robot)
    assert obs.t == pytest.approx(robot.dt)
    assert obs.clipped.tolist() == [False, True, False, False, False, False, True, False]
    assert obs.p_des[1] == robot.p_max[1] and obs.p_des[6] == robot.p_min[6]
    assert robot.step(p).t == pytest.approx(2 * robot.dt)


def test_a_high_agonist_pressure_raises_the_joint(robot: Robot) -> None:
    robot.reset(seed=0)
    p = robot.p_min.copy()
    p[4] = robot.p_max[4]  # DoF3's agonist
    for _ in range(round(0.5 / robot.dt)):
        obs = robot.step(p)
    assert obs.q[2] > np.radians(5.0)


def test_vent_commands_minimum_pressures_and_drives_the_chambers_there(robot: Robot) -> None:
    robot.reset(seed=0)
    for _ in range(20):
        robot.step(robot.p_max)
    for _ in range(round(1.5 / robot.dt)):
        obs = robot.vent()
    np.testing.assert_array_equal(obs.p_des, robot.p_min)
    np.testing.assert_allclose(obs.p, robot.p_min, atol=0.1)
