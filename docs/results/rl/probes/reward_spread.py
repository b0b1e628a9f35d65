"""θ_man's normalized return and RMSE sum across 32 arms drawn within 10, 20, 40 % of the default arm,
with the default arm's reward scales and with each arm's own (reward_per_arm).

A probe of docs/results/rl/README.md, from the repository root (PYTHONPATH=.):
    python docs/results/rl/probes/reward_spread.py > docs/results/rl/probes/reward_spread.log
"""

import sys

import numpy as np

sys.path.insert(0, "benchmarks")
import rl

from pamarm.envs.policy import evaluate


def zero(obs):
    return np.zeros((obs.shape[0], 8), dtype=np.float32)


seeds = list(range(2000, 2032))
for frac in (0.1, 0.2, 0.4):
    from pamarm.envs.randomization import relative_boxes
    from pamarm.learning.identification_config import load_identification_config
    from pamarm.robot.arm_config import load_arm_config

    boxes = relative_boxes(load_arm_config(), load_identification_config().parameters, frac)
    for per in (False, True):
        ev = evaluate(
            zero, rl.RESIDUAL, seeds, arm_randomization=boxes, reward_per_arm=per, **rl.TRAIN_OPTIONS
        )
        r = ev.returns
        s = ev.rmse_deg.sum(1)
        print(
            f"width {frac} per_arm {per}: return median {np.median(r):.0f} p10 {np.percentile(r, 10):.0f}"
            f" p90 {np.percentile(r, 90):.0f} std {r.std():.0f} | rmse sum median {np.median(s):.1f}"
            f" p10 {np.percentile(s, 10):.1f} p90 {np.percentile(s, 90):.1f}",
            flush=True,
        )
