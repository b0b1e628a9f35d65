"""Learners side by side on the hit: Algorithm 1 (BO), CMA-ES, random search and ILC; rollouts as currency.

The same default simulated arm, the same hitting reference, the same seeds. BO, CMA-ES and random
search run Algorithm 1 as ``pamarm tune`` does (:func:`~pamarm.learning.tuning.tune`: one DoF at a
time, ``N_it`` trials each on its seven parameters inside ``θ_lim``, the others on ``θ_man`` or
their ``θ_opt``), only the optimizer differs; ILC (:mod:`pamarm.learning.ilc`) learns a
feedforward on top of ``θ_man``, all four DoFs per rollout. The RMSE per DoF after ``R`` rollouts
is that of :mod:`pamarm.learning.comparison`. ``θ_man``'s RMSE and the noise floor (the arm holding
still at the hit's start pose for the hit's duration under ``θ_man``) are measured per seed with the
seed's own noise.

Per learner and DoF: median and IQR over seeds of the RMSE after 30, 100 and 800 rollouts (or the
budget), rollouts to reach half ``θ_man``'s RMSE (median over the seeds that reach it, and how
many do), aborts, wall time per seed. The targets of issue 20 are evaluated on ILC's curves. One
figure: RMSE against rollouts per DoF, every learner on one axis. Finished (learner, seed) jobs
are cached as ``CACHE/<learner>-b<budget>-s<seed>.npz``, and every job commits its trials to its own
run store ``CACHE/<learner>-b<budget>-s<seed>/`` as it goes, so an interrupted run loses at most the
trials in flight (``--rerun LEARNER`` drops a learner's cache and stores). ``--import-bo`` takes
``pamarm tune`` run directories or a ``pamarm study`` folder (its ``seed_<s>`` runs) as the BO jobs.
Jobs run on ``--workers`` processes (:class:`~pamarm.parallel.WorkerPool`), one learner's seeds side
by side, a progress bar per finished round on stderr.

    python benchmarks/learners.py [--quick] [--seeds 5] [--learners bo cmaes random ilc] [--workers 2]
        [--budget 800] [--ilc-budget 100] [--import-bo RUN_OR_STUDY ...] [--out docs/results]
        [--cache DIR] [--rerun ...] [--cached-only] [--json]
"""

from __future__ import annotations

import argparse
import functools
import json
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from pamarm.control.params import load_control_config
from pamarm.control.trajectories import Reference
from pamarm.experiments.ilc import make_ilc_problem, plot_learners
from pamarm.experiments.ilc import run_config as ilc_run_config
from pamarm.experiments.study import seed_dir, stored_seeds
from pamarm.experiments.tuning import make_problem
from pamarm.experiments.tuning import run_config as tuning_run_config
from pamarm.learning.comparison import algorithm1_curve, rollouts_to_reach, trial_arrays
from pamarm.learning.ilc import IlcStore, feedforward_rollout, learn_feedforward, rmse_matrix
from pamarm.learning.seeding import derived_seed
from pamarm.learning.store import DB_NAME, TrialStore
from pamarm.learning.tuning import tune
from pamarm.parallel import WorkerPool
from pamarm.plots import DOF_LABELS
from pamarm.robot.arm_config import load_arm_config
from pamarm.robot.interface import N_DOF
from pamarm.robot.sim import SimulatedArm

LEARNERS = ("bo", "cmaes", "random", "ilc")
CHECKPOINTS = (30, 100, 800)
ILC_BUDGET = 100
"""ILC iterations by default: the 30 and 100 columns and the growth over iterations 30-100."""
BASELINE_STREAM = 5
"""``derived_seed`` tag of the per-seed ``θ_man`` and noise-floor rollouts."""


def hold_still(reference: Reference, q: np.ndarray) -> Reference:
    """Constant angles ``q`` (4,) rad on ``reference``'s time grid (the noise-floor motion)."""
    hold = np.tile(q, (reference.t.size, 1))
    zero = np.zeros_like(hold)
    return Reference(t=reference.t, q=hold, dq=zero, ddq=zero)


