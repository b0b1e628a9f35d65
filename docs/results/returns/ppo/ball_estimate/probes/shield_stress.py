"""The limit shield under stress: bang-bang swings from the start posture, with and without it.

16 arms of ``pamarm/TableTennisReturn-v0`` (``start_posture=True``, ``launches``) for 3 000 ticks
(about 340 balls) under bang-bang actions, every muscle at one of its bounds (the action ``+-1``
about the holding pressures, clipped), drawn anew every ``hold`` ticks (10, 20, 40, 80: 0.1-0.8 s);
and under smooth noise, ``a <- 0.95 a + 0.15 N(0, 1)`` every tick (a slow wander of std about 0.5,
nearer PPO's gSDE exploration). Per shield (``lookahead_s``, ``guard_deg``; none: the env without
it): balls, aborts by the monitor's rule and DoF, and the share of balls the shield braked in.

    python docs/results/returns/ppo/ball_estimate/probes/shield_stress.py --launches TRAIN \
        --out docs/results/returns/ppo/ball_estimate/probes/shield_stress.json
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np

import pamarm.envs
from pamarm.envs.limit_shield import LimitShield

SHIELDS = [None] + [
    LimitShield(lookahead_s=a, guard_deg=g)
    for a, g in [
        (0.05, 10.0),
        (0.05, 5.0),
        (0.05, 2.0),
        (0.1, 0.0),
        (0.03, 5.0),
        (0.03, 2.0),
        (0.02, 2.0),
        (0.03, 0.0),
        (0.0, 2.0),
        (0.0, 5.0),
    ]
]
"""The shields tried (None: without)."""
HOLDS = (10, 20, 40, 80)
ARMS, TICKS = 16, 3000


def play(launches: Path, shield: LimitShield | None, hold: int | None) -> dict:
    """One pattern (``hold`` ticks of bang-bang, None: the smooth noise) with one shield."""
    venv = gym.make_vec(
        pamarm.envs.RETURN_ENV_IDS[0],
        num_envs=ARMS,
        vectorization_mode="vector_entry_point",
        launches=str(launches),
        start_posture=True,
        limit_shield=False if shield is None else shield,
    )
    venv.reset(seed=0)
    rng = np.random.default_rng(0 if hold else 1)
    actions = np.zeros((ARMS, 8))
    for k in range(TICKS):
        if hold is None:
            actions = 0.95 * actions + 0.15 * rng.normal(0.0, 1.0, (ARMS, 8))
        elif k % hold == 0:
            actions = rng.choice([-1.0, 1.0], (ARMS, 8))
        venv.step(actions)
    played = venv.unwrapped.played
    venv.close()
    kinds = Counter(f"DoF{b['abort_dof']} {b['abort_rule']}" for b in played if b["aborted"])
    return {
        "pattern": f"bang-bang every {hold} ticks" if hold else "smooth noise",
        "balls": len(played),
        "aborts": sum(kinds.values()),
        "abort_kinds": dict(kinds),
        "shielded_share": round(float(np.mean([b["shield_ticks"] > 0 for b in played])), 3),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--launches", type=Path, required=True)
    p.add_argument("--out", type=Path, required=True)
    args = p.parse_args()
    start = time.process_time()
    rows = []
    for shield in SHIELDS:
        for hold in (*HOLDS, None):
            row = (
                {"lookahead_s": None, "guard_deg": None}
                if shield is None
                else {
                    "lookahead_s": shield.lookahead_s,
                    "guard_deg": shield.guard_deg,
                }
            )
            rows.append(row | play(args.launches, shield, hold))
            print(json.dumps(rows[-1]), flush=True)
    result = {
        "command": "python docs/results/returns/ppo/ball_estimate/probes/shield_stress.py "
        f"--launches {args.launches.name} --out {args.out}",
        "arms": ARMS,
        "ticks": TICKS,
        "cpu_s": round(time.process_time() - start, 1),
        "runs": rows,
    }
    args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
