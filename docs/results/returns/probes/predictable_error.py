"""Can the planner's error at the hit be predicted from what it knows at ``t_plan``? (ninth pass)

For every planned ball of ``RECORDS`` (a run's ``balls.json`` over ``FOLDER``'s flights): the ball
predicted from the filter's state at ``t_plan`` (``filter_estimate``, ``ShotModels.predict``) against
the world's ball at the record's hit time, ``d = x_true - x_pred`` (m, recordings' frame), and the
features the planner has at ``t_plan``: the launcher, the filter's state (position, velocity, spin),
the predicted bounce (time, point, velocity in and out) and the predicted hit (position, time).

Models of ``d`` are fitted on the balls of ``DIR`` only and judged on ``HELD`` and ``OTHER``:
none; the mean; the mean per launcher; ridge regressions ``d ≈ W φ + b`` of standardized features
(the penalty by leave-one-out on DIR); a GP (ARD RBF + white noise, sklearn). For each: the median
and p90 of ``|d - d̂|`` and of what matters for a miss, the residual in the blade's plane at the
planned hit. A displacement ``e`` of the ball meets the moving face ``δt = -(e·n)/(v_r·n)`` later
(``v_r`` the ball's velocity relative to the racket, ``n`` the face's normal), at
``P e = e - v_r (e·n)/(v_r·n)`` in the face's plane (the oblique projection along ``v_r``); the ball
is met ``|l + P e|`` from the blade's centre, ``l`` the planned contact point's lever
(``kinematics.blade_lever``; the blade's radius is 0.076 m). Also printed: that distance for the
balls the racket passed, raw and corrected.

Run from the repository root (PYTHONPATH=.):
    python docs/results/returns/probes/predictable_error.py FOLDER RECORDS DIR HELD OTHER \
        > predictable_error.json
"""

import json
import math
import sys
import warnings
from pathlib import Path

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

from pamarm.control.params import load_control_config
from pamarm.robot import kinematics
from pamarm.world.fit import load_model
from pamarm.world.launcher import handover_reach
from pamarm.world.launches import filter_estimate, recorded_balls
from pamarm.world.returner import ShotModels, load_return_config

warnings.simplefilter("ignore", ConvergenceWarning)  # the GP's length scales at their bounds
folder, records = Path(sys.argv[1]), {r["ball"]: r for r in json.loads(Path(sys.argv[2]).read_text())}
sets = {
    name: {str(f.relative_to(p)) for f in Path(p).glob("*/*.json")}
    for name, p in zip(("DIR", "HELD", "OTHER"), sys.argv[3:6], strict=True)
}
model, task = load_model(None), load_return_config()
models = ShotModels(model.config)
geometry = models.geometry(load_control_config(None).stroke)
balls, _ = recorded_balls(folder, model, handover_reach(model.config), task.duration_s, seen_world=True)
estimate = filter_estimate(model, {b.name: b.name.split("/")[0] for b in balls})
RADIUS = model.config.racket.blade_radius

rows = []
for b in balls:
    rec = records[b.name]
    plan = rec["plan"]
    if not plan:
        continue
    t_hit = plan["t_hit_s"]
    state = estimate(b, task.t_plan_s)
    pred = models.predict(state, task.t_plan_s, t_hit - task.t_plan_s + 0.004, 0.002)
    k = int(np.argmin(np.abs(pred.t - t_hit)))
    j = int(np.argmin(np.abs(b.t - t_hit)))
    x_pred = models.to_world(pred.position[k])
    d = b.states[j, :3] - x_pred
    up = np.flatnonzero((pred.velocity[1:, 2] > 0.0) & (pred.velocity[:-1, 2] <= 0.0))
    i_b = int(up[0]) if up.size else k
    v_in = models.to_world(pred.velocity[i_b], point=False)
    v_out = models.to_world(pred.velocity[min(i_b + 1, k)], point=False)
    x_b = models.to_world(pred.position[i_b])
    q = np.deg2rad(plan["q_deg"])
    n = kinematics.face_normal(q, geometry.tilt)  # arm's frame
    lever = kinematics.blade_lever(q, plan["contact_m"], geometry.tilt)
    v_rel = pred.velocity[k] - np.asarray(plan["racket_velocity_mps"])
    name = b.name
    rows.append(
        {
            "ball": name,
            "set": next((s for s, m in sets.items() if name in m), "none"),
            "launcher": name.split("/")[0],
            "returned": rec["returned"],
            "hit": rec["hit"],
            "closest_m": rec["closest_m"],
            "contact_m": plan["contact_m"],
            "d": d,
            "features": {
                "pos_3": float(name.startswith("ball_gun_pos_3")),
                "x0": state[0],
                "y0": state[1],
                "z0": state[2],
                "vx0": state[3],
                "vy0": state[4],
                "vz0": state[5],
                "wx0": state[6],
                "wy0": state[7],
                "wz0": state[8],
                "t_bounce": float(pred.t[i_b]),
                "xb": x_b[0],
                "yb": x_b[1],
                "vx_in": v_in[0],
                "vy_in": v_in[1],
                "vz_in": v_in[2],
                "vx_out": v_out[0],
                "vy_out": v_out[1],
                "vz_out": v_out[2],
                "x_hit": x_pred[0],
                "y_hit": x_pred[1],
                "z_hit": x_pred[2],
                "t_hit": t_hit,
                "dt_after_bounce": t_hit - float(pred.t[i_b]),
            },
            "geometry": (models.rotation, n, lever, v_rel),
        }
    )

