"""Return a table-tennis ball (issue 34) as a compiled task: the ball's world stepped beside the arm.

One episode is one ball, from its launch (tick 0) until it lands, leaves or the arm aborts. Before
its episode the environment writes arm ``i``'s ball (:meth:`TableTennisReturn.load`): its true
path on the plant's grid (``path`` (n, 9): recorded, then the fitted model, as the launcher
replays it, :func:`pamarm.world.launcher.replay`; or the parametric launcher's), the row
``handover`` from which the racket can meet it, and what the tracker reported of it (``seen``:
capture time, arrival time, position). Every control period (``advance``, tick ``k``):

* before the handover tick ``k0 = ceil(t_handover / T)`` the ball follows its path;
* from ``k0`` on the ball's world steps it (:func:`pamarm.world.world.advance`: flight, table,
  net, and the racket on the arm's hand from the arm's joint angles of the period's two ends,
  here the true ones, those :func:`pamarm.world.returner.judge` reads from the reports
  ``feedback_delay_cycles`` rows later), as ``judge`` does: the closest ball-racket distance
  before any touch, the touches, the ball's speed after them, a net after a touch, and the first
  table contact after a touch (its landing point on the table's plane) or the ball falling
  ``leave_below_m`` below the table's top end the episode (``terminate``).

Reward of every step: 0 (the group's reward of the whole ball, :func:`pamarm.learning.returns.reward`,
is paid at the episode's end by the environment from :meth:`TableTennisReturn.record`). Features
(``observe``): the ``tracked`` latest tracker positions available by ``t = k T`` (recordings'
frame, m; newest first), each with its age ``t - t_capture`` (s) and a 1/0 flag (a slot without a
position yet: zeros), then ``t`` (s). The controller never reads the true ball: the tracker's rows
are noisy, late and with gaps (:mod:`pamarm.world.tracker`). After a racket touch the tracker's
rows of the incoming ball stop (the features age); the outcome no longer depends on the arm.

With ``ball_estimate`` (:attr:`ReturnTaskSettings.ball_estimate`, off by default) the features go on
with the ball world's own estimate from those rows (:mod:`pamarm.envs.ball_estimate`, written per
row by :meth:`TableTennisReturn.load`): for the newest row ``r`` available by ``t``, the filter's
state ``x_r`` (at the row's capture time ``t_r``) propagated to ``min(t, t_hit)`` by the ball's model
(:func:`pamarm.world.filter.propagate`, as ``BallFilter.state_at``): position (3, m), velocity (3,
m/s), a 1/0 flag (the filter has a state); then the predicted crossing of the hitting plane: ``x``,
``z`` (m), ``t_cross - t`` (s) and a 1/0 flag (zeros where the filter has no state or the ball no
crossing ahead of ``x_r``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from pamarm import numba_cache
from pamarm.config import param, validate
from pamarm.control.tasks.base import compiled_task
from pamarm.robot import kernel
from pamarm.robot.interface import N_DOF
from pamarm.world import ball
from pamarm.world.filter import propagate
from pamarm.world.world import DQ1, NET, Q1, RACKET, TABLE, advance, racket_face

RETURN_STATE = np.dtype(
    [
        ("ball", np.float64, ball.STATE_SIZE),  # the true ball, recordings' frame
        ("before", np.float64, ball.STATE_SIZE),  # the ball at the period's start
        ("joints", np.float64, (4, N_DOF)),  # the world's joint buffer (pamarm.world.world)
        ("hits", np.int64),  # racket touches
        ("closest", np.float64),  # m, ball centre to blade centre before any touch
        ("speed_out", np.float64),  # m/s after the (latest) touch
        ("top_speed", np.float64),  # m/s, largest after a touch
        ("landed", np.bool_),  # the table after a touch (``before``: the ball at that period's start)
        ("net", np.bool_),  # the net after a touch
        ("ended", np.bool_),  # landed or left
        ("t_hit", np.float64),  # s, the first touch's period end (inf: none)
    ]
)
"""Per-arm state of one ball."""
SEEN_T, SEEN_AVAILABLE, SEEN_X = 0, 1, 2
"""Columns of a ``seen`` row: capture time s, arrival time s, position (3,) m."""
# Rows of ``constants``.
C_PERIOD, C_STEPS, C_PATH_DT, C_LEAVE = 0, 1, 2, 3
E_STATE, E_T, E_READY, E_CROSS, E_CROSSES = 0, 9, 10, 11, 14
"""Columns of an ``estimate`` row (:mod:`pamarm.envs.ball_estimate`): the filter's state (9,), its time
s, its flag, the crossing's ``x``, ``z`` (m) and time since launch (s), its flag."""
ESTIMATE_COLUMNS = 15
ESTIMATE_FEATURES = 11
"""Features the estimate adds: position (3), velocity (3), flag, crossing ``x``, ``z``, time to it, flag."""


