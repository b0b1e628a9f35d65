"""Issue 33: fold J of ``ball-fit``'s 5 folds judged with constants fitted on its training flights only.

The constants are fitted on every third training flight from the packaged defaults (as
``docs/results/ball/start.toml`` was made), the launcher priors on all training flights; the held-out
flights' crossing errors of y = -0.2 m from 0.2 s and 0.75 s (estimator ``auto``) are saved.

    for J in 0 1 2 3 4; do python docs/results/ball/held-out-constants/check.py $J; done
"""

from __future__ import annotations

import sys

import numpy as np

from pamarm.experiments.ball_fit import default_launches
from pamarm.world import ball
from pamarm.world import fit as fitting
from pamarm.world.config import load_table_tennis_config
from pamarm.world.recordings import load_flights

base = load_table_tennis_config()
flights, _ = load_flights([default_launches()], base.recording)
fold = fitting.folds(flights, 5, 0)
j = int(sys.argv[1])
train = [f for f, k in zip(flights, fold, strict=True) if k != j]
test = [f for f, k in zip(flights, fold, strict=True) if k == j]
sub = train[::3]
theta = fitting.theta_of(base)
theta[[key for _, key, *_ in fitting.FITTED].index("top_z")] = fitting.table_guess(sub, base)
start = fitting.with_theta(base, theta)
p0 = ball.physics_params(start)
result = fitting.fit(sub, start, states0=np.array([fitting.prefit_state(f, p0) for f in sub]), max_nfev=12)
constants = dict(
    zip([f"{s}.{k}" for s, k, *_ in fitting.FITTED], fitting.theta_of(result.config), strict=True)
)
print(
    f"fit on {len(sub)} training flights of fold {j}", constants, f"resid med {1000 * result.median_m:.2f} mm"
)
scale = result.config.recording.time_scale / base.recording.time_scale
train = [fitting.rescaled(f, scale) for f in train]
test = [fitting.rescaled(f, scale) for f in test]
p = ball.physics_params(result.config)
states = np.array([fitting.refine_state(f, p, fitting.prefit_state(f, p), max_nfev=60)[0] for f in train])
priors = fitting.launcher_priors(train, states)
for observe in (0.2, 0.75):
    preds = [fitting.predict_crossing(f, result.config, priors[f.launcher], observe, -0.2) for f in test]
    e = fitting.crossing_errors(preds)
    med, p90 = 100 * np.median(e), 100 * np.percentile(e, 90)
    print(f"fold {j} held out, T={observe}: n {len(e)} median {med:.2f} cm p90 {p90:.2f} cm")
    np.save(f"clean_{j}_{observe:g}.npy", e)
