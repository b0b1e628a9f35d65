"""The result dict of ``pamarm tune`` (``alg:bo``, ``tab:perfcomp``, ``fig:mintrace``, ``fig:pareto``).

Iteration numbers are 0-based (iteration ``k`` is the ``k+1``-th trial of a DoF).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.control.controller import THETA_NAMES
from pamarm.control.trace import Trace
from pamarm.experiments import paper
from pamarm.learning.analysis import p0_bands, tenfold_iteration
from pamarm.learning.losses import rmse_deg
from pamarm.learning.tuning import TuningResult
from pamarm.robot.interface import N_DOF


def _nan_to_none(values: np.ndarray) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in np.asarray(values, dtype=float)]


def hit_saturation(trace: Trace, hit: tuple[float, float]) -> list[float | None]:
    """Per DoF, the fraction of the hit's samples (``hit[0] <= t <= hit[1]``, s) with ``|u_raw| >= 1``.

    ``u_raw`` is the controller output before the clip to [-1, 1] (``eq:dpcorr``): where it is
    saturated the muscles cannot follow the reference. None per DoF when the rollout ended before the hit.
    """
    during = (trace.t >= hit[0]) & (trace.t <= hit[1])
    if not during.any():
        return [None] * N_DOF
    return (np.abs(trace.u_raw[during]) >= 1.0).mean(axis=0).tolist()


def result_dict(
    result: TuningResult,
    manual: Trace,
    optimized: Trace,
    run_dir: Path,
    time_s: Mapping[str, float],
    files: Mapping[str, Path],
    hit: tuple[float, float],
) -> dict[str, Any]:
    """The JSON result of ``pamarm tune``; ``hit`` is the fast hit's time window (s).

    Keys: ``rmse_manual_deg``, ``rmse_optimized_deg``, ``best_loss`` (4 each), ``iterations``,
    ``run_dir``; and ``rmse_paper_deg``, ``rollout_status``, ``theta_names``, ``theta_opt``
    (4 x 7), ``best_iteration``, ``tenfold_iteration`` (0-based, None if never),
    ``p0_band`` / ``p0_band_paper`` (``[lo, hi]`` per DoF), ``n_failed``, ``resumed_trials``,
    ``time_s`` (this invocation: simulation, optimizer, figures, total), ``ask_s`` (per DoF:
    the optimizer time of the last iteration and the largest), ``files``, ``saturation_manual`` /
    ``saturation_optimized`` (per DoF, :func:`hit_saturation` of each rollout) and ``hit_window_s``.
    """
    by_dof = [[t for t in result.trials if t.dof == dof] for dof in range(N_DOF)]
    return {
        "rmse_manual_deg": rmse_deg(manual).tolist(),
        "rmse_optimized_deg": rmse_deg(optimized).tolist(),
        "best_loss": _nan_to_none(result.best_loss),
        "iterations": result.iterations,
        "run_dir": str(run_dir),
        "rmse_paper_deg": {
            "manual": list(paper.RMSE_MANUAL_DEG),
            "optimized": list(paper.RMSE_OPTIMIZED_DEG),
        },
        "rollout_status": {"manual": str(manual.status), "optimized": str(optimized.status)},
        "theta_names": list(THETA_NAMES),
        "theta_opt": result.theta_opt.tolist(),
        "best_iteration": result.best_iteration.tolist(),
        "tenfold_iteration": [tenfold_iteration(trace) for trace in result.min_trace],
        "p0_band": [None if b is None else list(b) for b in p0_bands(result.trials)],
        "p0_band_paper": [list(b) for b in paper.P0_BAND],
        "n_failed": [sum(t.failed for t in own) for own in by_dof],
        "resumed_trials": result.resumed,
        "time_s": dict(time_s),
        "ask_s": {
            "last": [own[-1].ask_s if own else None for own in by_dof],
            "max": [max((t.ask_s for t in own), default=None) for own in by_dof],
        },
        "files": {name: str(path) for name, path in files.items()},
        "saturation_manual": hit_saturation(manual, hit),
        "saturation_optimized": hit_saturation(optimized, hit),
        "hit_window_s": list(hit),
    }
