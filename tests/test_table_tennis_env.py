"""``pamarm/TableTennisReturn-v0`` and its residual variant (issue 34): checkers, the vector env arm for
arm, the ball judged as ``judge`` judges it, the group's reward, the tracker's rows only, aborts."""

from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from vector_replay import assert_single_envs_replay, vector_steps

import pamarm.envs
from pamarm.learning.returns import reward
from pamarm.world.launches import launched_balls
from pamarm.world.returner import ReturnConfig, judge
from pamarm.world.world import World

DIRECT, RESIDUAL = pamarm.envs.RETURN_ENV_IDS
LAUNCHES = Path(__file__).parent / "data" / "ball-trajectories"
FEATURES = 16  # q, dq, p: the task's features follow


def _episode(env, actions, seed=None):  # type: ignore[no-untyped-def]
    """One episode (reset with ``seed`` unless None) under ``actions(k)``: observations, rewards, info,
    and the arm's true joint angles and velocities at every tick."""
    obs, _ = env.reset(seed=seed) if seed is not None else env.reset()
    arm = env.unwrapped.robot
    observations, rewards, q, dq = [obs], [], [arm.q_true], [arm.data.qvel.copy()]
    k = 0
    while True:
        obs, r, terminated, truncated, info = env.step(actions(k))
        observations.append(obs)
        rewards.append(r)
        q.append(arm.q_true)
        dq.append(arm.data.qvel.copy())
        k += 1
        if terminated or truncated:
            return np.array(observations), np.array(rewards), info, np.array(q), np.array(dq)


def zero(k: int) -> np.ndarray:
    return np.zeros(8)


@pytest.mark.parametrize("env_id", pamarm.envs.RETURN_ENV_IDS)
def test_return_envs_pass_the_gymnasium_and_sb3_checkers(env_id: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the unbounded observation box
        # one env, a flight's stroke planned once; one candidate hit per plan (the planner's least squares
        # over six cost about 3 CPU s a stroke)
        env = gym.make(env_id, launches=LAUNCHES, return_config=ReturnConfig(candidates=1)).unwrapped
        check_env(env, skip_render_check=True)
        sb3_check_env(env)


def test_the_vector_env_is_the_single_env_arm_for_arm_through_autoresets() -> None:
    n, seed, ticks = 2, 5, 320  # about two balls per arm: the autoreset draws each arm's next ball
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.3, 0.3, (ticks, n, 8))
    venv = gym.make_vec(DIRECT, num_envs=n, vectorization_mode="vector_entry_point", launches=LAUNCHES)
    obs_v, _ = venv.reset(seed=seed)
    rows = [[obs_v[i]] for i in range(n)]
    rewards_v, dones_v = np.zeros((ticks, n)), np.zeros((ticks, n), dtype=bool)
    for k in range(ticks):
        obs_v, r, te, tr, _ = venv.step(actions[k])
        rewards_v[k], dones_v[k] = r, te | tr
        for i in range(n):
            rows[i].append(obs_v[i])
    assert dones_v.any(axis=0).all(), "every arm finished a ball"
    for i in range(n):
        env = gym.make(DIRECT, launches=LAUNCHES)
        obs, _ = env.reset(seed=seed + i)
        assert np.array_equal(obs, rows[i][0])
        pending = False
        for k in range(ticks):
            if pending:  # NEXT_STEP: the step after an end resets the arm, reward 0
                obs, _ = env.reset()
                r, done = 0.0, False
            else:
                obs, r, te, tr, _ = env.step(actions[k, i])
                done = te or tr
            assert np.array_equal(obs, rows[i][k + 1]), (i, k)
            assert r == rewards_v[k, i] and done == dones_v[k, i], (i, k)
            pending = done
    venv.close()


HIT_SEED = 2
"""A launcher ball the model-based stroke touches (reset seed of the residual env, zero action) and
the arm does not abort (found by trying seeds 0-9 with the planner of main at 56236f3), in the scene
of ``_hit_model``."""


