"""``pamarm tune``: Algorithm 1 (``alg:bo``) on the simulated arm (``ssec:botrack``).

Runs (or, with ``--resume``, continues) the per-DoF Bayesian optimization of :mod:`pamarm.learning.tuning`
on the default :class:`~pamarm.robot.sim.SimulatedArm` with ``pamarm/configs/control.toml`` and
``pamarm/configs/arm.toml``, storing every trial in ``RUN_DIR/trials.sqlite``. Afterwards it rolls out
``θ_man`` and ``θ_opt`` on the hitting trajectory (same noise seed for both), saves both traces
(``trace_manual.npz``, ``trace_optimized.npz``) and writes into the run directory:

* ``mintrace.png`` (``fig:mintrace``): smallest loss so far per DoF vs iteration, log scale;
* ``botrack.png`` (``fig:botrack``): desired, manual and optimized joint angles per DoF;
* ``pareto.png`` (``fig:pareto``): per DoF each successful trial at ``(L_pos, L_vel)``,
  coloured by ``p0``, zoomed to the estimated Pareto front (``eq:pareto``), front drawn;
* ``perfcomp.md`` (``tab:perfcomp``): RMSE manual vs optimized per DoF beside the paper's;
* ``result.json``: the result dict below.

Iteration numbers in results are 0-based (iteration ``k`` is the ``k+1``-th trial of a DoF).
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.config import from_dict, to_dict
from pamarm.control.controller import P0, THETA_NAMES
from pamarm.control.params import ControlConfig, load_control_config
from pamarm.control.trace import Trace
from pamarm.learning.losses import rmse_deg
from pamarm.learning.pareto import near_front_mask, p0_band, pareto_front
from pamarm.learning.store import Trial, TrialStore
from pamarm.learning.tuning import RobotFactory, TuningProblem, TuningResult, rollout_theta, tune
from pamarm.plots import DOF_LABELS, new_figure, save
from pamarm.robot.arm_config import ArmConfig, load_arm_config
from pamarm.robot.interface import N_DOF

log = logging.getLogger(__name__)

DEFAULT_ITERATIONS = 200
"""``N_it`` of ``fig:mintrace``: 200 iterations per DoF."""
DEFAULT_SEED = 0

PAPER_RMSE_MANUAL = (12.08, 11.06, 7.22, 3.47)
PAPER_RMSE_OPTIMIZED = (3.29, 2.00, 3.74, 2.11)
"""``tab:perfcomp``, per DoF (the paper's table gives no unit; read as degrees)."""
PAPER_P0_BAND = ((0.9, 1.0), (0.5, 0.7), (0.2, 0.5), (0.6, 0.9))
"""``fig:pareto``: the dominant ``p0`` range close to the Pareto front, per DoF."""

P0_BAND_REL_TOL = 0.2
"""A trial is near the front when some front point scaled by 1.2 is no worse in both losses."""
P0_BAND_QUANTILES = (0.1, 0.9)
PARETO_ZOOM_REL_TOL = 1.0
"""``fig:pareto`` is zoomed to the trials within a factor 2 of the front."""

CONTROL_SECTIONS = ("manual", "bounds", "weights", "hitting", "safety")
"""The parts of the control configuration that Algorithm 1 reads (recorded in the store)."""
TRACE_MANUAL, TRACE_OPTIMIZED = "trace_manual", "trace_optimized"
_OPTIMIZER_SETTINGS = (
    "n_initial",
    "output_warp",
    "refit_every",
    "warm_maxiter",
    "num_restarts",
    "raw_samples",
    "local_samples",
    "acq_maxiter",
    "num_threads",
)


# --------------------------------------------------------------------------- the run


def run_config(control: ControlConfig, arm: ArmConfig, iterations: int, seed: int) -> dict[str, Any]:
    """Everything that determines the trials, as stored in (and compared against) the run's database."""
    problem = make_problem(control, arm, iterations, seed)
    optimizer = problem.optimizer(0)
    return {
        "robot": "SimulatedArm",
        "control": {name: to_dict(getattr(control, name)) for name in CONTROL_SECTIONS},
        "arm": to_dict(arm),
        "iterations": iterations,
        "seed": seed,
        "include": None if problem.include is None else list(problem.include),
        "optimizer": {name: getattr(optimizer, name) for name in _OPTIMIZER_SETTINGS},
    }


def stored_control(config: Mapping[str, Any]) -> ControlConfig:
    """The control configuration recorded in a run's ``config`` (sections not recorded take defaults)."""
    return from_dict(ControlConfig, config["control"])


def make_problem(control: ControlConfig, arm: ArmConfig, iterations: int, seed: int) -> TuningProblem:
    """Algorithm 1's inputs for the simulated arm: hitting reference at the arm's control period."""
    lower, upper = control.bounds.arrays()
    w = control.weights
    return TuningProblem(
        reference=control.hitting.reference(arm.physics.control_period),
        theta_manual=control.manual.array(),
        lower=lower,
        upper=upper,
        weights=(w.w_pos, w.w_vel, w.w_act),
        iterations=iterations,
        seed=seed,
        monitor=control.safety.monitor(),
    )


def sim_factory(arm: ArmConfig) -> RobotFactory:
    """A fresh :class:`SimulatedArm` (configuration ``arm``) per rollout, seeded with the rollout's seed."""
    from pamarm.robot.sim import SimulatedArm

    def build(seed: int) -> SimulatedArm:
        robot = SimulatedArm(arm)
        robot.reset(seed=seed)
        return robot

    return build


def run_tuning(
    out_dir: str | Path | None = None,
    iterations: int | None = None,
    seed: int | None = None,
    resume: str | Path | None = None,
    *,
    control: ControlConfig | None = None,
    arm: ArmConfig | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Run (or resume) Algorithm 1 on the simulated arm and write traces, figures and tables.

    Args:
        out_dir: new run directory (default ``runs/<timestamp>``); must not hold a run already.
        iterations: ``N_it`` per DoF (default 200; on resume the stored value).
        seed: run seed (default 0; on resume the stored value).
        resume: an existing run directory to continue; its stored configuration must equal the
            requested one (configs, ``iterations``, ``seed``, optimizer settings).
        control, arm: configurations (default: ``pamarm/configs/control.toml``, ``pamarm/configs/arm.toml``).
        progress: tqdm progress bar on stderr.

    Returns:
        The result dict (keys in :func:`result_dict`).
    """
    total_start = time.perf_counter()
    control = load_control_config() if control is None else control
    arm = load_arm_config() if arm is None else arm
    if resume is not None:
        if out_dir is not None and Path(out_dir).resolve() != Path(resume).resolve():
            raise ValueError(f"--out ({out_dir}) and --resume ({resume}) name different directories")
        store = TrialStore.open(resume)
        try:
            iterations = store.config["iterations"] if iterations is None else iterations
            seed = store.seed if seed is None else seed
            store.check_compatible(run_config(control, arm, iterations, seed))
        except BaseException:
            store.close()
            raise
        log.info("resuming %s: %d trial(s) stored", store.run_dir, len(store))
    else:
        iterations = DEFAULT_ITERATIONS if iterations is None else iterations
        seed = DEFAULT_SEED if seed is None else seed
        out = Path("runs") / time.strftime("%Y%m%d-%H%M%S") if out_dir is None else Path(out_dir)
        config = run_config(control, arm, iterations, seed)  # validates before anything is written
        store = TrialStore.create(out, config, seed)
    with store:
        problem = make_problem(control, arm, iterations, seed)
        factory = sim_factory(arm)
        result = tune(factory, problem, store, progress=progress)

        start = time.perf_counter()
        manual = rollout_theta(factory, problem, problem.theta_manual, problem.evaluation_seed)
        optimized = rollout_theta(factory, problem, result.theta_opt, problem.evaluation_seed)
        store.save_trace(TRACE_MANUAL, manual)
        store.save_trace(TRACE_OPTIMIZED, optimized)
        evaluation_s = time.perf_counter() - start

        start = time.perf_counter()
        files = write_outputs(store.run_dir, result, manual, optimized)
        figures_s = time.perf_counter() - start

        new = result.trials[result.resumed :]
        time_s = {
            "simulation": sum(t.wall_s for t in new) + evaluation_s,
            "optimizer": sum(t.ask_s for t in new),
            "figures": figures_s,
            "total": time.perf_counter() - total_start,
        }
        out = result_dict(result, manual, optimized, store.run_dir, time_s, files)
        (store.run_dir / "result.json").write_text(json.dumps(out, indent=1))
        return out


# --------------------------------------------------------------------------- summaries


def tenfold_iteration(trace: np.ndarray) -> int | None:
    """First 0-based iteration where the min-objective ``trace`` (N,) is <= 1/10 of its first finite value."""
    finite = np.flatnonzero(np.isfinite(trace))
    if finite.size == 0:
        return None
    hits = np.flatnonzero(trace <= trace[finite[0]] / 10.0)
    return int(hits[0]) if hits.size else None


def objective_points(trials: Sequence[Trial], dof: int) -> tuple[np.ndarray, np.ndarray]:
    """``(points (K, 2), p0 (K,))``: ``(L_pos, L_vel)`` of DoF ``dof`` and ``p0`` of its successful trials.

    Only trials whose losses are both > 0 are kept (relative front distances need them).
    """
    own = [t for t in trials if t.dof == dof and not t.failed]
    points = np.array([[t.losses.pos[dof], t.losses.vel[dof]] for t in own]).reshape(-1, 2)
    p0 = np.array([t.theta[P0] for t in own])
    keep = np.all(points > 0.0, axis=1)
    return points[keep], p0[keep]


def p0_bands(trials: Sequence[Trial]) -> list[tuple[float, float] | None]:
    """Per DoF the ``p0`` band near the front (:func:`.pareto.p0_band`), None without trials."""
    bands: list[tuple[float, float] | None] = []
    for dof in range(N_DOF):
        points, p0 = objective_points(trials, dof)
        bands.append(p0_band(points, p0, P0_BAND_REL_TOL, P0_BAND_QUANTILES) if len(points) else None)
    return bands


def _nan_to_none(values: np.ndarray) -> list[float | None]:
    return [float(v) if np.isfinite(v) else None for v in np.asarray(values, dtype=float)]


def result_dict(
    result: TuningResult,
    manual: Trace,
    optimized: Trace,
    run_dir: Path,
    time_s: Mapping[str, float],
    files: Mapping[str, Path],
) -> dict[str, Any]:
    """The JSON result of ``pamarm tune``.

    Keys: ``rmse_manual_deg``, ``rmse_optimized_deg``, ``best_loss`` (4 each), ``iterations``,
    ``run_dir``; and ``rmse_paper_deg``, ``rollout_status``, ``theta_names``, ``theta_opt``
    (4 x 7), ``best_iteration``, ``tenfold_iteration`` (0-based, None if never),
    ``p0_band`` / ``p0_band_paper`` (``[lo, hi]`` per DoF), ``n_failed``, ``resumed_trials``,
    ``time_s`` (this invocation: simulation, optimizer, figures, total), ``ask_s`` (per DoF:
    the optimizer time of the last iteration and the largest), ``files``.
    """
    by_dof = [[t for t in result.trials if t.dof == dof] for dof in range(N_DOF)]
    return {
        "rmse_manual_deg": rmse_deg(manual).tolist(),
        "rmse_optimized_deg": rmse_deg(optimized).tolist(),
        "best_loss": _nan_to_none(result.best_loss),
        "iterations": result.iterations,
        "run_dir": str(run_dir),
        "rmse_paper_deg": {"manual": list(PAPER_RMSE_MANUAL), "optimized": list(PAPER_RMSE_OPTIMIZED)},
        "rollout_status": {"manual": str(manual.status), "optimized": str(optimized.status)},
        "theta_names": list(THETA_NAMES),
        "theta_opt": result.theta_opt.tolist(),
        "best_iteration": result.best_iteration.tolist(),
        "tenfold_iteration": [tenfold_iteration(trace) for trace in result.min_trace],
        "p0_band": [None if b is None else list(b) for b in p0_bands(result.trials)],
        "p0_band_paper": [list(b) for b in PAPER_P0_BAND],
        "n_failed": [sum(t.failed for t in own) for own in by_dof],
        "resumed_trials": result.resumed,
        "time_s": dict(time_s),
        "ask_s": {
            "last": [own[-1].ask_s if own else None for own in by_dof],
            "max": [max((t.ask_s for t in own), default=None) for own in by_dof],
        },
        "files": {name: str(path) for name, path in files.items()},
    }


# --------------------------------------------------------------------------- figures and tables


def write_outputs(run_dir: Path, result: TuningResult, manual: Trace, optimized: Trace) -> dict[str, Path]:
    """Write ``fig:mintrace``, ``fig:botrack``, ``fig:pareto`` and ``tab:perfcomp`` into ``run_dir``."""
    return {
        "mintrace": plot_mintrace(result.min_trace, run_dir),
        "botrack": plot_botrack(manual, optimized, run_dir),
        "pareto": plot_pareto(result.trials, run_dir),
        "perfcomp": write_perfcomp(rmse_deg(manual), rmse_deg(optimized), run_dir),
    }


def plot_mintrace(min_trace: np.ndarray, out_dir: str | Path, name: str = "mintrace") -> Path:
    """``fig:mintrace``: the (4, N) smallest loss so far per DoF against iteration (1..N), log y."""
    fig, ax = new_figure(width=7.0, height=4.3)
    iterations = np.arange(1, min_trace.shape[1] + 1)
    for dof, trace in enumerate(min_trace):
        ax.plot(iterations, trace, label=DOF_LABELS[dof])
    ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("minimum objective so far")
    ax.set_title("Minimum overall objective trace")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    return save(fig, out_dir, name)


def plot_botrack(manual: Trace, optimized: Trace, out_dir: str | Path, name: str = "botrack") -> Path:
    """``fig:botrack``: desired, manual and optimized joint angles (deg) per DoF against time (s)."""
    fig, axes = new_figure(1, N_DOF, width=16.0, height=4.0)
    for dof, ax in enumerate(axes):
        ax.plot(manual.t, np.rad2deg(manual.q_des[:, dof]), "k--", lw=1.2, label=r"$q^{des}$")
        ax.plot(manual.t, np.rad2deg(manual.q[:, dof]), lw=1.0, label=r"$q^{man}$")
        ax.plot(optimized.t, np.rad2deg(optimized.q[:, dof]), lw=1.0, label=r"$q^{opt}$")
        ax.set_title(DOF_LABELS[dof])
        ax.set_xlabel("time (s)")
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("joint angle (deg)")
    axes[0].legend()
    fig.suptitle("Tracking on the fast trajectory: manual vs. Bayesian optimization")
    return save(fig, out_dir, name)


def plot_pareto(trials: Sequence[Trial], out_dir: str | Path, name: str = "pareto") -> Path:
    """``fig:pareto``: per DoF each successful trial at ``(L_pos, L_vel)``, coloured by ``p0``, zoomed.

    The view is the bounding box of the trials within :data:`PARETO_ZOOM_REL_TOL` of the front
    (so trials far from it lie outside, as in the paper); the front is drawn as a staircase.
    """
    fig, axes = new_figure(1, N_DOF, width=17.0, height=4.2)
    scatter = None
    for dof, ax in enumerate(axes):
        points, p0 = objective_points(trials, dof)
        ax.set_title(DOF_LABELS[dof])
        ax.set_xlabel(r"$L_{pos}$ (rad$^2$)")
        if len(points) == 0:
            ax.text(0.5, 0.5, "no successful trial", ha="center", va="center", transform=ax.transAxes)
            continue
        front = pareto_front(points)
        scatter = ax.scatter(points[:, 0], points[:, 1], c=p0, cmap="viridis", vmin=0.0, vmax=1.0, s=14)
        ax.step(front[:, 0], front[:, 1], where="post", color="k", lw=1.0, label="Pareto front")
        near = points[near_front_mask(points, PARETO_ZOOM_REL_TOL)]
        lo, hi = near.min(axis=0), near.max(axis=0)
        pad = 0.05 * np.maximum(hi - lo, 1e-12 + 0.05 * hi)
        ax.set_xlim(lo[0] - pad[0], hi[0] + pad[0])
        ax.set_ylim(lo[1] - pad[1], hi[1] + pad[1])
        ax.ticklabel_format(style="sci", scilimits=(-2, 3))
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel(r"$L_{vel}$ (rad$^2$/s$^2$)")
    axes[0].legend(loc="upper right")
    if scatter is not None:
        fig.colorbar(scatter, ax=axes[-1], label=r"$p_0$")
    fig.suptitle("Objective space: co-contraction near the Pareto front")
    return save(fig, out_dir, name)


def write_perfcomp(
    rmse_manual: np.ndarray, rmse_optimized: np.ndarray, out_dir: str | Path, name: str = "perfcomp"
) -> Path:
    """``tab:perfcomp`` as a markdown table: RMSE (deg) manual vs optimized per DoF, beside the paper's."""
    lines = [
        "| DoF | RMSE manual (deg) | RMSE optimized (deg) | paper manual | paper optimized |",
        "|---|---|---|---|---|",
    ]
    for dof in range(N_DOF):
        lines.append(
            f"| {dof + 1} | {rmse_manual[dof]:.2f} | {rmse_optimized[dof]:.2f} | "
            f"{PAPER_RMSE_MANUAL[dof]:.2f} | {PAPER_RMSE_OPTIMIZED[dof]:.2f} |"
        )
    path = Path(out_dir) / f"{name}.md"
    path.write_text("\n".join(lines) + "\n")
    return path


# --------------------------------------------------------------------------- command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--iterations",
        type=int,
        default=None,
        help=f"iterations per DoF, N_it (default {DEFAULT_ITERATIONS}; on --resume the stored value)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=None,
        help=f"run seed (default {DEFAULT_SEED}; on --resume the stored value)",
    )
    parser.add_argument("--out", type=Path, default=None, help="new run directory (default runs/<timestamp>)")
    parser.add_argument("--resume", type=Path, default=None, metavar="RUN_DIR", help="continue this run")


def run(args: argparse.Namespace) -> dict[str, Any]:
    return run_tuning(args.out, args.iterations, args.seed, args.resume)
