"""ILC from zero under θ_man on twin I for ITERS trials, then where
 the last feedforward's error and saturation fall in time.

A probe of docs/adapt.md, run from the repository root (PYTHONPATH=.):
    python docs/results/adapt/probes/saturation.py 0 12 > saturation.log
"""

import sys
import time

import numpy as np

from pamarm.control.params import load_control_config
from pamarm.experiments.ilc import make_ilc_problem, sim_factory
from pamarm.learning.adapt import load_adapt_config, twin
from pamarm.learning.identification_config import load_identification_config
from pamarm.learning.ilc import feedforward_rollout, learn_feedforward, rmse_matrix
from pamarm.robot.arm_config import load_arm_config

idx = int(sys.argv[1])
iters = int(sys.argv[2])
control = load_control_config()
arm = twin(load_arm_config(), load_identification_config(), load_adapt_config().twins, idx)
theta = control.manual.array()
t0 = time.time()
p = make_ilc_problem(control, arm, theta, iters, idx)
trials = learn_feedforward(sim_factory(arm), p)
m = rmse_matrix(trials)
print("wall", time.time() - t0)
for i, r in enumerate(m):
    print(i, np.round(r, 2), round(r.sum(), 2))

tr = feedforward_rollout(sim_factory(arm)(), p, trials[-1].feedforward, 99)
e = np.rad2deg(tr.q_des - tr.q)
t = tr.t
for lo, hi in [(0, 1), (1, 3), (3, 3.2), (3.2, 3.5), (3.5, 4), (4, 4.8), (4.8, 5.01)]:
    w = (t >= lo) & (t < hi)
    print(
        f"{lo}-{hi}: msq contrib",
        np.round((e[w] ** 2).sum(0) / len(t), 2),
        "sat frac",
        np.round((np.abs(tr.u_raw[w]) >= 1).mean(0), 2),
    )
print("total rmse", np.round(np.sqrt((e**2).mean(0)), 2))
print(
    "q range deg",
    np.round(np.rad2deg(np.ptp(tr.q, 0)), 1),
    "qdes",
    np.round(np.rad2deg(np.ptp(tr.q_des, 0)), 1),
)
