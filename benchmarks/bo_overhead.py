"""Overhead and regret of :class:`pamarm.learning.bo.BayesianOptimizer` against a stock BoTorch loop.

Usage: ``python benchmarks/bo_overhead.py [--quick] [--json] [--warps] [--seeds N] [--workers W]
[--record RUN_DIR]``

* **Timing on a tuning run's own trials** (what ``pamarm tune`` pays). The trials of DoF1 of a stored
  ``pamarm tune --iterations 200`` run (seed 0) are kept in ``benchmarks/data/tuning_trials.json``
  (``--record RUN_DIR`` rewrites it from a run's ``trials.sqlite``). For ``N`` = 50, 100, 200 our
  optimizer (the run's bounds and seed) and Optuna's ``GPSampler`` are told the first ``N - 10``
  trials and then, 10 times in a row, propose a point and are told the run's next stored trial
  (so the asks see ``N - 10 .. N - 1`` trials; an untimed ask first fills our checkpoint cache).
  Printed: p50 and mean seconds per proposal and Optuna / ours. JSON: ``timing_tuning`` and the
  headline ``ask_p50_s_tuning_n200``, ``optuna_ask_p50_s_tuning_n200``, ``optuna_vs_ours_tuning_n200``
  (``--quick``: N = 200 only, 3 asks). Our ``ask`` runs torch and BLAS on ``BOSettings.num_threads``
  (1) threads; Optuna runs with the process's settings (torch 1 thread, BLAS its default). Both use
  the defaults of ``pamarm tune`` (``BOSettings()``; ``tune`` passes no optimizer options). Each
  timed proposal starts once no other thread of the process uses CPU (:func:`settle`): OpenBLAS's
  worker threads busy-wait for about 0.1 s after a multi-threaded call, and right after Optuna's
  ask they had used as much CPU as our next ask's own thread, on one of the two cores, through all
  of it (that ask took 1.5-2x its time alone).
* **Timing on Hartmann-6.** For ``n`` = 50, 100, 200 observations of Hartmann-6 padded with an inactive 7th
  input (D = 7, random inputs), both methods propose the next point on the same data, 10 times
  in a row (each proposal is followed by one more random observation, so the window of
  ``refit_every`` = 10 asks includes exactly one of our full refits; an untimed ask first fills
  our checkpoint cache as in a running loop; each timed call starts after :func:`settle`). Printed:
  median and mean seconds per proposal and the ratios ours / stock; the mean is the amortised cost.
  Also the total time spent in ``ask`` during one run of ``N_it`` trials (``[tuning] iterations`` of
  the control configuration) in D = 7.
* **Regret.** Hartmann-6 (Branin with ``--quick``), ``--seeds`` seeds, the same Sobol initial
  design for both, then sequential BO; the simple regret ``min_i f(x_i) - f*`` after the budget.
* **Warps** (``--warps``): our optimizer with each output warp on functions of very different
  dynamic range, including ``unstable7`` (a robot-like loss with a quadratic bowl and a steep
  instability barrier, range 1e-2 .. 2e4). All warps are shift-invariant, so a shifted copy
  (e.g. with negative values) would give identical results.

The stock loop uses the same GP specification as ours (:func:`pamarm.learning.gp.build_gp` with the
same warp) but, on every proposal, fits it from scratch with ``fit_gpytorch_mll`` and maximizes
LogEI with ``optimize_acqf(num_restarts=10, raw_samples=512)`` (BoTorch's defaults otherwise), so
the difference is our speed tricks only. Both run with one torch thread.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
import warnings
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import optuna
import torch
from botorch.acquisition import LogExpectedImprovement
from botorch.fit import fit_gpytorch_mll
from botorch.optim import optimize_acqf
from botorch.test_functions import Branin, Hartmann, Rosenbrock
from botorch.utils.sampling import manual_seed
from gpytorch.mlls import ExactMarginalLogLikelihood

from pamarm.control.controller import THETA_NAMES
from pamarm.control.params import load_control_config
from pamarm.experiments.tuning import stored_control
from pamarm.learning.bo import BayesianOptimizer
from pamarm.learning.gp import OutputWarp, build_gp, to_unit, warp_targets
from pamarm.learning.imputation import impute_failed
from pamarm.learning.seeding import derived_seed
from pamarm.learning.store import TrialStore
from pamarm.learning.tuning import OPTIMIZER_STREAM

Objective = Callable[[np.ndarray], float]

TUNING_TRIALS = Path(__file__).resolve().parent / "data" / "tuning_trials.json"
"""DoF1's trials of a stored ``pamarm tune --iterations 200`` run (``--record`` writes it)."""
REPLAY_ASKS = 10
"""Timed proposals per ``N`` in the replay of the tuning run's trials."""


