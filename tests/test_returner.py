"""The model-based return in the ball's world: its models agree with the world, a perfectly tracked
stroke returns the ball onto the target, an arm at rest misses it."""

from __future__ import annotations

import numpy as np
import pytest

from pamarm.control.params import load_control_config
from pamarm.control.safety import SafetyMonitor
from pamarm.world import ball
from pamarm.world.config import load_table_tennis_config
from pamarm.world.returner import ShotModels, judge, load_return_config, plan_return
from pamarm.world.world import World

# a recorded launch (ball_gun_pos_2/20190715-190643.json, its first sample: position m, velocity m/s)
LAUNCH = np.array([0.853, 3.082, 0.138, 0.176, -4.038, 2.622, 0.0, 0.0, 0.0])


@pytest.fixture(scope="module")
def setting():
    config = load_table_tennis_config()
    return config, ShotModels(config), load_return_config(), load_control_config().stroke


def test_landing_is_the_worlds_first_table_contact(setting):
    _, models, _, _ = setting
    s = np.array([0.6, 0.3, 0.2, 0.2, 4.0, 1.5, 0.0, 0.0, 0.0])
    t_land, point = models.landing(models.to_arm(s[:3]), models.to_arm(s[3:6], point=False), s[6:])
    t = np.arange(0.0, 1.5, 1e-4)
    z = ball.simulate(s, models.p, t, 1e-4)[:, 2]
    d = np.diff(z)
    k = int(np.flatnonzero((d[:-1] < 0.0) & (d[1:] > 0.0))[0]) + 1  # the first bounce: z turns upward
    assert t_land == pytest.approx(t[k], abs=2e-3)
    np.testing.assert_allclose(models.to_world(point)[2], models.config.table.top_z + models.p[ball.P_RADIUS])


def test_a_perfectly_tracked_stroke_returns_the_ball_onto_the_target(setting):
    config, models, task, stroke = setting
    s_plan = ball.simulate(LAUNCH, models.p, np.array([task.t_plan_s]), 1e-3)[0]
    plan = plan_return(s_plan, task.t_plan_s, models, task, stroke, 0.01)
    assert plan.reference is not None, plan.reason
    assert plan.hit.feasible and plan.hit.demand <= 1.0
    ref = plan.reference
    target = models.to_world(models.target(task))
    record = judge(World(config), models, LAUNCH, 0, ref.q, ref.dq, target, delay=0)
    assert record.hit and record.returned and not record.net
    assert record.landing_error_m < 0.02
    assert record.speed_out_mps > 2.0
    assert config.racket.blade_radius - 0.01 < record.edge_m <= config.racket.blade_radius  # at the centre


def test_a_perfectly_tracked_off_centre_stroke_returns_the_ball_onto_the_target(setting):
    """Met 4 cm toward the blade's tip, the world's contact (its own blade, the face's velocity at the
    contact point) lands the ball where the plan's impact at that point said."""
    import dataclasses

    from pamarm.world.returner import candidate_hits, strokes_for

    config, models, task, stroke = setting
    task = dataclasses.replace(task, contact_along_m=(0.04,), offcentre_demand=0.0)
    s_plan = ball.simulate(LAUNCH, models.p, np.array([task.t_plan_s]), 1e-3)[0]
    hits = candidate_hits(s_plan, task.t_plan_s, models, task, stroke)
    tip = [h for h in hits if h.contact == (0.0, 0.04)]
    assert tip and any(h.contact == (0.0, 0.0) for h in hits)
    plan = strokes_for(tip, task.t_plan_s, models, task, stroke, 0.01)[0]
    assert plan.reference is not None, plan.reason
    target = models.to_world(models.target(task))
    record = judge(World(config), models, LAUNCH, 0, plan.reference.q, plan.reference.dq, target, delay=0)
    assert record.hit and record.returned and not record.net
    assert record.landing_error_m < 0.03
    assert record.edge_m == pytest.approx(config.racket.blade_radius - 0.04, abs=0.01)  # met at the point


def test_an_arm_at_rest_misses(setting):
    config, models, task, _ = setting
    n = round(task.duration_s / 0.01) + 1
    q = np.tile(np.deg2rad([-80.0, 0.0, 0.0, 0.0]), (n, 1))
    record = judge(World(config), models, LAUNCH, 0, q, np.zeros_like(q), np.zeros(3), delay=1)
    assert record.racket_hits == 0 and not record.returned and not record.hit
    assert np.isnan(record.landing_error_m) and record.closest_m > 0.1 and np.isnan(record.edge_m)