FEATURES = {
    "launcher": ["pos_3"],
    "bounce": ["pos_3", "vy_in", "vz_in", "vx_in", "wx0", "dt_after_bounce"],
    "state": ["pos_3", "x0", "y0", "z0", "vx0", "vy0", "vz0", "wx0", "wy0", "wz0"],
    "filter state": ["x0", "y0", "z0", "vx0", "vy0", "vz0", "wx0", "wy0", "wz0"],
    "hit": ["pos_3", "x_hit", "y_hit", "z_hit", "t_hit", "dt_after_bounce"],
    "all": list(rows[0]["features"]),
}


def design(rs: list[dict], names: list[str]) -> np.ndarray:
    return np.array([[r["features"][f] for f in names] for r in rs], float)


def ridge(x: np.ndarray, y: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Standardize x (n, p), solve (Z'Z + lam I) W = Z'(y - ȳ): returns (mu, sd, W, ȳ) packed."""
    mu, sd = x.mean(0), x.std(0) + 1e-12
    z = (x - mu) / sd
    w = np.linalg.solve(z.T @ z + lam * np.eye(z.shape[1]), z.T @ (y - y.mean(0)))
    return mu, sd, w, y.mean(0)


def ridge_predict(fit, x: np.ndarray) -> np.ndarray:
    mu, sd, w, ybar = fit
    return (x - mu) / sd @ w + ybar


def loo_ridge(x: np.ndarray, y: np.ndarray) -> float:
    """The penalty with the least leave-one-out squared error on the training set."""
    best, best_err = None, math.inf
    for lam in 10.0 ** np.arange(-2, 4.01, 0.25):
        err = 0.0
        for i in range(len(y)):
            keep = np.arange(len(y)) != i
            err += float(np.sum((ridge_predict(ridge(x[keep], y[keep], lam), x[i : i + 1]) - y[i]) ** 2))
        if err < best_err:
            best, best_err = lam, err
    return best


train = [r for r in rows if r["set"] == "DIR"]
y_train = np.array([r["d"] for r in train])
predictors = {
    "none": lambda rs: np.zeros((len(rs), 3)),
    "mean": lambda rs: np.tile(y_train.mean(0), (len(rs), 1)),
}
by_launcher = {
    lau: y_train[[r["launcher"] == lau for r in train]].mean(0) for lau in {r["launcher"] for r in train}
}
predictors["mean per launcher"] = lambda rs: np.array([by_launcher[r["launcher"]] for r in rs])
lambdas = {}
for key, names in FEATURES.items():
    if key == "launcher":
        continue
    lam = loo_ridge(design(train, names), y_train)
    lambdas[key] = lam
    fit = ridge(design(train, names), y_train, lam)
    predictors[f"ridge {key}"] = lambda rs, fit=fit, names=names: ridge_predict(fit, design(rs, names))
for key in ("bounce", "all"):
    names = FEATURES[key]
    x = design(train, names)
    mu, sd = x.mean(0), x.std(0) + 1e-12
    kernel = ConstantKernel(1e-3) * RBF(np.ones(len(names)) * 3.0, (0.1, 1e3)) + WhiteKernel(1e-3)
    gps = [
        GaussianProcessRegressor(kernel, normalize_y=True, random_state=0, n_restarts_optimizer=2).fit(
            (x - mu) / sd, y_train[:, c]
        )
        for c in range(3)
    ]
    predictors[f"gp {key}"] = lambda rs, gps=gps, names=names, mu=mu, sd=sd: np.stack(
        [g.predict((design(rs, names) - mu) / sd) for g in gps], axis=1
    )


def in_plane(r: dict, e: np.ndarray) -> tuple[float, float, float]:
    """|e| projected orthogonally onto the face, obliquely along the relative velocity, and the
    distance of the ball from the blade's centre at contact, |l + P e| (m)."""
    rotation, n, lever, v_rel = r["geometry"]
    e = e @ rotation  # recordings' frame to the arm's (ShotModels.to_arm of a vector)
    ortho = e - (e @ n) * n
    oblique = e - v_rel * (e @ n) / (v_rel @ n)
    return (
        float(np.linalg.norm(ortho)),
        float(np.linalg.norm(oblique)),
        float(np.linalg.norm(lever + oblique)),
    )


def quantiles(x: np.ndarray) -> dict:
    return {"median": round(float(np.median(x)), 4), "p90": round(float(np.quantile(x, 0.9)), 4)}


passed = [r for r in rows if not r["hit"] and r["closest_m"] < 0.12]
out = {
    "records": sys.argv[2],
    "folder": str(folder),
    "balls": {s: sum(r["set"] == s for r in rows) for s in ("DIR", "HELD", "OTHER")},
    "train": "DIR",
    "ridge_lambda_loo": lambdas,
    "features": FEATURES,
    "mean_error_dir_m": y_train.mean(0).round(4).tolist(),
    "mean_error_per_launcher_dir_m": {k: v.round(4).tolist() for k, v in sorted(by_launcher.items())},
    "models": {},
    "passed_balls": {},
}
for key, predict in predictors.items():
    entry = {}
    for s in ("DIR", "HELD", "OTHER", "HELD+OTHER"):
        rs = [r for r in rows if r["set"] in s.split("+")]
        e = np.array([r["d"] for r in rs]) - predict(rs)
        planes = np.array([in_plane(r, x) for r, x in zip(rs, e, strict=True)])
        entry[s] = {
            "n": len(rs),
            "error_3d_m": quantiles(np.linalg.norm(e, axis=1)),
            "in_plane_m": quantiles(planes[:, 0]),
            "in_plane_along_relative_velocity_m": quantiles(planes[:, 1]),
            "from_blade_centre_m": quantiles(planes[:, 2]),
            "off_blade": int((planes[:, 2] > RADIUS).sum()),
            "mean_residual_m": e.mean(0).round(4).tolist(),
        }
    out["models"][key] = entry
    e = np.array([r["d"] for r in passed]) - predict(passed)
    out["passed_balls"][key] = {
        r["ball"]: {
            "set": r["set"],
            "closest_m": round(r["closest_m"], 4),
            "contact_m": r["contact_m"],
            "from_blade_centre_m": round(in_plane(r, x)[2], 4),
            "in_plane_along_relative_velocity_m": round(in_plane(r, x)[1], 4),
        }
        for r, x in zip(passed, e, strict=True)
    }
# how well the geometry explains the misses: |l + P d| against closest_m, hit or not
raw = np.array([in_plane(r, r["d"])[2] for r in rows])
closest = np.array([r["closest_m"] for r in rows])
hit = np.array([r["hit"] for r in rows])
out["geometry_check"] = {
    "corr_from_blade_centre_vs_closest": round(float(np.corrcoef(raw, closest)[0, 1]), 3),
    "from_blade_centre_m_hit": quantiles(raw[hit]),
    "from_blade_centre_m_not_hit": quantiles(raw[~hit]),
    "hit_with_from_blade_centre_over_radius": int((raw[hit] > RADIUS).sum()),
    "not_hit_with_from_blade_centre_under_radius": int((raw[~hit] <= RADIUS).sum()),
}
print(json.dumps(out, indent=1))