@dataclass(frozen=True)
class Problem:
    """A test function ``f`` on ``bounds`` (D, 2) with known minimum ``f_star``."""

    name: str
    f: Objective
    bounds: np.ndarray
    f_star: float
    budget: int


def _botorch_fn(fn: torch.nn.Module, pad: int = 0) -> Objective:
    """Wrap a BoTorch test function as ``x (D,) -> float``, ignoring ``pad`` trailing inputs."""

    def f(x: np.ndarray) -> float:
        return float(fn(torch.as_tensor(x[: x.size - pad], dtype=torch.float64)))

    return f


UNSTABLE_WEIGHTS = 10.0 ** np.linspace(1.0, -1.0, 7)
UNSTABLE_CENTER = np.array([0.7, 0.7, 0.7, 0.5, 0.3, 0.6, 0.4])


def unstable7(x: np.ndarray) -> float:
    """Robot-like loss on [0, 1]^7: ``0.01 + sum_d w_d (x_d - c_d)^2 + 1e5 max(0, s(x))^2``.

    ``s(x) = mean(x_0..x_2) + 0.3 x_3 - 0.9`` is a stability margin (aggressive "gains" make the
    loss explode); the bowl's center ``c`` lies just inside the stable region, so the minimum is
    0.01 at ``c``. Range about 1e-2 .. 2e4.
    """
    s = x[:3].mean() + 0.3 * x[3] - 0.9
    return float(0.01 + UNSTABLE_WEIGHTS @ (x - UNSTABLE_CENTER) ** 2 + 1e5 * max(0.0, s) ** 2)


def problems(quick: bool) -> dict[str, Problem]:
    """The benchmark problems; ``quick`` shortens the budgets."""
    scale = 0.3 if quick else 1.0
    unit7 = np.array([[0.0, 1.0]] * 7)
    specs = [
        ("hartmann6", _botorch_fn(Hartmann(dim=6)), np.array([[0.0, 1.0]] * 6), -3.32237, 60),
        ("branin", _botorch_fn(Branin()), np.array([[-5.0, 10.0], [0.0, 15.0]]), 0.397887, 30),
        ("rosenbrock4", _botorch_fn(Rosenbrock(dim=4)), np.array([[-5.0, 10.0]] * 4), 0.0, 50),
        ("unstable7", unstable7, unit7, 0.01, 60),
    ]
    return {name: Problem(name, f, b, f_star, int(budget * scale)) for name, f, b, f_star, budget in specs}


def stock_ask(x: np.ndarray, y: np.ndarray, bounds: np.ndarray, warp: OutputWarp, seed: int) -> np.ndarray:
    """Stock BoTorch proposal (D,) from data ``x`` (n, D), ``y`` (n,): fresh fit + ``optimize_acqf``."""
    u = torch.from_numpy(to_unit(x, bounds))
    z = torch.from_numpy(warp_targets(y, warp)).unsqueeze(-1)
    model = build_gp(u, z)
    unit = torch.tensor([[0.0] * x.shape[1], [1.0] * x.shape[1]], dtype=torch.float64)
    with manual_seed(seed):
        fit_gpytorch_mll(ExactMarginalLogLikelihood(model.likelihood, model))
        acqf = LogExpectedImprovement(model, best_f=float(z.min()), maximize=False)
        cand, _ = optimize_acqf(acqf, bounds=unit, q=1, num_restarts=10, raw_samples=512)
    lo, hi = bounds[:, 0], bounds[:, 1]
    return np.clip(lo + cand[0].numpy() * (hi - lo), lo, hi)


