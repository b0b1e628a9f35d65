"""Closed-loop rollout of a controller on a robot along a reference, returning a ``Trace``.

Each control tick ``k`` (time ``t_k = k * dt``): the safety monitor checks the latest
observation; the controller maps it and the reference sample ``k`` to ``u_raw``; ``u_raw`` is
clipped to [-1, 1] (``u``); the co-contraction map turns ``u`` and ``p0`` into ``p_des``;
``robot.step(p_des)`` applies it for one period. Row ``k`` of the trace holds what was known
and sent at ``t_k``: the observation (``q``, ``dq``, measured ``p``), reference sample ``k``,
``u_raw``, ``u`` and ``p_des``. The observation after the last step is neither checked nor
recorded, and the robot is left holding the last command (the caller vents it if needed).

Safety (``ssec:pid``): bounded instabilities (periodic, bounded oscillation) are allowed and
run to the end; only an unbounded one is stopped, by :class:`SafetyMonitor`. On abort the
robot is vented (``robot.vent()``) and the trace ends with the last tick whose command the
controller issued, with status ``ABORTED`` and the reason.
"""

from __future__ import annotations

import numpy as np

from pamarm.control.cocontraction import CoContraction, adapted, sat
from pamarm.control.controller import PIDFF
from pamarm.control.safety import SafetyMonitor
from pamarm.control.trace import Status, Trace
from pamarm.control.trajectories import Reference
from pamarm.robot.interface import N_DOF, N_MUSCLES, Robot


def rollout(
    robot: Robot,
    controller: PIDFF,
    reference: Reference,
    cocontraction: CoContraction = adapted,
    monitor: SafetyMonitor | None = None,
    seed: int | None = None,
) -> Trace:
    """Track ``reference`` with ``controller`` on ``robot``; one tick per reference sample.

    The robot is reset to ``reference.q[0]`` (``robot.reset(seed=seed, q0=reference.q[0])``),
    the controller's integral and the monitor are reset. ``p0`` comes from the controller's ``theta``.

    Args:
        robot: any :class:`~pamarm.robot.interface.Robot`; its ``dt`` must equal the reference's.
        controller: the PID + feedforward controller (``eq:compfb``, ``eq:compff``).
        reference: desired trajectory (N samples).
        cocontraction: ``adapted`` (``eq:dpcorr``, default) or ``symmetric`` (``eq:dp``).
        monitor: safety monitor; ``None`` uses ``SafetyMonitor()`` with its defaults.
        seed: noise seed of the robot for this rollout; None continues its noise streams.

    Returns:
        A :class:`Trace` of N rows, or fewer with status ``ABORTED`` if the monitor fired.
    """
    if abs(robot.dt - reference.dt) > 1e-9:
        raise ValueError(f"robot.dt = {robot.dt} s differs from the reference's dt = {reference.dt} s")
    if abs(controller.dt - reference.dt) > 1e-9:
        raise ValueError(
            f"controller.dt = {controller.dt} s differs from the reference's dt = {reference.dt} s"
        )
    monitor = SafetyMonitor() if monitor is None else monitor
    n = reference.t.size
    rows = {name: np.full((n, N_DOF), np.nan) for name in ("q", "dq", "u_raw", "u")}
    rows |= {name: np.full((n, N_MUSCLES), np.nan) for name in ("p_des", "p")}
    status, reason = Status.OK, ""

    obs = robot.reset(seed=seed, q0=reference.q[0])
    controller.reset()
    monitor.start(robot.q_min, robot.q_max, robot.dt)
    for k in range(n):
        reason = monitor.check(obs, reference.q[k])
        if reason:
            robot.vent()
            status, n = Status.ABORTED, k
            break
        u_raw = controller(obs.q, obs.dq, reference.q[k], reference.dq[k], reference.ddq[k])
        u = sat(u_raw, -1.0, 1.0)
        p_des = cocontraction(u, controller.p0, robot.p_min, robot.p_max)
        rows["q"][k], rows["dq"][k], rows["p"][k] = obs.q, obs.dq, obs.p
        rows["u_raw"][k], rows["u"][k], rows["p_des"][k] = u_raw, u, p_des
        obs = robot.step(p_des)

    return Trace(
        t=reference.t[:n].copy(),
        q_des=reference.q[:n].copy(),
        dq_des=reference.dq[:n].copy(),
        ddq_des=reference.ddq[:n].copy(),
        **{name: value[:n] for name, value in rows.items()},
        status=status,
        reason=reason,
    )