@dataclass(frozen=True)
class ReturnTaskSettings:
    """The task's own choices (the target and the episode's length are ``returns.toml``'s)."""

    tracked: int = param(
        4, unit="1", lo=1, hi=32, source="choice: four tracker rows (43 ms) give position and velocity"
    )
    leave_below_m: float = param(
        0.3, unit="m", lo=0.0, source="as pamarm.world.returner.judge: the ball is gone 0.3 m below the top"
    )
    max_seen: int = param(
        512, unit="1", lo=8, source="choice: tracker rows per ball; 2.5 s at 10.8 ms is 232"
    )
    ball_estimate: bool = param(
        False,
        source="choice: off keeps the tracker's rows alone (every committed result); on adds the "
        "filter's estimate and the predicted crossing (module docstring)",
    )

    def __post_init__(self) -> None:
        validate(self)


@njit(cache=True, error_model="numpy")
def _reset(task, i, arm, loop) -> None:  # type: ignore[no-untyped-def]
    st = task.state[i]
    mj = kernel.mujoco_views(arm, arm[kernel.N_WARNINGS])
    st.ball[:] = task.path[i, 0]
    st.before[:] = task.path[i, 0]
    for j in range(N_DOF):
        st.joints[Q1, j] = mj[2][j]
        st.joints[DQ1, j] = mj[3][j]
    st.hits = 0
    st.closest = math.inf
    st.speed_out = math.nan
    st.top_speed = math.nan
    st.landed = False
    st.net = False
    st.ended = False
    st.t_hit = math.inf


@njit(cache=True, error_model="numpy")
def _advance(task, i, arm, loop) -> None:  # type: ignore[no-untyped-def]
    st = task.state[i]
    if st.ended:
        return
    c = task.constants
    period, n_steps = c[C_PERIOD], int(c[C_STEPS])
    mj = kernel.mujoco_views(arm, arm[kernel.N_WARNINGS])
    q, dq = mj[2].copy(), mj[3].copy()
    k, k0 = loop.k, task.k0[i]
    path = task.path[i]
    if k <= k0:  # the launcher's path (recorded or drawn) until the racket can meet the ball
        row = min(round(k * period / c[C_PATH_DT]), path.shape[0] - 1)
        st.ball[:] = path[row]
        for j in range(N_DOF):
            st.joints[Q1, j] = q[j]
            st.joints[DQ1, j] = dq[j]
        return
    st.before[:] = st.ball
    events = advance(st.ball, task.p, task.w, st.joints, q, dq, period, n_steps)
    if st.hits == 0:  # judge's closest: the ball and the blade at the period's start
        centre, normal = np.empty(3), np.empty(3)
        racket_face(st.joints, period, 0.0, task.w, centre, normal)
        d = 0.0
        for a in range(3):
            d += (st.before[a] - centre[a]) ** 2
        st.closest = min(st.closest, math.sqrt(d))
    speed = math.sqrt(st.ball[3] ** 2 + st.ball[4] ** 2 + st.ball[5] ** 2)
    if events & RACKET:
        st.hits += 1
        st.speed_out = speed
        st.top_speed = speed
        if st.t_hit == math.inf:
            st.t_hit = k * period
        return
    if st.hits > 0:
        st.top_speed = max(st.top_speed, speed)
        st.net = st.net or (events & NET) != 0
        if events & TABLE:
            st.landed = True
            st.ended = True
            return
    if st.ball[2] < task.p[ball.P_TABLE_Z] - c[C_LEAVE]:
        st.ended = True