def _hit_model():  # type: ignore[no-untyped-def]
    """The packaged ball model in a scene whose arm stands 0.1 m from the table's end: there the plain
    stroke (no per-ball ILC) touches 5 of the launcher's first 6 balls; 0.4 m back (the packaged
    placement, chosen for the return with its ILC and rehearsals) it touches none of the first 10."""
    import dataclasses

    from pamarm.world.fit import load_model

    model = load_model(None)
    placement = dataclasses.replace(model.config.placement, base=(0.6, -0.1, 0.0))
    return dataclasses.replace(model, config=dataclasses.replace(model.config, placement=placement))


def test_the_ball_of_an_episode_is_judged_as_judge_judges_it_and_paid_the_groups_reward() -> None:
    env = gym.make(RESIDUAL, ball_model=_hit_model()).unwrapped
    _, rewards, info, q, dq = _episode(env, zero, HIT_SEED)
    task, setup = env.loops.task, env.setup
    item = env._resets.current[0]
    record = env._readout.record(0)
    k0 = int(task.k0[0])
    row = round(k0 * env.robot.dt / (item.t[1] - item.t[0]))
    # judge over the true joint states the task stepped the world with (delay 0: a row is its tick)
    judged = judge(
        World(setup.model.config), setup.models, item.states[row], k0, q, dq, setup.target, delay=0
    )
    assert record.racket_hits == judged.racket_hits == 1 and info["hit"]
    assert record.closest_m == judged.closest_m
    assert record.speed_out_mps == judged.speed_out_mps
    np.testing.assert_array_equal(record.landing, judged.landing)
    assert record.returned == judged.returned and not record.aborted and not info["aborted"]
    ready = env._resets.ready.q  # a planned stroke leaves the ready pose's rows as they were
    assert env._resets.planned[0] and np.all(ready == setup.control.stroke.ready)
    assert not np.allclose(env.loops.command.q[0], ready)
    assert rewards[:-1].tolist() == [0.0] * (rewards.size - 1)
    assert rewards[-1] == reward(record) and env.played[-1]["reward"] == rewards[-1]


def test_a_missed_ball_pays_minus_its_closest_distance_as_judge_finds_it() -> None:
    env = gym.make(DIRECT, launches=LAUNCHES).unwrapped
    _, rewards, info, q, dq = _episode(env, zero, 0)
    task, setup = env.loops.task, env.setup
    item = env._resets.current[0]
    k0 = int(task.k0[0])
    row = round(k0 * env.robot.dt / (item.t[1] - item.t[0]))
    judged = judge(
        World(setup.model.config), setup.models, item.states[row], k0, q, dq, setup.target, delay=0
    )
    assert judged.racket_hits == 0 and not info["hit"] and not info["aborted"]
    assert rewards[-1] == -judged.closest_m == reward(env._readout.record(0))


def test_the_observation_holds_the_trackers_rows_never_the_true_ball() -> None:
    env = gym.make(DIRECT).unwrapped  # the parametric launcher, seen by the simulated tracker
    observations, *_ = _episode(env, zero, 3)
    item = env._resets.current[0]
    tracked = env.loops.task.tracked
    dt = env.robot.dt
    for k, obs in enumerate(observations):
        t = k * dt
        features = obs[FEATURES:]
        assert features[-1] == pytest.approx(t)
        available = np.flatnonzero(item.seen_available <= t + 1e-12)
        for s in range(tracked):
            slot = features[5 * s : 5 * s + 5]
            if s >= available.size:
                assert slot.tolist() == [0.0] * 5
                continue
            r = available[-1 - s]
            np.testing.assert_array_equal(slot[:3], item.seen[r])
            assert slot[3] == pytest.approx(t - item.seen_t[r]) and slot[4] == 1.0
    truth = item.states[:, :3]
    newest = observations[20:, FEATURES : FEATURES + 3]
    gaps = np.min(np.linalg.norm(newest[:, None] - truth[None], axis=2), axis=1)
    assert gaps.max() > 0.0  # noisy: no tracked position is a true one


