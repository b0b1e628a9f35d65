"""Fill numba's on-disk cache: run every compiled kernel once, so that no later process compiles it.

numba compiles a ``cache=True`` function on its first call in a process that finds no cached machine
code for it, and writes the result beside the source (``__pycache__``); in a fresh checkout that
costs about 50 s of one core, paid by the first command (or by every process of a parallel run
that starts before the cache holds the kernel). ``make install`` runs ``python -m pamarm.precompile``
once after installing, ``make test`` before the suite (a few seconds when the cache is current; a kernel
whose source changed is compiled again there, not in every test process).
"""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np


def compile_kernels() -> None:
    """Run each numba kernel once: the arm's control period, the compiled rollout (with and without a
    feedforward, on a writable and on a read-only reference), the compiled ticks of the envs for one
    and two arms, with pressures and with residual actions, the toy hold-pose task and the table-tennis
    return, and the Gaussian
    process's and LogEI's loops (a few proposals of a two-dimensional problem: hyperparameter fits, posterior,
    acquisition), and the table-tennis world's ball flight, filter propagation and racket contact."""
    from pamarm.control.controller import PIDFF
    from pamarm.control.params import load_control_config
    from pamarm.control.rollout import rollout
    from pamarm.control.tick import LOOP, pidff_tick
    from pamarm.control.trajectories import Reference
    from pamarm.envs.hit_tracking import hit_tracking_loops
    from pamarm.envs.table_tennis import ReturnSetup, return_loops
    from pamarm.learning.acquisition import log_h
    from pamarm.learning.bo import BayesianOptimizer
    from pamarm.learning.optimizers import make_optimizer
    from pamarm.robot.interface import N_DOF, N_MUSCLES
    from pamarm.robot.muscle import force
    from pamarm.robot.sim import SimulatedArm
    from pamarm.world.ball import first_contact, restitution_at, simulate
    from pamarm.world.config import load_table_tennis_config
    from pamarm.world.filter import BallFilter, propagate
    from pamarm.world.returner import ShotModels, landing_point
    from pamarm.world.world import World

    control, arm = load_control_config(), SimulatedArm()
    arm.reset(seed=0)
    arm.step((arm.p_min + arm.p_max) / 2)
    reference = control.hitting.reference(arm.dt)
    arrays = [getattr(reference, field.name).copy() for field in dataclasses.fields(reference)]
    for array in arrays:
        array.flags.writeable = False
    read_only = Reference(*arrays)  # as a Ray worker receives it (zero-copy from the object store)
    manual = control.manual.array()  # column-major (the config's columns stacked); a learner's are row-major
    for theta, ref, feedforward in itertools.product(
        (manual, np.ascontiguousarray(manual)),
        (reference, read_only),
        (None, np.zeros((reference.t.size, N_DOF))),
    ):
        controller = PIDFF(theta, arm.dt)
        rollout(arm, controller, ref, monitor=control.safety.monitor(), seed=0, feedforward=feedforward)
    loop = np.zeros(1, LOOP)[0]  # the compiled controller on its own, as PIDFF's twin
    pidff_tick(manual, arm.dt, loop, *(np.zeros(N_DOF) for _ in range(3)))
    pressures = (arm.p_min + arm.p_max) / 2
    pressures.flags.writeable = False  # as a Ray worker receives them
    arm.step(pressures)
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
    for n_arms, residual, task in [
        *itertools.product((1, 2), (False, True), ("hit_tracking",)),
        (1, False, "hold_pose"),
    ]:
        loops, _ = hit_tracking_loops(n_arms, residual=residual, task=task)
        for i in range(n_arms):
            loops.reset(i, seed=i)
        loops.step(np.zeros((n_arms, N_MUSCLES)))
    for n_arms, residual in itertools.product((1, 2), (False, True)):  # the table-tennis return's ticks
        setup = ReturnSetup.of(
            launches=None, ball_model=None, return_config=None, control_config=None, target=None, smash=False
        )
        loops = return_loops(n_arms, setup, None, residual=residual, residual_scale=0.1, parallel=True)
        for i in range(n_arms):
            item = setup.balls.draw(np.random.default_rng(i))
            loops.task.load(i, item.states, 0.0, item.seen_t, item.seen_available, item.seen)
            loops.reset(i, seed=i)
        loops.step(np.zeros((n_arms, N_MUSCLES)))
    setup.balls.launch([setup.balls.pick(np.random.default_rng(0))], parallel=True)  # the batch of flights
    optimizer = BayesianOptimizer(np.array([[0.0, 1.0]] * 2), seed=0)
    for _ in range(optimizer.n_initial + 2):
        x = optimizer.ask()
        optimizer.tell(x, float(((x - 0.3) ** 2).sum()))
    log_h(np.zeros(1))
    world = World()
    world.reset(np.array([0.8, 2.0, 0.2, 0.0, -5.0, 0.0, 0.0, 0.0, 0.0]), np.zeros(N_DOF))
    world.step(np.zeros(N_DOF), np.zeros(N_DOF))
    simulate(world.ball.copy(), world.params, np.array([0.0, 0.01]), 0.001)
    propagate(np.tile(world.ball, (3, 1)), world.params, 0.01, 0.001)
    first_contact(world.ball.copy(), world.params, 0.001, 0.01)
    restitution_at(world.params, -1.0)
    config = load_table_tennis_config()
    filt = BallFilter(world.params, config.filter, np.zeros(3), np.eye(3), 0.001)  # its sigma points
    for t in (0.0, 0.01, 0.02):
        filt.update(t, world.ball[:3] + t * world.ball[3:6])
    filt.predict_to(0.03)
    filt.state_at(0.04)
    models = ShotModels(config)  # the return planner's free flights
    models.landing(world.ball[:3], world.ball[3:6], world.ball[6:9])
    landing_point(world.ball.copy(), world.ball.copy(), world.params, 0.01, 10)
    mobo = make_optimizer("qlognehvi", np.array([[0.0, 1.0]] * 2), seed=0)  # the Pareto front's loops
    for _ in range(mobo.settings.n_initial + 2):
        x = mobo.ask()
        mobo.tell(x, np.array([((x - 0.3) ** 2).sum(), ((x - 0.7) ** 2).sum()]))


if __name__ == "__main__":
    compile_kernels()
