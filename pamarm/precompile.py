"""Fill numba's on-disk cache: run every compiled kernel once, so that no later process compiles it.

numba compiles a ``cache=True`` function on its first call in a process that finds no cached machine
code for it, and writes the result beside the source (``__pycache__``); in a fresh checkout that
costs about a minute of one core, paid by the first command (or by every process of a parallel run
that starts before the cache holds the kernel). ``make install`` runs ``python -m pamarm.precompile``
once after installing, ``make test`` before the suite (a few seconds when the cache is current; a kernel
whose source changed is compiled again there, not in every test process). A kernel is compiled once per
signature (its arguments' types, an array's layout and writability included), so each is run here with
the layouts its callers hand it; ``tests/test_precompile.py`` checks that the suite's own calls of a
few kernels load from the cache.
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from pamarm.errors import MissingDependencyError

if TYPE_CHECKING:
    from pamarm.robot.sim import SimulatedArm


def compile_kernels() -> None:
    """Run each numba kernel once, with every argument layout the suite and the commands hand it
    (C- or Fortran-ordered, writable or read-only): the arm and its controller (:func:`_arm`), the
    envs' compiled ticks (:func:`_envs`), the learners' loops (:func:`_learners`) and the table-tennis
    world (:func:`_world`)."""
    _arm()
    _envs()
    _learners()
    _world()


def _arm() -> None:
    """The arm's control period (writable and read-only pressures), the compiled rollout (gains
    column-major as the config gives them and row-major as a learner's candidate is; with and without a
    feedforward; on a writable and on a read-only reference), the compiled controller on its own (PIDFF's
    twin), the muscle force law and the replay of a logged episode (:func:`_replay`)."""
    from pamarm.control.controller import PIDFF
    from pamarm.control.params import load_control_config
    from pamarm.control.rollout import rollout
    from pamarm.control.tick import LOOP, pidff_tick
    from pamarm.control.trajectories import Reference
    from pamarm.robot.interface import N_DOF
    from pamarm.robot.muscle import force
    from pamarm.robot.sim import SimulatedArm

    control, arm = load_control_config(), SimulatedArm()
    arm.reset(seed=0)
    pressures = (arm.p_min + arm.p_max) / 2
    arm.step(pressures)
    pressures.flags.writeable = False  # as a Ray worker receives them (zero-copy from the object store)
    arm.step(pressures)
    reference = control.hitting.reference(arm.dt)
    arrays = [getattr(reference, field.name).copy() for field in dataclasses.fields(reference)]
    for array in arrays:
        array.flags.writeable = False
    read_only = Reference(*arrays)
    manual = control.manual.array()
    for theta, ref, feedforward in itertools.product(
        (manual, np.ascontiguousarray(manual)),
        (reference, read_only),
        (None, np.zeros((reference.t.size, N_DOF))),
    ):
        controller = PIDFF(theta, arm.dt)
        rollout(arm, controller, ref, monitor=control.safety.monitor(), seed=0, feedforward=feedforward)
    pidff_tick(manual, arm.dt, np.zeros(1, LOOP)[0], *np.zeros((3, N_DOF)))
    mu = arm.config.muscle
    force(
        np.zeros(2),
        np.zeros(2),
        r0=mu.r0,
        alpha0_deg=mu.alpha0_deg,
        k=mu.k,
        p_threshold_bar=mu.p_threshold,
        k_elastic=mu.k_elastic,
        k_extension=mu.k_extension,
        stroke_max=mu.stroke_max,
    )
    with contextlib.suppress(MissingDependencyError):  # the episode log's Parquet: extras server or sysid
        _replay(arm, pressures)


def _replay(arm: SimulatedArm, pressures: np.ndarray) -> None:
    """The identification's open-loop replay of a logged episode: a short episode written as the
    server and ``pamarm excite`` log it and read back (its logged pressures a read-only, column-major
    table, so each period's row is strided)."""
    from pamarm.learning.episodes import UNITS, read_episode
    from pamarm.learning.replay import replay
    from pamarm.robot.log import EpisodeLog

    log, obs = EpisodeLog({"dt": arm.dt, "units": UNITS}), arm.reset(seed=0)
    for _ in range(3):
        log.record(0.0, pressures, obs, False, "")
        obs = arm.step(pressures)
    with tempfile.TemporaryDirectory() as tmp:
        episode = read_episode(log.write(Path(tmp) / "episode.parquet", "done"), arm.dt, 2)
    replay(arm.config, episode, robot=arm)


def _envs() -> None:
    """The envs' compiled ticks for one and two arms, with pressures and with residual actions: the
    hit-tracking and toy hold-pose tasks and the table-tennis return (and its batch of flights, and
    the ball's estimate of ``ball_estimate=True``)."""
    from pamarm.envs.ball_estimate import row_estimates
    from pamarm.envs.hit_tracking import hit_tracking_loops
    from pamarm.envs.muscle_start import load_return_env_config
    from pamarm.envs.table_tennis import ReturnSetup, return_loops
    from pamarm.robot.interface import N_MUSCLES

    for n_arms, residual, task in [
        *itertools.product((1, 2), (False, True), ("hit_tracking",)),
        (1, False, "hold_pose"),
    ]:
        loops, _ = hit_tracking_loops(n_arms, residual=residual, task=task)
        for i in range(n_arms):
            loops.reset(i, seed=i)
        loops.step(np.zeros((n_arms, N_MUSCLES)))
    for n_arms, residual in itertools.product((1, 2), (False, True)):
        setup = ReturnSetup.of(
            launches=None, ball_model=None, return_config=None, control_config=None, target=None, smash=False
        )
        loops = return_loops(n_arms, setup, None, residual=residual, residual_scale=0.1, parallel=True)
        for i in range(n_arms):
            item = setup.balls.draw(np.random.default_rng(i))
            loops.task.load(i, item.states, 0.0, item.seen_t, item.seen_available, item.seen)
            loops.reset(i, seed=i)
        loops.step(np.zeros((n_arms, N_MUSCLES)))
    (item,) = setup.balls.launch([setup.balls.pick(np.random.default_rng(0))], parallel=True)
    estimate = load_return_env_config().estimate
    row_estimates(item, setup.balls.model, setup.balls.launcher_of[item.name], estimate)


def _learners() -> None:
    """The Gaussian process's, LogEI's and the multi-objective optimizer's loops (a few proposals of a
    two-dimensional problem each: hyperparameter fits, posterior, acquisition, the Pareto front's cells)."""
    from pamarm.learning.acquisition import log_h
    from pamarm.learning.bo import BayesianOptimizer
    from pamarm.learning.optimizers import make_optimizer

    bounds = np.array([[0.0, 1.0]] * 2)
    optimizer = BayesianOptimizer(bounds, seed=0)
    for _ in range(optimizer.n_initial + 2):
        x = optimizer.ask()
        optimizer.tell(x, float(((x - 0.3) ** 2).sum()))
    log_h(np.zeros(1))
    mobo = make_optimizer("qlognehvi", bounds, seed=0)
    for _ in range(mobo.settings.n_initial + 2):
        x = mobo.ask()
        mobo.tell(x, np.array([((x - 0.3) ** 2).sum(), ((x - 0.7) ** 2).sum()]))


def _world() -> None:
    """The table-tennis world's step (ball flight, racket contact), the ball's simulated flight, first
    table contact and restitution, the filter's propagation (its own sigma points, Fortran-ordered, and a
    C-ordered batch) and the return planner's free flights."""
    from pamarm.robot.interface import N_DOF
    from pamarm.world.ball import first_contact, restitution_at, simulate
    from pamarm.world.filter import BallFilter, propagate
    from pamarm.world.returner import ShotModels, landing_point
    from pamarm.world.world import World

    world = World()
    world.reset(np.array([0.8, 2.0, 0.2, 0.0, -5.0, 0.0, 0.0, 0.0, 0.0]), np.zeros(N_DOF))
    world.step(np.zeros(N_DOF), np.zeros(N_DOF))
    s, p = world.ball.copy(), world.params
    simulate(s, p, np.array([0.0, 0.01]), 0.001)
    first_contact(s, p, 0.001, 0.01)
    restitution_at(p, -1.0)
    propagate(np.tile(s, (3, 1)), p, 0.01, 0.001)
    filt = BallFilter(p, world.config.filter, np.zeros(3), np.eye(3), 0.001)
    for t in (0.0, 0.01, 0.02):
        filt.update(t, s[:3] + t * s[3:6])
    filt.predict_to(0.03)
    filt.state_at(0.04)
    ShotModels(world.config).landing(s[:3], s[3:6], s[6:9])
    landing_point(s, s, p, 0.01, 10)


if __name__ == "__main__":
    compile_kernels()
