"""ILC from zero under θ_man on twin I (the twin itself, no fit),
variants of control.toml's [ilc]: RMSE sum after 5, 10, 20 and ITERS trials.

A probe of docs/adapt.md, run from the repository root (PYTHONPATH=.):
    python docs/results/adapt/probes/ilc_variants.py 0 30 > ilc_variants.log
"""

import dataclasses as dc
import sys

import numpy as np

from pamarm.control.params import load_control_config
from pamarm.experiments.ilc import make_ilc_problem, sim_factory
from pamarm.learning.adapt import load_adapt_config, twin
from pamarm.learning.identification_config import load_identification_config
from pamarm.learning.ilc import learn_feedforward, rmse_matrix
from pamarm.robot.arm_config import load_arm_config

idx = int(sys.argv[1])
iters = int(sys.argv[2])
control0 = load_control_config()
arm = twin(load_arm_config(), load_identification_config(), load_adapt_config().twins, idx)
ilc = control0.ilc
variants = {
    "default": {},
    "lr1": dict(learning_rate=(1.0,) * 4),
    "excess0": dict(excess_penalty=0.0),
    "excess2": dict(excess_penalty=2.0),
    "cutoff2x": dict(cutoff_hz=tuple(2 * c for c in ilc.cutoff_hz)),
    "lead+0.04": dict(lead_s=tuple(lead + 0.04 for lead in ilc.lead_s)),
    "lead-0.03": dict(lead_s=tuple(max(0.01, lead - 0.03) for lead in ilc.lead_s)),
}
for name, kw in variants.items():
    control = dc.replace(control0, ilc=dc.replace(ilc, **kw))
    p = make_ilc_problem(control, arm, control.manual.array(), iters, idx)
    m = rmse_matrix(learn_feedforward(sim_factory(arm), p))
    s = m.sum(1)
    print(
        name,
        "sum@5,10,20,last",
        np.round(s[[4, 9, 19, -1]], 2),
        "min",
        round(s.min(), 2),
        "last",
        np.round(m[-1], 2),
        flush=True,
    )
