"""ILC (15 trials) on twins I... under θ_man and θ_man with one gain column scaled on every DoF:
the lowest RMSE sum.

A probe of docs/adapt.md, run from the repository root (PYTHONPATH=.):
    python docs/results/adapt/probes/theta_variants.py 0 2 3 > theta_variants.log
"""

import sys

import numpy as np

from pamarm.control.params import load_control_config
from pamarm.experiments.ilc import make_ilc_problem, sim_factory
from pamarm.learning.adapt import load_adapt_config, twin
from pamarm.learning.identification_config import load_identification_config
from pamarm.learning.ilc import learn_feedforward, rmse_matrix
from pamarm.robot.arm_config import load_arm_config

control = load_control_config()
man = control.manual.array()
names = ["kp", "kd", "ki", "kpos", "kvel", "kacc", "p0"]
cands = {"man": man}
for col, fs in [(0, (0.5, 2)), (1, (0.5, 2)), (2, (0, 3)), (4, (0.5, 1.5)), (5, (0, 2))]:
    for f in fs:
        th = man.copy()
        th[:, col] *= f
        cands[f"{names[col]}x{f}"] = th
for idx in map(int, sys.argv[1:]):
    arm = twin(load_arm_config(), load_identification_config(), load_adapt_config().twins, idx)
    for name, th in cands.items():
        p = make_ilc_problem(control, arm, th, 15, idx)
        m = rmse_matrix(learn_feedforward(sim_factory(arm), p))
        s = m.sum(1)
        print(
            idx,
            name,
            "sum@1,5,15",
            np.round(s[[0, 4, -1]], 2),
            "min",
            round(s.min(), 2),
            np.round(m[s.argmin()], 2),
            flush=True,
        )
