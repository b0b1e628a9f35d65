"""N closed loops of one reference stepped in one compiled call: :class:`ClosedLoops`.

Arm ``i`` is a :class:`~pamarm.robot.sim.SimulatedArm` of its own (MuJoCo model and data, plant
record, state, encoder ring, pressure-noise stream) with, per tick ``k`` (the order of
:class:`~pamarm.control.rollout.ClosedLoop`):

1. the command: either given directly as normalized pressures ``a`` (8,) in [-1, 1]
   (``p_des = p_min + (sat(a) + 1) / 2 (p_max - p_min)``), or a residual ``a`` on the PID +
   feedforward controller of ``θ_i`` (``eq:compfb``, ``eq:compff``, conditional anti-windup as
   :class:`~pamarm.control.controller.PIDFF`) through the adapted co-contraction (``eq:dpcorr``,
   :func:`~pamarm.control.cocontraction.adapted`):
   ``p_des = clip(p_pid + s (p_max - p_min) sat(a), p_min, p_max)``;
2. one control period of the arm, :func:`pamarm.robot.kernel.control_period` (the very function
   ``SimulatedArm.step`` runs, on the arm's own arrays, so the physics has one copy);
3. the per-sample tracking loss of tick ``k + 1``: ``w_pos |e|² + w_vel |ė|² + w_act x``
   (``eq:lp``, ``eq:lv``, ``eq:la``; ``x = Σ max(|a| - 1, 0)`` plus, with a controller,
   ``Σ max(|u_raw| - 1, 0)``);
4. the safety monitor's rules (:class:`~pamarm.control.safety.SafetyMonitor`, ``ssec:pid``) on
   the new observation, venting the arm (one period at ``p_min``) on an abort;
5. the observation row ``[q, dq, p, features[k + 1]]``.

:meth:`ClosedLoops.step` runs these for every active arm in parallel over the arms (numba
``prange`` on the machine's cores), without entering Python per arm. The controller, the
co-contraction and the monitor are compiled here beside their numpy originals; the tests
(``tests/test_compiled_loop.py``, ``tests/test_envs.py``) hold them bit-identical to
:func:`~pamarm.control.rollout.rollout` and :class:`SafetyMonitor`.

:func:`rollout_ticks` runs the ticks of :func:`~pamarm.control.rollout.rollout` the same way for
one arm, on that arm's own arrays, filling a :class:`~pamarm.control.trace.Trace`'s rows.

Noise: arm ``i``'s pressure noise is the stream of :class:`SimulatedArm` (blocks of
``(n_substeps + 1) 256`` standard normals of 8 from ``default_rng(seed)``), so a loop seeded
``s`` sees exactly the noise of a ``SimulatedArm`` reset with ``seed=s``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence

import numba
import numpy as np
from numba import njit, prange

from pamarm.control.cocontraction import adapted
from pamarm.control.controller import KACC, KD, KI, KP, KPOS, KVEL, P0, PIDFF, check_theta
from pamarm.control.params import LossWeights
from pamarm.control.safety import SafetyMonitor
from pamarm.control.trajectories import Reference
from pamarm.robot import kernel
from pamarm.robot.interface import N_DOF, N_MUSCLES, Observation, RobotFault
from pamarm.robot.mujoco_c import addresses
from pamarm.robot.sim import _NOISE_PERIODS, SimulatedArm

if "NUMBA_THREADING_LAYER" not in os.environ:
    # numba's own thread pool: OpenMP's spin-waiting workers cost 2.6x serial speed on a loaded two-core
    # machine (64 arms, load 15: 4.0k steps/s in parallel vs 10.4k serial; workqueue 11.7k vs 8.5k)
    numba.config.THREADING_LAYER = "workqueue"

_f8, _b1, _i8 = np.float64, np.bool_, np.int64

LOOP = np.dtype(
    [
        ("k", _i8),  # tick of the latest observation
        ("q", _f8, N_DOF),  # rad, latest observation
        ("dq", _f8, N_DOF),  # rad/s
        ("p", _f8, N_MUSCLES),  # bar gauge, measured
        ("p_applied", _f8, N_MUSCLES),  # bar, command after the arm's clipping
        ("clipped", np.uint8, N_MUSCLES),  # 1 where the arm clipped the command
        ("integral", _f8, N_DOF),  # rad*s, the controller's error integral
        ("u_raw", _f8, N_DOF),  # 1, the controller's output of the latest tick
        ("p_pid", _f8, N_MUSCLES),  # bar, the controller's pressures of the latest tick
        ("p_des", _f8, N_MUSCLES),  # bar, the command sent at the latest tick
        ("loss", _f8),  # per-sample loss of the latest tick (rad^2-equivalents)
        ("verdict", _i8),  # SAFE, NON_FINITE, MARGIN, GROWING or FAULT
        ("verdict_dof", _i8),  # DoF index the verdict names (0-based)
        ("filled", _i8),  # samples in the monitor's current window
        ("n_energies", _i8),  # windows closed since the start
        ("noise_row", _i8),  # next unused row of the arm's noise buffer
        ("noise_end", _i8),  # rows of the buffer holding drawn noise
        ("active", _b1),  # stepped by step()
        ("terminated", _b1),  # the monitor aborted (or the arm faulted) at the latest tick
        ("truncated", _b1),  # the latest tick is the reference's last
    ]
)
"""Per-arm record of the loop's state and latest outputs (one element per arm)."""