def run(problem: Problem, method: str, seed: int, warp: OutputWarp = "auto") -> list[float]:
    """Best-so-far values (budget,) of ``method`` ("ours" or "stock") on ``problem``."""
    torch.set_num_threads(1)
    opt = BayesianOptimizer(problem.bounds, seed=seed, output_warp=warp)
    best: list[float] = []
    for i in range(problem.budget):
        if method == "ours" or i < opt.n_initial:
            x = opt.ask()
        else:
            x = stock_ask(opt.X, opt.y, problem.bounds, warp, seed=derived_seed(seed, i))
        opt.tell(x, problem.f(x))
        best.append(float(opt.best_y))
    return best


def _run_job(args: tuple[str, str, int, OutputWarp, bool]) -> tuple[str, str, int, OutputWarp, list[float]]:
    name, method, seed, warp, quick = args
    return name, method, seed, warp, run(problems(quick)[name], method, seed, warp)


def settle(window_s: float = 0.02, timeout_s: float = 2.0) -> None:
    """Return once the process's other threads used under a tenth of ``window_s`` of CPU in ``window_s``.

    Waits out the busy-waiting of BLAS worker threads left by the previous call (at most ``timeout_s``
    seconds), so that a timed call is not charged for the previous one's threads.
    """
    deadline = time.perf_counter() + timeout_s
    while time.perf_counter() < deadline:
        process, thread = time.process_time(), time.thread_time()
        time.sleep(window_s)
        if (time.process_time() - process) - (time.thread_time() - thread) < 0.1 * window_s:
            return


def timing(ns: list[int], k: int, seed: int = 0) -> list[dict[str, float]]:
    """Seconds per proposal of both methods on the same data, for each ``n`` in ``ns``."""
    torch.set_num_threads(1)
    f = _botorch_fn(Hartmann(dim=6), pad=1)
    bounds = np.array([[0.0, 1.0]] * 7)
    rng = np.random.default_rng(seed)
    rows = []
    for n in ns:
        opt = BayesianOptimizer(bounds, seed=seed)
        for x in rng.random((n, 7)):
            opt.tell(x, f(x))
        opt.ask()  # untimed: fills the cache of the latest checkpoint fit, as in a running loop
        ours, stock = [], []
        for j in range(k):
            settle()
            t0 = time.perf_counter()
            opt.ask()
            ours.append(time.perf_counter() - t0)
            settle()
            t0 = time.perf_counter()
            stock_ask(opt.X, opt.y, bounds, "auto", seed=derived_seed(seed, j))
            stock.append(time.perf_counter() - t0)
            x = rng.random(7)
            opt.tell(x, f(x))
        row = {
            "n": n,
            "ours_median_s": statistics.median(ours),
            "stock_median_s": statistics.median(stock),
            "ours_mean_s": statistics.fmean(ours),
            "stock_mean_s": statistics.fmean(stock),
        }
        row["ratio_median"] = row["ours_median_s"] / row["stock_median_s"]
        row["ratio_mean"] = row["ours_mean_s"] / row["stock_mean_s"]
        rows.append(row)
    return rows


def record_tuning_trials(run_dir: Path, path: Path = TUNING_TRIALS, dof: int = 0) -> Path:
    """Write DoF ``dof``'s stored trials of the tuning run in ``run_dir`` to ``path`` (JSON) and return it."""
    with TrialStore.open(run_dir, read_only=True) as store:
        config, seed, trials = store.config, store.seed, [t for t in store.trials() if t.dof == dof]
    lower, upper = (a[dof] for a in stored_control(config).bounds.arrays())
    data = {
        "source": f"pamarm tune --iterations {config['iterations']} --seed {seed}, DoF{dof + 1}",
        "optimizer_seed": derived_seed(seed, OPTIMIZER_STREAM, dof),
        "bounds": np.stack([lower, upper], 1).tolist(),
        "theta": [t.theta.tolist() for t in trials],
        "loss": [t.loss for t in trials],
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data) + "\n")
    return path


