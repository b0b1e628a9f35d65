"""Analysis of stored Algorithm 1 trials (``alg:bo``): pure functions of the trials and their traces.

Used by the ``tune`` command's summary and figures and by the benchmarks; nothing here runs a
rollout or reads a store.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from pamarm.control.controller import P0
from pamarm.learning.pareto import p0_band
from pamarm.learning.store import Trial
from pamarm.robot.interface import N_DOF

P0_BAND_REL_TOL = 0.2
"""A trial is near the front when some front point scaled by 1.2 is no worse in both losses."""
P0_BAND_QUANTILES = (0.1, 0.9)
"""Quantiles of the near-front trials' ``p0`` that bound the band."""


def tenfold_iteration(trace: np.ndarray) -> int | None:
    """First 0-based iteration where the min-objective ``trace`` (N,) is <= 1/10 of its first finite value.

    None if the trace never falls tenfold or has no finite value (``fig:mintrace``).
    """
    finite = np.flatnonzero(np.isfinite(trace))
    if finite.size == 0:
        return None
    hits = np.flatnonzero(trace <= trace[finite[0]] / 10.0)
    return int(hits[0]) if hits.size else None


def objective_points(trials: Sequence[Trial], dof: int) -> tuple[np.ndarray, np.ndarray]:
    """``(points (K, 2), p0 (K,))``: ``(L_pos, L_vel)`` of DoF ``dof`` and ``p0`` of its successful trials.

    ``dof`` is 0-based. Only trials whose losses are both > 0 are kept (relative front distances
    need them).
    """
    own = [t for t in trials if t.dof == dof and not t.failed]
    points = np.array([[t.losses.pos[dof], t.losses.vel[dof]] for t in own]).reshape(-1, 2)
    p0 = np.array([t.theta[P0] for t in own])
    keep = np.all(points > 0.0, axis=1)
    return points[keep], p0[keep]


def p0_bands(trials: Sequence[Trial]) -> list[tuple[float, float] | None]:
    """Per DoF the ``p0`` band near the front (``fig:pareto``), None without trials."""
    bands: list[tuple[float, float] | None] = []
    for dof in range(N_DOF):
        points, p0 = objective_points(trials, dof)
        bands.append(p0_band(points, p0, P0_BAND_REL_TOL, P0_BAND_QUANTILES) if len(points) else None)
    return bands
