"""Why each missed ball of a ``return-balls`` run was missed.

For every ball of ``RECORDS`` (a run's ``balls.json``) that was not returned: the prediction's error
at the planned hit (the filter's state at ``t_plan`` through the packaged model against the true
ball, as ``prediction_error.py``), how far the prediction there moved by ``LOOK`` s (the tracker
seeing the world's ball after the handover), the plan's demand and contact point, the joint nearest
``limit_deg`` and the fastest joint against ``speed_limit_degps`` at the hit, the racket speed
planned and reached, the rehearsals on the model, and the record's outcome.

Run from the repository root (PYTHONPATH=.):
    python docs/results/returns/probes/misses.py FOLDER RECORDS > misses.log
"""

import json
import sys
from pathlib import Path

import numpy as np

from pamarm.control.params import load_control_config
from pamarm.world.fit import load_model
from pamarm.world.launcher import handover_reach
from pamarm.world.launches import filter_estimate, recorded_balls
from pamarm.world.returner import ShotModels, load_return_config

LOOK = 0.5  # s: the second look measured in the sixth pass (replan_s)
folder, records = Path(sys.argv[1]), {r["ball"]: r for r in json.loads(Path(sys.argv[2]).read_text())}
model, task, stroke = load_model(None), load_return_config(), load_control_config().stroke
models = ShotModels(model.config)
reach = handover_reach(model.config)
balls, _ = recorded_balls(folder, model, reach, task.duration_s, seen_world=True)
estimate = filter_estimate(model, {b.name: b.name.split("/")[0] for b in balls})
for b in balls:
    r = records[b.name]
    if r["returned"]:
        continue
    plan = r["plan"]
    print(
        f"{b.name}: hits {r['racket_hits']}, closest {r['closest_m']:.3f} m, "
        f"landing error {r['landing_error_m']}"
    )
    if not plan:
        print(f"  no plan: {r['plan_reason']}")
        continue
    t_hit = plan["t_hit_s"]
    j = int(np.argmin(np.abs(b.t - t_hit)))
    first = models.position_at(estimate(b, task.t_plan_s), task.t_plan_s, t_hit, task.prediction_step_s)
    err = float(np.linalg.norm(models.to_world(first) - b.states[j, :3]))
    later = models.position_at(estimate(b, LOOK), LOOK, t_hit, task.prediction_step_s)
    moved = float(np.linalg.norm(later - first))
    q, dq = np.abs(plan["q_deg"]), np.abs(plan["dq_degps"])
    room = stroke.limit_deg - q
    speed = dq / np.array(stroke.speed_limit_degps)
    print(
        f"  hit {t_hit:.3f} s, contact {plan['contact_m']}, demand {plan['demand']:.2f}; "
        f"prediction error at the hit {err:.3f} m, moved by {LOOK} s {moved:.3f} m; "
        f"nearest the limit DoF{np.argmin(room) + 1} "
        f"({room.min():.1f} deg of room), fastest DoF{np.argmax(speed) + 1} ({speed.max():.2f} of its peak); "
        f"racket {r['racket_speed_needed_mps']:.2f} planned / {r['racket_speed_reached_mps']:.2f} m/s reached"
    )
    rh = r["rehearsals"]
    print(
        f"  rehearsals on the model: {len(rh)}, "
        f"returned the predicted ball {sum(x['returned'] for x in rh)}, "
        f"hit {sum(x['hit'] for x in rh)}; replanned {r.get('replanned')}"
    )