def _optuna_study(bounds: np.ndarray, seed: int) -> tuple[optuna.Study, dict]:
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.GPSampler(seed=seed)
    dists = {
        name: optuna.distributions.FloatDistribution(lo, hi)
        for name, (lo, hi) in zip(THETA_NAMES, bounds, strict=True)
    }
    return optuna.create_study(sampler=sampler, direction="minimize"), dists


def _optuna_add(study: optuna.Study, dists: dict, x: np.ndarray, value: float) -> None:
    params = dict(zip(dists, map(float, x), strict=True))
    study.add_trial(optuna.trial.create_trial(params=params, distributions=dists, value=value))


def timing_tuning(ns: list[int], k: int = REPLAY_ASKS, path: Path = TUNING_TRIALS) -> list[dict[str, float]]:
    """Seconds per proposal of ours and Optuna's ``GPSampler`` replaying a tuning run's trials (docstring)."""
    torch.set_num_threads(1)
    data = json.loads(path.read_text())
    bounds, xs = np.array(data["bounds"]), np.array(data["theta"])
    losses = [math.nan if v is None else v for v in data["loss"]]
    imputed = impute_failed(np.array(losses))  # what Optuna is told for a failed trial
    rows = []
    for n in ns:
        if n > len(xs):
            raise ValueError(f"{path} holds {len(xs)} trials, fewer than N = {n}")
        opt = BayesianOptimizer(bounds, seed=data["optimizer_seed"])
        study, dists = _optuna_study(bounds, data["optimizer_seed"])

        def tell(i: int) -> None:
            failed = math.isnan(losses[i])
            opt.tell(xs[i], None if failed else losses[i], failed=failed)  # noqa: B023
            _optuna_add(study, dists, xs[i], float(imputed[i]))  # noqa: B023

        for i in range(n - k):
            tell(i)
        opt.ask()  # untimed: fills the cache of the latest checkpoint fit, as in a running loop
        ours, theirs = [], []
        for i in range(n - k, n):
            settle()
            t0 = time.perf_counter()
            opt.ask()
            ours.append(time.perf_counter() - t0)
            settle()
            t0 = time.perf_counter()
            trial = study.ask(dists)
            theirs.append(time.perf_counter() - t0)
            study.tell(trial, state=optuna.trial.TrialState.FAIL)  # GPSampler ignores failed trials
            tell(i)
        row = {
            "n": n,
            "ours_p50_s": statistics.median(ours),
            "optuna_p50_s": statistics.median(theirs),
            "ours_mean_s": statistics.fmean(ours),
            "optuna_mean_s": statistics.fmean(theirs),
        }
        row["optuna_vs_ours_p50"] = row["optuna_p50_s"] / row["ours_p50_s"]
        rows.append(row)
    return rows


def full_run_time(budget: int, seed: int = 0) -> float:
    """Total seconds spent in ``ask`` over one ``budget``-trial run on the padded Hartmann-6 (D = 7)."""
    torch.set_num_threads(1)
    f = _botorch_fn(Hartmann(dim=6), pad=1)
    opt = BayesianOptimizer(np.array([[0.0, 1.0]] * 7), seed=seed)
    total = 0.0
    for _ in range(budget):
        t0 = time.perf_counter()
        x = opt.ask()
        total += time.perf_counter() - t0
        opt.tell(x, f(x))
    return total


