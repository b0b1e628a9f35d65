"""The residual return env's base: the stroke ``pamarm return-balls`` plays, one per recorded flight.

``pamarm return-balls`` learns each stroke's ILC feedforward on the arm's model and rehearses the
best candidate hits against the predicted ball before it plays one
(:func:`pamarm.world.returner.play_ball` with :class:`~pamarm.world.returner.StrokeLearning`, about
ten to thirty rollouts on the model per ball). That is too dear for every episode of a learner that
plays thousands of balls, and for a recorded flight it is the same at every draw (its tracker rows,
hence its plan, are fixed; only the model's noise seed differs), so a :class:`StrokeBook` holds it
per flight, learned once (:func:`learn_strokes`, the same :func:`~pamarm.experiments.return_balls.run_returns`
as ``return-balls``) and saved (``.npz``).

In the residual env the controller runs in the tick's ``RESIDUAL`` mode, which adds no feedforward;
the learned ``f`` (n, 4), added to the controller's output ``u`` (``eq:compff``'s feedforward term
is ``k_acc q̈_des``), enters through the reference's accelerations instead:
``q̈'_des = q̈_des + f / k_acc`` (:func:`folded`), so that ``u' = u + f`` sample by sample. One
difference stays: the anti-windup test (``|u| > 1`` with the error's sign) then sees ``u + f``
where ``return-balls``' ``CONTROLLER`` mode tests ``u``.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.control.controller import KACC
from pamarm.control.trajectories import Reference
from pamarm.robot.interface import N_DOF

BOOK_VERSION = 1
"""Layout of a saved book (:meth:`StrokeBook.save`)."""


@dataclass(frozen=True, eq=False)  # holds arrays
class StrokeBook:
    """Strokes and their learned feedforward, per recorded flight.

    Attributes:
        names: (B,) the flights' names (``Ball.name``).
        q, dq, ddq: (B, n, 4) each flight's stroke (rad, rad/s, rad/s²); the ready pose where none
            was planned or every ILC trial aborted on the model.
        feedforward: (B, n, 4) its learned feedforward (``u`` units; zeros where none).
        planned: (B,) a stroke was played (not the ready pose).
        returned, hit, aborted: (B,) what ``return-balls`` made of the flight when it was learned
            (one rollout on the plant, noise seed ``seed + b``).
        seed: the noise seed of the learning (flight ``b``: ``seed + b``).
        cpu_s: CPU seconds the learning took, all flights.
    """

    names: tuple[str, ...]
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    feedforward: np.ndarray
    planned: np.ndarray
    returned: np.ndarray
    hit: np.ndarray
    aborted: np.ndarray
    seed: int
    cpu_s: float

    def index(self, name: str) -> int:
        """The row of flight ``name``; ``KeyError`` naming it when the book has none."""
        try:
            return self._rows[name]
        except KeyError:
            raise KeyError(f"the stroke book has no flight {name!r} ({len(self.names)} flights)") from None

    @property
    def _rows(self) -> dict[str, int]:
        return {name: b for b, name in enumerate(self.names)}

    def reference(self, b: int, dt: float, theta: np.ndarray) -> Reference:
        """Flight ``b``'s stroke with its feedforward folded into the accelerations (:func:`folded`)."""
        t = np.arange(self.q.shape[1]) * dt
        return folded(Reference(t, self.q[b], self.dq[b], self.ddq[b]), self.feedforward[b], theta)

    def save(self, path: str | Path) -> Path:
        """Write the book to ``path`` (``.npz``)."""
        path = Path(path)
        fields = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        fields["names"] = np.array(self.names)
        np.savez_compressed(path, version=BOOK_VERSION, **fields)
        return path

    @classmethod
    def load(cls, path: str | Path) -> StrokeBook:
        """A book :meth:`save` wrote; ``ValueError`` naming the file when it is none."""
        try:
            with np.load(Path(path), allow_pickle=False) as data:
                if int(data["version"]) != BOOK_VERSION:
                    raise ValueError(f"version {int(data['version'])}, not {BOOK_VERSION}")
                values: dict[str, Any] = {f.name: data[f.name] for f in dataclasses.fields(cls)}
        except (OSError, KeyError, ValueError) as err:
            raise ValueError(f"strokes {str(path)!r}: not a stroke book ({err})") from None
        values["names"] = tuple(str(n) for n in values["names"])
        values["seed"], values["cpu_s"] = int(values["seed"]), float(values["cpu_s"])
        return cls(**values)


