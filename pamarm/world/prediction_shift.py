"""A learned shift of the planner's predicted ball after the table's bounce (issue 34, ninth pass).

The plan is made at ``t_plan`` from the filter's state ``s`` (9,: position m, velocity m/s, spin rad/s,
recordings' frame) through the ball model's bounce; against the real ball the prediction at the
planned hit is off by ``d = x_true - x_pred`` (0.043 m median over the 203 recorded flights,
``docs/results/returns/README.md``). Part of ``d`` follows from ``s``: the shift

    d̂(s) = b + G s        (b (3,) m, G (3, 9) m per unit of s)

is learned from the balls of one ``return-balls`` run (the training set: DIR's 52): the packaged
shift is their mean error, ``G = 0`` (:func:`mean_shift`); :func:`fit_shift` is the ridge regression
of ``d`` on ``s``, each feature standardized, the penalty ``λ`` by leave-one-out (measured, not
packaged: it predicts ``d`` better on held-out balls but returned fewer; ``docs/results/returns/README.md``,
ninth pass). The planner moves every predicted position after the first bounce by ``d̂(s)``
(:meth:`pamarm.world.returner.ShotModels.predict`): the hits, the rehearsals' ball and the second
look all read that prediction. ``b = 0, G = 0`` is no shift.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from pamarm.world.returner import Ball, ReturnConfig, ShotModels

STATE = 9
"""The filter's state: position (3), velocity (3), spin (3)."""
PENALTIES = tuple(10.0 ** np.arange(-2.0, 4.01, 0.25))
"""The ridge penalties ``λ`` (on standardized features) leave-one-out chooses from."""


@dataclass(frozen=True)
class PredictionShift:
    """``d̂(s) = offset + gain @ s``, m, recordings' frame (module docstring).

    Attributes:
        offset: (3,) m; gain: (3, 9) m per unit of the filter's state.
    """

    offset: np.ndarray
    gain: np.ndarray

    @classmethod
    def of(cls, offset: Sequence[float], gain: Sequence[float]) -> PredictionShift | None:
        """The shift of the configuration's ``offset`` (3,) and row-major ``gain`` (27,); None when
        both are zero (no shift)."""
        b, g = np.asarray(offset, float), np.asarray(gain, float).reshape(3, STATE)
        return None if not (b.any() or g.any()) else cls(b, g)

    def __call__(self, state: np.ndarray) -> np.ndarray:
        """(3,) m: the shift of the ball predicted from the filter's ``state`` (9,)."""
        return self.offset + self.gain @ np.asarray(state, float)


def mean_shift(errors: np.ndarray) -> PredictionShift:
    """The constant shift ``b = mean(d)``, ``G = 0``, of the errors (n, 3), m."""
    return PredictionShift(np.asarray(errors, float).mean(0), np.zeros((3, STATE)))


def ridge(x: np.ndarray, y: np.ndarray, penalty: float) -> PredictionShift:
    """The ridge fit ``y ≈ b + G x`` on standardized ``x`` (n, 9), ``y`` (n, 3):
    ``W = (ZᵀZ + λI)⁻¹ Zᵀ(y - ȳ)``, ``Z = (x - μ)/σ``; returned in ``x``'s units,
    ``G = (W/σ)ᵀ``, ``b = ȳ - G μ``."""
    mu, sd = x.mean(0), x.std(0)
    sd = np.where(sd > 0.0, sd, 1.0)
    z = (x - mu) / sd
    w = np.linalg.solve(z.T @ z + penalty * np.eye(x.shape[1]), z.T @ (y - y.mean(0)))
    gain = (w / sd[:, None]).T
    return PredictionShift(y.mean(0) - gain @ mu, gain)


def loo_error(x: np.ndarray, y: np.ndarray, penalty: float) -> float:
    """The summed squared leave-one-out error (m²) of :func:`ridge` at ``penalty``."""
    keep = np.ones(len(y), bool)
    total = 0.0
    for i in range(len(y)):
        keep[:] = True
        keep[i] = False
        total += float(np.sum((ridge(x[keep], y[keep], penalty)(x[i]) - y[i]) ** 2))
    return total


def fit_shift(
    states: np.ndarray, errors: np.ndarray, penalties: Sequence[float] = PENALTIES
) -> tuple[PredictionShift, float]:
    """The shift of :func:`ridge` on ``states`` (n, 9) and ``errors`` (n, 3), m, with the penalty of
    ``penalties`` whose leave-one-out error is least; ``(shift, penalty)``."""
    best, best_err = math.nan, math.inf
    for lam in penalties:
        err = loo_error(states, errors, lam)
        if err < best_err:
            best, best_err = float(lam), err
    return ridge(states, errors, best), best


def hit_errors(
    balls: Sequence[Ball],
    records: dict[str, dict[str, Any]],
    models: ShotModels,
    estimate: Callable[[Ball, float], np.ndarray],
    task: ReturnConfig,
) -> tuple[list[str], np.ndarray, np.ndarray]:
    """Per planned ball of a run (``records``: its ``balls.json`` by name): the filter's state (9,) at
    ``task.t_plan_s`` and the error ``d = x_true - x_pred`` (3,) m, recordings' frame, of the ball
    ``models`` predict from it at the record's hit time against the ball's true path there;
    ``(names, states (n, 9), errors (n, 3))``; to learn a shift, ``models`` without one and the
    records of a run without one."""
    names, states, errors = [], [], []
    for b in balls:
        plan = records[b.name]["plan"]
        if not plan:
            continue
        t_hit = plan["t_hit_s"]
        state = estimate(b, task.t_plan_s)
        predicted = models.position_at(state, task.t_plan_s, t_hit, task.prediction_step_s)
        j = int(np.argmin(np.abs(b.t - t_hit)))
        names.append(b.name)
        states.append(state)
        errors.append(b.states[j, :3] - models.to_world(predicted))
    return names, np.array(states).reshape(-1, STATE), np.array(errors).reshape(-1, 3)