def _summary(values: list[float]) -> dict[str, float]:
    q1, med, q3 = np.quantile(values, [0.25, 0.5, 0.75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "mean": float(np.mean(values))}


def main(argv: list[str] | None = None) -> dict:
    """Run the benchmark, print a report (or one JSON object with ``--json``) and return the results."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="tiny version (< 30 s)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--warps", action="store_true", help="also compare output warps (slow)")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--workers", type=int, default=2, help="processes for the regret runs")
    p.add_argument("--record", type=Path, metavar="RUN_DIR", help=f"rewrite {TUNING_TRIALS.name} and exit")
    a = p.parse_args(argv)
    if a.record is not None:
        print(record_tuning_trials(a.record))
        return {}
    # The stock loop's optimize_acqf warns and retries when a line search ends early; that is its
    # normal behavior, not a problem of this benchmark.
    warnings.filterwarnings("ignore", message="Optimization failed", category=RuntimeWarning)
    quick = a.quick
    seeds = range(1 if quick else a.seeds)
    results: dict = {"quick": quick}

    results["timing_tuning"] = timing_tuning(
        [200] if quick else [50, 100, 200], k=3 if quick else REPLAY_ASKS
    )
    last = results["timing_tuning"][-1]
    results["ask_p50_s_tuning_n200"] = last["ours_p50_s"]
    results["optuna_ask_p50_s_tuning_n200"] = last["optuna_p50_s"]
    results["optuna_vs_ours_tuning_n200"] = last["optuna_vs_ours_p50"]
    results["timing_d7"] = timing([20] if quick else [50, 100, 200], k=2 if quick else 10)
    if not quick:
        n_it = load_control_config().tuning.iterations
        results["full_run"] = {"asks": n_it, "ask_s": full_run_time(n_it)}

    regret_problem = "branin" if quick else "hartmann6"
    jobs = [(regret_problem, m, s, "auto", quick) for m in ("ours", "stock") for s in seeds]
    if a.warps:
        names = ("branin", "hartmann6", "rosenbrock4", "unstable7")
        warps: tuple[OutputWarp, ...] = ("none", "log", "copula")
        jobs += [(name, "ours", s, w, quick) for name in names for w in warps for s in seeds]
    with ProcessPoolExecutor(max_workers=a.workers) as pool:
        runs = list(pool.map(_run_job, jobs))
    probs = problems(quick)
    regret: dict[str, dict] = {}
    for name, method, _, warp, trace in runs:
        regret.setdefault(f"{name}/{method}/{warp}", []).append(trace[-1] - probs[name].f_star)
    results["regret"] = {
        k: {"budget": probs[k.split("/")[0]].budget, "seeds": len(v), **_summary(v)}
        for k, v in sorted(regret.items())
    }
    if a.json:
        print(json.dumps(results))
    else:
        print(f"Time to propose the next point on a tuning run's trials ({TUNING_TRIALS.name}), seconds")
        cols = ["ours_p50_s", "optuna_p50_s", "optuna_vs_ours_p50", "ours_mean_s", "optuna_mean_s"]
        print(f"{'n':>5} " + " ".join(f"{c:>18}" for c in cols))
        for r in results["timing_tuning"]:
            print(f"{r['n']:>5} " + " ".join(f"{r[c]:>18.3f}" for c in cols))
        print("\nTime to propose the next point, Hartmann-6 padded to D = 7, one torch thread (seconds)")
        cols = ["ours_median_s", "stock_median_s", "ratio_median"]
        cols += ["ours_mean_s", "stock_mean_s", "ratio_mean"]
        print(f"{'n':>5} " + " ".join(f"{c:>14}" for c in cols))
        for r in results["timing_d7"]:
            print(f"{r['n']:>5} " + " ".join(f"{r[c]:>14.3f}" for c in cols))
        if "full_run" in results:
            run = results["full_run"]
            print(f"one {run['asks']}-trial run in D = 7: {run['ask_s']:.1f} s in ask")
        print("\nSimple regret after the budget (median [q1, q3], mean)")
        for k, r in results["regret"].items():
            print(f"{k:<32} n={r['budget']:<3} seeds={r['seeds']:<3} {r['median']:.3g} "
                  f"[{r['q1']:.3g}, {r['q3']:.3g}]  mean {r['mean']:.3g}")  # fmt: skip
    return results


if __name__ == "__main__":
    main()