SAFE, NON_FINITE, MARGIN, GROWING, FAULT = range(5)
"""Verdicts of the monitor (and ``FAULT``: the simulation diverged)."""

# ---------------------------------------------------------------------------- compiled maths


@njit(cache=True, error_model="numpy")
def _sat(x: float, lo: float, hi: float) -> float:
    """``sat(x, lo, hi)`` (``fig:sat``) as ``np.minimum(np.maximum(x, lo), hi)``."""
    return min(max(x, lo), hi) if x == x else x


@njit(cache=True, error_model="numpy")
def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else (-1.0 if x < 0.0 else x)


@njit(cache=True, error_model="numpy")
def excess(x: np.ndarray) -> float:
    """``Σ max(|x| - 1, 0)``: how far a command lies beyond [-1, 1] (``eq:la``)."""
    total = 0.0
    for v in x:
        total += max(abs(v) - 1.0, 0.0)
    return total


@njit(cache=True, error_model="numpy")
def _law(theta, j, e, de, ie, q_des, dq_des, ddq_des) -> float:  # type: ignore[no-untyped-def]
    fb = theta[j, KP] * e + theta[j, KD] * de + theta[j, KI] * ie
    ff = theta[j, KPOS] * q_des + theta[j, KVEL] * dq_des + theta[j, KACC] * ddq_des
    return fb + ff


@njit(cache=True, error_model="numpy")
def pidff_tick(theta, dt, integral, q, dq, q_des, dq_des, ddq_des, u_raw) -> None:  # type: ignore[no-untyped-def]
    """One tick of :class:`~pamarm.control.controller.PIDFF` in place: ``u_raw`` (4,) and ``integral``
    (4,) rad*s from ``theta`` (4, 7), ``dt`` s, measured ``q``, ``dq`` and reference (4,) each."""
    for j in range(N_DOF):
        e = q_des[j] - q[j]
        de = dq_des[j] - dq[j]
        advanced = integral[j] + dt * e
        u = _law(theta, j, e, de, advanced, q_des[j], dq_des[j], ddq_des[j])
        if abs(u) > 1.0 and _sign(u) == _sign(e):
            advanced = integral[j]
            u = _law(theta, j, e, de, advanced, q_des[j], dq_des[j], ddq_des[j])
        integral[j] = advanced
        u_raw[j] = u


@njit(cache=True, error_model="numpy")
def adapted_into(u, theta, p_min, p_max, out) -> None:  # type: ignore[no-untyped-def]
    """:func:`~pamarm.control.cocontraction.adapted` (``eq:dpcorr``) of ``u`` (4,) with ``p0`` the
    last column of ``theta`` (4, 7) and limits (8,) bar, into ``out`` (8,) bar."""
    for j in range(N_DOF):
        p0 = theta[j, P0]
        swing = (0.5 - _sat(abs(p0 - 0.5), 0.0, 0.5)) * _sat(_sat(u[j], -1.0, 1.0), -1.0, 1.0)
        levels = (_sat(p0 + swing, 0.0, 1.0), _sat(p0 - swing, 0.0, 1.0))
        for side in range(2):
            m = 2 * j + side
            out[m] = p_min[m] + (p_max[m] - p_min[m]) * levels[side]


