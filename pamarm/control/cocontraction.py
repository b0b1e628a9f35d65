"""Co-contraction maps: one scalar control signal per DoF to two desired muscle pressures.

Both maps take ``u`` (4,) and the co-contraction ``p0`` (4,) in normalized units and the
per-muscle limits ``p_min``, ``p_max`` (8,) in bar, and return (8,) desired pressures in bar
in muscle order: muscle ``2*i`` (DoF ``i``'s agonist) gets the "+" sign, so a positive ``u``
raises ``q_i``; muscle ``2*i + 1`` (the antagonist) gets the "-" sign.

``p0`` is normalized: 0 is a muscle's minimum pressure, 1 its maximum. Both maps keep every
output inside ``[p_min, p_max]`` for any finite ``u``, however large.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from pamarm.robot.interface import N_DOF, N_MUSCLES

CoContraction = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
"""Signature shared by :func:`symmetric` and :func:`adapted`: ``(u, p0, p_min, p_max) -> p_des``."""


def sat(x: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """The paper's saturation ``sat(x, lo, hi)`` (``fig:sat``), elementwise."""
    return np.minimum(np.maximum(x, lo), hi)


def _check(u: np.ndarray, p0: np.ndarray, p_min: np.ndarray, p_max: np.ndarray) -> tuple[np.ndarray, ...]:
    u = np.asarray(u, dtype=float)
    p0 = np.asarray(p0, dtype=float)
    p_min = np.asarray(p_min, dtype=float)
    p_max = np.asarray(p_max, dtype=float)
    for name, x, n in (
        ("u", u, N_DOF),
        ("p0", p0, N_DOF),
        ("p_min", p_min, N_MUSCLES),
        ("p_max", p_max, N_MUSCLES),
    ):
        if x.shape != (n,):
            raise ValueError(f"{name} must have shape ({n},), got {x.shape}")
    if not np.isfinite(u).all():
        bad_u = np.flatnonzero(~np.isfinite(u))
        dofs = ", ".join(f"DoF{i + 1}" for i in bad_u)
        raise ValueError(f"u must be finite; {dofs} got {u[bad_u].tolist()}")
    if not ((p0 >= 0.0) & (p0 <= 1.0)).all():
        bad_p0 = np.flatnonzero(~((p0 >= 0.0) & (p0 <= 1.0)))
        dofs = ", ".join(f"DoF{i + 1}" for i in bad_p0)
        raise ValueError(f"p0 must lie in [0, 1]; {dofs} got {p0[bad_p0].tolist()}")
    if not (p_min <= p_max).all():  # also False for NaN
        bad_p = np.flatnonzero(~(p_min <= p_max))
        raise ValueError(f"need finite p_min <= p_max; muscle(s) {bad_p.tolist()} violate it")
    return u, p0, p_min, p_max


def _to_pressures(x_a: np.ndarray, x_b: np.ndarray, p_min: np.ndarray, p_max: np.ndarray) -> np.ndarray:
    """Interleave normalized agonist/antagonist levels (4,) each in [0, 1] into (8,) pressures, bar."""
    x = np.empty(N_MUSCLES)
    x[0::2] = x_a
    x[1::2] = x_b
    return p_min + (p_max - p_min) * x


def symmetric(u: np.ndarray, p0: np.ndarray, p_min: np.ndarray, p_max: np.ndarray) -> np.ndarray:
    """Symmetric co-contraction ``eq:dp`` with saturation (``sfig:deltap``).

    ``p_x = p_min_x + (p_max_x - p_min_x) * sat(p0 ± u, 0, 1)``, "+" for the agonist.

    The range of ``u`` that changes at least one pressure depends on ``p0``: it is
    ``(-max(p0, 1 - p0), max(p0, 1 - p0))``, e.g. (-1, 1) at ``p0 = 0`` and (-0.5, 0.5) at
    ``p0 = 0.5``. This is the map the slow-tracking experiment (``ssec:pidtracking``) uses:
    its "``p0 = 0``" reads as ``eq:dp`` with zero offset, i.e. minimal co-contraction, because
    under ``eq:dpcorr`` ``p0 = 0`` gives ``c = 0`` and no control authority at all.

    Args:
        u: (4,) control signal, dimensionless, any finite value.
        p0: (4,) co-contraction in [0, 1].
        p_min, p_max: (8,) pressure limits, bar.

    Returns:
        (8,) desired pressures in muscle order, bar, within ``[p_min, p_max]``.

    Raises:
        ValueError: wrong shape, non-finite ``u`` or ``p0`` outside [0, 1] (names the DoF).
    """
    u, p0, p_min, p_max = _check(u, p0, p_min, p_max)
    return _to_pressures(sat(p0 + u, 0.0, 1.0), sat(p0 - u, 0.0, 1.0), p_min, p_max)


def authority(p0: np.ndarray) -> np.ndarray:
    """Slope ``c = 0.5 - sat(|p0 - 0.5|, 0, 0.5)`` of ``eq:dpcorr``, (4,); 0 at ``p0`` = 0 or 1."""
    return 0.5 - sat(np.abs(np.asarray(p0, dtype=float) - 0.5), 0.0, 0.5)


def adapted(u: np.ndarray, p0: np.ndarray, p_min: np.ndarray, p_max: np.ndarray) -> np.ndarray:
    """Adapted symmetric co-contraction ``eq:dpcorr`` (``sfig:deltapcorr``).

    ``p_x = (p_max_x - p_min_x) (p0 ± c sat(u, -1, 1)) + p_min_x`` with
    ``c = 0.5 - sat(|p0 - 0.5|, 0, 0.5)``, "+" for the agonist. The effective input range is
    [-1, 1] for every ``p0`` in (0, 1); at ``p0`` = 0 or 1, ``c = 0`` and ``u`` has no effect.

    Args:
        u: (4,) control signal, dimensionless, any finite value (saturated to [-1, 1]).
        p0: (4,) co-contraction in [0, 1].
        p_min, p_max: (8,) pressure limits, bar.

    Returns:
        (8,) desired pressures in muscle order, bar, within ``[p_min, p_max]``.

    Raises:
        ValueError: wrong shape, non-finite ``u`` or ``p0`` outside [0, 1] (names the DoF).
    """
    u, p0, p_min, p_max = _check(u, p0, p_min, p_max)
    swing = authority(p0) * sat(u, -1.0, 1.0)
    # p0 ± c*s lies in [p0 - c, p0 + c], a subset of [0, 1]; the clip only removes rounding.
    return _to_pressures(sat(p0 + swing, 0.0, 1.0), sat(p0 - swing, 0.0, 1.0), p_min, p_max)
