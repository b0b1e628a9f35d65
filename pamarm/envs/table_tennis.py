"""``pamarm/TableTennisReturn-v0`` and ``pamarm/TableTennisReturnResidual-v0``: return a ball (issue 34).

One episode is one ball (:mod:`pamarm.control.tasks.table_tennis_return`, the task plugged into
the one compiled tick): the arm waits in the stroke's ready pose (``[stroke]`` of
``control.toml``), the ball is launched at tick 0, and the episode ends when it lands, leaves or
the safety monitor aborts the arm (``terminated``, ``info["reason"]`` as in hit tracking), or at
``duration_s`` of ``returns.toml`` (``truncated``). A step is one control period.

Balls: the recorded flights of ``launches=DIR`` (replayed as launcher (a) does,
:func:`pamarm.world.launcher.replay`: the recorded samples until the racket's reach, then the
fitted model; the tracker's rows are the recording's own samples), or fresh balls of the
parametric launcher (``launches=None``, each ball from a launcher position of the fit drawn at
random, seen by the simulated tracker, :class:`pamarm.world.tracker.Tracker`). Each reset draws
the ball from the arm's ball stream ``default_rng((BALL_STREAM, s))`` of ``reset(seed=s)``,
continued by unseeded resets; launcher balls are drawn ahead, every waiting arm's next flight in one
compiled batch (:meth:`BallResets._next`; on every core unless ``parallel=False``).

Action: ``TableTennisReturn-v0``: the 8 normalized pressures (muscle space, as the group's PPO;
``-1`` is ``p_min``, ``+1`` ``p_max``). ``TableTennisReturnResidual-v0``: a correction of the
pressures of the PID + feedforward controller (``θ_man``) tracking the model-based stroke
(:func:`pamarm.world.returner.plan_return` from the tracker's rows available by ``t_plan_s``,
filtered by :class:`pamarm.world.filter.BallFilter`, as :func:`~pamarm.world.returner.play_ball`
plans without learning: the aim moved by ``aim_offset``, the packaged ``correction``, the hit passed
the report delay later; without the per-ball ILC feedforward and rehearsals, which cost ten to
thirty rollouts per ball), ``clip(p_pid + s (p_max - p_min) clip(a, -1, 1), p_min, p_max)``; the
zero action plays the stroke ``pamarm return-balls --ilc 0`` plays. Where no stroke is found the
arm tracks its ready pose. With ``strokes=FILE`` (a :class:`~pamarm.envs.return_strokes.StrokeBook` of every
recorded flight of ``launches``) the stroke is the one ``pamarm return-balls`` plays instead, its
rehearsals and ILC feedforward learned on the arm's model once per flight, the feedforward riding on
the reference's accelerations (:func:`~pamarm.envs.return_strokes.folded`). The plan is made at
reset from the rows available by ``t_plan_s`` (the stroke holds the ready pose until then, so this
is causal) and never reads the true ball; a recorded flight's stroke is planned once and kept (its
tracker rows, hence its plan, are the same at every draw).

Observation (float64): ``q`` (4, rad), ``dq`` (4, rad/s), measured ``p`` (8, bar), then the task's
features: the latest ``tracked`` tracker positions (3, m, recordings' frame), their ages (s) and
flags, and the time since the launch (s).

Reward: 0 on every step but the last, which pays the group's reward of the ball
(:func:`pamarm.learning.returns.reward`, Büchler et al., T-RO 2022): minus the closest ball-racket
distance without a touch, ``max(1 - (d / 3 m)^0.75, -0.2)`` with one (``d`` the landing point to the
target, ``target`` of ``returns.toml``: the centre of the opponent's half), and with ``smash=True``
that times the ball's top speed. ``info`` at the episode's end: ``hit``, ``returned``,
``landing_error_m``, ``ball_speed_out_mps``, ``aborted``; every ball played is logged in order in
the env's ``played`` (``env.unwrapped.played``: outcome, ball name, arm, reward, the abort's reason).

``ball_estimate=True`` (:mod:`pamarm.envs.ball_estimate`, ``[estimate]`` of ``return_env.toml``; off
by default): the features go on with the ball world's own estimate from the tracker's rows, never the
true ball: the filter's position and velocity at ``t`` and the predicted crossing of the hitting
plane (where and when), 11 more floats.

``limit_shield=True`` (muscle-space env only; :mod:`pamarm.envs.limit_shield`, ``[shield]`` of
``return_env.toml``; off by default): the action map ends in a shield that brakes a DoF whose angle,
``lookahead_s`` ahead at its measured velocity, lies within ``guard_deg`` of the safety monitor's
margin (its pair commanded the strongest torque away from it); each ball's log counts the ticks it
braked (``shield_ticks``). The monitor is unchanged.

``start_posture=True`` (muscle-space env only; :mod:`pamarm.envs.muscle_start`, ``[start]`` of
``return_env.toml``): the arm starts at rest in a posture facing the balls, the monitor checks that
posture held, and the action is the change of each normalized pressure from those holding it
(``clip(c + a, -1, 1)``, :func:`~pamarm.envs.muscle_start.centred`).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from gymnasium.vector import AutoresetMode
from numba import njit, prange

from pamarm import numba_cache
from pamarm.control.compiled_loop import SAFE, ClosedLoops
from pamarm.control.intercept import Correction
from pamarm.control.params import ControlConfig, load_control_config
from pamarm.control.tasks import TaskContext, table_tennis_return
from pamarm.control.tick import FAULT, GROWING, MARGIN, NON_FINITE
from pamarm.control.trajectories import Reference, via_points
from pamarm.envs.ball_estimate import BallEstimate, row_estimates
from pamarm.envs.hit_tracking import HitTrackingEnv, check_actions, check_options, spaces_of
from pamarm.envs.limit_shield import LimitShield, shielded
from pamarm.envs.muscle_start import MuscleStart, centred, env_option, holding_pressures
from pamarm.envs.return_strokes import StrokeBook
from pamarm.envs.vector import HitTrackingVectorEnv, vector_mode
from pamarm.learning.returns import reward
from pamarm.robot.arm_config import ArmConfig, load_arm_config
from pamarm.robot.interface import N_MUSCLES
from pamarm.robot.render import check_size
from pamarm.robot.sim import SimulatedArm
from pamarm.world.ball import STATE_SIZE, physics_params, simulate
from pamarm.world.fit import DT, BallModel, load_model
from pamarm.world.launcher import BallPath, ParametricLauncher, handover_reach
from pamarm.world.launches import MAX_BALLS, filter_estimate, recorded_balls, tracked_ball
from pamarm.world.racket import racket_geoms
from pamarm.world.returner import (
    Ball,
    ReturnConfig,
    ShotModels,
    aimed,
    for_balls,
    load_return_config,
    plan_return,
    prediction_shift,
)

BALL_STREAM = 2
"""First word of the seed of an arm's ball stream (randomization uses 1, the noise the bare seed)."""
ABORT_RULES = {NON_FINITE: "non-finite", MARGIN: "margin", GROWING: "oscillation", FAULT: "fault"}
"""The safety monitor's verdicts (:mod:`pamarm.control.tick`) by the rule's name in the played log."""