@njit(cache=True, error_model="numpy")
def monitor_check(q, dq, p, q_des, window_q, window_e, energies, loop, lo, hi, per_window, growth, floor):  # type: ignore[no-untyped-def]
    """:meth:`SafetyMonitor.check` of one observation (``q``, ``dq`` (4,), ``p`` (8,)) against
    ``q_des`` (4,) rad: sets ``loop.verdict`` and ``loop.verdict_dof`` and returns the verdict.

    ``window_q``, ``window_e`` (per_window, 4) hold the open window's angles and errors,
    ``energies`` (n_growing + 1, 4) the latest windows' energies (a ring), ``lo``, ``hi`` (4,) the
    margins' bounds, rad."""
    for j in range(N_DOF):
        if not (np.isfinite(q[j]) and np.isfinite(dq[j])):
            loop.verdict, loop.verdict_dof = NON_FINITE, j
            return NON_FINITE
    for m in range(N_MUSCLES):
        if not np.isfinite(p[m]):
            loop.verdict, loop.verdict_dof = NON_FINITE, m // 2
            return NON_FINITE
    for j in range(N_DOF):
        if q[j] > hi[j] or q[j] < lo[j]:
            loop.verdict, loop.verdict_dof = MARGIN, j
            return MARGIN
    row = loop.filled
    for j in range(N_DOF):
        window_q[row, j] = q[j]
        window_e[row, j] = q_des[j] - q[j]
    loop.filled = row + 1
    if loop.filled < per_window:
        return SAFE
    loop.filled = 0
    ring = energies.shape[0]
    slot = loop.n_energies % ring
    deviation_max = np.zeros(N_DOF)
    for j in range(N_DOF):
        mean = 0.0
        for r in range(per_window):
            mean += window_e[r, j]
        mean /= per_window
        energy = 0.0
        for r in range(per_window):
            d = window_e[r, j] - mean
            energy += d * d
            deviation_max[j] = max(deviation_max[j], abs(d))
        energies[slot, j] = energy / per_window
    loop.n_energies += 1
    if loop.n_energies <= ring - 1:
        return SAFE
    first = loop.n_energies - ring  # chronological order: first, first + 1, ..., latest
    for j in range(N_DOF):
        growing = True
        for r in range(ring):
            now = energies[(first + r) % ring, j]
            if now < floor * floor:
                growing = False
            if r > 0 and not now >= growth * energies[(first + r - 1) % ring, j]:
                growing = False
        if not growing:
            continue
        latest, before = energies[(first + ring - 1) % ring, j], energies[(first + ring - 2) % ring, j]
        reach = (math.sqrt(latest / max(before, 1e-300)) - 1.0) * deviation_max[j]
        q_hi, q_lo = window_q[0, j], window_q[0, j]
        for r in range(per_window):
            q_hi, q_lo = max(q_hi, window_q[r, j]), min(q_lo, window_q[r, j])
        if q_hi + reach > hi[j] or q_lo - reach < lo[j]:
            loop.verdict, loop.verdict_dof = GROWING, j
            return GROWING
    return SAFE


# ---------------------------------------------------------------------------- compiled loop


@njit(cache=True, error_model="numpy")
def _period(address, p_des, noise, state, plant, history, loop, log, n_warnings) -> int:  # type: ignore[no-untyped-def]
    """One :func:`kernel.control_period` of one arm on its own MuJoCo arrays."""
    rows = plant[0].n_substeps + 1
    row = loop.noise_row
    loop.noise_row = row + rows
    return kernel.control_period(
        *kernel.mujoco_views(address, n_warnings),
        p_des,
        noise[row : row + rows],
        state,
        plant,
        history,
        loop.q,
        loop.dq,
        loop.p,
        loop.p_applied,
        loop.clipped,
        log,
    )


