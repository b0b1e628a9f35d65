"""Open-loop excitation patterns for system identification (normalized desired pressures).

Every pattern is an (n, 8) array ``u`` in ``[0, 1]`` per muscle (0 = ``p_min``, 1 = ``p_max``);
:func:`pressures` turns it into bar. Per DoF the agonist gets ``c + d`` and the antagonist ``c - d``:
``c`` is the co-contraction level (stiffness), ``d`` the difference (torque, angle). Each pattern
starts with ``rest_s`` at ``p_min`` so the logged initial state is at rest. Patterns:

* ``steps``: random levels of ``d`` and ``c`` held ``step_hold_s`` (large steps saturate the
  pressure loop's valve command, small ones stay linear: conductance and loop gain separate);
* ``chirp`` / ``chirp_holdout``: a linear chirp of ``d`` (DoFs a quarter period apart);
* ``cocontraction``: ``c`` swept 0.1 -> 0.9 -> 0.1 at a fixed ``d`` (stiffness vs pressure);
* ``ballistic``: ``d`` switched between ``-a`` and ``+a`` (fast moves: damping, friction, inertia).
"""

from __future__ import annotations

import numpy as np

from pamarm.learning.identification_config import ExciteConfig
from pamarm.robot.interface import N_DOF

OPEN_LOOP = ("steps", "chirp", "cocontraction", "ballistic", "chirp_holdout")
"""The open-loop patterns; ``hitting`` (closed loop under theta_man) is run by ``pamarm excite``."""


def _periods(seconds: float, dt: float) -> int:
    return max(1, round(seconds / dt))


def _muscles(c: np.ndarray, d: np.ndarray) -> np.ndarray:
    """(n, 8) normalized pressures from co-contraction ``c`` and difference ``d`` (n, 4)."""
    u = np.empty((c.shape[0], 2 * N_DOF))
    u[:, 0::2] = c + d
    u[:, 1::2] = c - d
    return np.clip(u, 0.0, 1.0)


def _chirp(n: int, dt: float, f0: float, f1: float, amplitude: float) -> np.ndarray:
    t = np.arange(n)[:, None] * dt
    duration = n * dt
    phase = 2 * np.pi * (f0 * t + (f1 - f0) * t**2 / (2 * duration))
    return amplitude * np.sin(phase + np.arange(N_DOF) * np.pi / 2)


def pattern(name: str, cfg: ExciteConfig, dt: float, seed: int) -> np.ndarray:
    """(n, 8) normalized desired pressures of pattern ``name`` at control period ``dt`` (s).

    Raises:
        ValueError: ``name`` is not one of :data:`OPEN_LOOP`.
    """
    rng = np.random.default_rng(seed)
    c0 = cfg.cocontraction
    if name == "steps":
        hold = _periods(cfg.step_hold_s, dt)
        d = rng.uniform(-cfg.step_amplitude, cfg.step_amplitude, (cfg.step_count, N_DOF))
        c = np.clip(c0 + rng.uniform(-0.2, 0.2, (cfg.step_count, N_DOF)), 0.0, 1.0)
        u = _muscles(np.repeat(c, hold, axis=0), np.repeat(d, hold, axis=0))
    elif name in ("chirp", "chirp_holdout"):
        n = _periods(cfg.chirp_s, dt)
        f0, f1 = (cfg.chirp_f0, cfg.chirp_f1) if name == "chirp" else (cfg.holdout_f0, cfg.holdout_f1)
        u = _muscles(np.full((n, N_DOF), c0), _chirp(n, dt, f0, f1, cfg.chirp_amplitude))
    elif name == "cocontraction":
        n = _periods(cfg.sweep_s, dt)
        c = 0.1 + 0.8 * (1.0 - np.abs(np.linspace(-1.0, 1.0, n)))
        signs = np.where(np.arange(N_DOF) % 2 == 0, 1.0, -1.0)
        u = _muscles(np.repeat(c[:, None], N_DOF, axis=1), np.tile(cfg.sweep_difference * signs, (n, 1)))
    elif name == "ballistic":
        hold = _periods(cfg.ballistic_hold_s, dt)
        sides = np.where(np.arange(cfg.ballistic_switches + 1) % 2 == 0, -1.0, 1.0)
        d = np.repeat(sides[:, None] * cfg.ballistic_amplitude, hold, axis=0) * np.ones(N_DOF)
        u = _muscles(np.full_like(d, c0), d)
    else:
        raise ValueError(f"excitation pattern must be one of {OPEN_LOOP}, got {name!r}")
    rest = np.zeros((_periods(cfg.rest_s, dt) if cfg.rest_s > 0 else 0, 2 * N_DOF))
    return np.concatenate([rest, u])


def pressures(u: np.ndarray, p_min: np.ndarray, p_max: np.ndarray) -> np.ndarray:
    """Desired pressures (n, 8) bar from normalized ``u`` (n, 8) and the limits (8,) bar."""
    return p_min + u * (p_max - p_min)