@njit(parallel=True, cache=True, error_model="numpy")
def _flights(starts, p, t, dt, out) -> None:  # type: ignore[no-untyped-def]
    """``out[b] = simulate(starts[b], p, t, dt)`` (:func:`pamarm.world.ball.simulate`) for every ball ``b``
    of ``starts`` (B, 9), in parallel over the balls; ``out`` (B, len(t), 9)."""
    for b in prange(starts.shape[0]):
        out[b] = simulate(starts[b], p, t, dt)


class Balls:
    """Where the balls come from (module docstring): ``launches`` (a folder of recorded flights) or
    the parametric launcher of ``model``; :meth:`draw` gives one ball from a generator."""

    def __init__(self, model: BallModel, task: ReturnConfig, launches: str | Path | None) -> None:
        self.model, self.task = model, task
        self.reach = handover_reach(model.config)
        self.recorded: list[Ball] = []
        if launches is not None:
            if not Path(launches).is_dir():
                raise ValueError(f"launches must be a folder of recorded flights, got {launches!r}")
            self.recorded, _ = recorded_balls(Path(launches), model, self.reach, task.duration_s)
            if not self.recorded:
                raise ValueError(f"launches {launches!r}: no usable recorded flight")
            launcher_of = {b.name: b.name.split("/")[0] for b in self.recorded}
        else:
            launcher_of = {}
        self.launchers = sorted(model.launchers)
        self.launcher_of = launcher_of
        self._estimate = filter_estimate(model, launcher_of)

    def draw(self, rng: np.random.Generator) -> Ball:
        """The next ball of the stream ``rng``: a recorded flight, or the launcher's ball ``b`` of a
        launcher position (both drawn from ``rng``), the ball ``pamarm return-balls --balls 1 --seed b
        --launcher NAME`` plays."""
        if self.recorded:
            return self.recorded[int(rng.integers(len(self.recorded)))]
        return self.launch([self.pick(rng)])[0]

    def pick(self, rng: np.random.Generator) -> tuple[str, int]:
        """The next launcher ball of the stream ``rng``: its launcher position and number (:meth:`draw`)."""
        name = self.launchers[int(rng.integers(len(self.launchers)))]
        return name, int(rng.integers(MAX_BALLS))

    def launch(self, picks: list[tuple[str, int]], parallel: bool = False) -> list[Ball]:
        """The launcher balls ``picks`` ((launcher, b) each, :meth:`pick`), their flights simulated in
        one compiled call on every core with ``parallel`` (:func:`_flights`; each flight as
        :meth:`ParametricLauncher.launch` simulates it), each seen by its own tracker
        (:func:`~pamarm.world.launches.tracked_ball`)."""
        t = np.arange(0.0, self.task.duration_s, DT)
        starts = np.array([ParametricLauncher(self.model.prior(name), seed=b).sample() for name, b in picks])
        paths = np.empty((len(picks), t.size, STATE_SIZE))
        p = physics_params(self.model.config)
        if parallel:
            _flights(starts.reshape(-1, STATE_SIZE), p, t, DT, paths)
        else:  # one thread: one compiled call per ball
            for b, start in enumerate(starts):
                paths[b] = simulate(start, p, t, DT)
        balls = []
        for (name, b), states in zip(picks, paths, strict=True):
            self.launcher_of[f"{name}#{b}"] = name
            balls.append(tracked_ball(f"{name}#{b}", BallPath(t, states, 0), self.model, b * MAX_BALLS))
        return balls

    def estimate(self, item: Ball, t: float) -> np.ndarray:
        """The filter's state (9,) at ``t`` s from the tracker's rows of ``item`` available by then."""
        return self._estimate(item, t)


