"""A limit shield in the muscle-space return env's action map: brake a DoF heading into its margin.

The safety monitor aborts the arm when a joint passes its margin (``[safety] margin_deg`` inside the
joint limits, :mod:`pamarm.control.safety`); PPO learning from scratch drove DoF3 there mid-swing
(8 aborts in 80 000 balls, ``docs/results/returns/ppo/README.md``). With ``limit_shield`` (``[shield]``
of ``pamarm/configs/return_env.toml``) the env's map from the action to the 8 normalized pressures
``u`` (``-1`` ``p_min``, ``+1`` ``p_max``; muscle ``2j`` DoF ``j``'s agonist, which raises ``q_j``)
ends in :func:`shielded`: from the measured angle and velocity (the observation's ``q``, ``dq``, what
the policy sees), each DoF's angle ``lookahead_s`` ahead,

    q_hat = q + lookahead_s * dq,

and where ``q_hat`` lies within ``guard_deg`` of the margin's bound (or past it), the DoF's pair is
commanded the strongest torque away from it: heading up, ``u_agonist = -1``, ``u_antagonist = +1``;
heading down the reverse. The other DoFs, and a DoF not heading into its bound, keep the policy's
command. The monitor is unchanged: a shielded arm that still reaches its margin aborts.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from pamarm.config import param, validate


@dataclasses.dataclass(frozen=True)
class LimitShield:
    """``[shield]`` of ``return_env.toml`` (module docstring)."""

    lookahead_s: float = param(
        0.03,
        unit="s",
        lo=0.0,
        hi=1.0,
        source="choice, with guard_deg: under bang-bang swings from the start posture 3 aborts in 1 345 "
        "balls against 45 without the shield, braking in 2.4 % of the balls of a smooth wander (0.05 s: "
        "none, 9.5 %); no abort in PPO's 40 000 balls with it (docs/results/returns/ppo/ball_estimate/"
        "probes/shield_stress.json, README.md)",
    )
    guard_deg: float = param(
        2.0,
        unit="deg",
        lo=0.0,
        hi=45.0,
        source="as lookahead_s (docs/results/returns/ppo/ball_estimate/probes/shield_stress.json)",
    )

    def __post_init__(self) -> None:
        validate(self)


def shielded(
    u: np.ndarray, q: np.ndarray, dq: np.ndarray, lo: np.ndarray, hi: np.ndarray, shield: LimitShield
) -> tuple[np.ndarray, np.ndarray]:
    """The commanded normalized pressures ``u`` (N, 8) shielded (module docstring) at the measured
    angles ``q`` (N, 4, rad) and velocities ``dq`` (N, 4, rad/s), the monitor's margin bounds ``lo``,
    ``hi`` (4,) rad; and (N, 4) bool, where the shield braked."""
    q_hat = q + shield.lookahead_s * dq
    guard = np.deg2rad(shield.guard_deg)
    up = (q_hat > hi - guard) & (dq > 0.0)
    down = (q_hat < lo + guard) & (dq < 0.0)
    out = np.array(u, dtype=float, copy=True)
    agonist, antagonist = out[:, 0::2], out[:, 1::2]
    agonist[up], antagonist[up] = -1.0, 1.0
    agonist[down], antagonist[down] = 1.0, -1.0
    return out, up | down
