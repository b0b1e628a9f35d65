"""The tracking objectives as a vector, their reference point and the front of a DoF's trials (issue 36).

A multi-objective run minimizes, per DoF ``i``, some of ``L_pos_i``, ``L_vel_i``, ``L_act_i``
(``eq:lp``, ``eq:lv``, ``eq:la``; :data:`OBJECTIVES` names them). Its front is judged by the
**normalized hypervolume** against a fixed reference point ``r``:

    HV(P) = vol({z : p <= z <= r for some p in P}) / prod_m r_m,

the fraction of the box ``[0, r]`` that the trials ``P`` dominate (0: none better than ``r`` in
every objective, 1 only for a trial with zero loss). The **reference point** is ``r = c L(θ_man)``,
``c`` = ``[pareto] reference_factor`` of ``control.toml`` (10) times the DoF's own losses of the
hand-tuned parameters ``θ_man`` on the evaluation rollout (noise seed
``derived_seed(seed, EVALUATION_STREAM)``) in the DoF's tuning context (``pamarm tune``: the DoFs
tuned before it on their ``θ_opt``, the rest on ``θ_man``; ``benchmarks/mobo.py``: every other DoF
on ``θ_man``): a trial counts towards the front where it is within a factor ``c`` of the hand
tuning in every objective. It is fixed per DoF, the same for every optimizer and seed, so
hypervolumes compare across them. Uniformly drawn ``θ_i`` fall below it in position error about
one time in ten on DoF1 and less often on the others (24 draws per DoF), so the hypervolume rewards
the region near the hand tuning and better.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from pamarm.control.controller import THETA_NAMES
from pamarm.learning.losses import Losses
from pamarm.learning.pareto import hypervolume, hypervolume_trace, pareto_mask
from pamarm.learning.store import Trial

if TYPE_CHECKING:
    from pamarm.learning.tuning import Weights

OBJECTIVES = {"position": "pos", "velocity": "vel", "action": "act"}
"""Objective name (``--objectives``) -> field of :class:`~pamarm.learning.losses.Losses`."""


def check_objectives(names: Sequence[str]) -> tuple[str, ...]:
    """``names`` as a tuple of two or three distinct objectives of :data:`OBJECTIVES` (``ValueError``)."""
    names = tuple(names)
    unknown = [n for n in names if n not in OBJECTIVES]
    if unknown:
        raise ValueError(f"unknown objective(s) {unknown}; expected some of {list(OBJECTIVES)}")
    if len(set(names)) != len(names) or len(names) < 2:
        raise ValueError(f"objectives must name at least two distinct losses, got {list(names)}")
    return names


def objective_values(losses: Losses, dof: int, objectives: Sequence[str]) -> np.ndarray:
    """(M,) the losses of DoF ``dof`` named by ``objectives`` (:data:`OBJECTIVES`)."""
    return np.array([getattr(losses, OBJECTIVES[name])[dof] for name in objectives], dtype=float)


def exploitation(
    objectives: Sequence[str], weights: Weights, budget: int, fraction: float
) -> dict[str, object]:
    """The options of :class:`~pamarm.learning.mobo.MultiObjectiveBO` that spend the last
    ``round(fraction * budget)`` of a DoF's ``budget`` trials on the paper's weighted sum of the
    ``objectives`` (``w_pos L_pos + w_vel L_vel [+ w_act L_act]``, Algorithm 1's LogEI on the same
    trials), after the front is searched: ``{"weights": (M,), "exploit_from": int}``.
    """
    by_name = {"position": weights.w_pos, "velocity": weights.w_vel, "action": weights.w_act}
    return {
        "weights": tuple(float(by_name[name]) for name in objectives),
        "exploit_from": budget - round(fraction * budget),
    }


def reference_point(manual: Losses, dof: int, objectives: Sequence[str], factor: float) -> np.ndarray:
    """(M,) ``factor`` times ``θ_man``'s losses ``manual`` of DoF ``dof`` (module docstring).

    An objective at which ``θ_man`` scores 0 (``L_act`` of a controller that never saturates)
    gets 1e-12, so the box keeps a positive volume (only trials as good count there).
    """
    r = factor * objective_values(manual, dof, objectives)
    return np.where(r > 0.0, r, 1e-12)


def trial_objectives(trials: Sequence[Trial], objectives: Sequence[str]) -> np.ndarray:
    """(n, M) the objectives of one DoF's ``trials`` in order; NaN rows for failed trials."""
    rows = np.full((len(trials), len(objectives)), np.nan)
    for k, t in enumerate(trials):
        if not t.failed:
            rows[k] = objective_values(t.losses, t.dof, objectives)
    return rows


def normalized_hypervolume(points: np.ndarray, reference: np.ndarray) -> float:
    """HV of ``points`` (N, M) (finite rows) as a fraction of the box ``[0, reference]`` (module doc)."""
    p = np.asarray(points, dtype=float).reshape(-1, reference.size)
    p = p[np.isfinite(p).all(axis=1)]
    return hypervolume(p / reference, np.ones(reference.size))


def normalized_hypervolume_trace(points: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """(N,) :func:`normalized_hypervolume` of the first ``k + 1`` rows of ``points`` (N, M)."""
    return hypervolume_trace(np.asarray(points, dtype=float) / reference, np.ones(reference.size))


def front_summary(
    trials: Sequence[Trial],
    objectives: Sequence[str],
    reference: np.ndarray,
    model_front: tuple[np.ndarray, np.ndarray] | None = None,
) -> dict[str, object]:
    """The searched front of one DoF's ``trials`` (in order) as a JSON-ready record.

    Keys: ``front`` (the non-dominated trials, ``[objective_1, ..., objective_M, p0]`` each, sorted
    by the first objective), ``front_iterations`` (their 0-based iterations), ``hypervolume`` (of
    all trials, normalized against ``reference``, module docstring), ``hypervolume_trace`` (after
    each trial), ``reference_point`` (M,), ``p0_front`` (``[min, max]`` of ``p0`` along the front),
    and with ``model_front`` = ``(points (K, 7), objectives (K, M))``
    (:meth:`~pamarm.learning.mobo.MultiObjectiveBO.model_front`) ``model_front`` in the same form
    as ``front`` and ``model_hypervolume``.
    """
    p0 = THETA_NAMES.index("p0")
    y = trial_objectives(trials, objectives)
    ok = np.flatnonzero(np.isfinite(y).all(axis=1))
    on_front = ok[pareto_mask(y[ok])] if ok.size else ok
    on_front = on_front[np.lexsort(y[on_front].T[::-1])]
    front_p0 = [float(trials[k].theta[p0]) for k in on_front]
    out: dict[str, object] = {
        "front": [[*map(float, y[k]), float(trials[k].theta[p0])] for k in on_front],
        "front_iterations": [int(trials[k].iteration) for k in on_front],
        "hypervolume": normalized_hypervolume(y, reference),
        "hypervolume_trace": normalized_hypervolume_trace(y, reference).tolist(),
        "reference_point": np.asarray(reference, dtype=float).tolist(),
        "p0_front": [min(front_p0), max(front_p0)] if front_p0 else None,
    }
    if model_front is not None:
        points, values = model_front
        out["model_front"] = [[*map(float, v), float(x[p0])] for x, v in zip(points, values, strict=True)]
        out["model_hypervolume"] = normalized_hypervolume(values, reference)
    return out