@dataclasses.dataclass
class ReturnSetup:
    """What the envs' pieces share: the ball model, the return task, the control configuration, the
    balls and the landing target (recordings' frame)."""

    model: BallModel
    task: ReturnConfig
    control: ControlConfig
    balls: Balls
    models: ShotModels
    target: np.ndarray
    smash: bool
    strokes: StrokeBook | None = None

    @classmethod
    def of(
        cls,
        *,
        launches: str | Path | None,
        ball_model: BallModel | str | Path | None,
        return_config: ReturnConfig | str | Path | None,
        control_config: ControlConfig | str | Path | None,
        target: tuple[float, float] | None,
        smash: bool,
        strokes: StrokeBook | str | Path | None = None,
    ) -> ReturnSetup:
        if not isinstance(smash, bool):
            raise ValueError(f"smash must be True or False, got {smash!r}")
        book = strokes if isinstance(strokes, StrokeBook) or strokes is None else StrokeBook.load(strokes)
        model = ball_model if isinstance(ball_model, BallModel) else load_model(ball_model)
        task = return_config if isinstance(return_config, ReturnConfig) else load_return_config(return_config)
        if target is not None:
            task = dataclasses.replace(task, target=tuple(float(v) for v in target))
        control = (
            control_config
            if isinstance(control_config, ControlConfig)
            else load_control_config(control_config)
        )
        task = for_balls(task, launches is not None)  # the real ball's shift, as return-balls plans
        models = ShotModels(model.config).shifted(prediction_shift(task))
        balls = Balls(model, task, launches)
        if book is not None:
            missing = sorted({b.name for b in balls.recorded} - set(book.names))
            if not balls.recorded or missing:
                raise ValueError(
                    "strokes must hold a stroke for every recorded flight of launches "
                    f"(pamarm.envs.return_strokes.learn_strokes); missing {missing[:3] or 'launches'}"
                )
        target_world = models.to_world(models.target(task))
        return cls(model, task, control, balls, models, target_world, smash, book)


