"""A fast joint-space stroke through a planned hit (:class:`~pamarm.control.intercept.Hit`).

The stroke is a :class:`~pamarm.control.trajectories.Reference` of :func:`hermite_points`
segments (quintic, zero acceleration at every knot), from the ready pose at rest:

1. hold the ready pose ``q_r`` until the plan is made, ``t_plan``;
2. move at rest-to-rest to the backswing ``q_b = q_h - dq_h T_s / 2``, reached at ``t_h - T_s``
   (skipped when there is less than ``min_move_s`` for it: the swing then starts from ``q_r``);
3. swing from rest to ``(q_h, dq_h)`` at ``t_h`` over ``T_s``: with ``Δ = dq_h T_s / 2`` the speed
   ``dq_h (3s² - 2s³)`` rises monotonically, so the peak joint speed is the hit's own, and the peak
   acceleration ``1.5 |dq_h| / T_s`` (at ``s = 1/2``);
4. follow through to rest at ``q_h + dq_h T_f / 2`` over ``T_f`` (the mirror of 3).

``T_s`` is ``swing_s`` and ``T_f`` is ``follow_through_s``, each shortened where the backswing or the
end of the follow-through would leave ``±limit_deg``: ``T ≤ 2 (limit ∓ q_h) / |dq_h|`` per joint
(:func:`swing_times`), down to ``min_swing_s`` and to ``1.5 |dq_h| / ddq_limit`` (the swing's peak
acceleration inside the arm's); a faster hit gets a shorter, harder swing;
5. hold until the end.

A re-plan at ``t`` (:func:`stroke`'s ``after``) keeps the stroke being played up to ``t`` and replaces
1 by a brake from its angles and speeds there to rest, over ``T_b = max(min_swing_s,
max_j 1.5 |dq_j| / ddq_limit_j)`` (``dq T_b / 2`` of travel, the peak deceleration inside the arm's),
then goes on with 2–5 from where it stopped. Without the brake (``brake=False``, a late correction
of the stroke's end) it replaces 1–3 by one quintic from its angles and speeds at ``t`` straight to
``(q_h, dq_h)`` at ``t_h`` (at least ``min_swing_s`` later), whose accelerations must keep inside
``accel_limit_degps2``, then 4–5.

Every angle the reference reaches must lie inside ``±limit_deg`` (which sits inside the safety
monitor's margin) and every joint speed inside ``speed_limit_degps`` (the move from the ready pose
to the backswing too), else :func:`stroke` refuses the plan with ``ValueError``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pamarm.config import param
from pamarm.control.intercept import Hit
from pamarm.control.trajectories import Reference, hermite_points
from pamarm.robot.interface import N_DOF

_CHOICE = "choice: docs/table-tennis.md, The stroke"
_BALLISTIC = (
    "pamarm ballistic --json: measured peak joint speeds DoF2 715, DoF3 976 deg/s (docs/calibration.md); "
    "DoF1, DoF4: min/max switching of that DoF alone with the racket, the arm outstretched "
    "(docs/table-tennis.md, The arm's limits)"
)


@dataclass(frozen=True)
class StrokeConfig:
    """The stroke's shape and the arm's limits the planner keeps (``[stroke]`` of ``control.toml``)."""

    ready_deg: tuple[float, ...] = param(
        (0.0, 45.0, 45.0, 0.0), unit="deg", lo=-80.0, hi=80.0, source=_CHOICE, length=4
    )
    swing_s: float = param(0.25, unit="s", lo=0.05, hi=2.0, source=_CHOICE)
    min_swing_s: float = param(0.04, unit="s", lo=0.01, hi=2.0, source=_CHOICE)
    follow_through_s: float = param(0.25, unit="s", lo=0.05, hi=2.0, source=_CHOICE)
    min_move_s: float = param(0.15, unit="s", lo=0.02, hi=2.0, source=_CHOICE)
    limit_deg: float = param(
        72.0, unit="deg", lo=10.0, hi=85.0, source="choice: 8 deg inside the safety monitor's 80 (85 - 5)"
    )
    speed_limit_degps: tuple[float, ...] = param(
        (525.0, 715.0, 976.0, 790.0), unit="deg/s", lo=1.0, hi=5000.0, source=_BALLISTIC, length=4
    )
    accel_limit_degps2: tuple[float, ...] = param(
        (4700.0, 12160.0, 25228.0, 31000.0),
        unit="deg/s^2",
        lo=1.0,
        hi=1e6,
        source=_BALLISTIC.replace("speeds DoF2 715, DoF3 976 deg/s", "accelerations"),
        length=4,
    )

    @property
    def ready(self) -> np.ndarray:
        """(4,) ready pose, rad."""
        return np.deg2rad(self.ready_deg)

    @property
    def q_limit(self) -> np.ndarray:
        """(4,) symmetric joint limit of a plan, rad."""
        return np.full(N_DOF, np.deg2rad(self.limit_deg))

    @property
    def dq_limit(self) -> np.ndarray:
        """(4,) joint speed limits, rad/s."""
        return np.deg2rad(self.speed_limit_degps)

    @property
    def ddq_limit(self) -> np.ndarray:
        """(4,) joint acceleration limits, rad/s²."""
        return np.deg2rad(self.accel_limit_degps2)


def swing_times(q_hit: np.ndarray, dq_hit: np.ndarray, config: StrokeConfig) -> tuple[float, float]:
    """``(T_s, T_f)`` s: the swing's and follow-through's durations that keep the backswing
    ``q_h - dq_h T_s / 2`` and the rest ``q_h + dq_h T_f / 2`` inside ``±limit_deg`` (module docstring)."""
    lim, speed = config.q_limit, np.maximum(np.abs(dq_hit), 1e-12)
    ahead = np.where(dq_hit >= 0.0, lim - q_hit, lim + q_hit)  # room in the hit's direction
    behind = np.where(dq_hit >= 0.0, lim + q_hit, lim - q_hit)
    shortest = max(config.min_swing_s, float(np.max(1.5 * speed / config.ddq_limit)))
    t_swing = min(config.swing_s, float(np.min(2.0 * behind / speed)))
    t_follow = min(config.follow_through_s, float(np.min(2.0 * ahead / speed)))
    return max(t_swing, shortest), max(t_follow, shortest)


def stroke(
    hit: Hit,
    config: StrokeConfig,
    t_plan: float,
    duration: float,
    dt: float,
    *,
    after: Reference | None = None,
    brake: bool = True,
) -> Reference:
    """The reference of the module docstring through ``hit``, on the grid ``k dt`` up to ``duration`` s.

    The knots sit at their exact times (the hit between two ticks too); ``duration`` is rounded to
    the grid. ``after``: a stroke already being played, re-planned at ``t_plan`` (on the grid): the
    result is ``after`` up to ``t_plan`` and, from its angles and speeds there (instead of the ready
    pose at rest), steps 2–5 (a mid-stroke re-plan, ``docs/table-tennis.md``), or with ``brake``
    False straight on into the hit (a late correction). Raises ``ValueError`` when the hit comes too
    early for a swing after ``t_plan`` or the stroke leaves the limits.
    """
    t_hit = hit.t
    t_swing, t_follow = swing_times(hit.q, hit.dq, config)
    t_back = t_hit - t_swing
    direct = after is not None and not brake
    if direct and t_hit - t_plan < config.min_swing_s - 1e-9:
        raise ValueError(
            f"hit at {hit.t:.3f} s leaves less than min_swing_s = {config.min_swing_s} after the "
            f"correction at {t_plan:.3f} s"
        )
    if not direct and t_back < t_plan - 1e-9:
        raise ValueError(
            f"hit at {hit.t:.3f} s leaves less than the swing's {t_swing:.3f} s "
            f"after the plan at {t_plan:.3f} s"
        )
    t_end = t_hit + t_follow
    if t_end >= duration:
        raise ValueError(f"the follow-through ends at {t_end:.3f} s, after the stroke's {duration:.3f} s")
    q_r, q_h, dq_h = config.ready, hit.q, hit.dq
    q_b = q_h - 0.5 * t_swing * dq_h
    q_e = q_h + 0.5 * t_follow * dq_h
    zero = np.zeros(N_DOF)
    k0 = 0 if after is None else round(t_plan / dt)
    t0 = t_rest = k0 * dt
    if after is None:
        knots: list[tuple[float, np.ndarray, np.ndarray]] = [(0.0, q_r, zero)]
        if t_plan > 1e-9:
            knots.append((t_plan, q_r, zero))
    elif direct:
        knots = [(t0, after.q[k0], after.dq[k0])]
    else:  # brake to rest first, at the arm's accelerations: 1.5 |dq| / T peak, v T / 2 of travel
        q0, dq0 = after.q[k0], after.dq[k0]
        t_brake = max(config.min_swing_s, float(np.max(1.5 * np.abs(dq0) / config.ddq_limit)))
        t_rest = t0 + t_brake
        if t_back < t_rest + config.min_swing_s - 1e-9:
            raise ValueError(
                f"hit at {hit.t:.3f} s leaves less than the swing's {t_swing:.3f} s after braking the "
                f"stroke being played to rest by {t_rest:.3f} s"
            )
        knots = [(t0, q0, dq0), (t_rest, q0 + 0.5 * t_brake * dq0, zero)]
    if not direct and t_back - t_rest >= config.min_move_s - 1e-9:
        knots.append((t_back, q_b, zero))
    knots += [(t_hit, q_h, dq_h), (t_end, q_e, zero), (duration, q_e, zero)]
    times = np.array([t for t, _, _ in knots]) - t0
    times[-1] = round(duration / dt) * dt - t0
    reference = hermite_points(times, np.array([k[1] for k in knots]), np.array([k[2] for k in knots]), dt)
    worst = np.abs(reference.q).max(axis=0)
    if np.any(worst > config.q_limit + 1e-9):
        i = int(np.argmax(worst - config.q_limit))
        raise ValueError(
            f"the stroke reaches {np.rad2deg(worst[i]):.1f} deg on DoF{i + 1}, "
            f"beyond limit_deg = {config.limit_deg}"
        )
    fastest = np.abs(reference.dq).max(axis=0) / config.dq_limit
    if np.any(fastest > 1.0 + 1e-9):
        i = int(np.argmax(fastest))
        raise ValueError(
            f"the stroke moves DoF{i + 1} at {fastest[i] * config.speed_limit_degps[i]:.0f} deg/s, beyond "
            f"speed_limit_degps = {config.speed_limit_degps[i]}"
        )
    if direct:
        k_hit = min(round((t_hit - t0) / dt) + 1, reference.t.size)
        hardest = np.abs(reference.ddq[:k_hit]).max(axis=0) / config.ddq_limit
        if np.any(hardest > 1.0 + 1e-9):
            i = int(np.argmax(hardest))
            raise ValueError(
                f"the correction accelerates DoF{i + 1} at {hardest[i] * config.accel_limit_degps2[i]:.0f} "
                f"deg/s^2, beyond accel_limit_degps2 = {config.accel_limit_degps2[i]}"
            )
    if after is None:
        return reference
    return Reference(
        after.t,
        np.concatenate([after.q[:k0], reference.q]),
        np.concatenate([after.dq[:k0], reference.dq]),
        np.concatenate([after.ddq[:k0], reference.ddq]),
    )