@njit(cache=True, error_model="numpy")
def _write_observation(loop, features, out) -> None:  # type: ignore[no-untyped-def]
    for j in range(N_DOF):
        out[j] = loop.q[j]
        out[N_DOF + j] = loop.dq[j]
    for m in range(N_MUSCLES):
        out[2 * N_DOF + m] = loop.p[m]
    row = features[loop.k]
    for c in range(row.size):
        out[2 * N_DOF + N_MUSCLES + c] = row[c]


@njit(cache=True, error_model="numpy")
def _tick(  # type: ignore[no-untyped-def]
    i,
    actions,
    loops,
    theta,
    residual_scale,
    addresses,
    noise,
    states,
    plants,
    histories,
    log,
    n_warnings,
    ref_q,
    ref_dq,
    ref_ddq,
    features,
    weights,
    dt,
    window_q,
    window_e,
    energies,
    lo,
    hi,
    per_window,
    growth,
    floor,
    observations,
) -> None:
    """Tick ``k -> k + 1`` of arm ``i`` (module docstring, steps 1-5)."""
    loop, plant, a = loops[i], plants[i : i + 1], actions[i]
    p_min, p_max = plant[0].p_min, plant[0].p_max
    k = loop.k
    x = excess(a)
    if residual_scale > 0.0:
        pidff_tick(theta[i], dt, loop.integral, loop.q, loop.dq, ref_q[k], ref_dq[k], ref_ddq[k], loop.u_raw)
        x += excess(loop.u_raw)
        adapted_into(loop.u_raw, theta[i], p_min, p_max, loop.p_pid)
        for m in range(N_MUSCLES):
            correction = residual_scale * (p_max[m] - p_min[m]) * _sat(a[m], -1.0, 1.0)
            loop.p_des[m] = min(max(loop.p_pid[m] + correction, p_min[m]), p_max[m])
    else:
        for m in range(N_MUSCLES):
            loop.p_des[m] = p_min[m] + 0.5 * (_sat(a[m], -1.0, 1.0) + 1.0) * (p_max[m] - p_min[m])
    state, history = states[i : i + 1], histories[i]
    code = _period(addresses[i], loop.p_des, noise[i], state, plant, history, loop, log, n_warnings)
    loop.k = k + 1
    if code != kernel.OK:
        loop.verdict, loop.verdict_dof = FAULT, 0
        loop.terminated, loop.truncated, loop.loss = True, False, np.inf
        return
    q_des, dq_des = ref_q[k + 1], ref_dq[k + 1]
    e2, de2 = 0.0, 0.0
    for j in range(N_DOF):
        e = q_des[j] - loop.q[j]
        de = dq_des[j] - loop.dq[j]
        e2 += e * e
        de2 += de * de
    loop.loss = weights[0] * e2 + weights[1] * de2 + weights[2] * x
    monitor = (window_q, window_e, energies, lo, hi, per_window, growth, floor)
    verdict = _check(i, loops, *monitor, q_des, features, observations)
    loop.terminated = verdict != SAFE
    loop.truncated = not loop.terminated and loop.k == ref_q.shape[0] - 1
    if loop.terminated:  # vent: every muscle to its minimum for one period; the observation stays
        vent_q, vent_dq, vent_p = loop.q.copy(), loop.dq.copy(), loop.p.copy()
        _period(addresses[i], p_min.copy(), noise[i], state, plant, history, loop, log, n_warnings)
        loop.q[:] = vent_q
        loop.dq[:] = vent_dq
        loop.p[:] = vent_p


@njit(cache=True, error_model="numpy")
def _step_serial(*args) -> None:  # type: ignore[no-untyped-def]
    loops = args[1]
    for i in range(loops.shape[0]):
        if loops[i].active:
            _tick(i, *args)


@njit(cache=True, error_model="numpy", parallel=True)
def _step_parallel(*args) -> None:  # type: ignore[no-untyped-def]
    loops = args[1]
    for i in prange(loops.shape[0]):
        if loops[i].active:
            _tick(i, *args)