def return_loops(
    n_arms: int,
    setup: ReturnSetup,
    arm_config: ArmConfig | str | Path | None,
    *,
    residual: bool,
    residual_scale: float,
    parallel: bool,
    start: MuscleStart | None = None,
    ball_estimate: bool = False,
) -> ClosedLoops:
    """``n_arms`` closed loops of the task, each arm with the world's racket on its hand, along the
    ready pose (or ``start``'s posture) held for ``duration_s``; ``ball_estimate``: the task's features
    go on with the ball's estimate."""
    base = arm_config if isinstance(arm_config, ArmConfig) else load_arm_config(arm_config)
    geoms = racket_geoms(setup.model.config.racket)
    arms = [SimulatedArm(base, end_effector=geoms) for _ in range(n_arms)]
    dt = arms[0].dt
    ready = np.array([setup.control.stroke.ready if start is None else start.posture] * 2)
    reference = via_points(np.array([0.0, round(setup.task.duration_s / dt) * dt]), ready, dt)
    task = table_tennis_return(TaskContext(n_arms, reference, setup.control), setup.model, ball_estimate)
    if not (isinstance(residual_scale, int | float) and 0.0 < residual_scale <= 1.0):
        raise ValueError(
            f"residual_scale must lie in (0, 1] (fraction of p_max - p_min), got {residual_scale!r}"
        )
    return ClosedLoops(
        arms,
        reference,
        setup.control.safety.monitor(),
        task,
        theta=setup.control.manual.array() if residual else None,
        residual_scale=float(residual_scale),
        parallel=parallel,
    )