@njit(cache=True, error_model="numpy")
def _reward(task, i, arm, loop) -> float:  # type: ignore[no-untyped-def]
    return 0.0


@njit(cache=True, error_model="numpy")
def _terminate(task, i, arm, loop) -> bool:  # type: ignore[no-untyped-def]
    return task.state[i].ended


@njit(cache=True, error_model="numpy")
def _observe(task, i, arm, loop, out) -> None:  # type: ignore[no-untyped-def]
    t = loop.k * task.constants[C_PERIOD]
    st, seen = task.state[i], task.seen[i]
    last = -1  # the newest row available by t (rows are in arrival order), captured before a touch
    for r in range(task.n_seen[i]):
        if seen[r, SEEN_AVAILABLE] > t + 1e-12 or seen[r, SEEN_T] >= st.t_hit:
            break
        last = r
    slots = task.tracked
    for s in range(slots):
        r = last - s
        base = 5 * s
        if r >= 0:
            for a in range(3):
                out[base + a] = seen[r, SEEN_X + a]
            out[base + 3] = t - seen[r, SEEN_T]
            out[base + 4] = 1.0
        else:
            for a in range(5):
                out[base + a] = 0.0
    out[5 * slots] = t
    if task.estimated:
        _observe_estimate(task, i, last, t, out[5 * slots + 1 :])


@njit(cache=True, error_model="numpy")
def _observe_estimate(task, i, last, t, out) -> None:  # type: ignore[no-untyped-def]
    """The estimate's features (module docstring) of arm ``i`` from its row ``last`` (-1: none) at ``t``."""
    for a in range(ESTIMATE_FEATURES):
        out[a] = 0.0
    if last < 0:
        return
    row = task.estimate[i, last]
    if row[E_READY] == 0.0:
        return
    s = np.empty((1, ball.STATE_SIZE))
    for a in range(ball.STATE_SIZE):
        s[0, a] = row[E_STATE + a]
    h = min(t, task.state[i].t_hit) - row[E_T]
    if h > 0.0:
        propagate(s, task.p, h, task.constants[C_PATH_DT])
    for a in range(6):
        out[a] = s[0, a]
    out[6] = 1.0
    if row[E_CROSSES] != 0.0:
        out[7] = row[E_CROSS]
        out[8] = row[E_CROSS + 1]
        out[9] = row[E_CROSS + 2] - t
        out[10] = 1.0