@njit(cache=True, error_model="numpy")
def _check(
    i, loops, window_q, window_e, energies, lo, hi, per_window, growth, floor, q_des, features, observations
):  # type: ignore[no-untyped-def]
    """The monitor's verdict on arm ``i``'s current observation against the desired pose ``q_des`` (4,)
    rad, and its observation row (at reset and after every tick)."""
    loop = loops[i]
    verdict = monitor_check(
        loop.q,
        loop.dq,
        loop.p,
        q_des,
        window_q[i],
        window_e[i],
        energies[i],
        loop,
        lo,
        hi,
        per_window,
        growth,
        floor,
    )
    _write_observation(loop, features, observations[i])
    return verdict


@njit(cache=True, error_model="numpy")
def _rollout_ticks(  # type: ignore[no-untyped-def]
    k,
    end,
    address,
    n_warnings,
    noise,
    state,
    plant,
    history,
    log,
    loops,
    theta,
    dt,
    feedforward,
    ref_q,
    ref_dq,
    ref_ddq,
    window_q,
    window_e,
    energies,
    lo,
    hi,
    per_window,
    growth,
    floor,
    rows_q,
    rows_dq,
    rows_p,
    rows_u_raw,
    rows_u,
    rows_p_des,
):
    """Ticks ``k .. end - 1`` of :func:`~pamarm.control.rollout.rollout` (its order: the monitor on
    the latest observation, the controller, the adapted co-contraction, one period) on one arm's
    own arrays, filling the trace rows of each tick issued. Returns ``(tick, verdict)``: ``(end,
    SAFE)`` when every tick ran, the monitor's verdict at the tick it refused (its rows left
    unfilled), or ``FAULT`` at the tick whose period diverged."""
    loop = loops[0]
    p_min, p_max = plant[0].p_min, plant[0].p_max
    monitor = (window_q, window_e, energies, loop, lo, hi, per_window, growth, floor)
    while k < end:
        verdict = monitor_check(loop.q, loop.dq, loop.p, ref_q[k], *monitor)
        if verdict != SAFE:
            return k, verdict
        pidff_tick(theta, dt, loop.integral, loop.q, loop.dq, ref_q[k], ref_dq[k], ref_ddq[k], loop.u_raw)
        if feedforward.shape[0] > 0:
            for j in range(N_DOF):
                loop.u_raw[j] += feedforward[k, j]
        adapted_into(loop.u_raw, theta, p_min, p_max, loop.p_des)
        for j in range(N_DOF):
            rows_q[k, j], rows_dq[k, j] = loop.q[j], loop.dq[j]
            rows_u_raw[k, j], rows_u[k, j] = loop.u_raw[j], _sat(loop.u_raw[j], -1.0, 1.0)
        for m in range(N_MUSCLES):
            rows_p[k, m], rows_p_des[k, m] = loop.p[m], loop.p_des[m]
        if _period(address, loop.p_des, noise, state, plant, history, loop, log, n_warnings) != kernel.OK:
            return k, FAULT
        k += 1
    return k, SAFE


# ---------------------------------------------------------------------------- Python side


def verdict_reason(
    verdict: int,
    loop: np.void,
    t: float,
    lo: np.ndarray,
    hi: np.ndarray,
    energies: np.ndarray,
    monitor: SafetyMonitor,
) -> str:
    """:meth:`SafetyMonitor.check`'s words for the compiled monitor's ``verdict`` (``NON_FINITE``,
    ``MARGIN`` or ``GROWING``) on the observation in ``loop`` (a :data:`LOOP` record) at time ``t``
    s; ``lo``, ``hi`` (4,) the margins' bounds, rad; ``energies`` (n_growing + 1, 4) the ring of
    window energies."""
    j = int(loop["verdict_dof"])
    if verdict == NON_FINITE:
        for name in ("q", "dq", "p"):
            bad = np.flatnonzero(~np.isfinite(loop[name]))
            if bad.size:
                where = f"muscle(s) {bad.tolist()}" if name == "p" else ", ".join(f"DoF{b + 1}" for b in bad)
                return f"t={t:.3f} s: non-finite {name} at {where}"
    if verdict == MARGIN:
        return (
            f"t={t:.3f} s: DoF{j + 1} at {np.rad2deg(loop['q'][j]):.1f} deg, beyond the safety margin "
            f"[{np.rad2deg(lo[j]):.1f}, {np.rad2deg(hi[j]):.1f}] deg"
        )
    ring = energies.shape[0]
    first = int(loop["n_energies"]) - ring
    chronological = energies[[(first + r) % ring for r in range(ring)], j]
    rms = ", ".join(f"{r:.2f}" for r in np.rad2deg(np.sqrt(chronological)))
    return (
        f"t={t:.3f} s: DoF{j + 1} oscillation growing over {monitor.n_growing} windows of {monitor.window} s "
        f"(RMS {rms} deg), heading past the safety margin"
    )


