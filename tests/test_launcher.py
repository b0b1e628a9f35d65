"""The replay's handover (``pamarm.world.launcher``): a recorded flight is the recording for as long as
the racket cannot meet it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

from pamarm.robot import kinematics
from pamarm.robot.arm_config import load_arm_config
from pamarm.world.fit import load_model
from pamarm.world.launcher import handover_index, handover_reach, racket_reach, shoulder
from pamarm.world.launches import recorded_balls
from pamarm.world.racket import blade_offset, half_thickness
from pamarm.world.recordings import load_flights

DATA = Path(__file__).parent / "data" / "ball-trajectories"


def _racket_points(config, n_poses: int, seed: int) -> np.ndarray:
    """Points (n_poses * 64, 3) of the racket's blade (its rim on both faces and its centre), in the
    recordings' frame, at poses drawn uniformly inside the arm's joint limits.

    A point ``offset`` off the blade's centre is ``kinematics.blade_point`` = ``forward`` +
    ``blade_lever``, and the lever is linear in the offset (``R(q) d``, ``d`` linear in ``(s_x, s_u)``):
    two levers per pose give all 32 points of its face."""
    limit = np.deg2rad(load_arm_config().physics.joint_limit_deg)
    poses = np.random.default_rng(seed).uniform(-limit, limit, (n_poses, 4))
    rk = config.racket
    length, tilt = kinematics.D4 + blade_offset(rk), np.deg2rad(rk.tilt_deg)
    angles = np.linspace(0, 2 * np.pi, 31)
    offsets = np.vstack([[0.0, 0.0], rk.blade_radius * np.column_stack([np.cos(angles), np.sin(angles)])])
    levers = np.array([[kinematics.blade_lever(q, unit, tilt) for unit in np.eye(2)] for q in poses])
    mids = kinematics.forward(poses, length)[:, None, :] + np.einsum("ok,nkd->nod", offsets, levers)
    for q, mid in zip(poses[:2], mids[:2], strict=True):  # the same points as blade_point's
        np.testing.assert_allclose(
            mid, [kinematics.blade_point(q, length, o, tilt) for o in offsets], rtol=0, atol=1e-12
        )
    normal = kinematics.face_normal(poses, tilt)[:, None, :]
    points = np.concatenate([mids + half_thickness(rk) * normal, mids - half_thickness(rk) * normal], axis=1)
    base = np.array(config.placement.base)
    return base + points.reshape(-1, 3)  # yaw 0 in the packaged placement


def test_no_racket_point_inside_the_joint_limits_lies_beyond_the_racket_reach():
    """``racket_reach`` bounds the shoulder's distance to every blade point plus the ball's radius, and
    is nearly reached (the arm straight, the blade's rim outward)."""
    config = load_model(None).config
    assert config.placement.yaw_deg == 0.0
    points = _racket_points(config, 3000, seed=0)
    far = np.linalg.norm(points - shoulder(config.placement), axis=1).max() + config.ball.radius
    assert far <= racket_reach(config)
    assert far > racket_reach(config) - 0.015


def test_no_replayed_ball_before_the_handover_is_within_the_racket_reach():
    """Every row of a recorded flight's path before the world's first tick lies farther from every
    point of the racket, at poses inside the joint limits, than the ball's radius: the racket could not
    have met the recorded ball there. The handover comes after the recorded table bounce."""
    model = load_model(None)
    config, dt = model.config, load_arm_config().physics.control_period
    points = cKDTree(_racket_points(config, 400, seed=1))  # each sample's nearest blade point
    balls, _ = recorded_balls(DATA, model, handover_reach(config), 1.5)
    flights, _ = load_flights([DATA])
    assert len(balls) == len(flights) == 8
    for item, flight in zip(balls, flights, strict=True):
        k0 = item.handover_tick(dt)
        before = item.states[item.t < k0 * dt - 1e-9, :3]
        near = before[np.linalg.norm(before - shoulder(config.placement), axis=1) < 1.5]
        gap = points.query(near)[0].min()
        assert gap > config.ball.radius, item.name
        z = flight.position[:, 2]
        low = (z[1:-1] < z[:-2]) & (z[1:-1] <= z[2:]) & (z[1:-1] < config.table.top_z + 0.1)
        bounce = np.flatnonzero(low)[0] + 1  # the first lowest sample near the table's top
        assert flight.t[bounce] < item.t[item.handover], item.name


def test_the_handover_sees_a_segment_that_passes_the_reach_between_samples():
    """``handover_index``: the first sample whose segment to the next comes within the reach, though no
    sample does; None for a path that stays outside."""
    centre = np.zeros(3)
    line = np.array([[-2.0, 0.5, 0.0], [-1.0, 0.5, 0.0], [1.0, 0.5, 0.0], [2.0, 0.5, 0.0]])
    assert handover_index(line, centre, 0.6) == 1
    assert handover_index(line, centre, 0.4) is None
    assert handover_index(line, centre, 1.2) == 0
