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
from pamarm.control.trace import Status, Trace
from pamarm.control.trajectories import Reference
from pamarm.robot.interface import N_DOF, N_MUSCLES, Observation, Robot


class SafetyMonitor:
    """Detects an unbounded instability from the observations of one rollout.

    Rules, checked on every observation, first match wins:

    1. non-finite: any non-finite ``q``, ``dq`` or ``p``;
    2. joint margin: ``q_i > q_max_i - margin`` or ``q_i < q_min_i + margin`` (limits from the robot);
    3. growing oscillation, which anticipates rule 2 by one window: the tracking error
       ``e = q - q_des`` is cut into consecutive windows of ``window`` s; a window's
       oscillation energy is the variance of ``e`` over it (its mean, a steady lag, removed),
       per DoF. The rule fires for DoF ``i`` when (a) the energy grew by at least ``growth``
       from each window to the next over ``n_growing`` consecutive window pairs, (b) every
       window in that run had an RMS deviation of at least ``floor``, and (c) one more window
       of the latest growth would carry the joint past the margin: ``max q + (√r - 1) A``
       or ``min q - (√r - 1) A`` beyond the margin, with ``r`` the latest energy ratio and
       ``A = max |e - mean e|`` over the last window. A steady bounded oscillation keeps a
       constant energy (to within sampling ripple, far below a factor 1.5 when the window
       spans a period) and never fires; nor does a limit cycle building up to an amplitude
       inside the margin (``ssec:pid``'s bounded instabilities run to the end).

    Args:
        margin: distance inside the joint limits that must not be crossed, rad.
        window: energy window, s.
        growth: minimal energy ratio between consecutive windows, > 1.
        n_growing: number of consecutive growing window pairs, >= 1.
        floor: RMS deviation below which a window never counts as growing, rad.
    """

    def __init__(
        self,
        margin: float = np.deg2rad(5.0),
        window: float = 0.5,
        growth: float = 1.5,
        n_growing: int = 3,
        floor: float = np.deg2rad(3.0),
    ) -> None:
        if not (margin >= 0.0 and window > 0.0 and growth > 1.0 and n_growing >= 1 and floor >= 0.0):
            raise ValueError(
                f"need margin >= 0, window > 0, growth > 1, n_growing >= 1, floor >= 0; got "
                f"{margin=}, {window=}, {growth=}, {n_growing=}, {floor=}"
            )
        self.margin = float(margin)
        self.window = float(window)
        self.growth = float(growth)
        self.n_growing = int(n_growing)
        self.floor = float(floor)
        self.start(np.full(N_DOF, -np.inf), np.full(N_DOF, np.inf), 1.0)

    def start(self, q_min: np.ndarray, q_max: np.ndarray, dt: float) -> None:
        """Begin a rollout on a robot with (4,) joint limits ``q_min``, ``q_max`` (rad), period ``dt`` (s)."""
        self._lo = np.asarray(q_min, dtype=float) + self.margin
        self._hi = np.asarray(q_max, dtype=float) - self.margin
        self._per_window = max(1, round(self.window / dt))
        self._q: list[np.ndarray] = []
        self._e: list[np.ndarray] = []
        self._energies: list[np.ndarray] = []

    def check(self, obs: Observation, q_des: np.ndarray) -> str:
        """Check one observation against reference angles ``q_des`` (4,), rad; "" if safe, else the reason."""
        q = np.asarray(obs.q, dtype=float)
        if not (np.isfinite(q).all() and np.isfinite(obs.dq).all() and np.isfinite(obs.p).all()):
            for name in ("q", "dq", "p"):
                bad = np.flatnonzero(~np.isfinite(np.asarray(getattr(obs, name), dtype=float)))
                if bad.size:
                    what = "muscle(s)" if name == "p" else "DoF(s)"
                    return f"t={obs.t:.3f} s: non-finite {name} at {what} {bad.tolist()}"
        if ((q > self._hi) | (q < self._lo)).any():
            i = int(np.flatnonzero((q > self._hi) | (q < self._lo))[0])
            return (
                f"t={obs.t:.3f} s: DoF {i} at {np.rad2deg(q[i]):.1f} deg, beyond the safety margin "
                f"[{np.rad2deg(self._lo[i]):.1f}, {np.rad2deg(self._hi[i]):.1f}] deg"
            )
        self._q.append(q)
        self._e.append(q - np.asarray(q_des, dtype=float))
        if len(self._e) < self._per_window:
            return ""
        return self._close_window(obs.t)

    def _close_window(self, t: float) -> str:
        q, e = np.array(self._q), np.array(self._e)
        self._q, self._e = [], []
        deviation = e - e.mean(axis=0)
        self._energies.append(np.mean(deviation**2, axis=0))
        if len(self._energies) <= self.n_growing:
            return ""
        energies = np.array(self._energies[-(self.n_growing + 1) :])
        growing = np.all(energies[1:] >= self.growth * energies[:-1], axis=0)
        growing &= np.all(energies >= self.floor**2, axis=0)
        reach = (np.sqrt(energies[-1] / np.maximum(energies[-2], 1e-300)) - 1.0) * np.abs(deviation).max(
            axis=0
        )
        growing &= (q.max(axis=0) + reach > self._hi) | (q.min(axis=0) - reach < self._lo)
        if not growing.any():
            return ""
        i = int(np.flatnonzero(growing)[0])
        rms = ", ".join(f"{r:.2f}" for r in np.rad2deg(np.sqrt(energies[:, i])))
        return (
            f"t={t:.3f} s: DoF {i} oscillation growing over {self.n_growing} windows of {self.window} s "
            f"(RMS {rms} deg), heading past the safety margin"
        )


def rollout(
    robot: Robot,
    controller: PIDFF,
    reference: Reference,
    cocontraction: CoContraction = adapted,
    monitor: SafetyMonitor | None = None,
    seed: int | None = None,
) -> Trace:
    """Track ``reference`` with ``controller`` on ``robot``; one tick per reference sample.

    The robot is reset to ``reference.q[0]``, the controller's integral and the monitor are
    reset. ``p0`` comes from the controller's ``theta``.

    Args:
        robot: any :class:`~pamarm.robot.interface.Robot`; its ``dt`` must equal the reference's.
        controller: the PID + feedforward controller (``eq:compfb``, ``eq:compff``).
        reference: desired trajectory (N samples).
        cocontraction: ``adapted`` (``eq:dpcorr``, default) or ``symmetric`` (``eq:dp``).
        monitor: safety monitor; ``None`` uses ``SafetyMonitor()`` with its defaults.
        seed: passed to ``robot.reset``: restarts the robot's noise streams; ``None`` continues them.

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
