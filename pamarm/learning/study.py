"""Statistics over the seeds of an Algorithm 1 study (``alg:bo``, ``tab:perfcomp``, ``fig:mintrace``).

Pure functions of per-seed results stacked along axis 0 (S seeds); NaN entries (a DoF without a
successful trial yet) are left out of each statistic, and a statistic over no finite value is NaN.
Quartiles are numpy's linear-interpolation percentiles 25 and 75.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np

from pamarm.learning.analysis import tenfold_iteration

TENFOLD_WITHIN = 60
"""The paper's claim: the minimum objective falls tenfold within 60 iterations (``fig:mintrace``)."""


def _nan_percentile(values: np.ndarray, q: float | Sequence[float]) -> np.ndarray:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # an all-NaN slice is NaN, by design
        return np.nanpercentile(np.asarray(values, dtype=float), q, axis=0)


def median(values: np.ndarray) -> np.ndarray:
    """Median over seeds (axis 0) of ``values`` (S, ...), NaN ignored."""
    return _nan_percentile(values, 50.0)


def iqr(values: np.ndarray) -> np.ndarray:
    """``[q25, q75]`` over seeds of ``values`` (S, D): (D, 2), NaN ignored."""
    return np.moveaxis(_nan_percentile(values, [25.0, 75.0]), 0, -1)


def trace_band(min_traces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(median, q25, q75)`` over seeds of the minimum-objective traces (S, 4, N): (4, N) each."""
    low, mid, high = _nan_percentile(min_traces, [25.0, 50.0, 75.0])
    return mid, low, high


def tenfold_iterations(min_traces: np.ndarray) -> list[list[int | None]]:
    """Per seed and DoF the 0-based iteration of the tenfold drop (None: never), of traces (S, 4, N)."""
    return [[tenfold_iteration(trace) for trace in seed] for seed in np.asarray(min_traces)]


def tenfold_within(min_traces: np.ndarray, within: int = TENFOLD_WITHIN) -> np.ndarray:
    """(4,) per DoF the number of seeds whose trace (S, 4, N) falls tenfold within ``within`` iterations.

    Within means at a 0-based iteration ``< within`` (the first ``within`` trials).
    """
    hits = [[it is not None and it < within for it in seed] for seed in tenfold_iterations(min_traces)]
    return np.asarray(hits, dtype=bool).reshape(-1, np.asarray(min_traces).shape[1]).sum(axis=0)