@pytest.fixture(scope="module")
def planned_stroke(setting):
    _, models, task, stroke = setting
    s_plan = ball.simulate(LAUNCH, models.p, np.array([task.t_plan_s]), 1e-3)[0]
    plan = plan_return(s_plan, task.t_plan_s, models, task, stroke, 0.01)
    assert plan.reference is not None, plan.reason
    return plan


def test_a_stroke_learned_on_the_model_tracks_better_than_the_controller_alone(setting, planned_stroke):
    from pamarm.control.controller import PIDFF
    from pamarm.control.rollout import rollout
    from pamarm.control.safety import SafetyMonitor
    from pamarm.robot.sim import SimulatedArm
    from pamarm.world.returner import StrokeLearning

    control = load_control_config()
    theta = control.manual.array()
    model, plant = SimulatedArm(), SimulatedArm()
    ref = planned_stroke.reference
    learning = StrokeLearning(model, control.ilc.law(theta, model.dt), setting[2].ilc_iterations)
    f, rmse = learning.feedforward(ref, theta, SafetyMonitor(), seed=3)
    assert f is not None and f.shape == ref.q.shape and np.isfinite(rmse)

    def rmse(feedforward):  # summed over the DoFs, deg: the criterion the trials are chosen by
        controller = PIDFF(theta, plant.dt)
        trace = rollout(plant, controller, ref, monitor=SafetyMonitor(), seed=5, feedforward=feedforward)
        assert not trace.aborted
        return float(np.sum(np.rad2deg(np.sqrt(np.mean((trace.q - trace.q_des) ** 2, axis=0)))))

    assert rmse(f) < 0.9 * rmse(None)


def test_a_stroke_that_aborts_on_the_model_is_refused(planned_stroke):
    from pamarm.control.safety import SafetyMonitor
    from pamarm.robot.sim import SimulatedArm
    from pamarm.world.returner import StrokeLearning

    control = load_control_config()
    theta = control.manual.array()
    model = SimulatedArm()
    tight = SafetyMonitor(margin=float(np.deg2rad(84.0)))  # +-1 deg: the ready pose already aborts
    f, rmse = StrokeLearning(model, control.ilc.law(theta, model.dt), 2).feedforward(
        planned_stroke.reference, theta, tight, seed=0
    )
    assert f is None and rmse == np.inf


def test_a_free_pace_asks_less_of_the_arm_than_a_fixed_one(setting):
    """The planner's free pace: the least-demand hit that lands on the target, against the same
    ball's plan held to the preferred 1.5 s flight."""
    import dataclasses

    _, models, task, stroke = setting
    s_plan = ball.simulate(LAUNCH, models.p, np.array([task.t_plan_s]), 1e-3)[0]
    free = plan_return(s_plan, task.t_plan_s, models, task, stroke, 0.01).hit
    held = dataclasses.replace(task, pace_weight_mps=2.0, flight_time_s=1.5)
    fixed = plan_return(s_plan, task.t_plan_s, models, held, stroke, 0.01).hit
    assert free.feasible and free.landing_error < 0.02
    assert free.demand <= fixed.demand
    assert np.linalg.norm(free.racket_velocity) < np.linalg.norm(fixed.racket_velocity)


def test_a_planned_return_clears_the_net(setting):
    _, models, task, stroke = setting
    s_plan = ball.simulate(LAUNCH, models.p, np.array([task.t_plan_s]), 1e-3)[0]
    hit = plan_return(s_plan, task.t_plan_s, models, task, stroke, 0.01).hit
    _, _, clearance = models.flight(hit.ball_position, hit.outgoing_velocity, hit.ball_spin)
    assert clearance >= task.net_margin_m - 1e-3


def test_the_flights_net_clearance_is_the_balls_height_over_the_net(setting):
    _, models, _, _ = setting
    p = models.p
    s = np.array([0.4, 0.6, 0.0, 0.0, 3.0, 1.0, 0.0, 0.0, 0.0])  # over the net at about 0.3 s
    t = np.arange(0.0, 0.6, 1e-4)
    path = ball.simulate(s, p, t, 1e-4)
    k = int(np.flatnonzero(path[:, 1] >= p[ball.P_NET_Y])[0])
    expected = path[k, 2] - p[ball.P_RADIUS] - p[ball.P_NET_TOP]
    _, _, clearance = models.flight(models.to_arm(s[:3]), models.to_arm(s[3:6], point=False), s[6:])
    assert clearance == pytest.approx(expected, abs=2e-3)
    away = np.array([0.4, 0.6, 0.0, 0.0, -3.0, 1.0, 0.0, 0.0, 0.0])  # never reaches the net
    assert (
        models.flight(models.to_arm(away[:3]), models.to_arm(away[3:6], point=False), away[6:])[2] == np.inf
    )