def test_a_launcher_ball_is_the_ball_return_balls_plays() -> None:
    env = gym.make(DIRECT).unwrapped
    balls = env.setup.balls
    rng = np.random.default_rng(7)
    item = balls.draw(rng)
    name, b = item.name.split("#")
    (expected,) = launched_balls(balls.model, name, 1, int(b), env.setup.task.duration_s)
    for field in ("t", "states", "seen_available", "seen_t", "seen"):
        np.testing.assert_array_equal(getattr(item, field), getattr(expected, field))
    assert item.handover == expected.handover


def test_a_monitor_abort_ends_the_episode_with_its_reason() -> None:
    env = gym.make(DIRECT, launches=LAUNCHES).unwrapped
    slam = np.tile([-1.0, 1.0], 4)  # every antagonist full, every agonist empty: into DoF2's margin
    *_, info, _, _ = _episode(env, lambda k: slam, 0)
    assert info["aborted"] and "safety margin" in info["reason"]
    assert not info["hit"]


def test_the_smash_variant_and_the_target_are_options() -> None:
    env = gym.make(RESIDUAL, smash=True, target=(0.3, 1.0), ball_model=_hit_model()).unwrapped
    default = ReturnConfig().target
    models = env.setup.models
    shifted = models.to_world(models.target(ReturnConfig(target=(0.3, 1.0))))
    assert env.setup.target == pytest.approx(shifted) and env.setup.smash
    assert not np.allclose(shifted, models.to_world(models.target(ReturnConfig(target=default))))
    _, rewards, *_ = _episode(env, zero, HIT_SEED)
    record = env._readout.record(0)
    assert rewards[-1] == reward(record, smash=True)
    if record.racket_hits:
        assert rewards[-1] == pytest.approx(reward(record) * record.top_speed_mps)


def test_bad_options_are_refused_naming_them() -> None:
    with pytest.raises(ValueError, match="launches"):
        gym.make(DIRECT, launches=LAUNCHES / "nowhere")
    with pytest.raises(ValueError, match="smash"):
        gym.make(DIRECT, smash="yes")
    with pytest.raises(ValueError, match="residual_scale"):
        gym.make(RESIDUAL, residual_scale=2.0)


def test_a_feedforward_folded_into_the_accelerations_is_the_rollout_with_that_feedforward() -> None:
    from manual_rollout import manual_trace

    from pamarm.control.params import load_control_config
    from pamarm.control.trajectories import sine
    from pamarm.envs.return_strokes import folded

    theta = load_control_config().manual.array()
    reference = sine(1.0, np.full(4, 0.2), np.zeros(4), 0.3, dt=0.01)
    f = 0.05 * np.sin(np.linspace(0.0, 6.0, reference.t.size))[:, None] * np.array([1.0, -1.0, 0.5, 0.2])
    env = gym.make(pamarm.envs.ENV_IDS[1], reference=folded(reference, f, theta))
    obs, _ = env.reset(seed=3)
    observations = [obs] + [env.step(np.zeros(8))[0] for _ in range(reference.t.size - 1)]
    plain = gym.make(pamarm.envs.ENV_IDS[1], reference=reference)
    from pamarm.control.controller import PIDFF
    from pamarm.control.rollout import rollout

    arm = plain.unwrapped.robot
    control = load_control_config()
    trace = rollout(
        arm, PIDFF(theta, arm.dt), reference, monitor=control.safety.monitor(), seed=3, feedforward=f
    )
    without = manual_trace(plain, seed=3)
    q = np.array(observations)[:, :4]
    np.testing.assert_allclose(q, trace.q, rtol=0.0, atol=1e-9)
    assert np.abs(q - without.q).max() > 1e-4  # the feedforward moved the arm
    with pytest.raises(ValueError, match="k_acc"):
        folded(reference, f, theta * np.array([1, 1, 1, 1, 1, 0, 1]))


FIELDS = ("q", "dq", "ddq", "feedforward", "planned", "returned", "hit", "aborted")
"""A stroke book's per-flight fields."""


