"""The model-based return of one ball: observe, predict, plan, stroke, and judge where the ball went.

One ball (``docs/table-tennis.md``):

1. **observe** the tracked positions up to ``t_plan`` (a recorded flight's own samples, or a
   tracker's) and filter them (:class:`pamarm.world.filter.BallFilter`): the controller never
   reads the true ball;
2. **predict** the flight from the filter's state with the ball's model
   (:func:`pamarm.world.ball.simulate`, table bounce included), in the arm's frame
   (:func:`pamarm.world.scene.to_arm_frame`);
3. **plan** where, when and how to meet it (:func:`pamarm.control.intercept.plan_hits`), inverting
   the racket impact of the world (:func:`pamarm.world.racket.impact`, called, not copied) and the
   flight to the table and over the net (:meth:`ShotModels.flight`);
4. **stroke**: a joint trajectory through the hit (:func:`pamarm.control.stroke.stroke`), tracked
   by the paper's controller through the ordinary rollout (:func:`pamarm.control.rollout.rollout`)
   on any robot, in process or served; with a model of the arm, the strokes of the best hits are
   first learned and tried on it against the predicted ball and re-planned (:func:`rehearse`);
5. **judge**: the ball's world (:class:`pamarm.world.world.World`) is stepped over the arm's
   reported joint angles, period by period, from the launch on: where the ball met the racket,
   the net and the table (:func:`judge`).

The world reads the arm's *reported* joints: a report is ``feedback_delay_cycles`` periods late, so
the world takes the report that describes each period (``delay`` rows later in the trace). The ball
does not push the arm (2.7 g against a 90 g racket on a stiff loop), so stepping the world after the
rollout over its trace equals stepping it beside the arm; the plan uses only what was observed
before ``t_plan`` and the arm holds its ready pose until then whatever the plan, so planning first and
rolling out the whole stroke after is causal. A re-plan at ``replan_s`` (:func:`play_ball`) uses what
was observed by then, and its stroke and feedforward equal the first ones up to ``replan_s``: the
arm's trace up to there is the one the first stroke gives, so that is causal too.
"""

from __future__ import annotations

import copy
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit

from pamarm import numba_cache
from pamarm.config import load, param
from pamarm.control.controller import PIDFF
from pamarm.control.ilc import LearningLaw
from pamarm.control.intercept import (
    Aim,
    BallPrediction,
    Correction,
    Hit,
    RacketGeometry,
    contact_state,
    corrected,
    first_after_bounce,
    plan_hits,
)
from pamarm.control.rollout import rollout
from pamarm.control.safety import SafetyMonitor
from pamarm.control.stroke import StrokeConfig, stroke
from pamarm.control.trace import Trace
from pamarm.control.trajectories import Reference, via_points
from pamarm.learning.ilc import IlcProblem, learn_feedforward
from pamarm.learning.seeding import derived_seed
from pamarm.robot.interface import N_DOF, Robot
from pamarm.robot.kinematics import D4
from pamarm.world import ball
from pamarm.world.config import TableTennisConfig
from pamarm.world.prediction_shift import PredictionShift
from pamarm.world.racket import blade_offset, half_thickness, impact, racket_velocity_for
from pamarm.world.scene import placement_rotation
from pamarm.world.world import NET, RACKET, TABLE, World

_CHOICE = "choice: docs/table-tennis.md, The return"
MAX_FLIGHT_S = 10.0
"""s: the longest a judged ball is followed (one that neither lands nor falls)."""
REHEARSAL_STREAM = 5
"""The noise stream of a rehearsal's rollout on the model (:func:`pamarm.learning.seeding.derived_seed`;
the ILC's are 3 and 4): never the played ball's noise."""
MAX_FIX = 2.0
"""m and m/s: the largest racket offset a rehearsal's correction may add per component (a runaway guard)."""