def test_the_stroke_passes_the_hit_one_report_delay_late(setting):
    """The controller makes the reported angles follow the reference; they describe the arm ``lag``
    earlier, so the reference passes the hit ``lag`` late and the arm at the hit's own time."""
    _, models, task, stroke = setting
    s_plan = ball.simulate(LAUNCH, models.p, np.array([task.t_plan_s]), 1e-3)[0]
    dt = 0.01
    plan = plan_return(s_plan, task.t_plan_s, models, task, stroke, dt, lag=dt)
    k = round(plan.hit.t / dt)
    early = plan_return(s_plan, task.t_plan_s, models, task, stroke, dt)
    np.testing.assert_allclose(plan.reference.q[k + 1], early.reference.q[k], atol=1e-9)
    np.testing.assert_allclose(plan.reference.dq[k + 1], early.reference.dq[k], atol=1e-9)


def test_a_rehearsal_brings_the_models_racket_nearer_the_planned_hit(setting):
    """The loop closed on the arm's model: the first stroke's racket centre on the model misses the
    planned hit's; the re-plan moved by that shortfall (and aimed by the predicted ball's miss)
    brings the model's racket centre at the hit nearer the planned one."""
    import dataclasses

    from pamarm.control.controller import PIDFF
    from pamarm.robot.sim import SimulatedArm
    from pamarm.world.racket import racket_geoms
    from pamarm.world.returner import StrokeLearning, rehearse

    # v0.3.0's scene (the untilted racket, the base 0.1 m from the table's end), where the first
    # stroke of the test's launch falls centimetres short: the packaged one tracks it within ~1 cm
    _, _, task, stroke = setting
    config = _tilted(setting[0], 0.0)
    config = dataclasses.replace(
        config, placement=dataclasses.replace(config.placement, base=(0.6, -0.1, 0.0))
    )
    models = ShotModels(config)
    control = load_control_config()
    model = SimulatedArm(end_effector=racket_geoms(config.racket))
    controller = PIDFF(control.manual.array(), model.dt)
    learning = StrokeLearning(model, control.ilc.law(controller.theta, model.dt), 6)
    s_plan = ball.simulate(LAUNCH, models.p, np.array([task.t_plan_s]), 1e-3)[0]
    plan = plan_return(s_plan, task.t_plan_s, models, task, stroke, model.dt, lag=model.dt)
    loop = dataclasses.replace(task, rehearsals=1, rehearsal_tolerance_m=0.0)
    tried = rehearse(
        plan,
        s_plan,
        learning,
        controller,
        models,
        World(config),
        loop,
        stroke,
        SafetyMonitor(),
        delay=1,
        smash=False,
        correction=None,
        seed=0,
    )
    assert len(tried) == 2 and not any(r.outcome.aborted for r in tried)
    hit = plan.hit
    gap = [np.linalg.norm(hit.racket_position - r.reached[:3]) for r in tried]
    assert gap[0] > 0.02 and gap[1] < 0.85 * gap[0]  # (its speed's shortfall is the saturated command's)
    np.testing.assert_allclose(
        tried[1].correction[1:4], task.rehearsal_racket_gain * (hit.racket_position - tried[0].reached[:3])
    )


def _tilted(config, tilt_deg: float):
    import dataclasses

    return dataclasses.replace(config, racket=dataclasses.replace(config.racket, tilt_deg=tilt_deg))


@pytest.mark.parametrize("tilt_deg", [0.0, 25.0, -40.0])
def test_the_mounts_tilt_is_the_same_face_for_the_planner_the_world_and_the_scene(setting, tilt_deg):
    """The blade turned about the hand's x axis: the planner's normal (``kinematics.face_normal``), the
    world's (``World.racket``) and the drawn blade's axis (the scene) are one, leaning ``tilt`` toward
    the forearm's axis; the blade's centre stays on that axis."""
    import mujoco

    from pamarm.robot import kinematics
    from pamarm.world.scene import load_scene, pose

    config = _tilted(setting[0], tilt_deg)
    models, tilt = ShotModels(config), np.radians(tilt_deg)
    q = np.radians([20.0, 50.0, 40.0, -30.0])
    centre, normal = World(config).racket(q)
    n_plan = kinematics.face_normal(q, tilt)
    np.testing.assert_allclose(models.to_arm(normal, point=False), n_plan, atol=1e-12)
    axis = kinematics.forward(q, 1.0) - kinematics.forward(q, 0.0)
    assert n_plan @ axis == pytest.approx(np.sin(tilt), abs=1e-12)
    length = models.geometry(setting[3]).length
    np.testing.assert_allclose(models.to_arm(centre), kinematics.forward(q, length), atol=1e-12)
    model = load_scene(config)
    data = mujoco.MjData(model)
    pose(model, data, q, None)
    blade = model.geom("arm/racket_blade").id
    np.testing.assert_allclose(data.geom_xpos[blade], centre, atol=1e-12)
    assert abs(data.geom_xmat[blade].reshape(3, 3)[:, 2] @ normal) == pytest.approx(1.0, abs=1e-12)


