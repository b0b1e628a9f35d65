"""Sensing and timing (paper ``ssec:pid``; docs/calibration.md, "Sensors").

Encoders quantize each joint angle to their resolution; position feedback reaches the
controller ``delay`` control periods late; joint velocity is the backward difference of
consecutive reported encoder samples over the control period; pressure sensors add
Gaussian noise. A joint at its stop may read up to half a count beyond it, as a real
encoder does (the reading is not clamped).

The encoder history is a ring of ``delay + 2`` samples (rad), one row per control period;
:func:`encoder_read` runs inside the compiled control period.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, error_model="numpy")
def encoder_sample(q: float, resolution: float, quantized: bool) -> float:
    """One encoder reading of angle ``q`` (rad): rounded to the nearest count (half to even)."""
    return np.rint(q / resolution) * resolution if quantized else q


@njit(cache=True, error_model="numpy")
def encoder_fill(history: np.ndarray, q: np.ndarray, resolution: np.ndarray, quantized: bool) -> None:
    """Fill the (delay + 2, 4) ``history`` with the arm at rest at ``q`` (rad)."""
    for i in range(history.shape[0]):
        for j in range(q.size):
            history[i, j] = encoder_sample(q[j], resolution[j], quantized)


@njit(cache=True, error_model="numpy")
def encoder_read(
    history: np.ndarray,
    newest_row: int,
    q: np.ndarray,
    resolution: np.ndarray,
    quantized: bool,
    dt: float,
    q_out: np.ndarray,
    dq_out: np.ndarray,
) -> int:
    """Sample the true angles ``q`` (rad) into row ``newest_row`` of the ring ``history``.

    Writes the reported angles (``delay = rows - 2`` periods old) to ``q_out`` (rad) and their
    backward difference over ``dt`` (s) to ``dq_out`` (rad/s); returns the next row to write.
    """
    rows = history.shape[0]
    delay = rows - 2
    reported, previous = (newest_row - delay) % rows, (newest_row - delay - 1) % rows
    for j in range(q.size):
        history[newest_row, j] = encoder_sample(q[j], resolution[j], quantized)
    for j in range(q.size):
        q_out[j] = history[reported, j]
        dq_out[j] = (history[reported, j] - history[previous, j]) / dt
    return (newest_row + 1) % rows