class BallResets:
    """Resets of the arms of the task's :class:`ClosedLoops`: each arm's ball stream, its next ball
    written into the task (with ``estimate``, the filter's estimate after each of its tracker rows),
    the stroke planned for it (residual), the start checked."""

    def __init__(
        self,
        loops: ClosedLoops,
        setup: ReturnSetup,
        residual: bool,
        parallel: bool = False,
        estimate: BallEstimate | None = None,
    ) -> None:
        self.loops, self.setup, self.residual, self.parallel = loops, setup, residual, parallel
        self.estimate = estimate
        self._estimates: dict[str, np.ndarray] = {}  # a recorded flight's: its rows are always the same
        if setup.strokes is not None and not residual:
            raise ValueError("strokes is an option of the residual env (TableTennisReturnResidual-v0)")
        if setup.strokes is not None and setup.strokes.q.shape[1] != loops.n:
            raise ValueError(
                f"strokes: the book's strokes have {setup.strokes.q.shape[1]} samples, the episode "
                f"{loops.n} (duration_s of another returns.toml?)"
            )
        arm = loops.arms[0].config
        delay = arm.report_delay_cycles
        self.lag = delay * loops.reference.dt
        """s: how late the arm's reports are; the plan passes the hit this much later (``strokes_for``)."""
        n = len(loops.arms)
        self._rngs = [np.random.default_rng((BALL_STREAM, 0)) for _ in range(n)]
        self.current: list[Ball | None] = [None] * n
        self._ahead: list[Ball | None] = [None] * n  # each arm's next launcher ball, drawn ahead
        self.planned = np.zeros(n, dtype=bool)
        self._plans: dict[str, Reference] = {}  # a recorded flight's stroke: its rows are always the same
        # the ready pose's rows (a copy: with one arm the command's rows are views of the loops' reference)
        self.ready = dataclasses.replace(
            loops.reference,
            **{f.name: getattr(loops.reference, f.name).copy() for f in dataclasses.fields(Reference)},
        )

    def reset(self, i: int, seed: int | None) -> None:
        """Reset arm ``i`` with its next ball (seed ``seed`` or continue its streams); a refused start:
        ``RuntimeError``."""
        if seed is not None:
            self._rngs[i] = np.random.default_rng((BALL_STREAM, int(seed)))
            self._ahead[i] = None
        item = self._next(i)
        self.current[i] = item
        task = self.loops.task
        task.load(
            i,
            item.states,
            float(item.t[item.handover]),
            item.seen_t,
            item.seen_available,
            item.seen,
            None if self.estimate is None else self._estimate(item),
        )
        if self.residual:
            self._plan(i, item)
        if self.loops.reset(i, seed) != SAFE:
            raise RuntimeError(f"the safety monitor refuses the start state: {self.loops.reason(i)}")

    def _estimate(self, item: Ball) -> np.ndarray:
        """The filter's estimate after each of ``item``'s tracker rows (:func:`~pamarm.envs.ball_estimate.
        row_estimates`), kept for a recorded flight."""
        balls = self.setup.balls
        rows = self._estimates.get(item.name)
        if rows is None:
            assert self.estimate is not None
            rows = row_estimates(item, balls.model, balls.launcher_of[item.name], self.estimate)
            if balls.recorded:
                self._estimates[item.name] = rows
        return rows

    def _next(self, i: int) -> Ball:
        """Arm ``i``'s next ball of its stream. Launcher balls are drawn ahead: where arm ``i`` has none,
        the next ball of every arm without one that has started is drawn from its own stream in one
        compiled batch (:meth:`Balls.launch`), so that each arm's balls are those its stream gives, one
        at a time, while the flights are simulated on every core at once."""
        balls = self.setup.balls
        if balls.recorded:
            return balls.draw(self._rngs[i])
        if self._ahead[i] is None:
            empty = [
                j for j, b in enumerate(self._ahead) if b is None and (j == i or self.current[j] is not None)
            ]
            for j, item in zip(
                empty, balls.launch([balls.pick(self._rngs[j]) for j in empty], self.parallel), strict=True
            ):
                self._ahead[j] = item
        item, self._ahead[i] = self._ahead[i], None
        assert item is not None
        return item

    def _plan(self, i: int, item: Ball) -> None:
        """Arm ``i``'s reference: the model-based stroke at ``item`` from the tracker's rows up to
        ``t_plan_s`` (the ready pose where the filter has too few rows or no stroke is found)."""
        s, loops = self.setup, self.loops
        if item.name in self._plans:
            reference = self._plans[item.name]
        elif s.strokes is not None:  # the stroke return-balls plays, its feedforward folded in
            b = s.strokes.index(item.name)
            reference = (
                s.strokes.reference(b, loops.reference.dt, loops.theta[i])
                if s.strokes.planned[b]
                else self.ready
            )
            self._plans[item.name] = reference
        else:
            reference = self.ready
            try:
                state = s.balls.estimate(item, s.task.t_plan_s)
            except RuntimeError:
                state = None
            if state is not None:  # as play_ball plans without learning (return-balls --ilc 0)
                task = aimed(s.task)
                plan = plan_return(
                    state,
                    task.t_plan_s,
                    s.models,
                    task,
                    s.control.stroke,
                    reference.dt,
                    smash=s.smash,
                    correction=Correction.of(np.array(task.correction)),
                    lag=self.lag,
                )
                if plan.reference is not None and plan.reference.t.size == loops.n:
                    reference = plan.reference
            if s.balls.recorded:
                self._plans[item.name] = reference
        self.planned[i] = reference is not self.ready
        loops.command.q[i] = reference.q
        loops.command.dq[i] = reference.dq
        loops.command.ddq[i] = reference.ddq