def baselines(seed: int, cache: Path) -> Path:
    """Cache ``θ_man``'s RMSE on the hit and its noise floor, (4,) deg each, with seed ``seed``'s noise.

    The noise floor is the RMSE of the arm holding still under ``θ_man`` at the hit's start pose
    for the hit's duration (there the muscles carry the arm as during the hit; sensor noise,
    quantization, valve and friction effects remain).
    """
    path = cache / f"baseline-s{seed}.npz"
    if path.is_file():
        return path
    control, arm = load_control_config(), load_arm_config()
    robot = SimulatedArm(arm)
    noise = derived_seed(seed, BASELINE_STREAM)
    rmse = []
    hit = make_ilc_problem(control, arm, control.manual.array(), 1, seed).reference
    for reference in (hit, hold_still(hit, np.deg2rad(control.hitting.start_deg))):
        problem = make_ilc_problem(control, arm, control.manual.array(), 1, seed, reference)
        trace = feedforward_rollout(robot, problem, None, noise)
        rmse.append(np.rad2deg(np.sqrt(np.mean((trace.q_des - trace.q) ** 2, axis=0))))
    _save(path, baseline=rmse[0], floor=rmse[1])
    return path


def _save(path: Path, **arrays: Any) -> None:
    """Write ``arrays`` to ``path`` (.npz) atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, **arrays)
    tmp.replace(path)


def job_path(cache: Path, name: str, budget: int, seed: int) -> Path:
    """Where the (learner, budget, seed) job's trials are cached."""
    return cache / f"{name}-b{budget}-s{seed}.npz"


def _run_job(_state: None, job: tuple[str, int, int], cache: Path) -> Path:
    """:func:`run_job` as a :class:`~pamarm.parallel.WorkerPool` job (no worker state)."""
    return run_job(job, cache)


