"""The value a failed trial is given where an optimizer needs one: the worst finite value seen.

A failed trial (aborted rollout, non-finite loss) has no loss. Optimizers that need a number for
it (the GP of :mod:`pamarm.learning.bo`, CMA-ES, TPE) get the largest finite value observed so
far, recomputed as the data grow, so no penalty constant is involved.
"""

from __future__ import annotations

import numpy as np


def impute_failed(y: np.ndarray, fallback: float = float("nan")) -> np.ndarray:
    """``y`` (n,) with every NaN (a failed trial) replaced by the largest finite value of ``y``.

    ``fallback`` is used where no value is finite (NaN by default: no value can be imputed yet).
    """
    y = np.asarray(y, dtype=np.float64)
    failed = ~np.isfinite(y)
    worst = y[~failed].max() if (~failed).any() else fallback
    return np.where(failed, worst, y)
