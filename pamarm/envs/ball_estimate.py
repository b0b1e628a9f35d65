"""The ball world's own estimate of the ball as the return env's features (``ball_estimate=True``).

The muscle-space return env's observation holds the tracker's latest raw rows (noisy, late, with
gaps); the group's PPO observed the ball's position and velocity (Büchler et al., T-RO 2022). With
``ball_estimate`` the task adds what the model-based return plans from: the state of the ball
world's filter (:class:`pamarm.world.filter.BallFilter`, the unscented Kalman filter of
``docs/ball.md``, with the ball's launcher's spin prior, as
:func:`pamarm.world.launches.filter_estimate`), fed the tracker's rows only, never the true ball, and
the ball's predicted crossing of the hitting plane ``y = hit_plane_y_m`` (recordings' frame).

Per tracker row ``r`` (:func:`row_estimates`, once per ball at its load; a recorded flight's rows,
hence its estimates, are the same at every draw), after the filter took rows ``0..r`` in their
arrival order (the tracker's latency is constant, so arrival order is capture order):

* the filter's state ``x_r`` (9,) at the row's capture time ``t_r`` (:data:`~pamarm.control.tasks.
  table_tennis_return.E_STATE`, ``E_T``; ``E_READY`` 1 once the filter has a state, from its
  second row);
* the crossing: ``x_r`` flown by the ball's model (:func:`pamarm.world.ball.step`, the filter's
  process, table bounce included) until its ``y`` first falls to ``hit_plane_y_m``, at most
  ``horizon_s`` s; where (``x``, ``z``, m) and when (``t_r + s``, s since launch), linear between the
  two steps around the crossing (``E_CROSS``; ``E_CROSSES`` 0 where the ball is past the plane or
  does not reach it within the horizon).

At tick ``k`` (``t = k T``) the task observes row ``r``, the newest available by ``t``, as
``filter.state_at(t)``: ``x_r`` propagated to ``t`` (:func:`pamarm.world.filter.propagate`; to the
first touch's time after a touch, when the tracker's rows of the incoming ball stop), the flag, and
the crossing's ``x``, ``z``, ``t_cross - t`` and flag (:func:`~pamarm.control.tasks.
table_tennis_return` ``_observe``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numba import njit

from pamarm import numba_cache
from pamarm.config import param, validate
from pamarm.control.tasks.table_tennis_return import (
    E_CROSS,
    E_CROSSES,
    E_READY,
    E_STATE,
    E_T,
    ESTIMATE_COLUMNS,
)
from pamarm.world import ball
from pamarm.world.filter import BallFilter
from pamarm.world.fit import DT, BallModel
from pamarm.world.returner import Ball


@dataclasses.dataclass(frozen=True)
class BallEstimate:
    """``[estimate]`` of ``pamarm/configs/return_env.toml``: the hitting plane of the crossing."""

    hit_plane_y_m: float = param(
        0.08,
        unit="m",
        lo=-1.0,
        hi=3.0,
        source="the y of the start posture's static blade centre (45, 55, 60, 15 deg: 0.082 m, "
        "recordings' frame; the balls fly towards -y), where 56 % of the training flights pass within "
        "the blade's radius (docs/results/returns/ppo/probes/start_posture.json)",
    )
    horizon_s: float = param(
        1.5,
        unit="s",
        lo=0.0,
        hi=5.0,
        source="choice: 40 training flights cross the plane 0.92-1.26 s after their launch (last prediction)",
    )

    def __post_init__(self) -> None:
        validate(self)


@njit(cache=True, error_model="numpy")
def crossing(
    state: np.ndarray, p: np.ndarray, plane_y: float, horizon: float, dt: float, out: np.ndarray
) -> bool:
    """Fly ``state`` (9,) by the ball's model on steps of ``dt`` s until its ``y`` first falls to
    ``plane_y`` (m), at most ``horizon`` s: ``out`` (3,) the crossing's ``x``, ``z`` (m) and its time
    from ``state`` (s), linear between the steps around it. False (``out`` untouched) where the ball
    starts at or past the plane or does not reach it within the horizon."""
    s = state.copy()
    if s[1] <= plane_y:
        return False
    t = 0.0
    while t < horizon:
        x, y, z = s[0], s[1], s[2]
        ball.step(s, p, dt)
        t += dt
        if s[1] <= plane_y:
            f = (y - plane_y) / (y - s[1])
            out[0] = x + f * (s[0] - x)
            out[1] = z + f * (s[2] - z)
            out[2] = t - dt + f * dt
            return True
    return False


def row_estimates(item: Ball, model: BallModel, launcher: str, settings: BallEstimate) -> np.ndarray:
    """(m, :data:`ESTIMATE_COLUMNS`) the filter's estimate after each of ``item``'s tracker rows (its
    rows' order; module docstring), with the spin prior of ``launcher`` (a launcher position of
    ``model``)."""
    p = ball.physics_params(model.config)
    prior = model.prior(launcher)
    filt = BallFilter(p, model.config.filter, prior.spin_mean, prior.spin_cov, DT)
    out = np.zeros((item.seen_t.size, ESTIMATE_COLUMNS))
    cross = np.empty(3)
    for r in np.argsort(item.seen_available, kind="stable"):
        t_r = float(item.seen_t[r])
        filt.update(t_r, item.seen[r])
        if not filt.ready:
            continue
        row = out[r]
        row[E_STATE : E_STATE + ball.STATE_SIZE] = filt.x
        row[E_T] = filt.t
        row[E_READY] = 1.0
        if crossing(filt.x, p, settings.hit_plane_y_m, settings.horizon_s, DT, cross):
            row[E_CROSS : E_CROSS + 2] = cross[:2]
            row[E_CROSS + 2] = filt.t + cross[2]
            row[E_CROSSES] = 1.0
    return out


numba_cache.refresh(__name__)