def run_job(job: tuple[str, int, int], cache: Path) -> Path:
    """Run (or resume) one (learner, seed, budget) job and cache every trial's RMSE; the cache file.

    The job's trials are committed one by one to its own run store ``CACHE/<job>/`` (a
    ``pamarm tune`` store for BO, CMA-ES and random search, a ``pamarm ilc`` store for ILC), so an
    interrupted job resumes from its last trial; the finished job's arrays go to ``CACHE/<job>.npz``.
    ``wall_s`` is the sum of the trials' own times (rollout, optimizer or update), not the elapsed
    time of this call, so it does not depend on interruptions or on the load of the other worker.
    """
    name, seed, budget = job
    path = job_path(cache, name, budget, seed)
    if path.is_file():
        return path
    control, arm = load_control_config(), load_arm_config()
    factory = functools.partial(SimulatedArm, arm)
    run_dir = path.with_suffix("")
    if name == "ilc":
        theta = control.manual.array()
        problem = make_ilc_problem(control, arm, theta, budget, seed)
        with _store(IlcStore, run_dir, ilc_run_config(control, arm, theta, seed), seed) as store:
            trials = learn_feedforward(factory, problem, store)
        rmse = rmse_matrix(trials)
        dof, loss = np.full(budget, -1), np.full(budget, np.nan)
        wall_s = sum(t.wall_s for t in trials)
    else:
        problem = make_problem(control, arm, budget // N_DOF, seed, optimizer=name)
        config = tuning_run_config(control, arm, budget // N_DOF, seed, optimizer=name)
        with _store(TrialStore, run_dir, config, seed) as store:
            trials = tune(factory, problem, store).trials
        rmse, dof, loss = trial_arrays(trials)
        wall_s = sum(t.wall_s + t.ask_s for t in trials)
    aborts = sum(t.status == "aborted" for t in trials)
    _save(path, rmse=rmse, dof=dof, loss=loss, aborts=aborts, wall_s=wall_s)
    return path


def _store(kind: type[TrialStore], run_dir: Path, config: dict[str, Any], seed: int) -> TrialStore:
    """The job's store: opened (and checked against ``config``) if ``run_dir`` holds one, else created."""
    if not (run_dir / DB_NAME).exists():
        return kind.create(run_dir, config, seed)
    store = kind.open(run_dir)
    try:
        store.check_compatible(config)
    except BaseException:
        store.close()
        raise
    return store


def tune_runs(path: Path) -> list[Path]:
    """The ``pamarm tune`` run directories at ``path``: itself, or the seeds of a ``pamarm study`` folder."""
    if (path / DB_NAME).is_file():
        return [path]
    seeds = stored_seeds(path)
    if not seeds:
        raise SystemExit(f"--import-bo {path}: neither a pamarm tune run nor a pamarm study (seed_<s>)")
    return [seed_dir(path, s) for s in seeds]


def import_tune_run(run_dir: Path, cache: Path) -> Path:
    """Cache a ``pamarm tune`` run on the default configuration as the BO job of its seed.

    Refused unless its stored configuration is the one this benchmark's BO job would run (default
    control and arm configuration, BO's settings) and every trial used the noise seed the job
    would use: the run then is that job (up to the code version, recorded as ``source``). An
    unfinished run is cached with the trials it has (its curve is shorter than the budget).
    """
    with TrialStore.open(run_dir, read_only=True) as store:
        config, trials, version = store.config, store.trials(), store.code_version
    control, arm = load_control_config(), load_arm_config()
    expected = json.loads(json.dumps(tuning_run_config(control, arm, config["iterations"], config["seed"])))
    if config != expected:
        raise SystemExit(f"--import-bo {run_dir}: not a pamarm tune run of the default configuration")
    problem = make_problem(control, arm, config["iterations"], config["seed"])
    if not trials or any(t.robot_seed != problem.robot_seed(t.dof, t.iteration) for t in trials):
        raise SystemExit(f"--import-bo {run_dir}: no trials, or their noise seeds differ from the BO job's")
    rmse, dof, loss = trial_arrays(trials)
    path = job_path(cache, "bo", N_DOF * problem.iterations, problem.seed)
    _save(
        path,
        rmse=rmse,
        dof=dof,
        loss=loss,
        aborts=sum(t.status == "aborted" for t in trials),
        wall_s=sum(t.wall_s + t.ask_s for t in trials),
        source=f"{run_dir}: {len(trials)} trials, code {version.get('git_commit', version)}",
    )
    return path


def summarize(runs: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:
    """The table (per learner, per DoF) and the issue's targets from the cached jobs.

    A checkpoint of a learner summarizes the seeds whose runs reached it (an imported, unfinished
    tuning run reaches fewer); ``seeds_at`` says how many.
    """
    longest = max(len(j["curve"]) for jobs in runs.values() for j in jobs)
    checkpoints = sorted({min(c, longest) for c in CHECKPOINTS})
    table: dict[str, Any] = {}
    for name, jobs in runs.items():
        curves = [j["curve"] for j in jobs]  # (R_seed, 4) each
        entry: dict[str, Any] = {"seeds": len(jobs), "rollouts": [len(c) for c in curves], "seeds_at": {}}
        for c in checkpoints:
            reached = np.array([curve[c - 1] for curve in curves if len(curve) >= c])
            entry["seeds_at"][c] = len(reached)
            if not len(reached):
                entry[f"rmse_after_{c}_deg"] = None
                continue
            q25, q50, q75 = np.percentile(reached, [25, 50, 75], axis=0)
            entry[f"rmse_after_{c}_deg"] = {"median": q50.tolist(), "iqr": (q75 - q25).tolist()}
        halves = [rollouts_to_reach(j["curve"], 0.5 * j["baseline"]) for j in jobs]
        reached_half = [[h[d] for h in halves if h[d] is not None] for d in range(N_DOF)]
        entry["rollouts_to_half_manual"] = {
            "median": [float(np.median(r)) if r else None for r in reached_half],
            "seeds_reaching": [len(r) for r in reached_half],
        }
        entry["aborts"] = int(sum(int(j["aborts"]) for j in jobs))
        entry["wall_s_per_seed"] = float(np.median([float(j["wall_s"]) for j in jobs]))
        entry["sources"] = [str(j["source"]) for j in jobs if "source" in j]
        table[name] = entry
    every = [j for jobs in runs.values() for j in jobs]
    manual = np.median([j["baseline"] for j in every], axis=0)
    floor = np.median([j["floor"] for j in every], axis=0)
    out: dict[str, Any] = {
        "checkpoints": checkpoints,
        "rmse_manual_deg": manual.tolist(),
        "noise_floor_deg": floor.tolist(),
        "learners": table,
    }
    if "ilc" in runs:
        out["targets"] = ilc_targets(runs, manual, floor)
    return out


def ilc_targets(runs: dict[str, list[dict[str, Any]]], manual: np.ndarray, floor: np.ndarray) -> dict:  # type: ignore[type-arg]
    """Issue 20's targets on the ILC curves (medians over seeds)."""
    ilc = np.array([j["curve"] for j in runs["ilc"]])  # (seeds, budget, 4)
    budget = ilc.shape[1]
    at = min(30, budget)
    at30 = np.median(ilc[:, at - 1], axis=0)
    targets: dict[str, Any] = {
        "ratio_30_to_manual": (at30 / manual).tolist(),
        "ratio_30_to_manual_dof1_3_le_0.4": bool((at30[:3] / manual[:3] <= 0.4).all()),
        "dof4_30_over_noise_floor": float(at30[3] / floor[3]),
        "dof4_within_1.5_noise_floor": bool(at30[3] <= 1.5 * floor[3]),
        "aborts": int(sum(int(j["aborts"]) for j in runs["ilc"])),
    }
    if budget >= 100:
        growth = np.median(ilc[:, 29:100].max(axis=1) / ilc[:, 29], axis=0)
        targets["growth_30_100"] = growth.tolist()
        targets["growth_le_1.2"] = bool((growth <= 1.2).all())
    if "bo" in runs:
        full = max(len(j["curve"]) for j in runs["bo"])
        bo = np.median([j["curve"][-1] for j in runs["bo"] if len(j["curve"]) == full], axis=0)
        targets["bo_rollouts"] = full
        targets["ilc_30_beats_bo_final_dofs"] = int((at30 < bo).sum())
        targets["ilc_30_beats_bo_final_on_3_of_4"] = bool((at30 < bo).sum() >= 3)
    return targets


def markdown(result: dict[str, Any]) -> str:
    """The table as markdown: one row per learner and DoF."""
    cps = result["checkpoints"]
    head = [
        "learner",
        "DoF",
        *(f"RMSE after {c} [deg] (IQR; seeds)" for c in cps),
        "rollouts to ½ θ_man",
        "aborts",
        "wall s/seed",
        "seeds",
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, e in result["learners"].items():
        for d in range(N_DOF):
            cells = [name, DOF_LABELS[d]]
            for c in cps:
                r = e[f"rmse_after_{c}_deg"]
                cells.append(
                    "—" if r is None else f"{r['median'][d]:.2f} ({r['iqr'][d]:.2f}; {e['seeds_at'][c]})"
                )
            half = e["rollouts_to_half_manual"]
            m = half["median"][d]
            cells.append(
                "never" if m is None else f"{m:.0f} ({half['seeds_reaching'][d]}/{e['seeds']} seeds)"
            )
            cells += [str(e["aborts"]), f"{e['wall_s_per_seed']:.0f}", str(e["seeds"])]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def run_benchmark(
    learners: list[str],
    seeds: int,
    budgets: dict[str, int],
    cache: Path,
    out: Path,
    workers: int,
    progress: bool = True,
    cached_only: bool = False,
) -> dict[str, Any]:
    """Run (or load from ``cache``) every (learner, seed) job and write the figure and table into ``out``.

    ``cached_only``: run nothing, summarize the jobs already in ``cache`` (each learner's ``seeds``
    then says how many it has).
    """
    jobs = [(name, s, budgets[name]) for name in learners for s in range(seeds)]
    if cached_only:
        jobs = [(name, s, b) for name, s, b in jobs if job_path(cache, name, b, s).is_file()]
    # one learner's seeds side by side (similar cost), the longest learners first
    cost = {"bo": 0, "cmaes": 1, "random": 2, "ilc": 3}
    jobs.sort(key=lambda j: (cost[j[0]], j[1]))
    start = time.perf_counter()
    floors = [baselines(s, cache) for s in range(seeds)]
    one = functools.partial(_run_job, cache=cache)
    paths: list[Path] = []
    with (
        tqdm(total=len(jobs), desc="learners", unit="job", file=sys.stderr, disable=not progress) as bar,
        WorkerPool(None, 1 if cached_only else workers) as pool,
    ):
        for k in range(0, len(jobs), pool.workers):  # a chunk per round: the bar moves as jobs finish
            chunk = jobs[k : k + pool.workers]
            paths += pool.map(one, chunk)
            bar.set_postfix_str(f"{chunk[-1][0]} seed {chunk[-1][1]}")
            bar.update(len(chunk))
    runs: dict[str, list[dict[str, Any]]] = {name: [] for name in learners if any(j[0] == name for j in jobs)}
    for (name, seed, _), path in zip(jobs, paths, strict=True):
        with np.load(path) as data, np.load(floors[seed]) as base:
            job = {k: data[k] for k in data.files} | {k: base[k] for k in base.files}
        job["curve"] = (
            job["rmse"] if name == "ilc" else algorithm1_curve(job["rmse"], job["dof"], job["loss"])
        )
        runs[name].append(job)
    result = summarize(runs)
    result["seeds"] = seeds
    curves = {}
    for name, jobs in runs.items():  # the figure draws the rollouts that every seed of a learner reached
        shortest = min(len(j["curve"]) for j in jobs)
        curves[name] = np.array([j["curve"][:shortest] for j in jobs])
    result["figure"] = str(plot_learners(curves, out))
    out.mkdir(parents=True, exist_ok=True)
    table = out / "learners.md"
    command = " ".join(["python", "benchmarks/learners.py", *sys.argv[1:]])
    targets = json.dumps(result.get("targets"))
    table.write_text(f"Made by `{command}`.\n\n{markdown(result)}\nTargets (issue 20): `{targets}`\n")
    result["table"] = str(table)
    result["wall_s"] = time.perf_counter() - start
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="tiny run: 2 seeds, 8 rollouts per learner, one process"
    )
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1, N in [1, 100] (default 5)")
    parser.add_argument(
        "--learners", nargs="+", choices=LEARNERS, default=list(LEARNERS), help="learners to run"
    )
    parser.add_argument("--workers", type=int, default=2, help="processes, in [1, 64] (default 2)")
    parser.add_argument(
        "--out", type=Path, default=Path("results/benchmarks"), help="figure and table folder"
    )
    parser.add_argument("--cache", type=Path, default=None, help="finished jobs (default OUT/learners-cache)")
    parser.add_argument("--rerun", nargs="*", choices=LEARNERS, default=[], help="drop these learners' cache")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument(
        "--cached-only", action="store_true", help="run nothing: summarize the jobs already cached"
    )
    n_it = load_control_config().tuning.iterations
    parser.add_argument(
        "--budget",
        type=int,
        default=N_DOF * n_it,
        help=f"rollouts of BO, CMA-ES and random search, a multiple of 4 (default 4 N_it = {N_DOF * n_it})",
    )
    parser.add_argument(
        "--ilc-budget",
        type=int,
        default=ILC_BUDGET,
        help=f"ILC rollouts (iterations), >= 1 (default {ILC_BUDGET}: the 30 and 100 columns; "
        f"{N_DOF * n_it} fills the {N_DOF * n_it} column too)",
    )
    parser.add_argument(
        "--import-bo",
        type=Path,
        nargs="*",
        default=[],
        metavar="RUN_DIR",
        help="cache `pamarm tune` runs (or every seed_<s> of a `pamarm study` folder) of the default "
        "configuration as the BO jobs of their seeds",
    )
    args = parser.parse_args()
    for option, value, lo, hi in (
        ("--seeds", args.seeds, 1, 100),
        ("--workers", args.workers, 1, 64),
        ("--budget", args.budget, N_DOF, 100_000),
        ("--ilc-budget", args.ilc_budget, 1, 100_000),
    ):
        if not lo <= value <= hi:
            parser.error(f"{option}: allowed range [{lo}, {hi}], got {value}")
    if args.budget % N_DOF:
        parser.error(f"--budget: a multiple of {N_DOF} (one N_it per DoF), got {args.budget}")
    budgets = {name: args.budget for name in LEARNERS} | {"ilc": args.ilc_budget}
    if args.quick:
        args.seeds, args.workers = 2, 1
        budgets = dict.fromkeys(LEARNERS, 8)
    cache = args.cache or args.out / "learners-cache"
    for name in args.rerun:
        for path in cache.glob(f"{name}-b{budgets[name]}-s*"):
            shutil.rmtree(path) if path.is_dir() else path.unlink()
    for path in args.import_bo:
        for run_dir in tune_runs(path):
            import_tune_run(run_dir, cache)
    result = run_benchmark(
        args.learners, args.seeds, budgets, cache, args.out, args.workers, cached_only=args.cached_only
    )
    print(json.dumps(result) if args.json else json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
