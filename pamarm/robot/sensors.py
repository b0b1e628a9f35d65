"""Sensing and timing (DESIGN.md, "Sensing and timing"; paper ``ssec:pid``).

Encoders quantise each joint angle to their resolution; position feedback reaches the
controller one control period late (the newest sample is held back); joint velocity is the
backward difference of consecutive encoder samples over the control period; pressure
sensors add Gaussian noise.
"""

from __future__ import annotations

from collections import deque

import numpy as np


def quantise(q: np.ndarray, resolution: np.ndarray) -> np.ndarray:
    """Encoder reading of angles ``q`` (rad) with per-joint ``resolution`` (rad/count, > 0)."""
    return np.round(q / resolution) * resolution


class EncoderChannel:
    """Quantised, delayed joint angles and the velocity estimated from them.

    Args:
        resolution: (4,) rad per count, or ``None`` for exact readings.
        delay: control periods by which the reported position lags the true one (0: none).
        dt: control period, s.
    """

    def __init__(self, resolution: np.ndarray | None, delay: int, dt: float) -> None:
        self.resolution = None if resolution is None else np.asarray(resolution, dtype=float)
        self.delay = delay
        self.dt = dt
        self._samples: deque[np.ndarray] = deque(maxlen=delay + 2)

    def reset(self, q: np.ndarray) -> None:
        """Fill the history with the arm at rest at ``q`` (rad)."""
        reading = self._reading(q)
        self._samples.clear()
        self._samples.extend(reading.copy() for _ in range(self.delay + 2))

    def read(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sample the true angles ``q`` (rad); return the reported ``(q, dq)`` (rad, rad/s)."""
        self._samples.append(self._reading(q))
        newest, previous = self._samples[-1 - self.delay], self._samples[-2 - self.delay]
        return newest.copy(), (newest - previous) / self.dt

    def _reading(self, q: np.ndarray) -> np.ndarray:
        return q.copy() if self.resolution is None else quantise(q, self.resolution)