@compiled_task(reset=_reset, advance=_advance, reward=_reward, terminate=_terminate, observe=_observe)
class TableTennisReturn(NamedTuple):
    """Constants, each arm's ball and its state (module docstring).

    Attributes:
        p: the ball's constants (:func:`pamarm.world.ball.physics_params`).
        w: the world's racket and placement constants (``pamarm.world.world``'s ``N_WORLD_PARAMS``).
        constants: ``[period s, plant steps per period, path step s, leave_below_m]``.
        tracked: tracker rows in the features.
        path: (N, n, 9) each arm's true ball on the plant's grid from the launch.
        k0: (N,) the tick from which the world steps the ball.
        seen: (N, m, 5) the tracker's rows (:data:`SEEN_T`, ...), in arrival order; n_seen: (N,) rows used.
        state: (N,) :data:`RETURN_STATE`.
        estimated: 1 where the features hold the ball's estimate (``ball_estimate``), else 0.
        estimate: (N, m, :data:`ESTIMATE_COLUMNS`) the estimate after each row of ``seen`` (its order).
    """

    p: np.ndarray
    w: np.ndarray
    constants: np.ndarray
    tracked: int
    path: np.ndarray
    k0: np.ndarray
    seen: np.ndarray
    n_seen: np.ndarray
    state: np.ndarray
    estimated: int
    estimate: np.ndarray

    @classmethod
    def of(
        cls,
        p: np.ndarray,
        w: np.ndarray,
        period: float,
        n_steps: int,
        path_dt: float,
        path_rows: int,
        n_arms: int,
        settings: ReturnTaskSettings,
    ) -> TableTennisReturn:
        """The task for ``n_arms`` arms, balls of ``path_rows`` rows every ``path_dt`` s not yet loaded."""
        return cls(
            np.ascontiguousarray(p, dtype=float),
            np.ascontiguousarray(w, dtype=float),
            np.array([period, n_steps, path_dt, settings.leave_below_m], dtype=float),
            settings.tracked,
            np.zeros((n_arms, path_rows, ball.STATE_SIZE)),
            np.zeros(n_arms, dtype=np.int64),
            np.zeros((n_arms, settings.max_seen, 5)),
            np.zeros(n_arms, dtype=np.int64),
            np.zeros(n_arms, RETURN_STATE),
            int(settings.ball_estimate),
            np.zeros((n_arms, settings.max_seen if settings.ball_estimate else 1, ESTIMATE_COLUMNS)),
        )

    def n_features(self) -> int:
        """Features per observation row: ``tracked`` x (position, age, flag), the time, then the
        estimate's :data:`ESTIMATE_FEATURES` where ``estimated``."""
        return 5 * self.tracked + 1 + (ESTIMATE_FEATURES if self.estimated else 0)

    def load(
        self,
        i: int,
        states: np.ndarray,
        handover_t: float,
        seen_t: np.ndarray,
        seen_available: np.ndarray,
        seen: np.ndarray,
        estimates: np.ndarray | None = None,
    ) -> None:
        """Write arm ``i``'s next ball: its true ``states`` (n, 9) on the path's grid (the last row
        repeats past n), the time ``handover_t`` s from which the world steps it, and the tracker's
        rows (capture times (m,), arrival times (m,), positions (m, 3)), kept in arrival order; where
        ``estimated``, the estimate after each row (m, :data:`ESTIMATE_COLUMNS`, the rows' order,
        :func:`pamarm.envs.ball_estimate.row_estimates`)."""
        if self.estimated and (estimates is None or estimates.shape != (seen_t.size, ESTIMATE_COLUMNS)):
            raise ValueError(f"estimates: the task observes the ball's estimate, ({seen_t.size}, 15) rows")
        rows = self.path.shape[1]
        n = min(rows, states.shape[0])
        self.path[i, :n] = states[:n]
        self.path[i, n:] = states[n - 1]
        period = self.constants[C_PERIOD]
        self.k0[i] = math.ceil(handover_t / period - 1e-9)
        order = np.argsort(seen_available, kind="stable")[: self.seen.shape[1]]
        m = order.size
        self.seen[i, :m, SEEN_T] = seen_t[order]
        self.seen[i, :m, SEEN_AVAILABLE] = seen_available[order]
        self.seen[i, :m, SEEN_X:] = seen[order]
        self.n_seen[i] = m
        if self.estimated:
            self.estimate[i, :m] = estimates[order]  # type: ignore[index]

    def record(self, i: int, target: np.ndarray, *, aborted: bool = False, reason: str = "") -> Any:
        """Arm ``i``'s ball as :func:`pamarm.world.returner.judge` records it: the landing point the
        table-plane crossing of the free flight from the landing period's start; returned when
        touched once, no net after it and its first table contact on the opponent's half; ``target``
        (3,) the landing target (recordings' frame)."""
        from pamarm.world.returner import BallRecord, landing_point  # the returner's rollout imports the tick

        st, p, c = self.state[i], self.p, self.constants
        landing = np.full(3, math.nan)
        if st["landed"]:
            landing = landing_point(st["before"], st["ball"], p, c[C_PERIOD], int(c[C_STEPS]))
        return BallRecord.of(
            hits=int(st["hits"]),
            net=bool(st["net"]),
            landing=landing,
            target=target,
            p=p,
            speed_out_mps=float(st["speed_out"]),
            top_speed_mps=float(st["top_speed"]),
            closest_m=float(st["closest"]),
            aborted=aborted,
            reason=reason,
        )


numba_cache.refresh(__name__)
