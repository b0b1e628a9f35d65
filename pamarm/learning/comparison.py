"""Learners compared on rollouts: the RMSE per DoF after each rollout of a run, and when a target is met.

The currency is rollouts on the arm. For an Algorithm 1 run (``alg:bo``; BO or another optimizer
behind :func:`~pamarm.learning.tuning.tune`), the RMSE of DoF ``i`` after ``R`` rollouts is DoF
``i``'s RMSE in the best trial (by Algorithm 1's loss) of DoF ``i``'s optimization among the first
``R`` rollouts, and, before DoF ``i``'s turn, DoF ``i``'s RMSE in rollout ``R`` itself (it runs
``θ_man`` then). For ILC it is the RMSE of rollout ``R`` (the feedforward in use).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pamarm.learning.store import Trial
from pamarm.robot.interface import N_DOF


def trial_arrays(trials: Sequence[Trial]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(rmse (R, 4) deg, dof (R,), loss (R,) NaN where failed)`` of an Algorithm 1 run's trials in order."""
    rmse = np.array([np.rad2deg(np.sqrt(t.losses.pos)) for t in trials]).reshape(-1, N_DOF)
    dof = np.array([t.dof for t in trials], dtype=int)
    loss = np.array([np.nan if t.loss is None else t.loss for t in trials], dtype=float)
    return rmse, dof, loss


def algorithm1_curve(rmse: np.ndarray, dof: np.ndarray, loss: np.ndarray) -> np.ndarray:
    """(R, 4) RMSE per DoF after each rollout of an Algorithm 1 run (module docstring), deg.

    Args:
        rmse: (R, 4) every trial's RMSE per DoF, deg.
        dof: (R,) the DoF each trial tuned.
        loss: (R,) each trial's loss, NaN for a failed one.
    """
    curve = np.array(rmse, dtype=float)
    for i in range(N_DOF):
        best = None
        for k in np.flatnonzero(dof == i):
            if np.isfinite(loss[k]) and (best is None or loss[k] < loss[best]):
                best = k
            if best is not None:
                curve[k, i] = rmse[best, i]
        if best is not None:
            curve[np.flatnonzero(dof == i)[-1] :, i] = rmse[best, i]
    return curve


def rollouts_to_reach(curve: np.ndarray, target: np.ndarray) -> list[int | None]:
    """Per DoF, the 1-based rollout after which ``curve`` (R, 4) is at most ``target`` (4,); None: never."""
    out: list[int | None] = []
    for dof in range(N_DOF):
        hit = np.flatnonzero(curve[:, dof] <= target[dof])
        out.append(int(hit[0]) + 1 if hit.size else None)
    return out
