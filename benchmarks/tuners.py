"""Is the optimizer worth it? BO against random search, CMA-ES and Optuna's TPE at the same budget.

The Algorithm 1 setting (``alg:bo``) per DoF: the fast hitting trajectory on the default
simulated arm, the DoF's seven parameters searched inside ``θ_lim``, the other DoFs on
``θ_man`` (each DoF is an independent problem here, so every tuner faces the same four
problems), the tuned DoF's weighted loss as objective. A rollout the safety monitor aborts
counts as failed: it never becomes a best-so-far value, and tuners that need a number for it
(CMA-ES, TPE) are given the worst finite loss seen so far
(:func:`~pamarm.learning.imputation.impute_failed`, the rule BO uses). Trial ``k`` of a run with
seed ``s`` rolls out with robot noise ``derived_seed(s, k)`` for every tuner.

Tuners: the registry of :mod:`pamarm.learning.optimizers` (``make_optimizer(name, bounds, seed)``,
the same tuners as ``pamarm tune --optimizer``): this project's BO, random search, CMA-ES (``cma``)
and TPE (Optuna), each trial scored by :func:`~pamarm.learning.tuning.scalar_loss` exactly as
``pamarm tune`` scores it. Every tuner proposes one point at a time, so the (tuner, DoF, seed)
jobs run in parallel, one per worker process or Ray task. Output: best-so-far curves
per DoF (median and interquartile range over seeds), and how many trials each tuner needs to
reach the median loss that random search reaches after the full budget; per seed, the trial at
which the best-so-far loss has fallen tenfold from its first value (the ``fig:mintrace`` claim).
``--tuners`` runs a subset (random search is always needed: it sets the table's target).
``--backend ray [--ray-address HOST:PORT]`` runs the jobs as Ray tasks (a local instance of
``--workers`` CPUs, or the cluster), with the same curves as on processes.

Target: BO reaches random search's full-budget loss within 50 trials on every DoF,
and its median at the full budget beats CMA-ES's and TPE's.

    python benchmarks/tuners.py [--budget N_IT] [--seeds 5] [--dofs 1 2 3 4] [--tuners ...] [--json]
        [--backend process|ray] [--ray-address HOST:PORT]
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from pamarm.control.batch import BatchRollout
from pamarm.control.params import load_control_config
from pamarm.experiments.common import add_backend_options
from pamarm.learning.analysis import tenfold_iteration
from pamarm.learning.losses import losses
from pamarm.learning.optimizers import make_optimizer
from pamarm.learning.seeding import derived_seed
from pamarm.learning.tuning import Weights, scalar_loss
from pamarm.parallel import connect, import_ray, parallel_map
from pamarm.plots import DOF_LABELS, new_figure, save
from pamarm.robot.sim import SimulatedArm

TUNERS = ("bo", "random", "cmaes", "tpe")


@dataclass(frozen=True)
class Problem:
    """One DoF's tuning problem: θ_i inside ``bounds`` (7, 2), the other DoFs at ``theta_manual`` (4, 7)."""

    dof: int
    batch: BatchRollout
    theta_manual: np.ndarray
    bounds: np.ndarray
    weights: Weights

    def evaluate(self, theta: np.ndarray, seed: int) -> float | None:
        """The tuned DoF's loss ``L`` of ``theta`` (7,), scored as ``pamarm tune`` does (None: failed)."""
        full = self.theta_manual.copy()
        full[self.dof] = theta
        (trace,) = self.batch.run(full[None], [seed])
        if trace.t.size == 0:
            return None
        return scalar_loss(losses(trace), trace.status, self.dof, self.weights, None)


def run_tuner(name: str, problem: Problem, budget: int, seed: int) -> list[float | None]:
    """Each trial's loss (None: failed) of ``budget`` trials of the registry's optimizer ``name``.

    Trial ``k`` rolls out with robot noise ``derived_seed(seed, k)``.
    """
    opt = make_optimizer(name, problem.bounds, seed)
    ys: list[float | None] = []
    for k in range(budget):
        x = opt.ask()
        y = problem.evaluate(x, derived_seed(seed, k))
        opt.tell(x, y, failed=y is None)
        ys.append(y)
    return ys


def run_job(
    job: tuple[str, int, int],
    setting: tuple,  # type: ignore[type-arg]
    workers: int | None,
    backend: str = "process",
    ray_address: str | None = None,
) -> tuple[np.ndarray, float]:
    """Best-so-far curve (budget,) and wall time (s) of one (tuner, DoF, seed) job."""
    name, dof, seed = job
    theta_manual, lower, upper, weights, reference, budget = setting
    bounds = np.stack([lower[dof], upper[dof]], 1)
    factory = functools.partial(SimulatedArm, None)
    with BatchRollout(factory, reference, workers=workers, backend=backend, ray_address=ray_address) as batch:
        start = time.perf_counter()
        curve = best_so_far(run_tuner(name, Problem(dof, batch, theta_manual, bounds, weights), budget, seed))
        return curve, time.perf_counter() - start


def best_so_far(ys: list[float | None]) -> np.ndarray:
    """(budget,) running minimum of the successful losses (inf before the first success)."""
    return np.minimum.accumulate([np.inf if y is None else y for y in ys])


def trials_to_reach(curve: np.ndarray, target: float) -> int | None:
    """1-based number of trials after which ``curve`` is at or below ``target``, None if never."""
    hit = np.flatnonzero(curve <= target)
    return int(hit[0]) + 1 if hit.size else None