def test_a_face_tilted_toward_the_target_asks_less_racket_speed(setting):
    """With the face holding the forearm (which points at the ball) it cannot face the target, and the
    racket's velocity makes up for the normal; a mount tilted 25 deg lets DoF4 turn the face nearer
    the outgoing direction, and the least-demand plan of the test's launch asks less racket speed,
    still landing on the target."""
    _, _, task, stroke = setting
    speed = {}
    for tilt in (0.0, 25.0):
        models = ShotModels(_tilted(setting[0], tilt))
        s_plan = ball.simulate(LAUNCH, models.p, np.array([task.t_plan_s]), 1e-3)[0]
        hit = plan_return(s_plan, task.t_plan_s, models, task, stroke, 0.01).hit
        assert hit.feasible and hit.landing_error < 0.02
        speed[tilt] = np.linalg.norm(hit.racket_velocity)
    assert speed[25.0] < 0.8 * speed[0.0]


def test_when_no_rehearsal_returns_the_off_centre_strokes_are_rehearsed_once_each(setting):
    """The model's verdict widens the choice: the strokes of the best hits off the blade's centre are
    tried on the model (each once, none already tried), whatever the centre's demand."""
    import dataclasses

    from pamarm.control.controller import PIDFF
    from pamarm.robot.sim import SimulatedArm
    from pamarm.world.racket import racket_geoms
    from pamarm.world.returner import Rehearsing, StrokeLearning, rehearse_off_centre

    config, models, task, stroke = setting
    task = dataclasses.replace(task, contact_along_m=(0.04,), rehearsal_candidates=2)
    control = load_control_config()
    model = SimulatedArm(end_effector=racket_geoms(config.racket))
    controller = PIDFF(control.manual.array(), model.dt)
    learning = StrokeLearning(model, control.ilc.law(controller.theta, model.dt), 1)
    s_plan = ball.simulate(LAUNCH, models.p, np.array([task.t_plan_s]), 1e-3)[0]
    rehearsing = Rehearsing(
        s_plan, learning, controller, models, World(config), stroke, SafetyMonitor(), 1, False, seed=0
    )
    tried = rehearse_off_centre(rehearsing, task)
    assert len(tried) == 2 and all(r.plan.hit.contact == (0.0, 0.04) for r in tried)
    assert len({r.plan.hit.t for r in tried}) == 2 and not any(r.outcome.aborted for r in tried)
    assert rehearse_off_centre(rehearsing, task, tried=tried[:1])[0].plan.hit.t == tried[1].plan.hit.t
    assert rehearse_off_centre(rehearsing, dataclasses.replace(task, contact_along_m=(0.0,))) == []


def test_a_replanned_stroke_goes_on_from_the_one_being_played(setting):
    """A re-plan at ``t`` (:func:`pamarm.control.stroke.stroke`'s ``after``): the stroke being played
    up to ``t``, then on from its angles and speeds there through the new hit, inside the limits."""
    import dataclasses

    from pamarm.world.returner import candidate_hits, strokes_for

    _, models, task, stroke = setting
    dt = 0.01
    s_plan = ball.simulate(LAUNCH, models.p, np.array([task.t_plan_s]), 1e-3)[0]
    first = plan_return(s_plan, task.t_plan_s, models, task, stroke, dt, lag=dt)
    t_re = 0.35
    later = ball.simulate(LAUNCH, models.p, np.array([t_re]), 1e-3)[0]
    moved = dataclasses.replace(task, t_plan_s=t_re, target=(task.target[0] + 0.2, task.target[1]))
    hits = candidate_hits(later, t_re, models, moved, stroke)
    again = strokes_for(hits, t_re, models, moved, stroke, dt, lag=dt, after=first.reference)[0]
    assert again.reference is not None, again.reason
    k = round(t_re / dt)
    ref, old = again.reference, first.reference
    assert ref.q.shape == old.q.shape
    np.testing.assert_array_equal(ref.q[: k + 1], old.q[: k + 1])  # continuous at the re-plan
    np.testing.assert_array_equal(ref.dq[: k + 1], old.dq[: k + 1])
    assert not np.allclose(ref.q[k + 5 :], old.q[k + 5 :])
    h = round(again.hit.t / dt) + 1  # the reference passes the hit one report delay late
    if abs(again.hit.t / dt - round(again.hit.t / dt)) < 1e-9:
        np.testing.assert_allclose(ref.q[h], again.hit.q, atol=1e-9)
        np.testing.assert_allclose(ref.dq[h], again.hit.dq, atol=1e-9)
    assert np.abs(ref.q).max() <= stroke.q_limit[0] + 1e-9
    assert np.all(np.abs(ref.dq).max(axis=0) <= stroke.dq_limit + 1e-9)