class ReturnReadout:
    """The observations (the loop's rows) and rewards (the group's, at the episode's end) of the
    task's loops, and each arm's ball record at its end."""

    def __init__(self, loops: ClosedLoops, setup: ReturnSetup) -> None:
        self.loops, self.setup = loops, setup
        self.size = loops.observations.shape[1]
        self.played: list[dict[str, Any]] = []
        self.shield_ticks = np.zeros(loops.observations.shape[0], dtype=np.int64)
        """(N,) ticks of each arm's ball so far that the limit shield braked (:class:`MuscleCommand`)."""

    def finish(self, i: int, ball: Ball | None) -> dict[str, Any]:
        """Arm ``i``'s ball at its episode's end: its outcome (for ``info``), logged in :attr:`played`
        (every ball in the order its episode ended, with its name, arm, reward and, where the safety
        monitor aborted the arm, its reason, the verdict's rule (:data:`ABORT_RULES`) and the DoF it
        names (1-4; 0 for the arm's fault); "", "" and 0 otherwise)."""
        row, record = self.outcome(i), self.record(i)
        loop = self.loops.loops[i]
        verdict = int(loop["verdict"]) if record.aborted else SAFE
        self.played.append(
            row
            | {
                "ball": None if ball is None else ball.name,
                "arm": i,
                "reward": reward(record, self.setup.smash),
                "reason": record.reason,
                "abort_rule": ABORT_RULES.get(verdict, ""),
                "abort_dof": int(loop["verdict_dof"]) + 1 if verdict not in (SAFE, FAULT) else 0,
                "shield_ticks": int(self.shield_ticks[i]),
            }
        )
        self.shield_ticks[i] = 0
        return row

    def observations(self) -> np.ndarray:
        """(N, size) the arms' latest observations (a new array)."""
        return self.loops.observations.copy()

    def record(self, i: int) -> Any:
        """Arm ``i``'s ball so far (:class:`~pamarm.world.returner.BallRecord`)."""
        loop = self.loops.loops[i]
        aborted = bool(loop["terminated"]) and int(loop["verdict"]) != SAFE
        return self.loops.task.record(
            i, self.setup.target, aborted=aborted, reason=self.loops.reason(i) if aborted else ""
        )

    def rewards(self, actions: np.ndarray) -> np.ndarray:
        """(N,) rewards of the tick just stepped: the group's reward of the ball where its episode ended."""
        loops = self.loops.loops
        out = loops["reward"].copy()
        for i in np.flatnonzero(loops["terminated"] | loops["truncated"]):
            if np.isfinite(out[i]):
                out[i] += reward(self.record(int(i)), self.setup.smash)
        return out

    def outcome(self, i: int) -> dict[str, Any]:
        """What became of arm ``i``'s ball, for ``info``."""
        r = self.record(i)
        return {
            "hit": r.hit,
            "returned": r.returned,
            "landing_error_m": r.landing_error_m,
            "ball_speed_out_mps": r.speed_out_mps,
            "aborted": r.aborted,
        }


def _env_loops(
    n_arms: int,
    setup: ReturnSetup,
    arm_config: ArmConfig | str | Path | None,
    residual: bool,
    residual_scale: float,
    parallel: bool,
    start_posture: bool | MuscleStart | str | Path,
    ball_estimate: bool = False,
) -> tuple[ClosedLoops, np.ndarray | None]:
    """An env's :func:`return_loops` and, with a start posture (:func:`~pamarm.envs.muscle_start.
    env_option`; the muscle-space env's only, the residual env's arm waits in the stroke's ready pose),
    the action's zero: the (8,) normalized pressures ``θ_man`` holds it with on the env's arm and
    racket (:func:`~pamarm.envs.muscle_start.holding_pressures`, on a fresh arm, so that the env's arms
    keep their noise streams); None without one."""
    start = env_option("start_posture", start_posture, "start")
    if start is not None and residual:
        raise ValueError("start_posture is an option of the muscle-space env (TableTennisReturn-v0)")
    loops = return_loops(
        n_arms,
        setup,
        arm_config,
        residual=residual,
        residual_scale=residual_scale,
        parallel=parallel,
        start=start,
        ball_estimate=ball_estimate,
    )
    if start is None:
        return loops, None
    arm = SimulatedArm(loops.arms[0].config, end_effector=racket_geoms(setup.model.config.racket))
    return loops, holding_pressures(arm, setup.control.manual.array(), start)


class MuscleCommand:
    """The muscle-space env's map from the actions (N, 8) to the normalized pressures: about the start
    posture's holding pressures where it has one (:func:`~pamarm.envs.muscle_start.centred`; the
    actions themselves otherwise), then the limit shield where on (:func:`~pamarm.envs.limit_shield.
    shielded`, at the loops' latest measured ``q``, ``dq``), its braked ticks counted in ``readout``."""

    def __init__(
        self,
        loops: ClosedLoops,
        readout: ReturnReadout,
        centre: np.ndarray | None,
        shield: LimitShield | None,
    ) -> None:
        self.loops, self.readout, self.centre, self.shield = loops, readout, centre, shield
        arm, margin = loops.arms[0], loops.monitor.margin
        self.lo, self.hi = arm.q_min + margin, arm.q_max - margin

    @property
    def active(self) -> bool:
        """Whether the map changes the actions (a start posture's centre or a shield)."""
        return self.centre is not None or self.shield is not None

    def __call__(self, actions: np.ndarray) -> np.ndarray:
        """(N, 8) the pressures the checked ``actions`` (N, 8) command."""
        if not self.active:
            return actions
        u = np.clip(actions, -1.0, 1.0) if self.centre is None else centred(actions, self.centre)
        if self.shield is None:
            return u
        obs = self.loops.observations
        u, braked = shielded(u, obs[:, :4], obs[:, 4:8], self.lo, self.hi, self.shield)
        self.readout.shield_ticks += braked.any(axis=1)
        return u