def monitor_bounds(arm: SimulatedArm, monitor: SafetyMonitor) -> tuple[np.ndarray, np.ndarray, int]:
    """The compiled monitor's margin bounds ``lo``, ``hi`` (4,) rad on ``arm`` and its samples per
    energy window (:meth:`SafetyMonitor.start`'s)."""
    return arm.q_min + monitor.margin, arm.q_max - monitor.margin, max(1, round(monitor.window / arm.dt))


def runs_compiled(robot: object, cocontraction: object) -> bool:
    """Whether :func:`~pamarm.control.rollout.rollout` runs its ticks here (:func:`rollout_ticks`): an
    in-process :class:`SimulatedArm` (not a subclass, not logging at the physics rate) with the
    adapted co-contraction (``eq:dpcorr``)."""
    return type(robot) is SimulatedArm and cocontraction is adapted and not robot.log_physics


def rollout_ticks(
    arm: SimulatedArm,
    controller: PIDFF,
    reference: Reference,
    monitor: SafetyMonitor,
    feedforward: np.ndarray | None,
    obs: Observation,
    rows: dict[str, np.ndarray],
) -> tuple[int, str]:
    """The ticks of :func:`~pamarm.control.rollout.rollout` on ``arm``, just reset to ``obs``, in
    compiled code, with the numbers of the Python loop (``tests/test_rollout.py`` holds the two
    traces equal): fills ``rows`` (:func:`~pamarm.control.rollout.trace_rows`) and returns the
    ticks issued and the monitor's reason for stopping ("" when the reference ran to its end).

    The arm's own arrays are stepped (its state, noise stream and encoder ring stay its own, as
    after ``arm.step``); ``controller.integral`` ends as the Python loop leaves it. On an abort
    the arm is vented (``arm.vent()``).

    Raises:
        RobotFault: the simulation diverged (``SimulatedArm.step``'s error).
    """
    lo, hi, per_window = monitor_bounds(arm, monitor)
    window_q, window_e = np.zeros((per_window, N_DOF)), np.zeros((per_window, N_DOF))
    energies = np.zeros((monitor.n_growing + 1, N_DOF))
    loops = np.zeros(1, LOOP)
    loop = loops[0]
    loop["q"], loop["dq"], loop["p"] = obs.q, obs.dq, obs.p
    loop["integral"] = controller.integral
    ff = np.zeros((0, N_DOF)) if feedforward is None else np.ascontiguousarray(feedforward, dtype=float)
    ref = tuple(np.ascontiguousarray(x, dtype=float) for x in (reference.q, reference.dq, reference.ddq))
    per_period = arm.n_substeps + 1
    k, n, verdict = 0, reference.t.size, SAFE
    while k < n:
        free = (arm._noise_end - arm._noise_row) // per_period
        if free == 0:
            arm._draw_noise()
            continue
        loop["noise_row"] = arm._noise_row
        k, verdict = _rollout_ticks(
            k, min(n, k + free), arm._bindings, arm._n_warnings, arm._noise, arm._state, arm._plant,
            arm._history, arm._no_log, loops, controller.theta, controller.dt, ff, *ref, window_q,
            window_e, energies, lo, hi, per_window, monitor.growth, monitor.floor, rows["q"], rows["dq"],
            rows["p"], rows["u_raw"], rows["u"], rows["p_des"],
        )  # fmt: skip
        arm._noise_row = int(loop["noise_row"])
        if verdict != SAFE:
            break
    controller.integral = loop["integral"].copy()
    if verdict == FAULT:
        arm._fault = arm._divergence_message()
        raise RobotFault(arm._fault)
    if verdict == SAFE:
        return n, ""
    reason = verdict_reason(verdict, loop, float(arm.data.time), lo, hi, energies, monitor)
    arm.vent()
    return k, reason


