"""Losses eq:lp, eq:lv, eq:la per DoF, their weighting and the tuning scalar."""

import dataclasses

import numpy as np
import pytest

from pamarm.control.trace import Status, Trace
from pamarm.learning.losses import (
    Losses,
    action_loss,
    losses,
    max_error_deg,
    position_loss,
    rmse_deg,
    tuning_loss,
    velocity_loss,
    weighted,
)


def make_trace() -> Trace:
    """Three samples with hand-picked errors (q_des = dq_des = 0)."""
    q = np.array([[0.1, 0.0, -0.2, 0.0], [0.1, 0.0, 0.2, 0.3], [-0.1, 0.0, 0.2, 0.0]])
    dq = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 2.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 3.0]])
    u_raw = np.array([[1.5, -0.5, 0.0, -3.0], [0.5, 1.0, -1.2, 0.0], [2.0, 0.0, 0.0, 0.0]])
    z4, z8 = np.zeros((3, 4)), np.zeros((3, 8))
    return Trace(
        t=np.arange(3) * 0.01,
        q=q,
        dq=dq,
        q_des=z4,
        dq_des=z4,
        ddq_des=z4,
        u_raw=u_raw,
        u=np.clip(u_raw, -1.0, 1.0),
        p_des=z8,
        p=z8,
    )


def test_hand_computed_losses():
    trace = make_trace()
    np.testing.assert_allclose(position_loss(trace), [0.01, 0.0, 0.04, 0.03], atol=1e-15)
    np.testing.assert_allclose(velocity_loss(trace), [2.0 / 3.0, 4.0 / 3.0, 0.0, 3.0])
    # |u_raw| - 1 beyond 1: DoF0 0.5 and 1.0, DoF2 0.2, DoF3 2.0.
    np.testing.assert_allclose(action_loss(trace), [0.5, 0.0, 0.2 / 3.0, 2.0 / 3.0])
    both = losses(trace)
    np.testing.assert_array_equal(both.pos, position_loss(trace))
    np.testing.assert_array_equal(both.vel, velocity_loss(trace))
    np.testing.assert_array_equal(both.act, action_loss(trace))


def test_action_loss_uses_the_unclipped_output():
    trace = make_trace()
    assert np.all(np.abs(trace.u) <= 1.0)
    assert action_loss(trace)[0] > 0.0


def test_losses_are_means_so_they_do_not_depend_on_duration():
    trace = make_trace()
    doubled = Trace(
        **{
            f.name: np.concatenate([getattr(trace, f.name)] * 2)
            for f in dataclasses.fields(Trace)
            if f.name not in ("status", "reason")
        }
    )
    a, b = losses(trace), losses(doubled)
    for name in ("pos", "vel", "act"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name))


def test_aborted_trace_losses_cover_the_part_that_ran():
    trace = dataclasses.replace(make_trace(), status=Status.ABORTED, reason="test")
    np.testing.assert_allclose(position_loss(trace), [0.01, 0.0, 0.04, 0.03], atol=1e-15)
    empty = Trace(
        **{
            f: np.zeros((0, 8 if f in ("p", "p_des") else 4))
            for f in ("q", "dq", "q_des", "dq_des", "ddq_des", "u_raw", "u", "p_des", "p")
        },
        t=np.zeros(0),
        status=Status.ABORTED,
        reason="at once",
    )
    with pytest.raises(ValueError, match="empty trace"):
        losses(empty)


def test_weighted_and_tuning_loss():
    ls = Losses(
        pos=np.array([1.0, 2.0, 3.0, 4.0]), vel=np.array([10.0, 20.0, 30.0, 40.0]), act=np.full(4, 0.5)
    )
    per_dof = weighted(ls, w_pos=1.0, w_vel=0.1, w_act=2.0)
    np.testing.assert_allclose(per_dof, [3.0, 5.0, 7.0, 9.0])
    assert tuning_loss(ls, 2, 1.0, 0.1, 2.0) == pytest.approx(7.0)  # default: the tuned DoF only
    assert tuning_loss(ls, 2, 1.0, 0.1, 2.0, include=range(4)) == pytest.approx(24.0)
    assert tuning_loss(ls, 0, 1.0, 0.1, 2.0, include=[0, 3]) == pytest.approx(12.0)
    with pytest.raises(ValueError, match="DoF indices"):
        tuning_loss(ls, 4, 1.0, 0.1, 2.0)
    with pytest.raises(ValueError, match="DoF indices"):
        tuning_loss(ls, 0, 1.0, 0.1, 2.0, include=[])


def test_rmse_and_max_error_in_degrees():
    trace = make_trace()
    np.testing.assert_allclose(rmse_deg(trace), np.rad2deg(np.sqrt([0.01, 0.0, 0.04, 0.03])))
    np.testing.assert_allclose(max_error_deg(trace), np.rad2deg([0.1, 0.0, 0.2, 0.3]))