def _shield(value: bool | LimitShield | str | Path, residual: bool) -> LimitShield | None:
    """The env option ``limit_shield`` (:func:`~pamarm.envs.muscle_start.env_option`), the muscle-space
    env's only."""
    shield = env_option("limit_shield", value, "shield")
    if shield is not None and residual:
        raise ValueError("limit_shield is an option of the muscle-space env (TableTennisReturn-v0)")
    return shield


def _setup(options: dict[str, Any]) -> ReturnSetup:
    return ReturnSetup.of(
        launches=options.pop("launches", None),
        ball_model=options.pop("ball_model", None),
        return_config=options.pop("return_config", None),
        control_config=options.pop("control_config", None),
        target=options.pop("target", None),
        smash=options.pop("smash", False),
        strokes=options.pop("strokes", None),
    )


class TableTennisReturnEnv(HitTrackingEnv):
    """Return a ball by commanding the 8 pressures (module docstring).

    Args:
        launches: a folder of recorded flights, or None (the parametric launcher).
        ball_model: :class:`~pamarm.world.fit.BallModel`, ``ball.toml`` path or None (the packaged fit).
        return_config: :class:`ReturnConfig`, ``returns.toml`` path or None (target, ``duration_s`` ...).
        target: (x, y) m from the table's centre, overriding ``return_config``'s.
        smash: the smash variant of the reward (and the stroke's short flight time, residual).
        ball_estimate: the ball's estimate as more features (module docstring; True, a
            :class:`~pamarm.envs.ball_estimate.BallEstimate` or a ``return_env.toml`` path).
        arm_config, control_config: as :class:`~pamarm.envs.hit_tracking.HitTrackingEnv`.
        render_mode, width, height: as :class:`~pamarm.envs.hit_tracking.HitTrackingEnv` (the arm only).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 100}
    residual: ClassVar[bool] = False

    def __init__(
        self,
        *,
        arm_config: ArmConfig | str | Path | None = None,
        render_mode: str | None = None,
        width: int = 640,
        height: int = 480,
        residual_scale: float = 0.1,
        start_posture: bool | MuscleStart | str | Path = False,
        ball_estimate: bool | BallEstimate | str | Path = False,
        limit_shield: bool | LimitShield | str | Path = False,
        **options: Any,
    ) -> None:
        check_options(0, 1, render_mode, width, height)
        setup = _setup(options)
        if options:
            raise TypeError(f"unknown options {sorted(options)}")
        self.setup = setup
        estimate = env_option("ball_estimate", ball_estimate, "estimate")
        self.loops, self.centre = _env_loops(
            1, setup, arm_config, self.residual, residual_scale, False, start_posture, estimate is not None
        )
        self._resets = BallResets(self.loops, setup, self.residual, estimate=estimate)
        self._readout = ReturnReadout(self.loops, setup)
        self._command = MuscleCommand(
            self.loops, self._readout, self.centre, _shield(limit_shield, self.residual)
        )
        self._settle(render_mode, (width, height), type(self).metadata["render_modes"])

    @property
    def played(self) -> list[dict[str, Any]]:
        """Every ball played, in order (:meth:`ReturnReadout.finish`)."""
        return self._readout.played  # type: ignore[attr-defined]

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One control period; at the episode's end the ball's reward and ``info``'s outcome."""
        if self._command.active:
            action = self._command(check_actions(action, (N_MUSCLES,))[None])[0]
        obs, r, terminated, truncated, info = super().step(action)
        if terminated or truncated:
            info |= self._readout.finish(0, self._resets.current[0])
        return obs, r, terminated, truncated, info


class TableTennisReturnResidualEnv(TableTennisReturnEnv):
    """The same task; the action corrects the controller's pressures tracking the model-based stroke
    (module docstring; ``residual_scale`` in (0, 1], the largest correction as a fraction of each
    muscle's range)."""

    residual: ClassVar[bool] = True


