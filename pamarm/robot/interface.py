"""The robot interface: the only thing controllers see (DESIGN.md, "Layers").

Muscle index convention: muscle ``2*i`` is DoF ``i``'s agonist (raising its pressure
raises ``q_i``), muscle ``2*i + 1`` its antagonist. Pressures are gauge pressures in bar,
angles in rad, time in s.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

N_DOF = 4
N_MUSCLES = 2 * N_DOF


@dataclass(slots=True)
class Observation:
    """What the robot reports after each control period.

    Attributes:
        t: time since reset, s.
        q: (4,) joint angles as the encoders read them, rad (delayed, quantised).
        dq: (4,) joint velocities estimated from encoder positions, rad/s.
        p: (8,) measured muscle pressures, bar.
        p_des: (8,) desired pressures actually applied, bar (after clipping).
        clipped: (8,) bool, True where the requested pressure was clipped to the limits.
    """

    t: float
    q: np.ndarray
    dq: np.ndarray
    p: np.ndarray
    p_des: np.ndarray
    clipped: np.ndarray


@runtime_checkable
class Robot(Protocol):
    """A four-DoF antagonistic muscular arm driven by desired pressures.

    Attributes:
        dt: control period, s.
        p_min, p_max: (8,) per-muscle pressure limits, bar.
        q_min, q_max: (4,) joint hard limits, rad.
    """

    dt: float
    p_min: np.ndarray
    p_max: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray

    def reset(self, q0: np.ndarray | None = None) -> Observation:
        """Return the arm to rest (at ``q0`` if given, rad) with all muscles at ``p_min``."""
        ...

    def step(self, p_des: np.ndarray) -> Observation:
        """Apply (8,) desired pressures (bar) for one control period and observe."""
        ...

    def vent(self) -> Observation:
        """Safe state: command every muscle to its minimum pressure for one period."""
        ...


def check_pressures(p_des: np.ndarray, p_min: np.ndarray, p_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate and clip a desired-pressure command as the low-level loop would.

    Args:
        p_des: (8,) requested pressures, bar.
        p_min, p_max: (8,) limits, bar.

    Returns:
        ``(p_clipped, clipped)``: (8,) pressures inside the limits and a (8,) bool mask of
        the entries that were clipped.

    Raises:
        ValueError: if ``p_des`` has the wrong shape or a non-finite entry.
    """
    p = np.asarray(p_des, dtype=float)
    if p.shape != p_min.shape:
        raise ValueError(
            f"p_des must have shape {p_min.shape} (one pressure per muscle, bar), got shape {p.shape}"
        )
    bad = ~np.isfinite(p)
    if bad.any():
        raise ValueError(
            f"p_des must be finite; non-finite entries at muscles {np.flatnonzero(bad).tolist()}: {p[bad]}"
        )
    clipped_p = np.clip(p, p_min, p_max)
    return clipped_p, clipped_p != p
