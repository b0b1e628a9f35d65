"""Where, when and how to meet a predicted ball so that it lands on a target (the model-based return).

Pure maths over numpy arrays and two forward models passed in as callables, so this module
holds no copy of the ball's physics (``docs/table-tennis.md``):

- ``impact(v_ball, w_ball, v_racket, normal) -> (v_out, w_out)``: the racket impact, the ball's
  velocity (m/s) and spin (rad/s) just before and after it, the racket's velocity (m/s) at the
  contact and the face's unit normal, all (3,);
- ``landing(position, velocity, spin) -> (t, point)``: the flight model from the hit to the
  ball's first touch of the table's plane, its time (s, ``inf`` if it never lands) and point (3,);
- ``inverse(v_ball, w_ball, v_out) -> (normal, v_racket)``: an approximate inverse of ``impact``
  with the normal free, only the starting guess of the search (DoF4 turns the face toward it).

The racket is a face turned about the forearm's axis by DoF4, its centre ``length`` m beyond DoF3
on that axis, its normal leaning ``tilt`` toward the axis (the racket's mount; 0: the face holds
the axis; :func:`pamarm.robot.kinematics.face_normal`, :func:`~pamarm.robot.kinematics.inverse`). A hit
at prediction sample ``k`` puts the racket's centre at ``p_k - r n`` (``r`` the standoff: the
ball's radius plus half the racket's thickness, ``n`` the normal facing the ball). Its unknowns
``x = (v_r, q4)`` (racket velocity, DoF4's angle) solve, in the least-squares sense,

    landing_xy(p_k, impact(v_k, w_k, v_r, n(q4))) = target_xy,
    c (landing_t(...) - T) → small,   λ (s_i, ρ_i) → small,   max(0, m - clearance) → small,

with ``(s_i, ρ_i)`` the joints' share of their speed and of their swing room (:func:`demand_terms`,
DoF1-3), weighted by ``λ`` (m), and the ball's clearance over the net (``clearance``, optional)
kept above the margin ``m``. ``T`` is the preferred flight time from racket to table, weighted by
``c`` (m/s, ``Aim.pace_weight``): with ``c = 0`` the pace is free and, among the racket states
that land the ball on the target (two equations, four unknowns), the search takes the one that
asks least of the arm; ``T`` then only seeds it. A smash keeps its short ``T`` with ``c > 0``.
DoF1-3's velocity follows from ``J(q) dq = v_r`` (:func:`pamarm.robot.kinematics.jacobian`).
Among the samples the racket can reach within the joint limits, the hit asks the least of the
arm (:func:`demand`: joint speed against the ballistic peaks and the room a swing needs against
the room to the limits); it is ``feasible`` when that is at most 1, the landing error at most the
tolerance and the net cleared. The search adds ``max(0, demand - 0.8)`` to its residuals, so it
prefers the racket states the arm can swing.

The ball may also be met off the blade's centre, at ``d = (s_x, s_u)`` in the blade's plane
(:attr:`Hit.contact`, :func:`pamarm.robot.kinematics.blade_point`): the contact point then sits one
standoff behind the ball, the centre ``R(q) d`` from it, and ``v_r`` is the contact point's velocity,
``J_c(q) dq = v_r`` with ``J_c = J + [w_i × R(q) d]`` (the impact takes the face's velocity there).
Toward the tip (``s_u > 0``) a ball at the edge of the centre's reach is met with the arm less
stretched, its joints clear of their limits and the face turned by a different pose; the points are
planned only when the centre's best hit asks too much (:func:`plan_hits`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

from pamarm.robot import kinematics

Impact = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
Landing = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[float, np.ndarray]]
Inverse = Callable[[np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
Clearance = Callable[[np.ndarray, np.ndarray, np.ndarray], float]

MAX_RACKET_SPEED = 40.0
"""m/s per axis: the search's box for the racket velocity (four times what the arm reaches)."""
STRAIN_FROM = 0.8
"""The demand above which the search's strain residual ``max(0, demand - 0.8)`` grows."""
POLISH, POLISH_STRAIN_FROM = 0.1, 0.95
"""A plan that misses the target by more than the tolerance is solved again from its first solution
with the effort's weight cut to this share and the strain from this demand on (the landing point's
equations then outweigh both; a feasible hit still asks at most 1)."""
PACE_WEIGHT = 0.1
"""m/s: the default weight ``c`` of the flight time's error against the landing point's (module docstring)."""