def folded(reference: Reference, feedforward: np.ndarray, theta: np.ndarray) -> Reference:
    """``reference`` whose accelerations carry the feedforward ``f`` (n, 4) of the controller ``theta``
    (4, 7): ``q̈' = q̈ + f / k_acc`` per DoF, so that ``eq:compff``'s ``k_acc q̈'`` adds ``f``.

    Raises:
        ValueError: a DoF with ``f != 0`` and ``k_acc = 0`` (its feedforward cannot enter so).
    """
    k_acc = np.asarray(theta, dtype=float)[:, KACC]
    f = np.asarray(feedforward, dtype=float).reshape(-1, N_DOF)
    used = np.any(f != 0.0, axis=0)
    if np.any(used & (k_acc == 0.0)):
        raise ValueError(
            f"the feedforward needs k_acc > 0 on DoF {np.flatnonzero(used & (k_acc == 0.0)).tolist()}"
        )
    ddq = reference.ddq + np.divide(f, k_acc, out=np.zeros_like(f), where=used[None, :])
    return dataclasses.replace(reference, ddq=ddq)


def learn_strokes(setup: Any, arm_config: Any = None, *, seed: int = 0, progress: bool = True) -> StrokeBook:
    """The book of every recorded flight of ``setup`` (:class:`~pamarm.envs.table_tennis.ReturnSetup`):
    each flight played once as ``pamarm return-balls --launches DIR --seed SEED`` plays it (its
    packaged correction, the stroke's ILC and rehearsals on the arm's model,
    :func:`~pamarm.experiments.return_balls.run_returns`), its played stroke and feedforward kept.

    Raises:
        ValueError: ``setup`` has no recorded flights.
    """
    from pamarm.control.intercept import Correction
    from pamarm.experiments.return_balls import run_returns
    from pamarm.robot.arm_config import ArmConfig, load_arm_config
    from pamarm.robot.sim import SimulatedArm
    from pamarm.world.racket import racket_geoms

    balls = setup.balls.recorded
    if not balls:
        raise ValueError("a stroke book needs recorded flights (launches=DIR)")
    arm = arm_config if isinstance(arm_config, ArmConfig) else load_arm_config(arm_config)

    def simulated() -> SimulatedArm:
        return SimulatedArm(arm, end_effector=racket_geoms(setup.model.config.racket))

    robot = simulated()
    dt = robot.dt
    n = round(setup.task.duration_s / dt) + 1
    ready = np.array(setup.control.stroke.ready, dtype=float)
    q = np.tile(ready, (len(balls), n, 1))
    dq, ddq, ff = (np.zeros_like(q) for _ in range(3))
    planned = np.zeros(len(balls), dtype=bool)
    records: list[dict[str, Any]] = []

    def keep(b: int, item: Any, played: Any, record: dict[str, Any]) -> None:
        reference = played.plan.reference
        records.append(record)
        if reference is None or reference.t.size != n:
            return
        planned[b] = True
        q[b], dq[b], ddq[b] = reference.q, reference.dq, reference.ddq
        if played.feedforward is not None:  # the best rehearsal's, or the late correction's
            ff[b] = played.feedforward

    delay = arm.report_delay_cycles
    start = time.process_time()
    run_returns(
        robot,
        balls,
        setup.balls.launcher_of,
        setup.model,
        setup.task,
        control=setup.control,
        correction=Correction.of(np.array(setup.task.correction)),
        smash=setup.smash,
        delay=delay,
        seed=seed,
        model_robot=simulated() if setup.task.ilc_iterations > 0 else None,
        progress=progress,
        on_played=keep,
    )
    return StrokeBook(
        names=tuple(b.name for b in balls),
        q=q,
        dq=dq,
        ddq=ddq,
        feedforward=ff,
        planned=planned,
        returned=np.array([bool(r["returned"]) for r in records]),
        hit=np.array([bool(r["hit"]) for r in records]),
        aborted=np.array([bool(r["aborted"]) for r in records]),
        seed=seed,
        cpu_s=time.process_time() - start,
    )
