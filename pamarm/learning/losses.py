"""Tracking losses of a ``Trace``, kept apart per DoF and per kind (``eq:lp``, ``eq:lv``, ``eq:la``).

Normalization: the paper writes ``eq:lp`` and ``eq:lv`` as sums over the trajectory; here
every loss is the MEAN over the trace's N samples, so a loss does not depend on the
trajectory's duration or sampling rate and an aborted trace (fewer rows) is comparable:

    L_pos_i = mean_t e_i^2,   e = q_des - q          rad^2          (eq:lp)
    L_vel_i = mean_t ė_i^2,   ė = dq_des - dq        (rad/s)^2      (eq:lv)
    L_act_i = mean_t max(|u_raw_i| - 1, 0)           1              (eq:la)

``eq:la`` penalizes the UNCLIPPED controller output ``u_raw``. For an aborted trace the
losses cover the part that ran; the optimizer treats aborted trials separately.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pamarm.control.trace import Trace


@dataclass(frozen=True)
class Losses:
    """Per-DoF losses of one trace, (4,) each: ``pos`` rad², ``vel`` (rad/s)², ``act`` dimensionless."""

    pos: np.ndarray
    vel: np.ndarray
    act: np.ndarray


def _rows(trace: Trace) -> int:
    n = trace.t.shape[0]
    if n == 0:
        raise ValueError(f"cannot compute losses of an empty trace (status {trace.status}: {trace.reason})")
    return n


def position_loss(trace: Trace) -> np.ndarray:
    """``eq:lp`` per DoF, mean over time of ``e^2`` with ``e = q_des - q``, (4,), rad²."""
    _rows(trace)
    return np.mean((trace.q_des - trace.q) ** 2, axis=0)


def velocity_loss(trace: Trace) -> np.ndarray:
    """``eq:lv`` per DoF, mean over time of ``ė^2`` with ``ė = dq_des - dq``, (4,), (rad/s)²."""
    _rows(trace)
    return np.mean((trace.dq_des - trace.dq) ** 2, axis=0)


def action_loss(trace: Trace) -> np.ndarray:
    """``eq:la`` per DoF, mean over time of ``max(|u_raw| - 1, 0)``, (4,), dimensionless."""
    _rows(trace)
    return np.mean(np.maximum(np.abs(trace.u_raw) - 1.0, 0.0), axis=0)


def losses(trace: Trace) -> Losses:
    """All three losses of ``trace``, per DoF."""
    return Losses(pos=position_loss(trace), vel=velocity_loss(trace), act=action_loss(trace))


def weighted(losses: Losses, w_pos: float, w_vel: float, w_act: float) -> np.ndarray:
    """Scalarized loss per DoF, ``w_pos L_pos + w_vel L_vel + w_act L_act``, (4,)."""
    return w_pos * losses.pos + w_vel * losses.vel + w_act * losses.act


def tuning_loss(
    losses: Losses, dof: int, w_pos: float, w_vel: float, w_act: float, include: Sequence[int] | None = None
) -> float:
    """The scalar ``L`` that Algorithm 1 (``alg:bo``) minimizes while tuning DoF ``dof``.

    Decision: by default only the tuned DoF's own weighted loss enters (``include = (dof,)``):
    the others run fixed parameters (manual or already optimized), so their losses add an
    almost constant offset that only dilutes the signal. Pass ``include`` (DoF indices) to sum
    the weighted losses of other DoFs as well, e.g. ``range(4)`` for all of them.
    """
    per_dof = weighted(losses, w_pos, w_vel, w_act)
    idx = [dof] if include is None else list(include)
    if not idx or any(not 0 <= i < per_dof.size for i in idx):
        raise ValueError(f"include must list DoF indices in [0, {per_dof.size - 1}], got {idx}")
    return float(per_dof[idx].sum())


def rmse_deg(trace: Trace) -> np.ndarray:
    """Root-mean-square tracking error per DoF, (4,), deg (``tab:perfcomp``)."""
    return np.rad2deg(np.sqrt(position_loss(trace)))


def max_error_deg(trace: Trace) -> np.ndarray:
    """Largest absolute tracking error per DoF, (4,), deg."""
    _rows(trace)
    return np.rad2deg(np.abs(trace.q_des - trace.q).max(axis=0))