def test_the_residual_env_plays_the_strokes_of_a_book_learned_as_return_balls_plays_them(tmp_path) -> None:
    from pamarm.control.trajectories import Reference
    from pamarm.envs.return_strokes import StrokeBook, folded, learn_strokes

    env = gym.make(RESIDUAL, launches=LAUNCHES).unwrapped
    setup = env.setup
    names = [b.name for b in setup.balls.recorded]
    setup.balls.recorded = setup.balls.recorded[:1]  # one flight learned: a few seconds of ILC on the model
    one = learn_strokes(setup, seed=0, progress=False)
    assert one.planned.all() and np.abs(one.feedforward).max() > 0.0  # a stroke with its feedforward
    rest = len(names) - 1  # the other flights: the ready pose, no stroke
    book = dataclasses.replace(
        one,
        names=tuple(names),
        **{k: np.concatenate([getattr(one, k), np.repeat(getattr(one, k)[:1] * 0, rest, 0)]) for k in FIELDS},
    )
    path = book.save(tmp_path / "book.npz")
    loaded = StrokeBook.load(path)
    assert loaded.names == book.names and np.array_equal(loaded.feedforward, book.feedforward)
    played = gym.make(RESIDUAL, launches=LAUNCHES, strokes=path).unwrapped
    played.reset(seed=0)
    while played._resets.current[0].name != names[0]:  # the learned flight's draw
        played.reset()
    command, theta = played.loops.command, played.loops.theta[0]
    np.testing.assert_array_equal(command.q[0], one.q[0])
    t = played.loops.reference.t
    stroke = folded(Reference(t, one.q[0], one.dq[0], one.ddq[0]), one.feedforward[0], theta)
    np.testing.assert_array_equal(command.ddq[0], stroke.ddq)
    assert not np.array_equal(command.ddq[0], one.ddq[0])  # the feedforward rides on the accelerations
    with pytest.raises(ValueError, match="residual env"):
        gym.make(DIRECT, launches=LAUNCHES, strokes=path)
    with pytest.raises(ValueError, match="every recorded flight"):
        gym.make(RESIDUAL, launches=LAUNCHES, strokes=one)
    with pytest.raises(ValueError, match="not a stroke book"):
        gym.make(RESIDUAL, launches=LAUNCHES, strokes=tmp_path / "none.npz")


def test_the_plain_residual_plays_the_stroke_return_balls_plays_without_ilc() -> None:
    """Without a book the zero action's stroke is ``return-balls --ilc 0``'s: its aim, its packaged
    correction and the report delay's lag (``strokes_for``'s ``lag``, one period)."""
    from pamarm.control.intercept import Correction
    from pamarm.control.params import load_control_config
    from pamarm.experiments.return_balls import run_returns
    from pamarm.robot.arm_config import load_arm_config

    task = dataclasses.replace(ReturnConfig(candidates=1), ilc_iterations=0)
    env = gym.make(RESIDUAL, launches=LAUNCHES, return_config=task).unwrapped
    env.reset(seed=0)
    item, setup = env._resets.current[0], env.setup
    assert env._resets.lag == pytest.approx(load_arm_config().sensors.feedback_delay_cycles * env.robot.dt)
    plans = []
    run_returns(
        env.robot,
        [item],
        setup.balls.launcher_of,
        setup.model,
        task,
        control=load_control_config(),
        correction=Correction.of(np.array(task.correction)),  # as return-balls' --policy model
        smash=False,
        delay=load_arm_config().sensors.feedback_delay_cycles,
        seed=0,
        progress=False,
        on_played=lambda i, ball, played, record: plans.append(played.plan),
    )
    (plan,) = plans
    assert plan.reference is not None and env._resets.planned[0]
    for field in ("q", "dq", "ddq"):
        np.testing.assert_array_equal(getattr(env.loops.command, field)[0], getattr(plan.reference, field))


