"""ILC (30 trials) on twins I... under θ_man and under θ_opt of
docs/results/rl/theta_opt (BO on the default arm).

A probe of docs/adapt.md, run from the repository root (PYTHONPATH=.):
    python docs/results/adapt/probes/theta_opt.py 0 2 3 4 5 7 > theta_opt.log
"""

import json
import sys

import numpy as np

from pamarm.control.params import load_control_config
from pamarm.experiments.ilc import make_ilc_problem, sim_factory
from pamarm.learning.adapt import load_adapt_config, twin
from pamarm.learning.identification_config import load_identification_config
from pamarm.learning.ilc import learn_feedforward, rmse_matrix
from pamarm.robot.arm_config import load_arm_config

control = load_control_config()
with open("docs/results/rl/theta_opt/result.json") as file:
    thopt = np.array(json.load(file)["theta_opt"])
for idx in map(int, sys.argv[1:]):
    arm = twin(load_arm_config(), load_identification_config(), load_adapt_config().twins, idx)
    for name, th in [("man", control.manual.array()), ("opt", thopt)]:
        p = make_ilc_problem(control, arm, th, 30, idx)
        m = rmse_matrix(learn_feedforward(sim_factory(arm), p))
        s = m.sum(1)
        print(
            idx,
            name,
            "sum@1,5,10,30",
            np.round(s[[0, 4, 9, -1]], 2),
            "min",
            round(s.min(), 2),
            "last",
            np.round(m[-1], 2),
            flush=True,
        )