def _tenfold_trial(curve: np.ndarray) -> int | None:
    """1-based trial at which ``curve`` has fallen tenfold from its first finite value (``fig:mintrace``)."""
    iteration = tenfold_iteration(curve)
    return None if iteration is None else iteration + 1


def plot(curves: dict[str, np.ndarray], dofs: list[int], out: Path) -> Path:
    fig, axes = new_figure(1, len(dofs), width=4 * len(dofs), height=3.8, squeeze=False)
    for ax, dof in zip(axes[0], dofs, strict=True):
        for name, c in ((name, c[:, dof]) for name, c in curves.items()):  # c: (seeds, budget)
            x = np.arange(1, c.shape[1] + 1)
            q25, q50, q75 = np.percentile(c, [25, 50, 75], axis=0)
            ax.plot(x, q50, label=name)
            ax.fill_between(x, q25, q75, alpha=0.2)
        ax.set(xlabel="trial", ylabel="best loss so far", yscale="log", title=DOF_LABELS[dof])
        ax.legend()
    return save(fig, out, "tuners")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    n_it = load_control_config().tuning.iterations
    parser.add_argument(
        "--budget", type=int, default=n_it, help=f"trials per tuner, seed and DoF (default N_it = {n_it})"
    )
    parser.add_argument("--seeds", type=int, default=5, help="seeds per tuner")
    parser.add_argument(
        "--dofs",
        type=int,
        nargs="+",
        choices=range(1, 5),
        default=[1, 2, 3, 4],
        help="DoFs, 1-based (DoF1-DoF4)",
    )
    parser.add_argument("--workers", type=int, default=None, help="processes (default: every core)")
    parser.add_argument("--out", type=Path, default=Path("results/benchmarks"), help="figure folder")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--tuners", nargs="+", choices=TUNERS, default=list(TUNERS), help="tuners to run (random is needed)"
    )
    parser.add_argument("--quick", action="store_true", help="tiny run: 1 DoF, 2 seeds, budget 6")
    add_backend_options(parser)
    args = parser.parse_args()
    if args.quick:
        args.budget, args.seeds, args.dofs = 6, 2, [4]
    if "random" not in args.tuners:
        parser.error("--tuners must include random: its final loss is the target of the table")
    tuners = [name for name in TUNERS if name in args.tuners]
    args.dofs = [d - 1 for d in args.dofs]  # 0-based from here on
    cfg = load_control_config()
    lower, upper = cfg.bounds.arrays()
    weights = Weights.of(cfg.weights)
    reference = cfg.hitting.reference(SimulatedArm().dt)
    curves = {name: np.full((args.seeds, 4, args.budget), np.nan) for name in tuners}
    times = dict.fromkeys(tuners, 0.0)
    setting = (cfg.manual.array(), lower, upper, weights, reference, args.budget)
    jobs = [(name, dof, s) for dof in args.dofs for name in tuners for s in range(args.seeds)]
    cpus = args.workers or os.cpu_count() or 1
    owns_ray = args.backend == "ray" and connect(args.ray_address, cpus)
    one_job = functools.partial(run_job, setting=setting, workers=1)
    with tqdm(total=len(jobs), desc="tuners", file=sys.stderr) as bar:
        # One job per worker process or Ray task, rollouts in the job's process.
        done = parallel_map(one_job, jobs, cpus, args.backend, start_method="fork")
        for (name, dof, s), (curve, seconds) in zip(jobs, done, strict=True):
            curves[name][s, dof], times[name] = curve, times[name] + seconds
            bar.update()
    if owns_ray:
        import_ray().shutdown()
    curves = {k: v.transpose(0, 2, 1) for k, v in curves.items()}  # (seeds, budget, 4)
    table, medians = {}, {}
    for dof in args.dofs:
        target = float(np.median(curves["random"][:, -1, dof]))
        medians[dof] = {name: float(np.median(curves[name][:, -1, dof])) for name in tuners}
        table[dof] = {
            name: trials_to_reach(np.median(curves[name][:, :, dof], axis=0), target) for name in tuners
        }
    verdict: dict[str, bool] = {}
    if "bo" in tuners:
        verdict["bo_reaches_random_within_50"] = all((table[d]["bo"] or math.inf) <= 50 for d in args.dofs)
    if {"bo", "cmaes", "tpe"} <= set(tuners):
        verdict["bo_beats_cma_and_tpe"] = all(
            medians[d]["bo"] < min(medians[d]["cmaes"], medians[d]["tpe"]) for d in args.dofs
        )
    tenfold = {  # per DoF, tuner and seed
        DOF_LABELS[d]: {name: [_tenfold_trial(c[:, d]) for c in curves[name]] for name in tuners}
        for d in args.dofs
    }
    result = {
        "budget": args.budget,
        "seeds": args.seeds,
        "trials_to_reach_random_final": {DOF_LABELS[d]: table[d] for d in args.dofs},
        "median_final_loss": {DOF_LABELS[d]: medians[d] for d in args.dofs},
        "tenfold_drop_trial": tenfold,
        "time_s": times,
        **verdict,
        "figure": str(plot({k: v.transpose(0, 2, 1) for k, v in curves.items()}, args.dofs, args.out)),
    }
    if args.json:
        print(json.dumps(result))
    else:
        print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
