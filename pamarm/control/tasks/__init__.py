"""Compiled tasks of the closed loop (:mod:`pamarm.control.tasks.base`) and :data:`TASKS`, where a
new one plugs in.

A task builder takes the :class:`TaskContext` of the loops it will run in and returns the task
(a NamedTuple decorated with :func:`~pamarm.control.tasks.base.compiled_task`); the environments
(``task=`` of :class:`~pamarm.envs.hit_tracking.HitTrackingEnv`) look builders up here by name.
``docs/envs.md`` ("Adding a task") walks through one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pamarm.control.params import ControlConfig
from pamarm.control.tasks.hit_tracking import HitTracking, preview_table
from pamarm.control.tasks.hold_pose import HoldPose, HoldPoseSettings
from pamarm.control.tasks.table_tennis_return import ReturnTaskSettings, TableTennisReturn
from pamarm.control.tasks.trace import TraceRows
from pamarm.control.trajectories import Reference

__all__ = [
    "TASKS",
    "HitTracking",
    "HoldPose",
    "HoldPoseSettings",
    "ReturnTaskSettings",
    "TableTennisReturn",
    "TaskContext",
    "TraceRows",
    "task_builder",
]


@dataclass(frozen=True)
class TaskContext:
    """What a task builder may use: ``n_arms`` arms along ``reference`` (n samples; an episode is
    its ``n - 1`` ticks), the control configuration, and the environment's preview options."""

    n_arms: int
    reference: Reference
    control: ControlConfig
    preview: int = 5
    preview_stride: int = 5


TaskBuilder = Callable[[TaskContext], Any]
"""A task builder: :class:`TaskContext` -> task."""


def hit_tracking(context: TaskContext) -> HitTracking:
    """Track the reference (:mod:`pamarm.control.tasks.hit_tracking`), its previews as features."""
    features = preview_table(context.reference, context.preview, context.preview_stride)
    return HitTracking.of(context.reference, context.control.weights, features)


def hold_pose(context: TaskContext) -> HoldPose:
    """Hold the reference's first pose (:mod:`pamarm.control.tasks.hold_pose`)."""
    n = context.reference.t.size
    return HoldPose.of(
        context.reference.q[0], n - 1, context.control.weights.w_act, context.n_arms, HoldPoseSettings()
    )


def table_tennis_return(
    context: TaskContext, model: Any = None, ball_estimate: bool = False
) -> TableTennisReturn:
    """Return a ball (:mod:`pamarm.control.tasks.table_tennis_return`) in the world of ``model`` (a
    :class:`~pamarm.world.fit.BallModel`; None: the packaged fit), episodes as long as the reference;
    each arm's ball is written by the environment (:meth:`TableTennisReturn.load`) before its reset;
    ``ball_estimate``: the features go on with the ball's estimate."""
    from pamarm.world.fit import DT, load_model
    from pamarm.world.world import World

    model = load_model() if model is None else model
    world = World(model.config, period=context.reference.dt)
    rows = round(context.reference.t[-1] / DT) + 1
    return TableTennisReturn.of(
        world.params,
        world.constants,
        world.period,
        world.n_steps,
        DT,
        rows,
        context.n_arms,
        ReturnTaskSettings(ball_estimate=ball_estimate),
    )


TASKS: dict[str, TaskBuilder] = {
    "hit_tracking": hit_tracking,
    "hold_pose": hold_pose,
    "table_tennis_return": table_tennis_return,
}
"""The tasks by name: add a builder here to make a task available to the environments."""


def task_builder(task: str | TaskBuilder) -> TaskBuilder:
    """The builder of ``task`` (a name of :data:`TASKS` or a builder itself).

    Raises:
        ValueError: an unknown name.
    """
    if callable(task):
        return task
    if task not in TASKS:
        raise ValueError(f"task must be one of {sorted(TASKS)} or a task builder, got {task!r}")
    return TASKS[task]