class TableTennisReturnVectorEnv(HitTrackingVectorEnv):
    """``num_envs`` arms of ``pamarm/TableTennisReturn-v0`` stepped in compiled code (arm ``i`` reset
    with seed ``s + i`` is the single env reset with ``s + i``); autoresets, ``info`` and seeds as
    :class:`~pamarm.envs.vector.HitTrackingVectorEnv`, plus the ball's outcome where an episode ended
    (``hit``, ``returned``, ``landing_error_m``, ``ball_speed_out_mps``, ``aborted``, masks ``_hit`` ...)."""

    residual: ClassVar[bool] = False

    def __init__(
        self,
        num_envs: int,
        *,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        arm_config: ArmConfig | str | Path | None = None,
        render_mode: str | None = None,
        render_arm: int = 0,
        width: int = 640,
        height: int = 480,
        residual_scale: float = 0.1,
        parallel: bool = True,
        start_posture: bool | MuscleStart | str | Path = False,
        ball_estimate: bool | BallEstimate | str | Path = False,
        limit_shield: bool | LimitShield | str | Path = False,
        **options: Any,
    ) -> None:
        from gymnasium.vector.utils import batch_space

        mode = vector_mode(num_envs, autoreset_mode)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode of a vector env must be None or 'rgb_array', got {render_mode!r}")
        check_size(width, height)
        if not (isinstance(render_arm, int) and 0 <= render_arm < num_envs):
            raise ValueError(f"render_arm must be an integer in [0, {num_envs - 1}], got {render_arm!r}")
        setup = _setup(options)
        if options:
            raise TypeError(f"unknown options {sorted(options)}")
        self.setup = setup
        estimate = env_option("ball_estimate", ball_estimate, "estimate")
        self.loops, self.centre = _env_loops(
            num_envs,
            setup,
            arm_config,
            self.residual,
            residual_scale,
            parallel,
            start_posture,
            estimate is not None,
        )
        self._resets = BallResets(self.loops, setup, self.residual, parallel, estimate)  # type: ignore[assignment]
        self._readout = ReturnReadout(self.loops, setup)  # type: ignore[assignment]
        self._command = MuscleCommand(
            self.loops,
            self._readout,  # type: ignore[arg-type]
            self.centre,
            _shield(limit_shield, self.residual),
        )
        self._settle(num_envs, mode, render_mode, render_arm, (width, height))
        self.single_action_space, self.single_observation_space = spaces_of(self._readout)  # type: ignore[arg-type]
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._pending = np.zeros(num_envs, dtype=bool)
        self._started = np.zeros(num_envs, dtype=bool)

    @property
    def played(self) -> list[dict[str, Any]]:
        """Every ball played, in the order the episodes ended (:meth:`ReturnReadout.finish`)."""
        return self._readout.played  # type: ignore[attr-defined]

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One control period of every arm (:class:`HitTrackingVectorEnv`), the actions about the start
        posture's holding pressures where it has one."""
        if self._command.active:
            actions = self._command(check_actions(actions, (self.num_envs, N_MUSCLES)))
        return super().step(actions)

    def _info(self, terminated: np.ndarray) -> dict[str, Any]:
        info = super()._info(terminated)
        loops = self.loops.loops
        done = (loops["terminated"] | loops["truncated"]) & ~self._pending
        if done.any():
            rows = {
                i: self._readout.finish(int(i), self._resets.current[i])  # type: ignore[attr-defined]
                for i in np.flatnonzero(done)
            }
            for key in next(iter(rows.values())):
                column = np.zeros(self.num_envs, dtype=type(rows[next(iter(rows))][key]))
                for i, row in rows.items():
                    column[i] = row[key]
                info |= {key: column, f"_{key}": done.copy()}
        return info


class TableTennisReturnResidualVectorEnv(TableTennisReturnVectorEnv):
    """``num_envs`` arms of ``pamarm/TableTennisReturnResidual-v0``."""

    residual: ClassVar[bool] = True


__all__ = [
    "BALL_STREAM",
    "TableTennisReturnEnv",
    "TableTennisReturnResidualEnv",
    "TableTennisReturnResidualVectorEnv",
    "TableTennisReturnVectorEnv",
]


numba_cache.refresh(__name__)
