"""Batched rollouts: the same traces in-process and on two spawned worker processes."""

import functools

import numpy as np
import pytest

from pamarm.control.batch import BatchRollout
from pamarm.control.params import load_control_config
from pamarm.control.trajectories import sine
from pamarm.robot.sim import SimulatedArm


def test_batched_rollouts_on_spawned_workers_equal_in_process_rollouts() -> None:
    cfg = load_control_config()
    ref = sine(0.5, np.radians([10.0] * 4), np.zeros(4), duration=0.5, dt=SimulatedArm().dt)
    theta = cfg.manual.array()
    thetas = [theta, theta * np.array([1.5, 1, 1, 1, 1, 1, 1]), theta]
    seeds = [0, 1, 2]
    factory = functools.partial(SimulatedArm, None)
    with BatchRollout(factory, ref, workers=1) as local:
        expected = local.run(thetas, seeds)
        again = local.run(thetas[::-1], seeds[::-1])[::-1]  # one robot reused, seeds restart its noise
    with BatchRollout(factory, ref, workers=2, start_method="spawn") as pool:
        got = pool.run(thetas, seeds)
    for a, b, c in zip(expected, got, again, strict=True):
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.p, b.p)
        np.testing.assert_array_equal(a.p, c.p)
    assert not np.array_equal(expected[0].p, expected[2].p)  # a different seed, different noise


def test_unknown_start_method_is_refused() -> None:
    ref = sine(0.5, np.radians([10.0] * 4), np.zeros(4), duration=0.1, dt=0.01)
    with pytest.raises(ValueError, match="start_method must be one of"):
        BatchRollout(functools.partial(SimulatedArm, None), ref, workers=2, start_method="teleport")
