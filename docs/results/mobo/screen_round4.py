"""Round 4 of issue 36's levers: screening variants of the shipped qLogNEHVI search (docs/results/mobo/).

Around ``benchmarks/mobo.py``'s ``run_job``, ``make_method``, ``scalarized_best`` and ``rmse_of``:
per (DoF, seed), seeds 0-9, one 60-rollout run of the search ``pamarm tune --objectives`` builds
(``[pareto]``), changed by the variant from its first changed trial on; the trials before it are
told from the shipped run's cached jobs (``ask`` is a pure function of the told trials, so the
variant ``shipped`` reproduces them bit for bit). Judged against the cached Algorithm 1 jobs (200
rollouts) of the same seeds: per seed the hypervolume ratio, ``θ_opt``'s RMSE ratio and the front's
ends (least ``L_pos / r_pos`` and ``L_vel / r_vel``); medians over the seeds.

    python docs/results/mobo/screen_round4.py --jobs JOBS --out OUT VARIANT [VARIANT ...]

``JOBS`` holds the shipped run's ``alg1-*-n200.npz`` and ``qlognehvi-*-n60.npz``; ``OUT/VARIANT.json``
per variant, ``OUT/jobs/`` its trials. Variants: the names of :data:`PATTERNS` (which optimizer
proposes each of the 24 exploitation trials: ``ws`` the weighted sum's LogEI, 0 / 1 LogEI of
``L_pos`` / ``L_vel`` alone on that objective's own model, ``hvi`` qLogNEHVI), and ``warpqQ``
(every model's log warp with ``delta`` the ``Q``-quantile of the gaps ``y - min y`` instead of the
median, from trial 14 on; one per process: it replaces ``log_warp_scale``), and ``lsxF`` (every
model's lengthscale prior with its mode ``F`` times the shipped one, from trial 14 on; one per
process: it replaces ``gp_priors`` before the first fit).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3] / "benchmarks"))
import mobo as bench

import pamarm.learning.gp as gp_module
import pamarm.learning.mobo as mobo_module
from pamarm.control.batch import BatchRollout
from pamarm.control.params import load_control_config
from pamarm.learning.bo import _threads
from pamarm.learning.fronts import normalized_hypervolume, reference_point
from pamarm.learning.gp import from_unit
from pamarm.learning.losses import losses
from pamarm.learning.seeding import derived_seed
from pamarm.learning.tuning import EVALUATION_STREAM, Weights
from pamarm.robot.sim import SimulatedArm

SEEDS = range(10)
BUDGET = 60
PATTERNS = {
    "shipped": lambda j, n: "ws",
    "alt3": lambda j, n: ("ws", 0, 1)[j % 3],
    "every3": lambda j, n: "ws" if j % 3 != 2 else (0, 1)[(j // 3) % 2],
    "every4": lambda j, n: "ws" if j % 4 != 3 else (0, 1)[(j // 4) % 2],
    "last2": lambda j, n: "ws" if j < n - 2 else (0, 1)[j % 2],
    "last4": lambda j, n: "ws" if j < n - 4 else (0, 1)[j % 2],
    "last6": lambda j, n: "ws" if j < n - 6 else (0, 1)[j % 2],
    "last8": lambda j, n: "ws" if j < n - 8 else (0, 1)[j % 2],
    "alt-ws-pos": lambda j, n: ("ws", 0)[j % 2],
    "alt-ws-vel": lambda j, n: ("ws", 1)[j % 2],
    "every3-vel": lambda j, n: "ws" if j % 3 != 2 else 1,
    "last6-vel": lambda j, n: "ws" if j < n - 6 else 1,
    "vel-first6": lambda j, n: 1 if j < 6 else "ws",
    "every3-hvi": lambda j, n: "ws" if j % 3 != 2 else "hvi",
    "alt-ws-hvi": lambda j, n: ("ws", "hvi")[j % 2],
}
"""Exploitation trial ``j`` of ``n`` (24) -> its proposer (module docstring)."""


def patch_warp(q: float) -> None:
    """Every model's log warp (and the acquisition's map back to losses) with ``delta`` the
    ``q``-quantile of the gaps ``y - min y`` (shipped: the median, ``q`` = 0.5)."""

    def scale(y: np.ndarray) -> tuple[float, float]:
        y = np.asarray(y, dtype=np.float64)
        gap = y - y.min()
        return float(y.min()), next((float(d) for d in (np.quantile(gap, q), gap.mean()) if d > 0.0), 1.0)

    gp_module.log_warp_scale = scale
    mobo_module.log_warp_scale = scale


def patch_lengthscale_prior(factor: float) -> None:
    """Every model's lengthscale prior ``LogNormal(sqrt(2) + log(D)/2 + log(factor), sqrt(3))``:
    its mode (and median) ``factor`` times the shipped one (Hvarfner et al.'s)."""
    shipped = gp_module.gp_priors

    def priors(dim: int):  # type: ignore[no-untyped-def]
        lengthscale, signal, noise = shipped(dim)
        loc = lengthscale.base_dist.loc + math.log(factor)
        return type(lengthscale)(loc, lengthscale.base_dist.scale), signal, noise

    gp_module.gp_priors = priors


def setting() -> bench.Setting:
    """The benchmark's setting (``benchmarks/mobo.py``'s ``main``)."""
    cfg = load_control_config()
    lower, upper = cfg.bounds.arrays()
    reference = cfg.hitting.reference(SimulatedArm().dt)
    with BatchRollout(functools.partial(SimulatedArm, None), reference, workers=1) as batch:
        (trace,) = batch.run(cfg.manual.array()[None], [derived_seed(0, EVALUATION_STREAM)])
    manual = losses(trace)
    refs = {d: reference_point(manual, d, bench.OBJECTIVES, cfg.pareto.reference_factor) for d in range(4)}
    return bench.Setting(
        cfg.manual.array(), lower, upper, Weights.of(cfg.weights), reference, refs, cfg.pareto
    )


def variant_optimizer(variant: str, s: bench.Setting, dof: int, seed: int):  # type: ignore[no-untyped-def]
    """``(optimizer, first changed trial)`` of ``variant`` for (``dof``, ``seed``)."""
    opt = bench.make_method("qlognehvi", s, dof, seed, BUDGET)
    if variant.startswith(("warpq", "lsx")):
        return opt, opt.settings.n_initial
    pattern, shipped_ask, n_exploit = PATTERNS[variant], opt.ask, BUDGET - opt.exploit_from

    def ask() -> np.ndarray:
        n = len(opt.models[0].y)
        if n < opt.exploit_from:
            return shipped_ask()
        who = pattern(n - opt.exploit_from, n_exploit)
        if who == "ws":
            return opt.scalarized.ask()
        if who == "hvi":
            with _threads(opt.settings.num_threads):
                return from_unit(opt._model_point(n), opt.bounds)
        return opt.models[who].ask()

    opt.ask = ask
    return opt, opt.exploit_from


def job(variant: str, s: bench.Setting, dof: int, seed: int, jobs: Path, out: Path, make=None):  # type: ignore[no-untyped-def]
    """``(points (60, 7), objectives (60, 2))`` of one variant's run, cached in ``out/jobs``;
    ``make(variant, s, dof, seed) -> (optimizer, first changed trial)`` (default
    :func:`variant_optimizer`)."""
    path = out / "jobs" / f"{variant}-dof{dof + 1}-seed{seed}.npz"
    if path.exists():
        with np.load(path) as cached:
            return cached["x"], cached["y"]
    opt, start = (variant_optimizer if make is None else make)(variant, s, dof, seed)
    with np.load(jobs / f"qlognehvi-dof{dof + 1}-seed{seed}-n{BUDGET}.npz") as shipped:
        told_x, told_y = shipped["x"], shipped["y"]
    points, rows = np.full((BUDGET, 7), np.nan), np.full((BUDGET, 2), np.nan)
    with BatchRollout(functools.partial(SimulatedArm, None), s.reference, workers=1) as batch:
        for k in range(BUDGET):
            if k < start:
                x, y = told_x[k], (told_y[k] if np.isfinite(told_y[k]).all() else None)
            else:
                x = opt.ask()
                full = s.theta_manual.copy()
                full[dof] = x
                y, _ = bench._evaluate(batch, full, dof, derived_seed(seed, k), s.weights)
            opt.tell(x, y, failed=y is None)
            points[k] = x
            if y is not None:
                rows[k] = y
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, x=points, y=rows)
    return points, rows


