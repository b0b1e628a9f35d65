"""Learn the planner's prediction shift (``pamarm.world.prediction_shift``) from one run's balls.

``RECORDS`` is a ``return-balls`` run's ``balls.json`` over ``FOLDER``'s recorded flights, run without
a shift (the ninth pass: DIR's 52, the seventh pass's ``balls.json``). Per planned ball the filter's
state at ``t_plan`` and the prediction's error at the record's hit (``hit_errors``); the packaged
shift, their mean (``mean_shift``), and the ridge fit with the leave-one-out penalty (``fit_shift``,
measured, not packaged); prints one JSON object: the balls it took, each shift, and the lines of
``returns.toml`` that hold it.

Run from the repository root (PYTHONPATH=.):
    python docs/results/returns/probes/learn_prediction_shift.py FOLDER RECORDS > prediction_shift.json
"""

import json
import sys
from pathlib import Path

import numpy as np

from pamarm.world.fit import load_model
from pamarm.world.launcher import handover_reach
from pamarm.world.launches import filter_estimate, recorded_balls
from pamarm.world.prediction_shift import fit_shift, hit_errors, mean_shift
from pamarm.world.returner import ShotModels, load_return_config

folder, records = Path(sys.argv[1]), {r["ball"]: r for r in json.loads(Path(sys.argv[2]).read_text())}
model, task = load_model(None), load_return_config()
balls, _ = recorded_balls(folder, model, handover_reach(model.config), task.duration_s, seen_world=True)
estimate = filter_estimate(model, {b.name: b.name.split("/")[0] for b in balls})
names, states, errors = hit_errors(balls, records, ShotModels(model.config), estimate, task)
shift, penalty = fit_shift(states, errors)
mean = mean_shift(errors)


def lines(s) -> dict:
    offset = [round(float(v), 6) for v in s.offset]
    gain = [round(float(v), 6) for v in s.gain.ravel()]
    residual = errors - np.array([s(x) for x in states])
    return {
        "residual_m_median_in_sample": float(np.median(np.linalg.norm(residual, axis=1))),
        "prediction_shift_m": offset,
        "prediction_shift_gain": gain,
        "toml": [f"prediction_shift_m = {offset}", f"prediction_shift_gain = {gain}"],
    }


print(
    json.dumps(
        {
            "folder": str(folder),
            "records": sys.argv[2],
            "balls": len(names),
            "error_m_median": float(np.median(np.linalg.norm(errors, axis=1))),
            "mean (packaged)": lines(mean),
            "ridge": {"penalty": penalty, **lines(shift)},
        },
        indent=1,
    )
)