class ClosedLoops:
    """N closed loops along one reference, stepped together in compiled code (module docstring).

    Args:
        arms: the N simulated arms (each used by this object only; same structure: control
            period, physics step, joint limits, feedback delay).
        reference: the trajectory every arm tracks (its ``dt`` the arms').
        monitor: the safety monitor whose settings every arm uses.
        weights: the loss weights ``[w_pos, w_vel, w_act]``.
        features: (n, m) numbers appended to the observation of tick ``k`` (row ``k``).
        theta: None (the action is the pressures), or (4, 7) / (N, 4, 7) controller parameters
            (the action is a residual of scale ``residual_scale`` in (0, 1]).
        residual_scale: largest correction as a fraction of each muscle's pressure range.
        parallel: step the arms on every core (numba ``prange``); False: one thread.

    Attributes:
        loops: (N,) :data:`LOOP` records; ``loops["q"]`` etc. are (N, ...) views.
        observations: (N, 16 + m) the latest observation rows.
    """

    def __init__(
        self,
        arms: Sequence[SimulatedArm],
        reference: Reference,
        monitor: SafetyMonitor,
        weights: LossWeights,
        features: np.ndarray,
        theta: np.ndarray | None = None,
        residual_scale: float = 0.1,
        parallel: bool = True,
    ) -> None:
        if not arms:
            raise ValueError("ClosedLoops needs at least one arm")
        first = arms[0]
        for arm in arms:
            if (arm.dt, arm.n_substeps, arm._history.shape) != (
                first.dt,
                first.n_substeps,
                first._history.shape,
            ):
                raise ValueError(
                    "every arm of ClosedLoops needs the same control period, physics step and delay"
                )
            if abs(arm.dt - reference.dt) > 1e-9:
                raise ValueError(f"robot.dt = {arm.dt} s differs from the reference's dt = {reference.dt} s")
        n = len(arms)
        self.arms = list(arms)
        self.reference = reference
        self.n = reference.t.size
        self.features = np.ascontiguousarray(features, dtype=float)
        if self.features.shape[0] != self.n:
            raise ValueError(
                f"features need one row per reference sample ({self.n}), got {self.features.shape}"
            )
        if theta is None:
            self.theta, self.residual_scale = np.zeros((n, N_DOF, 7)), 0.0
        else:
            theta = np.asarray(theta, dtype=float)
            rows = [check_theta(t) for t in (np.broadcast_to(theta, (n, N_DOF, 7)))]
            self.theta, self.residual_scale = np.ascontiguousarray(rows), float(residual_scale)
            if not 0.0 < self.residual_scale <= 1.0:
                raise ValueError(f"residual_scale must lie in (0, 1], got {residual_scale!r}")
        self.monitor = monitor
        self.weights = np.array([weights.w_pos, weights.w_vel, weights.w_act])
        self._lo, self._hi, self._per_window = monitor_bounds(first, monitor)
        self.loops = np.zeros(n, LOOP)
        self._window_q = np.zeros((n, self._per_window, N_DOF))
        self._window_e = np.zeros((n, self._per_window, N_DOF))
        self._energies = np.zeros((n, monitor.n_growing + 1, N_DOF))
        self.observations = np.zeros((n, 2 * N_DOF + N_MUSCLES + self.features.shape[1]))
        self._rows = first.n_substeps + 1
        self._block = self._rows * _NOISE_PERIODS
        self._noise = np.zeros((n, 2 * self._block, N_MUSCLES))
        self._rngs = [np.random.default_rng(0) for _ in range(n)]
        self._addresses = np.array([addresses(arm.model, arm.data) for arm in arms])
        self._states = np.zeros(n, kernel.STATE)
        self._plants = np.zeros(n, kernel.PLANT)
        self._histories = np.zeros((n, *first._history.shape))
        self._log = np.zeros(0, kernel.LOG)
        self._n_warnings = len(first.data.warning.number)
        self._step = _step_parallel if parallel and n > 1 else _step_serial
        self._ref = tuple(
            np.ascontiguousarray(x, dtype=float) for x in (reference.q, reference.dq, reference.ddq)
        )

    def reset(self, i: int, seed: int | None = None) -> int:
        """Reset arm ``i`` to rest at ``reference.q[0]``: controller integral, monitor, tick 0.

        ``seed`` restarts the arm's noise stream (None continues it; never seeded: as seed 0); the
        arm's constants are those it holds now (:meth:`SimulatedArm.configure`). Returns the
        monitor's verdict on the first observation (``SAFE`` or the rule that refuses it).
        """
        arm = self.arms[i]
        if seed is not None:
            self._rngs[i] = np.random.default_rng(int(seed))
            self.loops[i]["noise_row"] = self.loops[i]["noise_end"] = 0
        obs = arm.reset(q0=self.reference.q[0])
        self._states[i] = arm._state[0]
        self._plants[i] = arm._plant[0]
        self._histories[i] = arm._history
        loop = self.loops[i]
        for name in ("q", "dq", "p"):
            loop[name] = getattr(obs, name)
        for name in ("k", "filled", "n_energies", "verdict", "verdict_dof", "integral", "u_raw"):
            loop[name] = 0
        loop["p_des"] = loop["p_pid"] = loop["p_applied"] = arm.p_min
        loop["loss"] = 0.0
        loop["terminated"] = loop["truncated"] = False
        loop["active"] = True
        lo, hi, w = self._lo, self._hi, self._per_window
        m = self.monitor
        return int(
            _check(
                i,
                self.loops,
                self._window_q,
                self._window_e,
                self._energies,
                lo,
                hi,
                w,
                m.growth,
                m.floor,
                self._ref[0][0],
                self.features,
                self.observations,
            )
        )

    def step(self, actions: np.ndarray) -> None:
        """Advance every active arm by one tick with ``actions`` (N, 8) (finite, float64)."""
        loops = self.loops
        short = np.flatnonzero(loops["active"] & (loops["noise_end"] - loops["noise_row"] < 2 * self._rows))
        for i in short:
            self._draw_noise(int(i))
        m = self.monitor
        self._step(
            np.ascontiguousarray(actions, dtype=float),
            loops,
            self.theta,
            self.residual_scale,
            self._addresses,
            self._noise,
            self._states,
            self._plants,
            self._histories,
            self._log,
            self._n_warnings,
            *self._ref,
            self.features,
            self.weights,
            self.arms[0].dt,
            self._window_q,
            self._window_e,
            self._energies,
            self._lo,
            self._hi,
            self._per_window,
            m.growth,
            m.floor,
            self.observations,
        )
        done = np.flatnonzero(loops["active"] & loops["terminated"])
        loops["active"][done] = False
        loops["active"][loops["truncated"]] = False

    def _draw_noise(self, i: int) -> None:
        """Move arm ``i``'s unused noise to the front of its buffer and append the next block."""
        loop, buffer = self.loops[i], self._noise[i]
        row, end = int(loop["noise_row"]), int(loop["noise_end"])
        left = end - row
        buffer[:left] = buffer[row:end]
        buffer[left : left + self._block] = self._rngs[i].standard_normal((self._block, N_MUSCLES))
        loop["noise_row"], loop["noise_end"] = 0, left + self._block

    def reason(self, i: int) -> str:
        """Why arm ``i`` stopped, in :class:`SafetyMonitor`'s words (or the arm's fault); "" if it runs."""
        loop = self.loops[i]
        verdict = int(loop["verdict"])
        t = float(self.arms[i].data.time) - (
            self.arms[i].dt if loop["terminated"] and verdict != FAULT else 0.0
        )
        if verdict == SAFE:
            return ""
        if verdict == FAULT:
            return self.arms[i]._divergence_message()
        return verdict_reason(verdict, loop, t, self._lo, self._hi, self._energies[i], self.monitor)