@dataclass(frozen=True)
class ReturnConfig:
    """The return's task: where the ball should land, its pace, when the plan is made
    (``pamarm/configs/returns.toml``)."""

    target: tuple[float, ...] = param(
        (0.0, 0.685),
        unit="m",
        lo=-3.0,
        hi=3.0,
        source="the centre of the opponent's half: (0, length / 4) from the table's centre (ITTF 2.74 m)",
        length=2,
    )
    flight_time_s: float = param(
        1.5,
        unit="s",
        lo=0.1,
        hi=2.0,
        source="the free pace's starting guess; a preferred pace when pace_weight_mps > 0 (measured: 52 "
        "recorded flights, 0.55 / 1.2 / 1.5 s, docs/results/returns/README.md)",
    )
    smash_flight_time_s: float = param(0.25, unit="s", lo=0.05, hi=2.0, source=_CHOICE + "; about 12 m/s out")
    pace_weight_mps: float = param(
        0.0,
        unit="m/s",
        lo=0.0,
        hi=10.0,
        source=_CHOICE + "; the flight time's weight against the landing point's; 0: the pace is free, "
        "the plan asks least of the arm",
    )
    smash_pace_weight_mps: float = param(0.1, unit="m/s", lo=0.0, hi=10.0, source=_CHOICE)
    effort_weight: float = param(
        0.05,
        unit="m",
        lo=0.0,
        hi=1.0,
        source=_CHOICE
        + "; the joints' share of their speed and swing room against the landing point's error",
    )
    net_margin_m: float = param(
        0.05, unit="m", lo=0.0, hi=1.0, source=_CHOICE + "; the planned ball's bottom over the net's top"
    )
    t_plan_s: float = param(
        0.3, unit="s", lo=0.02, hi=2.0, source=_CHOICE + "; the crude check of issue 33 observed 0.2 s"
    )
    replan_s: float = param(
        0.75,
        unit="s",
        lo=0.0,
        hi=2.0,
        source=_CHOICE + "; the second look: the prediction at the planned hit from what was tracked by "
        "then; at or before t_plan_s none. 0.75 s, chosen on DIR (probes/look_time.py): after every "
        "bounce, the prediction's error at the hit 0.007 m median, 0.023 at most, against 0.018 and "
        "0.075 at 0.7 s, with 0.10 s or more left before the hit (docs/results/returns/README.md, "
        "eleventh pass; braked re-plans at 0.5 s returned 195 of 203 against 196 without, sixth pass)",
    )
    replan_tolerance_m: float = param(
        0.0,
        unit="m",
        lo=0.0,
        hi=3.0,
        source=_CHOICE + "; the stroke is re-planned from the arm's reference at replan_s when the "
        "predicted ball at the planned hit moved more than this (0: every stroke is looked at again; "
        "with replan_check the model's judgement decides, eleventh pass; the sixth pass's 0.05 m, two "
        "thirds of the blade's radius, for braked re-plans)",
    )
    replan_brake: bool = param(
        False,
        source=_CHOICE + "; a re-plan brakes the stroke being played to rest and swings again (the "
        "sixth pass); false: a late correction, one quintic from the arm's reference at replan_s "
        "straight into the new hit, inside the arm's accelerations (pamarm.control.stroke)",
    )
    replan_check: bool = param(
        True,
        source=_CHOICE + "; true: the stroke being played is first judged on the arm's model against "
        "the ball predicted at replan_s, re-planned only when it does not keep it (Rehearsal.kept), and "
        "kept when no re-plan scores better (docs/results/returns/README.md, eleventh pass); false: "
        "re-planned wherever the prediction moved more than replan_tolerance_m",
    )
    replan_landing_m: float = param(
        0.5,
        unit="m",
        lo=0.0,
        hi=10.0,
        source=_CHOICE + "; with replan_check, the stroke being played is re-planned too where the model "
        "lands the later prediction more than this from the target (the opponent's half reaches 0.685 m "
        "along and 0.76 m across from it; no DIR ball is re-planned by it, on all 203 it returns 199 "
        "against 198 without, docs/results/returns/README.md, eleventh pass)",
    )
    horizon_s: float = param(
        1.6, unit="s", lo=0.2, hi=5.0, source=_CHOICE + "; a recorded flight lasts ~1.3 s"
    )
    prediction_step_s: float = param(
        0.002,
        unit="s",
        lo=1e-4,
        hi=0.02,
        source=_CHOICE + "; numerical: the spacing of the predicted samples the planner picks its hits "
        "from and reads the predicted ball at (the flight itself is integrated at the plant's 1 ms)",
    )
    duration_s: float = param(2.5, unit="s", lo=0.5, hi=10.0, source=_CHOICE + "; launch to landing")
    candidates: int = param(6, unit="1", lo=1, hi=100, source=_CHOICE)
    contact_along_m: tuple[float, ...] = param(
        (0.02, 0.04),
        unit="m",
        lo=-0.07,
        hi=0.07,
        source=_CHOICE + "; points of the blade off its centre the plan may meet the ball at, along the "
        "blade's axis toward its tip (the blade's radius is 0.076 m, [racket] of table_tennis.toml)",
    )
    contact_across_m: tuple[float, ...] = param(
        (0.0,),
        unit="m",
        lo=-0.07,
        hi=0.07,
        source=_CHOICE + "; the same across the blade (the hand's x); every pair of the two but the "
        "centre is a contact point (intercept.plan_hits)",
    )
    offcentre_demand: float = param(
        0.6,
        unit="1",
        lo=0.0,
        hi=1.0,
        source=_CHOICE + "; the off-centre contact points are planned when the best hit at the blade's "
        "centre asks more of the arm than this (intercept.demand) or none is feasible; chosen on DIR "
        "(docs/results/returns/README.md, fifth pass: its returned balls asked at most 0.56)",
    )
    landing_tolerance_m: float = param(
        0.02,
        unit="m",
        lo=0.0,
        hi=3.0,
        source=_CHOICE + "; the landing error a feasible hit may keep (intercept.plan_at)",
    )
    ilc_iterations: int = param(
        10,
        unit="1",
        lo=0,
        hi=100,
        source=_CHOICE + "; ILC trials per planned stroke on the arm's model before it is played; 0: none",
    )
    rehearsals: int = param(
        2,
        unit="1",
        lo=0,
        hi=20,
        source=_CHOICE + "; re-plans judged on the arm's model against the predicted ball (rehearse)",
    )
    rehearsal_ilc_iterations: int = param(
        4,
        unit="1",
        lo=1,
        hi=100,
        source=_CHOICE + "; ILC trials of a re-planned stroke, from its predecessor's",
    )
    rehearsal_aim_gain: float = param(
        0.5,
        unit="1",
        lo=0.0,
        hi=2.0,
        source=_CHOICE + "; the share of a rehearsal's landing miss the aim moves by",
    )
    rehearsal_racket_gain: float = param(
        0.5,
        unit="1",
        lo=0.0,
        hi=2.0,
        source=_CHOICE + "; the share of the racket state a rehearsal fell short of the next hit adds",
    )
    rehearsal_candidates: int = param(
        3,
        unit="1",
        lo=1,
        hi=20,
        source=_CHOICE + "; the best feasible hits whose strokes are each rehearsed once on the model",
    )
    rehearsal_tolerance_m: float = param(
        0.05,
        unit="m",
        lo=0.0,
        hi=3.0,
        source=_CHOICE + "; a rehearsal landing this near the target ends the loop",
    )
    rehearsal_edge_margin_m: float = param(
        0.03,
        unit="m",
        lo=0.0,
        hi=0.07,
        source=_CHOICE + "; a rehearsal counts as returning the predicted ball only when it met it at "
        "least this far inside the blade's edge (BallRecord.edge_m; the blade's radius is 0.076 m): "
        "the real ball is met off the predicted one by the prediction's in-plane error, sigma 0.012-"
        "0.014 m on DIR's 52 balls (median 0.0141, p90 0.0291 m), and 0.03 m is about 2.3 sigma, a "
        "contact there met with P 0.98-0.99; on DIR 0.02-0.05 m all returned 50 of 52, at all 203 0.03 m "
        "returned 196 against 195 without (docs/results/returns/README.md, tenth pass); 0: any return",
    )
    aim_offset: tuple[float, ...] = param(
        (0.0, 0.0),
        unit="m",
        lo=-1.0,
        hi=1.0,
        source="learned: the landing point's bias on real balls, the plan aims at target + aim_offset "
        "(pamarm.learning.returns; docs/results/returns/README.md)",
        length=2,
    )
    prediction_shift_m: tuple[float, ...] = param(
        (0.0033, 0.038378, 0.010327),
        unit="m",
        lo=-0.5,
        hi=0.5,
        source="learned on DIR's 52 balls, their mean error at the planned hit "
        "(pamarm.world.prediction_shift.mean_shift; docs/results/returns/README.md, ninth pass): the "
        "offset b of the shift b + G s of the predicted ball after the bounce, s the filter's state at "
        "t_plan_s; 0 with a zero gain: none",
        length=3,
    )
    prediction_shift_gain: tuple[float, ...] = param(
        (0.0,) * 27,
        unit="m per m, m/s, rad/s",
        lo=-10.0,
        hi=10.0,
        source="learned with prediction_shift_m: the gain G (3 x 9, row-major) of the shift on the "
        "filter's state (position, velocity, spin; recordings' frame); 0: the mean shift (the ridge "
        "fit_shift returned 191 of the 203 recorded flights against the mean's 195, ninth pass)",
        length=27,
    )
    correction: tuple[float, ...] = param(
        (0.0,) * 7,
        unit="s, m, m/s",
        lo=-2.0,
        hi=2.0,
        source="learned: the model-based return's packaged Correction (dt, dp, dv); benchmarks/returns.py",
        length=7,
    )


def load_return_config(path: str | Path | None = None) -> ReturnConfig:
    """Load ``path`` (default ``pamarm/configs/returns.toml``); the stroke is ``control.toml``'s."""
    return load(ReturnConfig, path, "returns.toml")


def contact_points(task: ReturnConfig) -> tuple[tuple[float, float], ...]:
    """The blade's points off its centre the plan may meet the ball at, ``(s_x, s_u)`` m
    (:attr:`~pamarm.control.intercept.Hit.contact`): every pair of ``contact_across_m`` and
    ``contact_along_m`` but the centre."""
    return tuple((float(x), float(u)) for u in task.contact_along_m for x in task.contact_across_m if x or u)


@njit(cache=True, error_model="numpy")
def _flight(s0: np.ndarray, p: np.ndarray, h: float, t_max: float) -> np.ndarray:
    """(t, x, y, z, c) of free flight from ``s0`` (9,) to the ball's bottom reaching the table's plane
    moving down, linearly interpolated inside the step ``h`` (``t = inf`` if not within ``t_max``), and
    ``c``, m, the ball's bottom above the net's top where its centre crosses the net's plane
    (``inf`` when it does not cross it before landing)."""
    s, nxt = s0.copy(), np.empty(ball.STATE_SIZE)
    plane = p[ball.P_TABLE_Z] + p[ball.P_RADIUS]
    t = 0.0
    out = np.empty(5)
    out[4] = math.inf
    while t < t_max:
        ball.flight(s, p, h, nxt)
        if (s[1] - p[ball.P_NET_Y]) * (nxt[1] - p[ball.P_NET_Y]) <= 0.0 and s[1] != nxt[1]:
            g = (p[ball.P_NET_Y] - s[1]) / (nxt[1] - s[1])
            out[4] = min(out[4], s[2] + g * (nxt[2] - s[2]) - p[ball.P_RADIUS] - p[ball.P_NET_TOP])
        if nxt[2] <= plane and nxt[5] < 0.0 and s[2] > plane:
            f = (s[2] - plane) / (s[2] - nxt[2])
            out[0] = t + f * h
            for i in range(3):
                out[1 + i] = s[i] + f * (nxt[i] - s[i])
            return out
        s[:] = nxt
        t += h
    out[0] = math.inf
    out[1:4] = s[:3]
    return out