def test_an_aborted_ball_is_logged_with_the_monitors_reason() -> None:
    env = gym.make(DIRECT, launches=LAUNCHES).unwrapped
    slam = np.tile([-1.0, 1.0], 4)
    *_, info, _, _ = _episode(env, lambda k: slam, 0)
    assert env.played[-1]["aborted"] and env.played[-1]["reason"] == info["reason"] != ""
    _episode(env, zero, 1)  # a ball the arm does not abort: no reason
    assert not env.played[-1]["aborted"] and env.played[-1]["reason"] == ""


def test_the_start_posture_holds_the_arm_facing_the_balls_under_the_zero_action() -> None:
    from pamarm.envs.muscle_start import centred, load_return_env_config

    start = load_return_env_config().start
    env = gym.make(DIRECT, launches=LAUNCHES, start_posture=True).unwrapped
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs[:4], start.posture, atol=1e-3)  # at rest there
    np.testing.assert_array_equal(env.loops.reference.q, np.tile(start.posture, (env.loops.n, 1)))
    c = env.centre
    assert c.shape == (8,) and np.all(np.abs(c) < 1.0) and np.allclose(c[0::2], -c[1::2])  # symmetric pairs
    p_min, p_max = env.robot.p_min, env.robot.p_max
    for _ in range(60):
        obs, _, terminated, truncated, info = env.step(np.zeros(8))
        assert not (terminated or truncated)
    np.testing.assert_allclose(info["p_des"], p_min + (c + 1.0) / 2.0 * (p_max - p_min))
    # settled within 10 deg of the posture (DoF1's rest under the held pressures lies a few deg off)
    assert np.max(np.abs(np.rad2deg(obs[:4] - start.posture))) < 10.0
    default = gym.make(DIRECT, launches=LAUNCHES).unwrapped  # unchanged without the option
    assert default.centre is None and np.all(default.loops.reference.q == env.setup.control.stroke.ready)
    with pytest.raises(ValueError, match="start_posture"):
        gym.make(RESIDUAL, launches=LAUNCHES, start_posture=True)
    with pytest.raises(ValueError, match="start_posture"):
        gym.make(DIRECT, launches=LAUNCHES, start_posture=3)
    # the action is the change from the held pressure, clipped to the muscle's range
    a = np.linspace(-1.0, 1.0, 9)[:, None] * np.ones(8)
    u = centred(a, c)
    assert np.array_equal(u[4], c) and np.array_equal(u, np.clip(c + a, -1.0, 1.0))
    assert np.array_equal(centred(np.full((1, 8), 5.0), c)[0], np.clip(c + 1.0, -1.0, 1.0))


def test_the_start_posture_config_is_refused_out_of_range(tmp_path: Path) -> None:
    from pamarm.config import ConfigError
    from pamarm.envs.muscle_start import ReturnEnvConfig, load_return_env_config

    assert load_return_env_config() == ReturnEnvConfig()  # the packaged file holds the defaults

    bad = tmp_path / "return_env.toml"
    bad.write_text("[start]\nposture_deg = [0.0, 95.0, 0.0, 0.0]\n")
    with pytest.raises(ConfigError, match="posture_deg"):
        load_return_env_config(bad)
    bad.write_text("[start]\nhold_s = 0.2\naverage_s = 0.5\n")
    with pytest.raises(ValueError, match="average_s"):
        gym.make(DIRECT, launches=LAUNCHES, start_posture=bad)


def test_the_vector_env_with_the_start_posture_is_the_single_env_arm_for_arm() -> None:
    n, seed, ticks = 2, 3, 200
    actions = np.random.default_rng(1).uniform(-0.3, 0.3, (ticks, n, 8))
    venv = gym.make_vec(
        DIRECT, num_envs=n, vectorization_mode="vector_entry_point", launches=LAUNCHES, start_posture=True
    )
    rows, steps = vector_steps(venv, actions, seed)
    assert_single_envs_replay(
        lambda: gym.make(DIRECT, launches=LAUNCHES, start_posture=True), actions, seed, rows, steps
    )
    venv.close()
