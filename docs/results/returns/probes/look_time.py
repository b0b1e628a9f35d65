"""The ball predicted at the planned hit from the filter's state at each look time, against the true
(replayed) ball there, per planned ball of a ``return-balls`` run: what a second look at ``replan_s``
sees (from a state after the predicted bounce through ``ShotModels.after_bounce``, before it through
the unshifted models), and the time it leaves before the hit.

Run from the repository root (PYTHONPATH=.):
    python docs/results/returns/probes/look_time.py FOLDER RECORDS > look_time.json
"""

import json
import sys
from pathlib import Path

import numpy as np

from pamarm.world.fit import load_model
from pamarm.world.launcher import handover_reach
from pamarm.world.launches import filter_estimate, recorded_balls
from pamarm.world.returner import ShotModels, load_return_config

folder = Path(sys.argv[1])
recs = {r["ball"]: r for r in json.loads(Path(sys.argv[2]).read_text())}
TIMES = (0.3, 0.65, 0.7, 0.75, 0.8)
model, task = load_model(None), load_return_config()
models = ShotModels(model.config)
seen = models.after_bounce()
balls, _ = recorded_balls(folder, model, handover_reach(model.config), task.duration_s, seen_world=True)
est = filter_estimate(model, {b.name: b.name.split("/")[0] for b in balls})
err = {t: [] for t in TIMES}
left = {t: [] for t in TIMES}
per = {}
for b in balls:
    plan = recs[b.name]["plan"]
    if not plan:
        continue
    t_hit = plan["t_hit_s"]
    true = models.to_arm(b.states[int(np.argmin(np.abs(b.t - t_hit))), :3])
    s0 = est(b, 0.3)
    tb = models.bounce_time(s0, 0.3, 1.3)
    per[b.name] = {}
    for t in TIMES:
        m = seen if t > tb else models.shifted(None)
        e = float(np.linalg.norm(m.position_at(est(b, t), t, t_hit, task.prediction_step_s) - true))
        err[t].append(e)
        left[t].append(t_hit - t)
        per[b.name][t] = e
out = {
    str(t): {
        "median_m": float(np.median(err[t])),
        "p90_m": float(np.percentile(err[t], 90)),
        "max_m": float(np.max(err[t])),
        "over_0.05": int(np.sum(np.array(err[t]) > 0.05)),
        "time_left_min_s": float(np.min(left[t])),
        "time_left_median_s": float(np.median(left[t])),
    }
    for t in TIMES
}
print(json.dumps({"n": len(per), "by_look_time_s": out}, indent=1))