@dataclass(frozen=True)
class BallPrediction:
    """A predicted ball trajectory, N samples (from the tracker's filter and the flight model).

    Attributes:
        t: (N,) time, s, increasing.
        position: (N, 3) m; velocity: (N, 3) m/s; spin: (N, 3) rad/s.
        bounced: the ball had bounced on the table before the first sample (a prediction from a
            state observed after the bounce): every sample is after it.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    spin: np.ndarray
    bounced: bool = False

    def __post_init__(self) -> None:
        n = self.t.shape[0]
        for name in ("position", "velocity", "spin"):
            if getattr(self, name).shape != (n, 3):
                raise ValueError(f"{name} must have shape ({n}, 3), got {getattr(self, name).shape}")

    def after_bounce(self) -> np.ndarray:
        """(N,) bool: samples after the first table bounce (:func:`first_after_bounce`; all when
        :attr:`bounced`)."""
        mask = np.zeros(self.t.shape[0], dtype=bool)
        k = 0 if self.bounced else first_after_bounce(self.velocity[:, 2])
        if k is not None:
            mask[k:] = True
        return mask


def first_after_bounce(vz: np.ndarray) -> int | None:
    """The index of the first sample after the first table bounce of a flight's vertical velocities
    ``vz`` (N,) m/s: where it turned from falling (≤ 0) to rising; None without a bounce."""
    up = np.flatnonzero((vz[1:] > 0.0) & (vz[:-1] <= 0.0))
    return int(up[0]) + 1 if up.size else None


@dataclass(frozen=True)
class Aim:
    """What the shot asks for: land at ``target`` (3,) m, preferably ``flight_time`` s after the racket.

    ``pace_weight`` (m/s) weighs the flight time's error against the landing point's; 0 leaves the pace
    free (``flight_time`` only seeds the search), so the plan is the landing hit that asks least of the
    arm (module docstring).
    """

    target: np.ndarray
    flight_time: float
    pace_weight: float = PACE_WEIGHT


@dataclass(frozen=True)
class RacketGeometry:
    """The racket as the planner sees it: centre ``length`` m beyond DoF3, joint limits, speeds.

    Attributes:
        length: m, the racket centre's distance beyond DoF3 on the forearm's axis.
        standoff: m, the ball centre's distance from the blade's mid-plane at contact (the ball's
            radius plus half the racket's thickness).
        q_limit: (4,) rad, symmetric joint limits the hit must keep inside.
        dq_limit: (4,) rad/s, the arm's reachable joint speeds (its ballistic peaks).
        ddq_limit: (4,) rad/s², its reachable joint accelerations.
        min_swing: s, the shortest swing the stroke makes.
        tilt: rad, the face normal's lean toward the forearm's axis (the racket's mount,
            :func:`pamarm.robot.kinematics.face_normal`); 0: the face holds the axis.
    """

    length: float
    standoff: float
    q_limit: np.ndarray
    dq_limit: np.ndarray
    ddq_limit: np.ndarray
    min_swing: float = 0.0
    tilt: float = 0.0


def demand_terms(q: np.ndarray, dq: np.ndarray, geometry: RacketGeometry) -> tuple[np.ndarray, np.ndarray]:
    """Per joint (4,) what a hit at ``(q, dq)`` (4,) asks of the arm: ``|dq_i| / dq_limit_i`` and the
    room a swing needs over the room it has.

    The stroke's quintic swing from rest reaches ``v_i`` after ``Δ_i = v_i T / 2`` (its peak
    acceleration ``1.5 v_i / T``), all joints over one ``T >= max_i 1.5 v_i / a_i`` (and the
    shortest swing), and stops as far ahead; the room is the distance to the joint limit on each side.
    """
    lim, v = geometry.q_limit, np.abs(dq)
    ahead = np.where(dq >= 0.0, lim - q, lim + q)
    behind = np.where(dq >= 0.0, lim + q, lim - q)
    need = 0.5 * v * max(geometry.min_swing, float(np.max(1.5 * v / geometry.ddq_limit)))
    return v / geometry.dq_limit, need / np.maximum(np.minimum(ahead, behind), 1e-9)


def demand(q: np.ndarray, dq: np.ndarray, geometry: RacketGeometry) -> float:
    """What a hit at ``(q, dq)`` (4,) asks of the arm, 1 = all it has: the largest of
    :func:`demand_terms`."""
    speed, room = demand_terms(q, dq, geometry)
    return float(max(np.max(speed), np.max(room)))


@dataclass(frozen=True)
class Hit:
    """A planned racket state at the hit.

    Attributes:
        t: s, hit time (a prediction sample's).
        ball_position, ball_velocity, ball_spin: (3,) the predicted ball there.
        racket_position, racket_velocity, normal: (3,) m, m/s, unit normal facing the ball.
        outgoing_velocity: (3,) m/s, the ball's velocity after the impact.
        landing: (3,) m, where the plan's ball lands; landing_error: m, to the target.
        q, dq: (4,) joint angles (rad) and velocities (rad/s) at the hit.
        speed_ratio: ``max_i |dq_i| / dq_limit_i``; demand: :func:`demand` (speed and room);
        feasible: the demand is at most 1 and the plan lands within ``tolerance`` of the target.
        contact: (2,) m, where on the blade the ball is met, ``(s_x, s_u)`` from its centre in its
            plane (:func:`pamarm.robot.kinematics.blade_point`; ``(0, 0)``: the centre).
            ``racket_position`` is the blade's centre, ``racket_velocity`` the velocity of the blade
            at the contact point (what the impact takes).
    """

    t: float
    ball_position: np.ndarray
    ball_velocity: np.ndarray
    ball_spin: np.ndarray
    racket_position: np.ndarray
    racket_velocity: np.ndarray
    normal: np.ndarray
    outgoing_velocity: np.ndarray
    landing: np.ndarray
    landing_error: float
    q: np.ndarray
    dq: np.ndarray
    speed_ratio: float
    demand: float
    feasible: bool
    contact: tuple[float, float] = (0.0, 0.0)


CENTRE = (0.0, 0.0)
"""The blade's centre as a contact point (:attr:`Hit.contact`)."""
OFFCENTRE_PASSES = 8
"""IK passes of :func:`racket_pose` off the centre (the lever ``R(q) d`` turns with the pose too; the
centre's 3 leave ~0.5 mm at 4 cm off it, 8 about 2e-8 m)."""


def contact_state(
    q: np.ndarray, dq: np.ndarray, geometry: RacketGeometry, contact: tuple[float, float] = CENTRE
) -> np.ndarray:
    """(6,) m, m/s: the blade's point ``contact`` (:attr:`Hit.contact`) and its velocity at ``(q, dq)``
    (4,) (:func:`pamarm.robot.kinematics.blade_point`, its Jacobian)."""
    point = kinematics.blade_point(q, geometry.length, contact, geometry.tilt)
    jac = kinematics.blade_point_jacobian(q, geometry.length, contact, geometry.tilt)
    return np.concatenate([point, jac @ dq])


def racket_pose(
    ball_position: np.ndarray,
    q4: float,
    geometry: RacketGeometry,
    side: float = 1.0,
    contact: tuple[float, float] = CENTRE,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Joint angles (4,) and face normal ``n`` (3,) that touch the ball at ``ball_position`` with DoF4 at
    ``q4``, the ball on the face's ``side`` (``+1``: at ``+r n`` from the racket's centre, ``-1``: at
    ``-r n``; ``r`` the standoff), at the blade's point ``contact`` (:attr:`Hit.contact`).

    The blade's contact point sits one standoff behind the ball along the normal, and the centre
    ``R(q) d`` from it (:func:`pamarm.robot.kinematics.blade_point`); both depend on the arm's pose:
    fixed-point passes of IK, three at the centre (the normal moves by about ``r / |p|`` rad between
    them), ``OFFCENTRE_PASSES`` off it. Of the two elbow branches, the one inside the joint limits
    with the smaller largest angle. None when the point is out of reach or outside the limits on
    both branches.
    """
    best = None
    off = any(contact)
    for elbow in (1.0, -1.0):
        centre = np.asarray(ball_position, dtype=float)
        q = None
        for _ in range(OFFCENTRE_PASSES if off else 3):
            q123 = kinematics.inverse(centre, geometry.length, elbow)
            if q123 is None:
                break
            q = np.append(q123, q4)
            centre = ball_position - side * geometry.standoff * kinematics.face_normal(q, geometry.tilt)
            if off:
                centre = centre - kinematics.blade_lever(q, contact, geometry.tilt)
        else:
            if np.all(np.abs(q[:3]) <= geometry.q_limit[:3]) and (
                best is None or np.abs(q).max() < np.abs(best).max()
            ):
                best = q
    if best is None:
        return None
    return best, kinematics.face_normal(best, geometry.tilt)


def plan_at(
    k: int,
    prediction: BallPrediction,
    aim: Aim,
    geometry: RacketGeometry,
    impact: Impact,
    landing: Landing,
    inverse: Inverse,
    regularization: float = 0.01,
    tolerance: float = 0.02,
    *,
    clearance: Clearance | None = None,
    net_margin: float = 0.05,
    contact: tuple[float, float] = CENTRE,
) -> Hit | None:
    """The racket state that returns the ball at prediction sample ``k`` onto ``aim`` (module docstring),
    met at the blade's point ``contact`` (:attr:`Hit.contact`; its velocity is the impact's).

    Solved by :func:`scipy.optimize.least_squares` over ``(v_r, q4)`` from the guess of ``inverse``
    for the vacuum's outgoing velocity ``(target - p) / T + g T / 2 e_z``, DoF4 turning the face
    nearest to its normal. ``regularization`` weighs the joints' share of their speed and of their
    swing room (:func:`demand_terms`) against the landing point's error, m; ``clearance(p, v, w)``
    (m, the ball's bottom over the net's top) adds ``max(0, net_margin - clearance)``. None when the
    sample is out of reach. ``tolerance`` (m) is the landing error a feasible plan may keep.
    """
    p, v, w = prediction.position[k], prediction.velocity[k], prediction.spin[k]
    pose0 = racket_pose(p, 0.0, geometry, contact=contact)
    if pose0 is None:
        return None
    target, T = np.asarray(aim.target, dtype=float), float(aim.flight_time)
    lim4 = float(geometry.q_limit[3])
    # the face's normal at q4 is cos q4 e1 + sin q4 e2, tilted toward the forearm's axis
    # (kinematics.face_normal); either face may hit
    e1 = kinematics.face_normal(pose0[0])
    e2 = kinematics.face_normal(np.append(pose0[0][:3], 0.5 * np.pi))

    def guess(t_flight: float) -> np.ndarray:
        v_out0 = (target - p) / t_flight + np.array([0.0, 0.0, 0.5 * 9.81 * t_flight])
        n0, v_r0 = inverse(v, w, v_out0)
        q4_0 = float(np.arctan2(n0 @ e2, n0 @ e1))
        if abs(q4_0) > 0.5 * np.pi:
            q4_0 -= np.sign(q4_0) * np.pi
        return np.append(v_r0, np.clip(q4_0, -lim4, lim4))

    def state(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
        pose = racket_pose(p, float(x[3]), geometry, contact=contact)
        if pose is not None and np.dot(v - x[:3], pose[1]) > 0.0:
            # the ball comes at the face's other side: the centre goes behind the ball on that side
            pose = racket_pose(p, float(x[3]), geometry, side=-1.0, contact=contact)
            pose = None if pose is None else (pose[0], -pose[1])
        if pose is None:
            return None
        q, n = pose
        v_out, w_out = impact(v, w, x[:3], n)
        jac = _contact_jacobian(q, geometry, contact)
        dq = np.append(np.linalg.lstsq(jac, x[:3], rcond=None)[0], 0.0)
        return q, dq, n, v_out, w_out

    def residual(x: np.ndarray, weight: float = regularization, cap: float = STRAIN_FROM) -> np.ndarray:
        s = state(x)
        if s is None:
            return np.full(11, 10.0)  # the size of the residual below
        q, dq, _, v_out, w_out = s
        t_land, point = landing(p, v_out, w_out)
        t_err = min(t_land - T, 10.0) if np.isfinite(t_land) else 10.0
        speed, room = demand_terms(q, dq, geometry)
        effort = weight * np.concatenate([speed[:3], room[:3]])
        strain = max(0.0, max(speed.max(), room.max()) - cap)
        net = 0.0 if clearance is None else max(0.0, net_margin - clearance(p, v_out, w_out))
        return np.concatenate([point[:2] - target[:2], [aim.pace_weight * t_err, strain, net], effort])

    lo = np.array([-MAX_RACKET_SPEED] * 3 + [-lim4])
    hi = np.array([MAX_RACKET_SPEED] * 3 + [lim4])
    sol = least_squares(
        residual, np.clip(guess(T), lo + 1e-9, hi - 1e-9), bounds=(lo, hi), x_scale=[1, 1, 1, 0.3]
    )
    s = state(sol.x)
    if s is None:
        return None
    if np.linalg.norm(landing(p, s[3], s[4])[1][:2] - target[:2]) > tolerance:
        # the effort outweighed the landing point: polish it from there with the effort's weight cut
        polished = least_squares(
            residual,
            sol.x,
            bounds=(lo, hi),
            x_scale=[1, 1, 1, 0.3],
            args=(POLISH * regularization, POLISH_STRAIN_FROM),
        )
        if (s2 := state(polished.x)) is not None:
            sol, s = polished, s2
    q, dq, n, v_out, w_out = s
    v_r = sol.x[:3]
    _, point = landing(p, v_out, w_out)
    ratio = float(np.max(np.abs(dq) / geometry.dq_limit))
    need = demand(q, dq, geometry)
    error = float(np.linalg.norm(point[:2] - target[:2]))
    inside = bool(np.all(np.abs(q) <= geometry.q_limit))
    clear = clearance is None or clearance(p, v_out, w_out) >= 0.0
    return Hit(
        t=float(prediction.t[k]),
        ball_position=p,
        ball_velocity=v,
        ball_spin=w,
        racket_position=kinematics.forward(q, geometry.length),
        racket_velocity=v_r,
        normal=n,
        outgoing_velocity=v_out,
        landing=point,
        landing_error=error,
        q=q,
        dq=dq,
        speed_ratio=ratio,
        demand=need,
        feasible=bool(need <= 1.0 and error <= tolerance and inside and clear),
        contact=(float(contact[0]), float(contact[1])),
    )


def _contact_jacobian(q: np.ndarray, geometry: RacketGeometry, contact: tuple[float, float]) -> np.ndarray:
    """(3, 3) m/rad: DoF1-3's columns of the contact point's Jacobian (the centre's without an offset)."""
    if not any(contact):
        return kinematics.jacobian(q, geometry.length)[:, :3]
    return kinematics.blade_point_jacobian(q, geometry.length, contact, geometry.tilt)[:, :3]


def reachable(
    prediction: BallPrediction,
    geometry: RacketGeometry,
    t_earliest: float,
    contacts: tuple[tuple[float, float], ...] = (CENTRE,),
) -> np.ndarray:
    """Indices of the samples after the bounce, not before ``t_earliest`` s, where the racket meets the
    ball inside the joint limits (DoF4 at 0) at one of the blade's points ``contacts``."""
    keep = []
    for k in np.flatnonzero(prediction.after_bounce() & (prediction.t >= t_earliest)):
        if any(racket_pose(prediction.position[k], 0.0, geometry, contact=c) is not None for c in contacts):
            keep.append(k)
    return np.asarray(keep, dtype=int)


def plan_hits(
    prediction: BallPrediction,
    aim: Aim,
    geometry: RacketGeometry,
    impact: Impact,
    landing: Landing,
    inverse: Inverse,
    t_earliest: float,
    candidates: int = 6,
    *,
    contacts: tuple[tuple[float, float], ...] = (),
    offcentre_demand: float = 1.0,
    **options: float | Clearance | None,
) -> list[Hit]:
    """The hits at ``candidates`` reachable samples, evenly spread, best first: feasible ones
    (:class:`Hit`) first, then by ``demand``; empty when the ball never passes within reach
    after ``t_earliest`` s. ``options``: :func:`plan_at`'s keywords.

    The ball is met at the blade's centre; when no such hit is feasible or the best asks more than
    ``offcentre_demand`` of the arm, the same is planned at each of the blade's points ``contacts``
    (:attr:`Hit.contact`, off the centre: the pose, hence the face and the joints' share, moves with
    the point) at the samples any of them reaches, and every hit is ranked together."""

    def planned(points: tuple[tuple[float, float], ...]) -> list[Hit]:
        ks = reachable(prediction, geometry, t_earliest, points)
        if ks.size == 0:
            return []
        picks = ks[np.unique(np.linspace(0, ks.size - 1, min(candidates, ks.size)).round().astype(int))]
        plans = (
            plan_at(int(k), prediction, aim, geometry, impact, landing, inverse, **options, contact=c)
            for c in points
            for k in picks
        )
        return [h for h in plans if h is not None]

    def rank(hits: list[Hit]) -> list[Hit]:
        return sorted(hits, key=lambda h: (not h.feasible, h.demand, h.landing_error))

    hits = rank(planned((CENTRE,)))
    if contacts and (not hits or not hits[0].feasible or hits[0].demand > offcentre_demand):
        hits = rank(hits + planned(tuple(contacts)))
    return hits


@dataclass(frozen=True)
class Correction:
    """A learned correction of a planned hit (the learners' parameters, ``docs/table-tennis.md``).

    Attributes:
        dt: s, added to the time the stroke passes the hit (a lag of the tracking, say).
        dp: (3,) m, added to the racket centre's position at the hit (arm frame).
        dv: (3,) m/s, added to the racket's velocity at the hit.
    """

    dt: float = 0.0
    dp: tuple[float, float, float] = (0.0, 0.0, 0.0)
    dv: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @classmethod
    def of(cls, x: np.ndarray) -> Correction:
        """From the vector ``(dt, dp, dv)`` (7,)."""
        a, b, c, d, e, f, g = (float(v) for v in np.asarray(x, dtype=float))
        return cls(a, (b, c, d), (e, f, g))

    def vector(self) -> np.ndarray:
        """``(dt, dp, dv)`` (7,)."""
        return np.array([self.dt, *self.dp, *self.dv])


def corrected(hit: Hit, correction: Correction, geometry: RacketGeometry) -> Hit | None:
    """``hit`` moved by ``correction``: the stroke's racket state, not the ball's (which stays as
    predicted). DoF4 keeps its angle, DoF1-3 follow from IK of the moved centre (same elbow) and
    ``J_c(q) dq = v_r + dv`` (``J_c`` the contact point's Jacobian). Feasible when ``hit`` was (its
    landing within the plan's tolerance, the net cleared) and the moved state asks at most 1 inside
    the limits. None when the moved centre is out of reach."""
    elbow = 1.0 if hit.q[2] >= 0.0 else -1.0
    centre = hit.racket_position + np.asarray(correction.dp)
    q123 = kinematics.inverse(centre, geometry.length, elbow)
    if q123 is None:
        return None
    q = np.append(q123, hit.q[3])
    v_r = hit.racket_velocity + np.asarray(correction.dv)
    jac = _contact_jacobian(q, geometry, hit.contact)
    dq = np.append(np.linalg.lstsq(jac, v_r, rcond=None)[0], 0.0)
    ratio = float(np.max(np.abs(dq) / geometry.dq_limit))
    need = demand(q, dq, geometry)
    return dataclasses.replace(
        hit,
        t=hit.t + correction.dt,
        racket_position=kinematics.forward(q, geometry.length),
        racket_velocity=v_r,
        q=q,
        dq=dq,
        speed_ratio=ratio,
        demand=need,
        feasible=bool(hit.feasible and need <= 1.0 and np.all(np.abs(q) <= geometry.q_limit)),
    )