@njit(cache=True, error_model="numpy")
def _landing(s0: np.ndarray, p: np.ndarray, h: float, t_max: float) -> np.ndarray:
    """(t, x, y, z) of :func:`_flight`: where and when the ball first comes down to the table's plane."""
    return _flight(s0, p, h, t_max)[:4]


def landing_point(
    before: np.ndarray, now: np.ndarray, p: np.ndarray, period: float, n_steps: int
) -> np.ndarray:
    """(3,) m: where a ball that met the table during a control period came down, the table-plane
    crossing of its free flight from the period's start state ``before`` (ball state, recordings'
    frame) at the plant's step ``period / n_steps``; ``now``'s position where none is found."""
    out = _landing(before, p, period / n_steps, 2.0 * period)
    return out[1:] if np.isfinite(out[0]) else now[:3].copy()


def met_at(
    before: np.ndarray, c0: np.ndarray, c1: np.ndarray, n: np.ndarray, gap: float, period: float
) -> np.ndarray:
    """(3,) m: where on the blade's plane, from its centre, a ball that met the racket during a control
    period touched it.

    The ball ``before`` (9,) at the period's start and the blade's centre moving from ``c0`` to ``c1``
    (3,) over the ``period`` s with the face's normal ``n`` (3,) held: the ball's position relative to
    the centre ``r`` meets the face (``|r·n| = gap``, the ball's radius plus the blade's half
    thickness) ``τ = (|r·n| - gap) / |v_r·n|`` later along the relative velocity ``v_r = v - (c1 -
    c0) / period``, at ``r + τ v_r``, whose part in the plane is returned (the turn of the face
    within the period neglected: 10 ms)."""
    r = before[:3] - c0
    v = before[3:6] - (c1 - c0) / period
    side = 1.0 if r @ n >= 0.0 else -1.0
    closing = -side * (v @ n)
    tau = max(side * (r @ n) - gap, 0.0) / closing if closing > 0.0 else 0.0
    x = r + tau * v
    return x - (x @ n) * n


