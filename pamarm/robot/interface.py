"""The robot interface: the only thing controllers see.

Muscle index convention: muscle ``2*i`` is DoF ``i + 1``'s agonist (raising its pressure
raises ``q_i``), muscle ``2*i + 1`` its antagonist. Pressures are gauge pressures in bar,
angles in rad, time in s.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

N_DOF = 4
N_MUSCLES = 2 * N_DOF
SEED_MAX = 2**32 - 1
"""Largest seed every robot, the command line and the seed derivation accept (seeds are ints in
``[0, SEED_MAX]``): the largest that every consumer takes as is, numpy's ``SeedSequence`` and
``default_rng`` (any int >= 0), the legacy ``RandomState`` seeding behind the ``cma`` and Optuna
samplers (< 2**32), torch (< 2**64) and the robot server's int64 wire field."""


class RobotFault(RuntimeError):  # noqa: N818 (the name is part of the Robot contract)
    """The robot cannot continue (the simulation diverged, a hardware fault); the message names the cause.

    Raised by :meth:`Robot.reset` or :meth:`Robot.step`; a simulated arm that raised it keeps
    raising it until it is reset.
    """


@dataclass(slots=True)
class Observation:
    """What the robot reports after each control period.

    Attributes:
        t: time since reset, s.
        q: (4,) joint angles as the encoders read them, rad (delayed, quantized: a joint resting
            at its stop may read up to half an encoder count beyond it, as a real encoder does).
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
        q_min, q_max: (4,) joint hard limits (mechanical stops), rad.
    """

    dt: float
    p_min: np.ndarray
    p_max: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray

    def reset(self, seed: int | None = None, q0: np.ndarray | None = None) -> Observation:
        """Return the arm to rest (at ``q0`` if given, rad) with all muscles at ``p_min``.

        ``seed`` (an int >= 0) restarts every noise stream from that seed; ``None`` lets the
        streams continue where the last episode left them (Gymnasium semantics). A robot never
        seeded behaves as if seeded with 0 when it was built. Call with keywords.
        """
        ...

    def step(self, p_des: np.ndarray) -> Observation:
        """Apply (8,) desired pressures (bar) for one control period and observe."""
        ...

    def vent(self) -> Observation:
        """Safe state: command every muscle to its minimum pressure for one period."""
        ...


def check_seed(seed: object) -> int | None:
    """``seed`` as an int in ``[0, SEED_MAX]`` or None; ValueError for anything else (booleans included)."""
    if seed is None:
        return None
    integer = isinstance(seed, numbers.Integral) and not isinstance(seed, (bool, np.bool_))
    if not (integer and 0 <= seed <= SEED_MAX):
        raise ValueError(f"seed must be an int >= 0 and <= {SEED_MAX} (SEED_MAX) or None, got {seed!r}")
    return int(seed)


def check_q0(q0: object, q_min: np.ndarray, q_max: np.ndarray) -> np.ndarray:
    """``q0`` as (4,) finite joint angles inside ``[q_min, q_max]``, rad (zeros for None).

    Raises:
        ValueError: wrong shape, non-finite or outside the limits.
    """
    if q0 is None:
        return np.zeros(N_DOF)
    try:
        q = np.asarray(q0, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"q0 must be 4 finite joint angles in rad, got {q0!r}") from None
    if q.shape != (N_DOF,) or not np.all(np.isfinite(q)):
        raise ValueError(f"q0 must be 4 finite joint angles in rad, got {q0!r}")
    if np.any(q < q_min) or np.any(q > q_max):
        raise ValueError(
            f"q0 must lie inside the joint limits [{q_min[0]:.4f}, {q_max[0]:.4f}] rad, got {q.tolist()}"
        )
    return q


_FLOAT64 = np.dtype(np.float64)
"""The native float64 dtype (numpy's instance of it is one object)."""


def pressure_array(p_des: object, n: int = N_MUSCLES) -> np.ndarray:
    """``p_des`` as an (n,) float64 array of pressures in bar, refusing what is not real numbers.

    Integers are accepted; booleans, complex numbers, strings and objects are refused (a
    pressure command is never coerced from them). Finiteness is not checked here.

    Raises:
        ValueError: wrong type or shape, naming what was given.
    """
    if type(p_des) is np.ndarray and p_des.dtype is _FLOAT64 and p_des.shape == (n,):
        return p_des  # the fast path; any other float64 (e.g. byte-swapped) is converted below
    if isinstance(p_des, (list, tuple)) and any(isinstance(x, (bool, np.bool_)) for x in p_des):
        raise ValueError(f"p_des must be real pressures in bar, got booleans in {p_des!r}")
    p = np.asarray(p_des)
    if p.dtype.kind not in "iuf":
        raise ValueError(
            f"p_des must be real pressures in bar (float or int array), got dtype {p.dtype} ({p_des!r})"
        )
    if p.shape != (n,):
        raise ValueError(f"p_des must have shape ({n},) (one pressure per muscle, bar), got shape {p.shape}")
    return p.astype(np.float64)


def non_finite_error(p: np.ndarray) -> ValueError:
    """The error for a pressure command with non-finite entries (naming the muscle indices 0..7)."""
    bad = np.flatnonzero(~np.isfinite(p))
    return ValueError(f"p_des must be finite; non-finite entries at muscles {bad.tolist()}: {p[bad]}")


def check_pressures(p_des: object, p_min: np.ndarray, p_max: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Validate and clip a desired-pressure command as the low-level loop would.

    Args:
        p_des: (8,) requested pressures, bar.
        p_min, p_max: (8,) limits, bar.

    Returns:
        ``(p_clipped, clipped)``: (8,) pressures inside the limits and a (8,) bool mask of
        the entries that were clipped.

    Raises:
        ValueError: wrong type or shape, or a non-finite entry (see :func:`pressure_array`).
    """
    p = pressure_array(p_des, p_min.size)
    if not np.isfinite(p).all():
        raise non_finite_error(p)
    clipped_p = np.clip(p, p_min, p_max)
    return clipped_p, clipped_p != p
