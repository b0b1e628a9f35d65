"""The learned shift of the planner's predicted ball after the bounce (``pamarm.world.prediction_shift``):
off it leaves the prediction as it was; on it moves the ball after the bounce by the learned amount,
for the hits and the rehearsals' ball alike; learned from balls it recovers a shift that is there."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pamarm.world import ball
from pamarm.world.config import load_table_tennis_config
from pamarm.world.prediction_shift import PredictionShift, fit_shift, hit_errors, mean_shift, ridge
from pamarm.world.returner import Ball, ShotModels, load_return_config

# a recorded launch (ball_gun_pos_2/20190715-190643.json, its first sample: position m, velocity m/s)
LAUNCH = np.array([0.853, 3.082, 0.138, 0.176, -4.038, 2.622, 0.0, 0.0, 0.0])
T_PLAN = 0.3


@pytest.fixture(scope="module")
def models():
    return ShotModels(load_table_tennis_config())


def _shift() -> PredictionShift:
    gain = np.zeros((3, 9))
    gain[0, 3], gain[1, 4], gain[2, 5] = 0.01, -0.005, 0.008  # m per m/s
    return PredictionShift(np.array([0.01, 0.03, -0.02]), gain)


def _state_at(models: ShotModels, launch: np.ndarray, t: float) -> np.ndarray:
    return ball.simulate(launch, models.p, np.array([t]), models.dt)[0]


def test_a_zero_shift_is_none_and_leaves_the_models_as_they_are(models):
    shift = PredictionShift.of((0.0, 0.0, 0.0), (0.0,) * 27)
    assert shift is None
    assert models.shifted(shift) is models
    k, state = models.rehearsal_ball(LAUNCH, T_PLAN, 0.002, 1.0)
    assert k == 150 and state is LAUNCH


def test_the_packaged_shift_is_a_constant_offset(models):
    task = load_return_config()
    shift = PredictionShift.of(task.prediction_shift_m, task.prediction_shift_gain)
    assert shift is not None and not shift.gain.any()
    np.testing.assert_allclose(shift(LAUNCH), task.prediction_shift_m)


def test_the_predicted_ball_moves_by_the_shift_after_the_bounce_only(models):
    s = _state_at(models, LAUNCH, T_PLAN)
    plain = models.predict(s, T_PLAN, 0.8, 0.002)
    moved = models.shifted(_shift()).predict(s, T_PLAN, 0.8, 0.002)
    after = plain.after_bounce()
    assert 0 < after.sum() < after.size
    np.testing.assert_array_equal(moved.position[~after], plain.position[~after])
    np.testing.assert_allclose(
        models.to_world(moved.position[after]) - models.to_world(plain.position[after]),
        np.tile(_shift()(s), (after.sum(), 1)),
        atol=1e-12,
    )
    np.testing.assert_array_equal(moved.velocity, plain.velocity)


def test_the_rehearsals_ball_flies_the_shifted_path(models):
    """The state a rehearsal's world starts from, flown on, is the shifted prediction."""
    s, dt = _state_at(models, LAUNCH, T_PLAN), 0.002
    shifted = models.shifted(_shift())
    k, start = shifted.rehearsal_ball(s, T_PLAN, dt, 1.0)
    assert k > round(T_PLAN / dt) and start[5] > 0.0  # after the bounce, going up
    later = ball.simulate(start, models.p, np.array([0.1]), models.dt)[0]
    pred = shifted.predict(s, T_PLAN, 1.0, 0.002)
    i = int(np.argmin(np.abs(pred.t - (k * dt + 0.1))))
    np.testing.assert_allclose(models.to_world(pred.position[i]), later[:3], atol=2e-3)
    assert np.linalg.norm(models.to_world(pred.position[i]) - later[:3]) < 0.1 * np.linalg.norm(_shift()(s))


def test_the_ridge_recovers_a_linear_shift():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(40, 9)) * [0.1, 0.1, 0.05, 0.5, 0.5, 0.5, 10.0, 10.0, 10.0]
    truth = _shift()
    y = x @ truth.gain.T + truth.offset
    fit = ridge(x, y, 1e-9)
    np.testing.assert_allclose(fit.gain, truth.gain, atol=1e-6)
    np.testing.assert_allclose(fit.offset, truth.offset, atol=1e-6)
    _, penalty = fit_shift(x, y + rng.normal(scale=1e-4, size=y.shape), penalties=(1e-3, 1e3))
    assert penalty == 1e-3  # the shift is there: the small penalty predicts the left-out balls


def test_a_shift_learned_from_balls_is_the_one_their_true_paths_carry(models):
    """Balls whose true path is the model's shifted after the bounce by ``d̂(s)``: their hit errors
    are that shift, and the ridge on them finds it."""
    truth, dt = _shift(), 0.002
    balls, records, states = [], {}, {}
    t = np.arange(0.0, 1.2, dt)
    for i, dv in enumerate(np.linspace(-0.3, 0.3, 12)):
        launch = LAUNCH + np.array([0.02 * (i % 3), 0.0, 0.0, 0.1 * (i % 4), dv, -0.5 * dv, 0, 0, 0])
        path = ball.simulate(launch, models.p, t, models.dt)
        s = _state_at(models, launch, T_PLAN)
        up = int(np.flatnonzero((path[1:, 5] > 0.0) & (path[:-1, 5] <= 0.0))[0]) + 1
        path[up:, :3] += truth(s)
        name = f"gun/{i}"
        balls.append(Ball(name, t, path, len(t) - 1, np.zeros(0), np.zeros(0), np.zeros((0, 3))))
        records[name] = {"plan": {"t_hit_s": float(t[up] + 0.15)}}
        states[name] = s
    task = dataclasses.replace(load_return_config(), t_plan_s=T_PLAN)
    names, x, d = hit_errors(balls, records, models, lambda b, _t: states[b.name], task)
    assert len(names) == 12
    np.testing.assert_allclose(d, np.array([truth(s) for s in x]), atol=3e-3)
    learned, _ = fit_shift(x, d, penalties=(1e-6,))
    np.testing.assert_allclose(np.array([learned(s) for s in x]), d, atol=1e-3)


def test_the_mean_shift_is_the_mean_error_and_no_gain():
    errors = np.array([[0.0, 0.03, 0.01], [0.01, 0.05, 0.0], [-0.01, 0.04, 0.02]])
    shift = mean_shift(errors)
    np.testing.assert_allclose(shift(LAUNCH), [0.0, 0.04, 0.01])
    assert not shift.gain.any()