def test_a_replan_too_late_for_the_limits_is_refused(setting):
    """Re-planned while the stroke being played drives DoF2 toward its limit (70 deg at 300 deg/s),
    the new stroke would carry it past ``limit_deg``: refused, the limit named."""
    from pamarm.control.stroke import stroke as make_stroke
    from pamarm.control.trajectories import hermite_points

    _, models, task, stroke = setting
    dt = 0.01
    s_plan = ball.simulate(LAUNCH, models.p, np.array([task.t_plan_s]), 1e-3)[0]
    hit = plan_return(s_plan, task.t_plan_s, models, task, stroke, dt, lag=dt).hit
    t_re = 0.5
    ready, rushing = stroke.ready, stroke.ready.copy()
    rushing[1] = np.deg2rad(70.0)
    speed = np.zeros(4)
    speed[1] = np.deg2rad(300.0)
    times = (0.0, t_re, task.duration_s)
    after = hermite_points(
        times, np.array([ready, rushing, rushing]), np.array([0 * speed, speed, 0 * speed]), dt
    )
    make_stroke(hit, stroke, t_re, task.duration_s, dt)  # from the ready pose at rest: inside the limits
    with pytest.raises(ValueError, match=r"DoF2.*limit_deg"):
        make_stroke(hit, stroke, t_re, task.duration_s, dt, after=after)


def test_after_the_handover_the_tracker_sees_the_worlds_ball():
    """``seen_after_handover``: the recording's captures before the handover unchanged, from it on
    the simulated tracker's view of the true (simulated) path, within its noise."""
    from pathlib import Path

    from pamarm.world.fit import load_model
    from pamarm.world.launcher import handover_reach
    from pamarm.world.launches import recorded_balls

    data = Path(__file__).parent / "data" / "ball-trajectories" / "ball_gun_pos_2"
    model = load_model(None)
    reach = handover_reach(model.config)
    balls, _ = recorded_balls(data.parent, model, reach, 2.5)
    seen, _ = recorded_balls(data.parent, model, reach, 2.5, seen_world=True)
    for a, b in zip(balls, seen, strict=True):
        t0 = a.t[a.handover]
        before = a.seen_t < t0
        np.testing.assert_array_equal(b.seen_t[: before.sum()], a.seen_t[before])
        np.testing.assert_array_equal(b.seen[: before.sum()], a.seen[before])
        after = b.seen_t >= t0
        assert after.sum() > 10 and np.all(np.diff(b.seen_t) > 0)
        true = np.array([a.states[np.argmin(np.abs(a.t - t)), :3] for t in b.seen_t[after]])
        err = np.linalg.norm(b.seen[after] - true, axis=1)
        assert np.median(err) < 5 * model.config.tracker.noise_std * np.sqrt(3)
        assert np.all(b.seen_available[after] >= b.seen_t[after])