class ShotModels:
    """The world's models as the planner needs them, in the arm's base frame.

    The flight is invariant under the placement (a turn about z and a shift): the planner's
    positions go to the recordings' frame and back, velocities and spins turn only.

    Args:
        config: the table-tennis world.
        dt: the flight's step, s (the plant's rate).
        shift: the learned shift of the predicted ball after the bounce
            (:class:`~pamarm.world.prediction_shift.PredictionShift`; None: none).
    """

    def __init__(
        self, config: TableTennisConfig, dt: float = 1e-3, shift: PredictionShift | None = None
    ) -> None:
        self.config, self.dt, self.shift = config, dt, shift
        self.bounced = False
        self.p = ball.physics_params(config)
        self.rotation = placement_rotation(config.placement)
        self.base = np.array(config.placement.base, dtype=float)
        racket = config.racket
        self.restitution, self.friction = racket.restitution, racket.friction

    def shifted(self, shift: PredictionShift | None) -> ShotModels:
        """These models with the predicted ball shifted after the bounce by ``shift`` (None: none)."""
        if shift is self.shift:
            return self
        other = copy.copy(self)
        other.shift = shift
        return other

    def after_bounce(self) -> ShotModels:
        """These models for a ball observed after its bounce: every predicted sample is after the
        bounce (:attr:`BallPrediction.bounced`, the hits may be planned at any), and no shift is
        applied (it is learned for the path through the bounce)."""
        other = copy.copy(self)
        other.shift, other.bounced = None, True
        return other

    def bounce_time(self, state: np.ndarray, t0: float, horizon: float) -> float:
        """s: when the ball predicted from the recordings'-frame ``state`` (9,) at ``t0`` s first
        bounces on the table, within ``horizon`` s (``inf``: not within it)."""
        t = np.arange(0.0, horizon + 1e-12, self.dt)
        k = first_after_bounce(ball.simulate(np.asarray(state, float), self.p, t, self.dt)[:, 5])
        return math.inf if k is None else t0 + float(t[k])

    def to_arm(self, x: np.ndarray, *, point: bool = True) -> np.ndarray:
        """Points (``point``) or vectors (..., 3) of the recordings' frame in the arm's."""
        x = np.asarray(x, dtype=float)
        return ((x - self.base) if point else x) @ self.rotation

    def to_world(self, x: np.ndarray, *, point: bool = True) -> np.ndarray:
        """Points or vectors (..., 3) of the arm's frame in the recordings'."""
        y = np.asarray(x, dtype=float) @ self.rotation.T
        return y + self.base if point else y

    def flight(
        self, position: np.ndarray, velocity: np.ndarray, spin: np.ndarray
    ) -> tuple[float, np.ndarray, float]:
        """Time (s) and point (3,) where the ball from this arm-frame state first comes down to the
        table's plane in free flight, and its clearance over the net, m (``intercept.Flight``)."""
        s = np.concatenate(
            [self.to_world(position), self.to_world(velocity, point=False), self.to_world(spin, point=False)]
        )
        out = _flight(s, self.p, self.dt, 3.0)
        return float(out[0]), self.to_arm(out[1:4]), float(out[4])

    def landing(
        self, position: np.ndarray, velocity: np.ndarray, spin: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """The time and point of :meth:`flight` (``intercept.Landing``)."""
        t, point, _ = self.flight(position, velocity, spin)
        return t, point

    def clearance(self, position: np.ndarray, velocity: np.ndarray, spin: np.ndarray) -> float:
        """The clearance of :meth:`flight` over the net, m (``intercept.Clearance``)."""
        return self.flight(position, velocity, spin)[2]

    def impact(
        self, v_ball: np.ndarray, w_ball: np.ndarray, v_racket: np.ndarray, normal: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The racket impact of :func:`pamarm.world.racket.impact` (``intercept.Impact``); frame-free."""
        s = np.zeros(ball.STATE_SIZE)
        s[3:6], s[6:9] = v_ball, w_ball
        impact(
            s,
            np.asarray(normal, float),
            np.asarray(v_racket, float),
            self.restitution,
            self.friction,
            self.p[ball.P_RADIUS],
        )
        return s[3:6].copy(), s[6:9].copy()

    def inverse(
        self, v_ball: np.ndarray, w_ball: np.ndarray, v_out: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The face normal and racket velocity of :func:`pamarm.world.racket.racket_velocity_for`
        (``intercept.Inverse``, the planner's first guess)."""
        return racket_velocity_for(
            v_ball, v_out, self.restitution, spin=w_ball, friction=self.friction, radius=self.p[ball.P_RADIUS]
        )

    def predict(self, state: np.ndarray, t0: float, horizon: float, step: float) -> BallPrediction:
        """The flight from the recordings'-frame ``state`` (9,) at ``t0`` s, sampled every ``step`` s for
        ``horizon`` s (table and net included), in the arm's frame; with a :attr:`shift`, every
        position after the first bounce (:meth:`BallPrediction.after_bounce`) moved by
        ``shift(state)``; after :meth:`after_bounce`, every sample counts as after the bounce."""
        t = np.arange(0.0, horizon + 1e-12, step)
        states = ball.simulate(np.asarray(state, float), self.p, t, self.dt)
        prediction = BallPrediction(
            t=t + t0,
            position=self.to_arm(states[:, 0:3]),
            velocity=self.to_arm(states[:, 3:6], point=False),
            spin=self.to_arm(states[:, 6:9], point=False),
            bounced=self.bounced,
        )
        if self.shift is None:
            return prediction
        moved = self.to_arm(self.shift(state), point=False)
        position = prediction.position + prediction.after_bounce()[:, None] * moved
        return dataclasses.replace(prediction, position=position)

    def position_at(self, state: np.ndarray, t0: float, t: float, step: float) -> np.ndarray:
        """(3,) m, arm's frame: the ball at ``t`` s predicted from the recordings'-frame ``state`` (9,)
        at ``t0`` s, the sample of :meth:`predict` (every ``step`` s) nearest ``t``."""
        prediction = self.predict(state, t0, t - t0 + 2 * step, step)
        return prediction.position[int(np.argmin(np.abs(prediction.t - t)))]

    def rehearsal_ball(
        self, state: np.ndarray, t0: float, dt: float, horizon: float
    ) -> tuple[int, np.ndarray]:
        """The tick (period ``dt`` s) and the recordings'-frame ball state (9,) a rehearsal's world
        flies the predicted ball from: ``state`` (the filter's at ``t0`` s) at ``round(t0 / dt)``;
        with a :attr:`shift`, the ball :meth:`predict` gives at its first tick after the bounce
        (within ``horizon`` s), its position moved by ``shift(state)``: the world then flies the
        shifted path (no table contact before the racket)."""
        k0 = round(t0 / dt)
        if self.shift is None:
            return k0, state
        t = np.arange(0.0, horizon + 1e-12, dt)
        states = ball.simulate(np.asarray(state, float), self.p, t, self.dt)
        k = first_after_bounce(states[:, 5])
        if k is None:
            return k0, state
        moved = states[k].copy()
        moved[:3] += self.shift(state)
        return k0 + k, moved

    def geometry(self, stroke: StrokeConfig) -> RacketGeometry:
        """The racket as the planner sees it: its centre ``D4 + blade_offset`` beyond DoF3, the
        ball touching a face ``radius + half_thickness`` from the blade's mid-plane, the face tilted
        by the mount's ``tilt_deg``."""
        racket = self.config.racket
        return RacketGeometry(
            length=D4 + blade_offset(racket),
            standoff=self.p[ball.P_RADIUS] + half_thickness(racket),
            q_limit=stroke.q_limit,
            dq_limit=stroke.dq_limit,
            ddq_limit=stroke.ddq_limit,
            min_swing=stroke.min_swing_s,
            tilt=math.radians(racket.tilt_deg),
        )

    def target(self, task: ReturnConfig) -> np.ndarray:
        """The landing target (3,) in the arm's frame: ``task.target`` from the table's centre, on its top."""
        table = self.config.table
        point = np.array([table.center[0] + task.target[0], table.center[1] + task.target[1], table.top_z])
        return self.to_arm(point)


@dataclass(frozen=True)
class ReturnPlan:
    """A planned return: the hit (None: no reachable hit), its stroke (None: every candidate's stroke
    was refused, ``reason`` says why), and the hits tried."""

    hit: Hit | None
    reference: Reference | None
    reason: str
    tried: int


def candidate_hits(
    state: np.ndarray,
    t_state: float,
    models: ShotModels,
    task: ReturnConfig,
    config: StrokeConfig,
    *,
    smash: bool = False,
) -> list[Hit]:
    """The hits of :func:`~pamarm.control.intercept.plan_hits`, best first, for a ball whose filtered
    state (recordings' frame) at ``t_state`` s is ``state``."""
    prediction = models.predict(state, t_state, task.horizon_s - t_state, task.prediction_step_s)
    aim = Aim(
        models.target(task),
        task.smash_flight_time_s if smash else task.flight_time_s,
        task.smash_pace_weight_mps if smash else task.pace_weight_mps,
    )
    return plan_hits(
        prediction,
        aim,
        models.geometry(config),
        models.impact,
        models.landing,
        models.inverse,
        t_state + config.min_swing_s,
        task.candidates,
        contacts=contact_points(task),
        offcentre_demand=task.offcentre_demand,
        regularization=task.effort_weight,
        clearance=models.clearance,
        net_margin=task.net_margin_m,
        tolerance=task.landing_tolerance_m,
    )


def strokes_for(
    hits: list[Hit],
    t_state: float,
    models: ShotModels,
    task: ReturnConfig,
    config: StrokeConfig,
    dt: float,
    correction: Correction | None = None,
    *,
    lag: float = 0.0,
    limit: int = 1,
    after: Reference | None = None,
) -> list[ReturnPlan]:
    """Up to ``limit`` plans, best first: the feasible hits of ``hits`` whose strokes keep the limits,
    each moved by the learned ``correction`` (:func:`~pamarm.control.intercept.corrected`) if any.
    When there is none, one plan without a stroke whose ``reason`` says why.

    ``lag``, s: how late the arm's reports describe it (``feedback_delay_cycles`` periods). The
    controller makes the *reported* angles follow the reference, so the arm itself runs ``lag``
    ahead of it: the stroke passes the hit ``lag`` after the hit's time, and the arm at the hit's.
    ``after``: the stroke being played, re-planned at ``t_state`` (:func:`~pamarm.control.stroke.stroke`).
    """
    reason = "the ball never passes within the racket's reach"
    if hits and not hits[0].feasible:
        h = hits[0]
        reason = (
            f"no feasible hit: the best asks {h.demand:.2f} x what the arm has (joint speed "
            f"{h.speed_ratio:.2f} x its peak; "
            f"racket {np.linalg.norm(h.racket_velocity):.2f} m/s) and lands {h.landing_error:.3f} m off"
        )
    geometry = models.geometry(config)
    plans = []
    for planned in (h for h in hits if h.feasible):
        hit = planned if correction is None else corrected(planned, correction, geometry)
        if hit is None:
            reason = "the corrected hit is out of reach"
            continue
        try:
            swing = stroke(
                dataclasses.replace(hit, t=hit.t + lag),
                config,
                t_state,
                task.duration_s,
                dt,
                after=after,
                brake=task.replan_brake,
            )
        except ValueError as err:
            reason = str(err)
            continue
        plans.append(ReturnPlan(hit, swing, "", len(hits)))
        if len(plans) == limit:
            break
    return plans or [ReturnPlan(hits[0] if hits else None, None, reason, len(hits))]


def stroke_for(
    hits: list[Hit],
    t_state: float,
    models: ShotModels,
    task: ReturnConfig,
    config: StrokeConfig,
    dt: float,
    correction: Correction | None = None,
    *,
    lag: float = 0.0,
    after: Reference | None = None,
) -> ReturnPlan:
    """The best of :func:`strokes_for`: the first feasible hit whose stroke keeps the limits."""
    return strokes_for(hits, t_state, models, task, config, dt, correction, lag=lag, after=after)[0]


def plan_return(
    state: np.ndarray,
    t_state: float,
    models: ShotModels,
    task: ReturnConfig,
    config: StrokeConfig,
    dt: float,
    *,
    smash: bool = False,
    correction: Correction | None = None,
    lag: float = 0.0,
) -> ReturnPlan:
    """:func:`candidate_hits`, then :func:`stroke_for`: the stroke for the ball seen in ``state``."""
    hits = candidate_hits(state, t_state, models, task, config, smash=smash)
    return stroke_for(hits, t_state, models, task, config, dt, correction, lag=lag)


@dataclass(frozen=True)
class BallRecord:
    """What became of one ball (positions in the recordings' frame).

    Attributes:
        racket_hits: racket contacts; hit: exactly one.
        returned: one hit, no net after it, and its first table contact on the opponent's half.
        landing: (3,) m, the first table-plane crossing after the hit (NaN without one).
        landing_error_m: distance of ``landing`` to the target on the table (NaN without one).
        speed_out_mps: the ball's speed at the end of the hit's period; top_speed_mps: its largest
            speed from the hit to the landing (NaN without a hit).
        closest_m: the ball centre's least distance to the blade's centre before any hit.
        net: the ball met the net after the hit.
        aborted: the safety monitor stopped the arm; reason: why.
        edge_m: how far inside the blade's edge the ball was met, ``R - |c|`` (``R`` the blade's
            radius, ``c`` the contact point in the blade's plane from its centre, :func:`met_at`;
            NaN without a hit or where the judge does not know it).
    """

    racket_hits: int
    returned: bool
    landing: np.ndarray
    landing_error_m: float
    speed_out_mps: float
    top_speed_mps: float
    closest_m: float
    net: bool
    aborted: bool
    reason: str
    edge_m: float = math.nan

    @property
    def hit(self) -> bool:
        return self.racket_hits == 1

    @classmethod
    def of(
        cls, *, hits: int, net: bool, landing: np.ndarray, target: np.ndarray, p: np.ndarray, **rest: Any
    ) -> BallRecord:
        """The record of a ball touched ``hits`` times that came down at ``landing`` (3,) (NaN: it did
        not): returned when touched once, no net after it and ``landing`` on the opponent's half of
        the table of ``p`` (:func:`pamarm.world.ball.physics_params`); ``target`` (3,) the landing
        target; ``rest`` the speeds, ``closest_m``, ``aborted`` and ``reason``."""
        landed = bool(np.isfinite(landing[0]))
        on_half = (
            landed
            and p[ball.P_TABLE_X0] <= landing[0] <= p[ball.P_TABLE_X1]
            and p[ball.P_NET_Y] <= landing[1] <= p[ball.P_TABLE_Y1]
        )
        return cls(
            racket_hits=hits,
            returned=bool(hits == 1 and not net and on_half),
            landing=landing,
            landing_error_m=float(np.linalg.norm(landing[:2] - target[:2])) if landed else math.nan,
            net=net,
            **rest,
        )


def judge(
    world: World,
    models: ShotModels,
    state: np.ndarray,
    k0: int,
    q: np.ndarray,
    dq: np.ndarray,
    target: np.ndarray,
    *,
    delay: int,
    aborted: bool = False,
    reason: str = "",
) -> BallRecord:
    """Step ``world`` from the ball ``state`` (9,) at tick ``k0`` over the arm's reported joints and judge.

    Args:
        world: the ball's world (its placement and racket are the arm's).
        models: the same world's models (its constants ``p``).
        state: the true ball at tick ``k0`` (recordings' frame).
        q, dq: (N, 4) the arm's reports per tick (a trace's ``q``, ``dq``); past the end the last
            report holds (the arm rests or was vented).
        target: (3,) the landing target, recordings' frame.
        delay: how many ticks late a report is (``feedback_delay_cycles``).
        aborted, reason: the rollout's verdict.
    """
    n = q.shape[0]

    def report(k: int) -> tuple[np.ndarray, np.ndarray]:
        j = min(k + delay, n - 1)
        return q[j], (dq[j] if k + delay < n else np.zeros_like(dq[j]))

    p = models.p
    world.reset(state, *report(k0))
    hits, closest, net, edge = 0, math.inf, False, math.nan
    landing, speed_out, top = np.full(3, np.nan), math.nan, math.nan
    k, k_end = k0, k0 + round(MAX_FLIGHT_S / world.period)
    gap = p[ball.P_RADIUS] + half_thickness(world.config.racket)
    while k < k_end:
        before = world.ball.copy()
        if hits == 0:
            centre, normal = world.racket(report(k)[0])
            closest = min(closest, float(np.linalg.norm(before[:3] - centre)))
        events = world.step(*report(k + 1))
        k += 1
        if events & RACKET:
            if hits == 0:
                c = met_at(before, centre, world.racket(report(k)[0])[0], normal, gap, world.period)
                edge = world.config.racket.blade_radius - float(np.linalg.norm(c))
            hits += 1
            speed_out = float(np.linalg.norm(world.ball[3:6]))
            top = speed_out
            continue
        if hits:
            top = max(top, float(np.linalg.norm(world.ball[3:6])))
            net = net or bool(events & NET)
        if events & TABLE and hits:  # a bounce before the hit is the serve's, on the arm's half
            landing = landing_point(before, world.ball, p, world.period, world.n_steps)
            break
        if world.ball[2] < p[ball.P_TABLE_Z] - 0.3:
            break  # below the table's top: the ball is gone
    return BallRecord.of(
        hits=hits,
        net=net,
        landing=landing,
        target=target,
        p=p,
        speed_out_mps=speed_out,
        top_speed_mps=top,
        closest_m=closest,
        aborted=aborted,
        reason=reason,
        edge_m=edge,
    )


@dataclass(frozen=True)
class Ball:
    """One ball to return: its true path (recorded, then simulated) and what the tracker saw.

    Attributes:
        name: the recorded flight's name or the launcher's ball number.
        t: (n,) s, the path's times on the plant's grid from the launch; states: (n, 9) the true ball
            (recordings' frame); handover: the first simulated row (the racket cannot meet the ball
            before it).
        seen_available: (m,) s, when each tracked position reached the controller; seen_t: (m,) s,
            when it was captured; seen: (m, 3) m, the positions.
    """

    name: str
    t: np.ndarray
    states: np.ndarray
    handover: int
    seen_available: np.ndarray
    seen_t: np.ndarray
    seen: np.ndarray

    def handover_tick(self, dt: float) -> int:
        """The first control tick (period ``dt`` s) at or after the handover, where the world takes the
        ball."""
        return math.ceil(self.t[self.handover] / dt - 1e-9)


@dataclass(frozen=True, eq=False)  # holds a robot
class StrokeLearning:
    """ILC of a planned stroke on the arm's *model* before the ball arrives (``docs/table-tennis.md``).

    The plan is made at ``t_plan``; before the stroke is played its feedforward ``f`` (N, 4) is learned
    by ``iterations`` trials of :func:`pamarm.learning.ilc.learn_feedforward` (the law of
    :mod:`pamarm.control.ilc`, ``f_{j+1} = clip(Q[f_j + L e_j - ρ x_j])``) on ``model``, a separate
    robot: in process a copy of the simulated arm (the model *is* the plant then), against a real arm
    its fitted model. The stroke is played with the tried feedforward ``f_j`` (``f_0 = 0``) whose
    trial had the smallest summed RMSE and did not abort; when every trial aborts on the model the
    ball is refused (the arm holds its ready pose) rather than the stroke played into the monitor.

    Attributes:
        model: the robot the trials run on (never the one that plays the ball).
        law: the ILC law on top of the controller's ``θ`` (``IlcConfig.law``).
        iterations: trials per stroke, >= 1.
    """

    model: Robot
    law: LearningLaw
    iterations: int

    def feedforward(
        self,
        reference: Reference,
        theta: np.ndarray,
        monitor: SafetyMonitor,
        seed: int,
        *,
        initial: np.ndarray | None = None,
        iterations: int | None = None,
    ) -> tuple[np.ndarray | None, float]:
        """The feedforward (N, 4) to play ``reference`` with and its trial's summed RMSE, deg;
        ``(None, inf)`` when every trial aborted on the model. ``initial``: the first trial's
        feedforward (a re-planned stroke starts from its predecessor's); ``iterations``: trials
        (default ``self.iterations``)."""
        problem = IlcProblem(
            reference, theta, self.law, iterations or self.iterations, seed, monitor, initial=initial
        )
        trials = learn_feedforward(lambda: self.model, problem)
        n = reference.t.size
        tried = [problem.first_feedforward()] + [t.feedforward for t in trials[:-1]]
        best, best_rmse = None, math.inf
        for f, trial in zip(tried, trials, strict=True):
            rmse = float(np.sum(trial.rmse_deg))
            if trial.status != "aborted" and rmse < best_rmse:
                best, best_rmse = f, rmse
        return (best if best is None else best.reshape(n, N_DOF)), best_rmse


@dataclass(frozen=True, eq=False)  # holds arrays
class Rehearsal:
    """A stroke tried on the arm's model against the *predicted* ball (:func:`rehearse`).

    Attributes:
        plan: the plan the stroke was made from; feedforward: its learned feedforward (N, 4).
        outcome: the predicted ball judged over the model's trace.
        aim: (2,) m, the landing point the plan aimed at (the target shifted by earlier misses).
        correction: (7,) the :class:`~pamarm.control.intercept.Correction` the plan's hit was moved by.
        reached: (6,) m, m/s: the racket centre and velocity on the model at the hit's time.
    """

    plan: ReturnPlan
    feedforward: np.ndarray
    outcome: BallRecord
    aim: np.ndarray
    correction: np.ndarray
    reached: np.ndarray

    def kept(self, margin_m: float = 0.0) -> bool:
        """Returned the predicted ball, and (``margin_m`` > 0) met it at least ``margin_m`` m inside the
        blade's edge (``outcome.edge_m``): the real ball, met off the predicted one by the prediction's
        error, is then still met."""
        o = self.outcome
        return o.returned and (margin_m <= 0.0 or o.edge_m >= margin_m)

    def score(self, margin_m: float = 0.0) -> tuple[bool, bool, bool, bool, float]:
        """Larger is better: not aborted, :meth:`kept` with the edge margin ``margin_m`` m (the
        task's ``rehearsal_edge_margin_m``; 0: returned), returned, hit, then minus the landing error
        (returned), the closest distance (missed) or 3 m (hit, not returned)."""
        o = self.outcome
        miss = o.landing_error_m if o.returned else (o.closest_m if not o.hit else 3.0)
        return not o.aborted, self.kept(margin_m), o.returned, o.hit, -miss


def best_rehearsal(rehearsals: list[Rehearsal], task: ReturnConfig) -> Rehearsal:
    """The best of ``rehearsals`` (non-empty) by :meth:`Rehearsal.score` with ``task``'s edge margin."""
    return max(rehearsals, key=lambda r: r.score(task.rehearsal_edge_margin_m))


@dataclass(frozen=True, eq=False)  # holds a robot
class OnModel:
    """What a stroke is tried with on the arm's model: the ``model`` robot, the controller, the
    ball's models and world, the stroke's configuration, the safety monitor and the report
    ``delay`` (control periods)."""

    model: Robot
    controller: PIDFF
    models: ShotModels
    world: World
    config: StrokeConfig
    monitor: SafetyMonitor
    delay: int

    def tried(
        self,
        plan: ReturnPlan,
        feedforward: np.ndarray,
        state: np.ndarray,
        task: ReturnConfig,
        seed: int,
        aim: np.ndarray,
        fix: np.ndarray,
    ) -> Rehearsal:
        """``plan``'s stroke with ``feedforward`` (N, 4) rolled out once on the model (noise ``seed``)
        and judged against the ball predicted from the filter's ``state`` (9,) at ``task.t_plan_s``
        (:meth:`ShotModels.rehearsal_ball`, :func:`judge`); ``aim`` and ``fix`` are recorded."""
        dt = self.model.dt
        k_ball, ball_state = self.models.rehearsal_ball(
            state, task.t_plan_s, dt, task.horizon_s - task.t_plan_s
        )
        target = self.models.to_world(self.models.target(task))
        trace = rollout(
            self.model,
            self.controller,
            plan.reference,
            monitor=self.monitor,
            seed=seed,
            feedforward=feedforward,
        )
        outcome = judge(
            self.world,
            self.models,
            ball_state,
            k_ball,
            trace.q,
            trace.dq,
            target,
            delay=self.delay,
            aborted=trace.aborted,
        )
        k = min(round(plan.hit.t / dt) + self.delay, trace.q.shape[0] - 1)
        reached = contact_state(trace.q[k], trace.dq[k], self.models.geometry(self.config), plan.hit.contact)
        return Rehearsal(plan, feedforward, outcome, aim, fix, reached)


def rehearse(
    plan: ReturnPlan,
    state: np.ndarray,
    learning: StrokeLearning,
    controller: PIDFF,
    models: ShotModels,
    world: World,
    task: ReturnConfig,
    config: StrokeConfig,
    monitor: SafetyMonitor,
    *,
    delay: int,
    smash: bool,
    correction: Correction | None,
    seed: int,
    start: Rehearsal | None = None,
    after: Reference | None = None,
    played: np.ndarray | None = None,
) -> list[Rehearsal]:
    """The stroke's ILC on the model, then up to ``task.rehearsals`` re-plans judged on the model: the
    loop of the plan closed on the arm's model and the predicted ball, spending no ball.

    A rehearsal learns the stroke's feedforward on ``learning.model`` (``learning.iterations`` trials;
    a re-plan ``task.rehearsal_ilc_iterations`` from its predecessor's feedforward), rolls it out there
    once and judges the ball predicted from ``state`` (the filter's, recordings' frame, at ``t_plan``;
    shifted after the bounce as the hits', :meth:`ShotModels.rehearsal_ball`) over that trace
    (:func:`judge`). A rehearsal that lands ``m`` (2,) away from the target ``x*``
    moves the next plan's aim, ``a_{j+1} = a_j + g_a (x* - m)``, and the racket state ``s`` (centre,
    velocity) the model fell short of at the hit moves the next hit, ``c_{j+1} = c_j + g_r (s_plan -
    s_model)`` (a :class:`~pamarm.control.intercept.Correction`; ``g_a``, ``g_r`` the task's gains).
    The loop stops at a return (:meth:`Rehearsal.kept`) within ``task.rehearsal_tolerance_m`` or an
    abort on the model.
    ``start``: an earlier rehearsal of ``plan`` to go on from (not repeated in the result).
    ``after``, ``played``: a re-plan at ``task.t_plan_s`` of the stroke ``after`` being played with
    the feedforward ``played`` (N, 4): the strokes go on from ``after`` there, their ILC starts from
    ``played`` and the feedforward before ``t_plan_s`` stays ``played``'s (it was played already).
    Every new rehearsal, in order (the caller plays the best, :meth:`Rehearsal.score`); empty when
    every ILC trial of the first stroke aborted on the model.
    """
    dt = learning.model.dt
    k_plan = round(task.t_plan_s / dt)
    geometry = models.geometry(config)
    target = models.to_world(models.target(task))
    on_model = OnModel(learning.model, controller, models, world, config, monitor, delay)

    def attempt(plan: ReturnPlan, previous: Rehearsal | None, j: int, aim: np.ndarray, fix: np.ndarray):
        f0 = played if previous is None else previous.feedforward
        f, _ = learning.feedforward(
            plan.reference,
            controller.theta,
            monitor,
            seed,
            initial=f0,
            iterations=None if previous is None else task.rehearsal_ilc_iterations,
        )
        if f is None:
            return None
        if played is not None:
            f = np.concatenate([played[:k_plan], f[k_plan:]])
        return on_model.tried(plan, f, state, task, derived_seed(seed, REHEARSAL_STREAM, j), aim, fix)

    fix0 = np.zeros(7) if correction is None else correction.vector()
    current = start or attempt(plan, None, 0, np.array(task.target, dtype=float), fix0)
    if current is None:
        return []
    done = [] if start is not None else [current]
    for j in range(1, task.rehearsals + 1):
        o, hit = current.outcome, current.plan.hit
        if o.aborted or (
            current.kept(task.rehearsal_edge_margin_m) and o.landing_error_m <= task.rehearsal_tolerance_m
        ):
            break
        aim = current.aim
        if o.hit and np.isfinite(o.landing[0]):
            aim = aim + task.rehearsal_aim_gain * (target[:2] - o.landing[:2])
        planned = contact_state(hit.q, hit.dq, geometry, hit.contact)
        short = np.concatenate(
            [[0.0], planned[:3] - current.reached[:3], hit.racket_velocity - current.reached[3:]]
        )
        fix = current.correction + task.rehearsal_racket_gain * short
        fix[1:] = np.clip(fix[1:], -MAX_FIX, MAX_FIX)
        shifted = dataclasses.replace(task, target=tuple(aim))
        hits = candidate_hits(state, task.t_plan_s, models, shifted, config, smash=smash)
        plan = stroke_for(
            hits, task.t_plan_s, models, shifted, config, dt, Correction.of(fix), lag=delay * dt, after=after
        )
        if plan.reference is None:
            break
        nxt = attempt(plan, current, j, aim, fix)
        if nxt is None:
            break
        done.append(current := nxt)
    return done


@dataclass(frozen=True, eq=False)  # holds a robot
class Rehearsing:
    """What the rehearsals of one ball share: the filter's ``state`` (9,) at ``t_plan``, the arm's
    model (``learning``), the controller, the ball's models, the world, the stroke's configuration,
    the safety monitor, the report ``delay`` (control periods), ``smash``, the learned racket
    ``correction``, the ``seed`` (None: 0), and for a re-plan the stroke being played (``after``)
    and its feedforward (``played``, :func:`rehearse`)."""

    state: np.ndarray
    learning: StrokeLearning
    controller: PIDFF
    models: ShotModels
    world: World
    config: StrokeConfig
    monitor: SafetyMonitor
    delay: int
    smash: bool
    correction: Correction | None = None
    seed: int | None = None
    after: Reference | None = None
    played: np.ndarray | None = None

    def stroke(self, plan: ReturnPlan, task: ReturnConfig, start: Rehearsal | None = None) -> list[Rehearsal]:
        """:func:`rehearse` of ``plan`` under ``task`` (``start``: an earlier rehearsal to go on from)."""
        return rehearse(
            plan,
            self.state,
            self.learning,
            self.controller,
            self.models,
            self.world,
            task,
            self.config,
            self.monitor,
            delay=self.delay,
            smash=self.smash,
            correction=self.correction,
            seed=0 if self.seed is None else self.seed,
            start=start,
            after=self.after,
            played=self.played,
        )

    def strokes(self, hits: list[Hit], task: ReturnConfig) -> list[ReturnPlan]:
        """:func:`strokes_for` of ``hits`` from ``task.t_plan_s`` with these rehearsals' models,
        correction and report delay, going on from :attr:`after` (at most
        ``task.rehearsal_candidates``)."""
        dt = self.learning.model.dt
        return strokes_for(
            hits,
            task.t_plan_s,
            self.models,
            task,
            self.config,
            dt,
            self.correction,
            lag=self.delay * dt,
            limit=task.rehearsal_candidates,
            after=self.after,
        )

    def rejudged(self, rehearsal: Rehearsal, task: ReturnConfig) -> Rehearsal:
        """``rehearsal``'s stroke and feedforward tried once more on the model against the ball
        predicted from :attr:`state` at ``task.t_plan_s`` (:meth:`OnModel.tried`)."""
        on_model = OnModel(
            self.learning.model,
            self.controller,
            self.models,
            self.world,
            self.config,
            self.monitor,
            self.delay,
        )
        seed = derived_seed(0 if self.seed is None else self.seed, REHEARSAL_STREAM, 0)
        return on_model.tried(
            rehearsal.plan, rehearsal.feedforward, self.state, task, seed, rehearsal.aim, rehearsal.correction
        )


def rehearse_off_centre(
    rehearsing: Rehearsing, task: ReturnConfig, *, tried: list[Rehearsal] = ()
) -> list[Rehearsal]:
    """When no rehearsal returned the predicted ball (:meth:`Rehearsal.kept`, the task's edge
    margin): the strokes of the ``task.rehearsal_candidates`` best feasible hits off the blade's
    centre (:func:`contact_points`, planned whatever the centre's demand) each tried once on the
    model (:func:`rehearse` without re-plans), moved by the learned ``correction`` as the centre's,
    but those ``tried`` already (the same hit time and contact point); empty without such a hit.
    """
    if not contact_points(task):
        return []
    r = rehearsing
    wider = dataclasses.replace(task, offcentre_demand=0.0)
    hits = [
        h
        for h in candidate_hits(r.state, task.t_plan_s, r.models, wider, r.config, smash=r.smash)
        if any(h.contact)
    ]
    plans = r.strokes(hits, task)
    seen = {(x.plan.hit.t, x.plan.hit.contact) for x in tried}
    once = dataclasses.replace(task, rehearsals=0)
    new = []
    for plan in (p for p in plans if p.reference is not None and (p.hit.t, p.hit.contact) not in seen):
        new += r.stroke(plan, once)
    return new


def rehearse_plans(rehearsing: Rehearsing, plans: list[ReturnPlan], task: ReturnConfig) -> list[Rehearsal]:
    """Every rehearsal of one look at the ball: each of ``plans``' strokes tried once on the model,
    the best of them re-planned ``task.rehearsals`` times (:func:`rehearse`), and the off-centre
    strokes when none returned the predicted ball (:meth:`Rehearsal.kept`,
    :func:`rehearse_off_centre`); empty when every ILC trial of every stroke aborted on the model."""
    once = dataclasses.replace(task, rehearsals=0)
    rehearsals: list[Rehearsal] = []
    for candidate in plans:
        rehearsals += rehearsing.stroke(candidate, once)
    if rehearsals and task.rehearsals > 0:
        first = best_rehearsal(rehearsals, task)
        rehearsals += rehearsing.stroke(first.plan, task, start=first)
    if rehearsals and not any(r.kept(task.rehearsal_edge_margin_m) for r in rehearsals):
        rehearsals += rehearse_off_centre(rehearsing, task, tried=rehearsals)
    return rehearsals


def aimed(task: ReturnConfig) -> ReturnConfig:
    """The task the plan and its rehearsals aim at: the target moved by the learned ``aim_offset``
    (the real ball lands ``-aim_offset`` from where the model predicts, on average); the ball is
    judged against ``task.target``."""
    if not any(task.aim_offset):
        return task
    return dataclasses.replace(
        task, target=tuple(np.add(task.target, task.aim_offset)), aim_offset=(0.0, 0.0)
    )


def prediction_shift(task: ReturnConfig) -> PredictionShift | None:
    """The learned shift of the predicted ball after the bounce, ``task.prediction_shift_m`` and
    ``prediction_shift_gain`` (:mod:`pamarm.world.prediction_shift`; None: none)."""
    return PredictionShift.of(task.prediction_shift_m, task.prediction_shift_gain)


def for_balls(task: ReturnConfig, recorded: bool) -> ReturnConfig:
    """``task`` for recorded flights (``recorded``), or without its learned prediction shift for the
    parametric launcher's balls, which the model itself flies (the shift, learned against the real
    ball, moved 30 of them 4 cm off: 28 returned against 30; docs/results/returns/README.md, ninth
    pass)."""
    if recorded:
        return task
    return dataclasses.replace(task, prediction_shift_m=(0.0,) * 3, prediction_shift_gain=(0.0,) * 27)


def look_again(looked: Rehearsing, played: Rehearsal, task: ReturnConfig) -> list[Rehearsal]:
    """The second look at ``task.t_plan_s`` (the task's ``replan_s``) for the stroke ``played`` being
    played: ``looked`` holds the filter's state then, the stroke and its feedforward. The hits planned
    again from that state, their strokes going on from the one being played (braked to rest, or
    straight into the new hit without ``task.replan_brake``) and rehearsed as the first ones
    (:func:`rehearse_plans`), every rehearsal returned. With ``task.replan_check`` the stroke being
    played is first judged on the model against the new prediction (:meth:`Rehearsing.rejudged`):
    kept (:meth:`Rehearsal.kept`) and landing within ``task.replan_landing_m`` of the target, it is
    all that is returned; else it is returned with the re-plans' rehearsals, and the caller plays the
    best by :meth:`Rehearsal.score`. Empty without a feasible or rehearsed re-plan (and no check)."""
    current = []
    if task.replan_check:
        current = [looked.rejudged(played, task)]
        o = current[0].outcome
        if current[0].kept(task.rehearsal_edge_margin_m) and o.landing_error_m <= task.replan_landing_m:
            return current
    again = looked.strokes(
        candidate_hits(looked.state, task.t_plan_s, looked.models, task, looked.config, smash=looked.smash),
        task,
    )
    if again[0].reference is None:
        return current
    return current + rehearse_plans(looked, again, task)


Estimate = Callable[[Ball, float], np.ndarray]
"""``estimate(ball, t)``: the filter's state (9,) at ``t`` s from the positions available by then."""


def second_look(
    item: Ball, estimate: Estimate, first: Rehearsing, best: Rehearsal, task: ReturnConfig, dt: float
) -> tuple[float, list[Rehearsal]]:
    """The look at ``item`` at ``task.replan_s`` (on the grid of the arm's period ``dt`` s) for the
    stroke of ``best`` being played, planned with ``first`` (the rehearsals at ``task.t_plan_s``):
    how far the predicted ball at the planned hit moved (NaN: no look, ``replan_s`` not after
    ``t_plan_s``) and, where it moved more than ``task.replan_tolerance_m``, :func:`look_again`'s
    rehearsals from the filter's state then, with the models of a ball seen after its bounce where
    the look comes after the predicted bounce (:meth:`ShotModels.after_bounce`)."""
    t_re = round(task.replan_s / dt) * dt
    if t_re <= task.t_plan_s + 1e-9:
        return math.nan, []
    models, state, t_hit = first.models, first.state, best.plan.hit.t
    later = estimate(item, t_re)
    moved = float(
        np.linalg.norm(
            models.position_at(later, t_re, t_hit, task.prediction_step_s)
            - models.position_at(state, task.t_plan_s, t_hit, task.prediction_step_s)
        )
    )
    if moved <= task.replan_tolerance_m:
        return moved, []
    if t_re > models.bounce_time(state, task.t_plan_s, task.horizon_s - task.t_plan_s):
        models = models.after_bounce()
    looked = dataclasses.replace(
        first, state=later, models=models, after=best.plan.reference, played=best.feedforward
    )
    return moved, look_again(looked, best, dataclasses.replace(task, t_plan_s=t_re))


@dataclass(frozen=True)
class Played:
    """One ball played: the plan, the arm's trace and the outcome; ``rehearsals``: the strokes tried
    on the arm's model first (:func:`rehearse`; empty without ``learning``), the played one the best;
    ``prediction_moved_m``: how far the predicted ball at the planned hit moved from ``t_plan_s`` to
    ``replan_s`` (NaN: not looked again), ``replanned``: the stroke was re-planned there;
    ``feedforward``: the (N, 4) feedforward the stroke was played with (None: the controller alone)."""

    plan: ReturnPlan
    trace: Trace
    outcome: BallRecord
    racket_speed_reached_mps: float
    rehearsals: tuple[Rehearsal, ...] = ()
    prediction_moved_m: float = math.nan
    replanned: bool = False
    feedforward: np.ndarray | None = None


def play_ball(
    robot: Robot,
    controller: PIDFF,
    item: Ball,
    models: ShotModels,
    world: World,
    task: ReturnConfig,
    config: StrokeConfig,
    estimate: Estimate,
    monitor: SafetyMonitor,
    *,
    delay: int,
    smash: bool = False,
    correction: Correction | None = None,
    seed: int | None = None,
    hits: list[Hit] | None = None,
    learning: StrokeLearning | None = None,
) -> Played:
    """Observe, plan, stroke and judge one ball (module docstring) on ``robot``.

    The plan aims at ``task.target`` moved by the learned ``task.aim_offset`` (:func:`aimed`), the
    ball is judged against ``task.target``; the predicted ball is shifted after the bounce by the
    learned :func:`prediction_shift` (:meth:`ShotModels.shifted`; :func:`for_balls` drops it for
    the parametric launcher's balls). ``hits``: the ball's
    :func:`candidate_hits` for that aim and shift when known (a learner replays the same ball with
    other corrections; the plan depends on the ball and the model only). Without a stroke (no
    reachable or feasible hit) the arm holds its ready pose and the ball is judged all the same (a
    miss, its closest distance to the racket kept). ``learning``: the strokes of the
    ``task.rehearsal_candidates`` best hits are each learned and tried once on the arm's model
    (:class:`StrokeLearning`, :func:`rehearse`), the best of them is re-planned ``task.rehearsals``
    times, and the best rehearsal is played; None: the first stroke under the controller alone.
    With ``learning`` and ``task.replan_s`` after ``task.t_plan_s``, the ball is looked at again at
    ``replan_s``: when the ball predicted then at the planned hit lies more than
    ``task.replan_tolerance_m`` from the first prediction, the hits are planned again from the filter's
    state there, their strokes go on from the one being played (:func:`~pamarm.control.stroke.stroke`'s
    ``after``, within the same limits) and are rehearsed as the first ones (:func:`rehearse_plans`),
    and the best is played; without a feasible or rehearsed re-plan the first stroke plays on.
    """
    dt = robot.dt
    models = models.shifted(prediction_shift(task))
    state = estimate(item, task.t_plan_s)
    judged, task = task, aimed(task)
    if hits is None:
        hits = candidate_hits(state, task.t_plan_s, models, task, config, smash=smash)
    plans = strokes_for(
        hits,
        task.t_plan_s,
        models,
        task,
        config,
        dt,
        correction,
        lag=delay * dt,
        limit=task.rehearsal_candidates if learning is not None else 1,
    )
    plan, f, rehearsals = plans[0], None, []
    moved, replanned = math.nan, False
    if learning is not None and plan.reference is not None:
        rehearsing = Rehearsing(
            state, learning, controller, models, world, config, monitor, delay, smash, correction, seed
        )
        rehearsals = rehearse_plans(rehearsing, plans, task)
        if not rehearsals:
            plan = dataclasses.replace(
                plan, reference=None, reason="refused: every ILC trial of the stroke aborts on the model"
            )
        else:
            best = best_rehearsal(rehearsals, task)
            plan, f = best.plan, best.feedforward
            moved, more = second_look(item, estimate, rehearsing, best, task, dt)
            if more and (chosen := best_rehearsal(more, task)).plan is not best.plan:
                plan, f, replanned = chosen.plan, chosen.feedforward, True
            rehearsals += [r for r in more if r.plan is not best.plan]
    reference = plan.reference
    if reference is None:
        ready = np.array([config.ready, config.ready])
        reference = via_points(np.array([0.0, round(task.duration_s / dt) * dt]), ready, dt)
    trace = rollout(robot, controller, reference, monitor=monitor, seed=seed, feedforward=f)
    step = float(item.t[1] - item.t[0])
    k0 = item.handover_tick(dt)
    row = min(round(k0 * dt / step), item.t.shape[0] - 1)
    target = models.to_world(models.target(judged))
    outcome = judge(
        world,
        models,
        item.states[row],
        k0,
        trace.q,
        trace.dq,
        target,
        delay=delay,
        aborted=trace.aborted,
        reason=trace.reason,
    )
    reached = math.nan
    if plan.hit is not None:
        k = min(round(plan.hit.t / dt) + delay, trace.q.shape[0] - 1)
        geometry = models.geometry(config)
        reached = float(
            np.linalg.norm(contact_state(trace.q[k], trace.dq[k], geometry, plan.hit.contact)[3:])
        )
    return Played(plan, trace, outcome, reached, tuple(rehearsals), moved, replanned, f)


numba_cache.refresh(__name__)