def screen(variant: str, s: bench.Setting, jobs: Path, out: Path, make=None) -> dict:  # type: ignore[no-untyped-def, type-arg]
    """One variant's 40 jobs (:func:`job`) judged against Algorithm 1's: ``OUT/VARIANT.json``'s record."""
    alg1_rmse_path = out / "alg1_rmse.json"
    alg1_rmse = json.loads(alg1_rmse_path.read_text()) if alg1_rmse_path.exists() else {}
    wall, cpu = time.perf_counter(), time.process_time()
    result = {"variant": variant, "seeds": list(SEEDS), "per_dof": {}}
    for dof in range(4):
        ref = s.fronts[dof]
        rec: dict[str, list[float]] = {
            k: [] for k in ("hv", "rmse", "p_end", "v_end", "alg1_p_end", "alg1_v_end")
        }
        for seed in SEEDS:
            x, y = job(variant, s, dof, seed, jobs, out, make)
            ax, ay = bench.run_job(("alg1", dof, seed, 200), s, jobs.parent)
            key = f"{dof}-{seed}"
            if key not in alg1_rmse:
                alg1_rmse[key] = bench.rmse_of(bench.scalarized_best(ax, ay, 200, s.weights), dof, s)
                alg1_rmse_path.write_text(json.dumps(alg1_rmse))
            best = bench.scalarized_best(x, y, BUDGET, s.weights)
            rec["hv"].append(normalized_hypervolume(y, ref) / normalized_hypervolume(ay, ref))
            rec["rmse"].append(bench.rmse_of(best, dof, s) / alg1_rmse[key])
            for name, rows in (("", y), ("alg1_", ay)):
                ok = rows[np.isfinite(rows).all(axis=1)]
                rec[f"{name}p_end"].append(float(ok[:, 0].min() / ref[0]))
                rec[f"{name}v_end"].append(float(ok[:, 1].min() / ref[1]))
        summary = {k: [round(float(v), 4) for v in values] for k, values in rec.items()}
        summary.update(
            {f"{k}_median": round(float(np.median(rec[k])), 4) for k in ("hv", "rmse", "p_end", "v_end")}
        )
        result["per_dof"][f"DoF{dof + 1}"] = summary
    result["wall_s"] = round(time.perf_counter() - wall, 1)
    result["cpu_s"] = round(time.process_time() - cpu, 1)
    (out / f"{variant}.json").write_text(json.dumps(result))
    print(variant, {d: (v["hv_median"], v["rmse_median"]) for d, v in result["per_dof"].items()}, flush=True)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=Path, required=True, help="the shipped run's OUT/jobs")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("variants", nargs="+")
    args = parser.parse_args()
    s = setting()
    args.out.mkdir(parents=True, exist_ok=True)
    for variant in args.variants:
        if variant.startswith("warpq"):
            patch_warp(float(variant[5:]))
        if variant.startswith("lsx"):
            patch_lengthscale_prior(float(variant[3:]))
        screen(variant, s, args.jobs, args.out)


if __name__ == "__main__":
    main()