def test_a_ball_whose_prediction_moves_is_replanned_from_the_stroke_being_played(setting):
    """``play_ball``'s second look without the model's check, braked (the sixth pass): the filter's
    state at ``t_plan`` misplaces the ball (its velocity off), the state at ``replan_s`` is the true
    one; the predicted hit moves more than the tolerance, so the stroke is re-planned, and the played
    reference is the first one up to ``replan_s``. With the tolerance above the move, or no second
    look (``replan_s`` 0), the first stroke plays on."""
    import dataclasses

    from pamarm.control.controller import PIDFF
    from pamarm.robot.sim import SimulatedArm
    from pamarm.world.racket import racket_geoms
    from pamarm.world.returner import Ball, StrokeLearning, play_ball

    config, models, task, stroke = setting
    task = dataclasses.replace(
        task,
        rehearsals=0,
        rehearsal_candidates=1,
        contact_along_m=(),
        replan_s=0.5,
        replan_brake=True,
        replan_check=False,
    )
    control = load_control_config()
    arm = SimulatedArm(end_effector=racket_geoms(config.racket))
    controller = PIDFF(control.manual.array(), arm.dt)
    learning = StrokeLearning(
        SimulatedArm(end_effector=racket_geoms(config.racket)), control.ilc.law(controller.theta, arm.dt), 1
    )
    t = np.arange(0.0, task.duration_s + 1e-9, 1e-3)
    states = ball.simulate(LAUNCH, models.p, t, 1e-3)
    item = Ball(
        "launch", t, states, int(np.searchsorted(t, 0.42)), np.zeros(0), np.zeros(0), np.zeros((0, 3))
    )
    off = np.zeros(9)
    off[3] = 0.05  # m/s across the table: the hit ~3 cm off

    def estimate(b, at):
        s = ball.simulate(LAUNCH, models.p, np.array([at]), 1e-3)[0]
        return s + off if at < task.replan_s - 1e-9 else s

    def play(tolerance, replan_s=task.replan_s):
        return play_ball(
            arm,
            controller,
            item,
            models,
            World(config),
            dataclasses.replace(task, replan_tolerance_m=tolerance, replan_s=replan_s),
            stroke,
            estimate,
            SafetyMonitor(),
            delay=1,
            seed=0,
            learning=learning,
        )

    moved = play(0.01)
    assert moved.prediction_moved_m > 0.01 and moved.replanned
    kept = play(moved.prediction_moved_m + 0.01)
    assert not kept.replanned and kept.prediction_moved_m == pytest.approx(moved.prediction_moved_m)
    k = round(task.replan_s / arm.dt)
    np.testing.assert_array_equal(moved.trace.q[:k], kept.trace.q[:k])  # the same arm until the re-plan
    assert not np.allclose(moved.plan.reference.q[k + 5 :], kept.plan.reference.q[k + 5 :])
    assert not moved.outcome.aborted
    once = play(0.01, replan_s=0.0)  # no second look: the first stroke, as with the move tolerated
    assert not once.replanned and np.isnan(once.prediction_moved_m)
    np.testing.assert_array_equal(once.trace.q, kept.trace.q)


def _rehearsal(returned: bool, landing_error_m: float, edge_m: float, aborted: bool = False):
    from pamarm.world.returner import BallRecord, Rehearsal

    outcome = BallRecord(
        racket_hits=1,
        returned=returned,
        landing=np.zeros(3),
        landing_error_m=landing_error_m,
        speed_out_mps=3.0,
        top_speed_mps=3.0,
        closest_m=0.01,
        net=False,
        aborted=aborted,
        reason="",
        edge_m=edge_m,
    )
    return Rehearsal(None, np.zeros((1, 4)), outcome, np.zeros(2), np.zeros(7), np.zeros(6))


def test_the_edge_margin_ranks_a_return_met_inside_the_blade_above_one_near_its_edge(setting):
    """Off (margin 0): the old order, the smaller landing error first whatever the edge; on: a return
    met at least the margin inside the blade's edge ranks above a nearer landing met beside it; two
    returns both within the margin of the edge, or both inside, are ranked by their landing error; an
    abort is last."""
    import dataclasses

    from pamarm.world.returner import best_rehearsal

    _, _, task, _ = setting
    near_edge = _rehearsal(True, 0.05, edge_m=0.01)  # met 6.6 cm from the centre
    inside = _rehearsal(True, 0.15, edge_m=0.06)  # met 1.6 cm from the centre
    missed = _rehearsal(False, float("nan"), edge_m=0.07)
    aborted = _rehearsal(True, 0.01, edge_m=0.07, aborted=True)
    every = [missed, aborted, near_edge, inside]
    off = dataclasses.replace(task, rehearsal_edge_margin_m=0.0)
    on = dataclasses.replace(task, rehearsal_edge_margin_m=0.03)
    assert best_rehearsal(every, off) is near_edge
    assert sorted(every, key=lambda r: r.score(), reverse=True) == [near_edge, inside, missed, aborted]
    assert best_rehearsal(every, on) is inside
    assert sorted(every, key=lambda r: r.score(0.03), reverse=True) == [inside, near_edge, missed, aborted]
    assert not near_edge.kept(0.03) and near_edge.kept(0.0) and inside.kept(0.03) and not missed.kept()
    also_near = _rehearsal(True, 0.02, edge_m=0.02)
    assert best_rehearsal([near_edge, also_near], on) is also_near
    assert best_rehearsal([inside, _rehearsal(True, 0.1, edge_m=0.05)], on).outcome.landing_error_m == 0.1


