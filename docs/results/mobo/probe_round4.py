"""Round 4 of issue 36: why the searched front misses DoF4's velocity end (docs/results/mobo/).

Per seed of ``--seeds`` (the shipped run's DoF4 jobs, ``--jobs``): the trial of least velocity
error ``θ_v`` among the 60 and

* **rolled out**: ``θ_v`` with only ``kp`` scaled by each of :data:`KP_SCALES` (the other DoFs on
  ``θ_man``, noise seed ``derived_seed(seed, PROBE_STREAM)``), its ``(L_pos / r_pos, L_vel / r_vel)``;
* **what it would add**: the DoF's hypervolume ratio to Algorithm 1's 200 (its job in ``--jobs``)
  of the 60 trials, and of the 60 with the lowered-``kp`` rollouts (``KP_SCALES`` below 1) added;
* **as the search saw it**: the shipped optimizer told the job's first ``n`` trials (each of
  ``--at``), the velocity model's posterior (warped mean and standard deviation) and the qLogNEHVI
  value (log) along the line from that ``n``'s velocity-end trial to ``kp`` = 0.1 of its range
  (the other parameters fixed), beside the value at the point it asks.

    python docs/results/mobo/probe_round4.py --jobs JOBS --out probes_round4.json
"""

from __future__ import annotations

import argparse
import functools
import json
from pathlib import Path

import numpy as np
import screen_round4 as screen

from pamarm.control.batch import BatchRollout
from pamarm.learning.fronts import normalized_hypervolume
from pamarm.learning.gp import to_unit
from pamarm.learning.mobo import acquisition
from pamarm.learning.seeding import derived_seed
from pamarm.robot.sim import SimulatedArm

DOF = 3
KP_SCALES = (1.0, 0.8, 0.6, 0.45, 0.3)
PROBE_STREAM = 99
LINE_POINTS = 8


def velocity_end(rows: np.ndarray) -> int:
    """Index of the least finite velocity error of ``rows`` (n, 2)."""
    return int(np.argmin(np.where(np.isfinite(rows).all(axis=1), rows[:, 1], np.inf)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=Path, required=True, help="the shipped run's OUT/jobs")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 3])
    parser.add_argument("--at", type=int, nargs="+", default=[36, 50])
    parser.add_argument("--out", type=Path, required=True)
    args = parser.parse_args()
    s = screen.setting()
    ref = s.fronts[DOF]
    result: dict[str, object] = {"dof": DOF + 1, "kp_range": float(s.upper[DOF, 0]), "seeds": {}}
    with BatchRollout(functools.partial(SimulatedArm, None), s.reference, workers=1) as batch:
        for seed in args.seeds:
            with np.load(args.jobs / f"qlognehvi-dof{DOF + 1}-seed{seed}-n60.npz") as job:
                x, y = job["x"], job["y"]
            end = velocity_end(y)
            rolled = []
            for scale in KP_SCALES:
                theta = x[end].copy()
                theta[0] *= scale
                full = s.theta_manual.copy()
                full[DOF] = theta
                values, _ = screen.bench._evaluate(
                    batch, full, DOF, derived_seed(seed, PROBE_STREAM), s.weights
                )
                rolled.append(
                    {
                        "kp_unit": float(theta[0] / s.upper[DOF, 0]),
                        "p": float(values[0] / ref[0]),
                        "v": float(values[1] / ref[1]),
                    }
                )
            with np.load(args.jobs / f"alg1-dof{DOF + 1}-seed{seed}-n200.npz") as job:
                alg1_hv = normalized_hypervolume(job["y"], ref)
            added = np.array([[r["p"], r["v"]] for r in rolled[1:]]) * ref
            hv_ratio = {
                "trials_60": normalized_hypervolume(y, ref) / alg1_hv,
                "trials_60_and_lowered_kp": normalized_hypervolume(np.vstack([y, added]), ref) / alg1_hv,
            }
            seen = []
            for n in args.at:
                opt = screen.bench.make_method("qlognehvi", s, DOF, seed, 60)
                for k in range(n):
                    ok = bool(np.isfinite(y[k]).all())
                    opt.tell(x[k], y[k] if ok else None, failed=not ok)
                posteriors = opt.posteriors(n)
                acqf = acquisition(
                    posteriors,
                    mc_samples=opt.settings.mc_samples,
                    prune_samples=opt.settings.prune_samples,
                    seed=derived_seed(opt.seed, n, 3),
                    loss_units=opt.loss_units(n),
                )
                start = to_unit(x[velocity_end(y[:n])][None], opt.bounds)[0]
                line = np.repeat(start[None], LINE_POINTS, 0)
                line[:, 0] = np.linspace(start[0], 0.1, LINE_POINTS)
                mean, variance = posteriors[1].mean_and_variance(line)
                asked = to_unit(opt.ask()[None], opt.bounds)
                seen.append(
                    {
                        "n": n,
                        "kp_unit": line[:, 0].round(3).tolist(),
                        "velocity_mean_z": np.round(mean, 3).tolist(),
                        "velocity_sd_z": np.round(np.sqrt(variance), 3).tolist(),
                        "log_qnehvi": np.round(acqf(line), 2).tolist(),
                        "log_qnehvi_at_ask": float(np.round(acqf(asked)[0], 2)),
                        "ask_kp_unit": float(asked[0, 0].round(3)),
                    }
                )
            result["seeds"][str(seed)] = {
                "velocity_end_trial": end,
                "hv_over_alg1_200": hv_ratio,
                "kp_line_rolled_out": rolled,
                "model_along_kp_line": seen,
            }
            print(seed, rolled, flush=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n")


if __name__ == "__main__":
    main()