ILC_TRIALS = 4
"""ILC trials of a stroke on the model in the late look's tests (one leaves the controller alone: the
stroke passes the ball)."""


def _played_with_a_late_look(setting, off_mps: float, true_from: float, **changes):
    """``play_ball`` of the simulated ``LAUNCH`` on a simulated arm (one ILC trial, one candidate, no
    re-plans on the model, no prediction shift: the model flies the ball), the filter's state
    ``off_mps`` m/s off across the table until ``true_from`` s (after the bounce) and true from
    there; ``changes`` to the packaged task."""
    import dataclasses

    from pamarm.control.controller import PIDFF
    from pamarm.robot.sim import SimulatedArm
    from pamarm.world.racket import racket_geoms
    from pamarm.world.returner import Ball, StrokeLearning, for_balls, play_ball

    config, models, task, stroke = setting
    task = dataclasses.replace(
        for_balls(task, recorded=False), rehearsals=0, rehearsal_candidates=1, contact_along_m=(), **changes
    )
    control = load_control_config()
    arm = SimulatedArm(end_effector=racket_geoms(config.racket))
    controller = PIDFF(control.manual.array(), arm.dt)
    learning = StrokeLearning(
        SimulatedArm(end_effector=racket_geoms(config.racket)),
        control.ilc.law(controller.theta, arm.dt),
        ILC_TRIALS,
    )
    t = np.arange(0.0, task.duration_s + 1e-9, 1e-3)
    states = ball.simulate(LAUNCH, models.p, t, 1e-3)
    item = Ball(
        "launch", t, states, int(np.searchsorted(t, 0.42)), np.zeros(0), np.zeros(0), np.zeros((0, 3))
    )
    off = np.zeros(9)
    off[3] = off_mps

    def estimate(b, at):
        s = ball.simulate(LAUNCH, models.p, np.array([at]), 1e-3)[0]
        return s + off if at < true_from - 1e-9 else s

    return task, play_ball(
        arm, controller, item, models, World(config), task, stroke, estimate, SafetyMonitor(),
        delay=1, seed=0, learning=learning,
    )  # fmt: skip


def test_a_late_correction_goes_straight_from_the_stroke_being_played_into_the_new_hit(setting):
    """``brake=False``: the stroke being played up to the correction, then one segment through the new
    hit (no rest between), inside the arm's accelerations; a hit too soon after it is refused."""
    import dataclasses

    from pamarm.control.stroke import stroke as make_stroke
    from pamarm.world.returner import candidate_hits

    _, models, task, stroke = setting
    dt = 0.01
    s_plan = ball.simulate(LAUNCH, models.p, np.array([task.t_plan_s]), 1e-3)[0]
    first = plan_return(s_plan, task.t_plan_s, models, task, stroke, dt)
    t_c = round((first.hit.t - 0.15) / dt) * dt
    later = ball.simulate(LAUNCH, models.p, np.array([t_c]), 1e-3)[0]
    seen = models.after_bounce()
    moved = dataclasses.replace(task, t_plan_s=t_c, target=(task.target[0] + 0.1, task.target[1]))
    hits = [h for h in candidate_hits(later, t_c, seen, moved, stroke) if h.feasible]
    hit = min(hits, key=lambda h: abs(h.t - first.hit.t))
    ref = make_stroke(hit, stroke, t_c, task.duration_s, dt, after=first.reference, brake=False)
    k, h = round(t_c / dt), round(hit.t / dt)
    np.testing.assert_array_equal(ref.q[: k + 1], first.reference.q[: k + 1])
    np.testing.assert_array_equal(ref.dq[: k + 1], first.reference.dq[: k + 1])
    assert np.all(np.linalg.norm(ref.dq[k:h], axis=1) > 0.1)  # never at rest before the hit
    if abs(hit.t / dt - h) < 1e-9:
        np.testing.assert_allclose(ref.q[h], hit.q, atol=1e-9)
    assert np.all(np.abs(ref.ddq[k:h]).max(axis=0) <= stroke.ddq_limit + 1e-9)
    braked = (
        make_stroke(hit, stroke, t_c, task.duration_s, dt, after=first.reference, brake=True)
        if (hit.t - t_c > 0.3)
        else None
    )
    assert braked is None or not np.allclose(braked.q[k:h], ref.q[k:h])
    from pamarm.control.trajectories import via_points

    resting = via_points(np.array([0.0, task.duration_s]), np.array([stroke.ready, stroke.ready]), dt)
    fast = np.zeros(4)
    fast[0] = np.deg2rad(400.0)  # inside DoF1's 525 deg/s, reached from rest in 0.05 s: 12 000 deg/s^2
    sudden = dataclasses.replace(hit, t=t_c + 0.05, q=stroke.ready + 0.025 * fast, dq=fast)
    with pytest.raises(ValueError, match=r"DoF1.*accel_limit_degps2"):
        make_stroke(sudden, stroke, t_c, task.duration_s, dt, after=resting, brake=False)
    gentle = dataclasses.replace(sudden, t=t_c + 0.2, q=stroke.ready + 0.1 * fast)
    make_stroke(gentle, stroke, t_c, task.duration_s, dt, after=resting, brake=False)  # 3 000 deg/s^2
    with pytest.raises(ValueError, match="min_swing_s"):
        make_stroke(
            dataclasses.replace(hit, t=t_c + 0.02), stroke, t_c, task.duration_s, dt, after=ref, brake=False
        )


def test_a_prediction_from_a_state_after_the_bounce_is_after_the_bounce_unshifted(setting):
    """After :meth:`ShotModels.after_bounce` every sample counts as after the bounce (so hits are
    planned from a state the tracker saw after it, none were before) and the learned shift, learned
    for the path through the bounce, is not applied."""
    from pamarm.world.prediction_shift import PredictionShift
    from pamarm.world.returner import candidate_hits

    _, models, task, stroke = setting
    shifted = models.shifted(PredictionShift.of((0.0, 0.05, 0.0), (0.0,) * 27))
    t_b = shifted.bounce_time(LAUNCH, 0.0, 1.5)
    assert 0.3 < t_b < 1.0
    t_c = t_b + 0.05
    later = ball.simulate(LAUNCH, models.p, np.array([t_c]), 1e-3)[0]
    assert not shifted.predict(later, t_c, 0.3, 0.01).after_bounce().any()
    assert candidate_hits(later, t_c, shifted, task, stroke) == []
    seen = shifted.after_bounce()
    assert seen.shift is None and shifted.shift is not None and not shifted.bounced
    p = seen.predict(later, t_c, 0.3, 0.01)
    assert p.bounced and p.after_bounce().all()
    np.testing.assert_array_equal(p.position, models.predict(later, t_c, 0.3, 0.01).position)
    assert any(h.feasible for h in candidate_hits(later, t_c, seen, task, stroke))


OFF_MPS = 0.15
"""m/s across the table: the filter's velocity error before the late look in the test below."""


def test_the_late_look_corrects_only_a_stroke_that_misses_the_later_ball(setting):
    """The packaged second look (after the bounce, no brake, the model's check): a ball seen true all
    along is judged again on the model, kept, and played as without the look (one seen 0.01 m/s off,
    with ``replan_landing_m`` 0, is re-planned all the same, and still returned); a ball misplaced ~0.1 m
    across until the look (the first stroke passes the true ball) is re-planned there onto the true
    one and hit."""
    _, models, task, _ = setting
    t_b = models.bounce_time(LAUNCH, 0.0, 1.5)
    replan_s = round((t_b + 0.06) / 0.01) * 0.01
    assert not task.replan_brake and task.replan_check
    _, plain = _played_with_a_late_look(setting, 0.0, replan_s, replan_s=0.0)
    _, looked = _played_with_a_late_look(setting, 0.0, replan_s, replan_s=replan_s)
    assert not looked.replanned and looked.prediction_moved_m < 0.01
    np.testing.assert_array_equal(looked.trace.q, plain.trace.q)
    _, near = _played_with_a_late_look(setting, 0.01, replan_s, replan_s=replan_s)
    _, eager = _played_with_a_late_look(setting, 0.01, replan_s, replan_s=replan_s, replan_landing_m=0.0)
    assert not near.replanned and eager.prediction_moved_m > 0.0
    assert len(eager.rehearsals) > len(near.rehearsals)  # no landing is that near: re-planned too
    assert eager.outcome.returned and not eager.outcome.aborted
    _, blind = _played_with_a_late_look(setting, OFF_MPS, replan_s, replan_s=0.0)
    assert not blind.outcome.hit
    _, corrected = _played_with_a_late_look(setting, OFF_MPS, replan_s, replan_s=replan_s)
    assert corrected.replanned and corrected.prediction_moved_m > 0.05
    assert corrected.outcome.returned and not corrected.outcome.aborted
    k = round(replan_s / (corrected.trace.t[1] - corrected.trace.t[0]))
    np.testing.assert_array_equal(corrected.trace.q[:k], blind.trace.q[:k])  # the same arm until the look
