"""``pamarm reproduce``: every experiment of the paper into one report directory.

Runs the step response, the ballistic experiment, the static behavior, slow tracking, the
co-contraction sweep and Algorithm 1 (with Pareto analysis), each into its own sub-folder (and,
beyond the paper, a few recorded balls returned by the model-based return), then
runs iterative learning control beside Algorithm 1 (beyond the paper), renders the tuned
hit, and writes ``report.md``: the figures, each measured number beside the
paper's (:mod:`pamarm.experiments.paper`), the choices made where the paper is silent, and where
the time went. Run again on the same folder, it resumes the tuning run it finds there (an
interrupted reproduce loses no trial); a run there with other settings is refused before
anything is simulated.

Both cores: Algorithm 1 keeps its order (DoF by DoF, each on the previous DoFs' ``θ_opt``) in
this process, then its searched front, while the experiments that do not depend on them run one
after another in a second process beside them. On a served arm (``--robot``) everything runs in
turn: one robot does one experiment at a time.

This module is the run's orchestration (which experiment runs where and when, resuming, timing);
the report's sections are :mod:`pamarm.experiments.reproduce_report`.
"""

from __future__ import annotations

import argparse
import functools
import json
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.control.params import ControlConfig, load_control_config
from pamarm.errors import UsageError
from pamarm.experiments.ball_fit import default_launches
from pamarm.experiments.ballistic import run_ballistic
from pamarm.experiments.common import (
    add_number,
    add_out_option,
    add_robot_options,
    arm_config,
    bounded_int,
    control_config,
    prepare_out,
    robot_factory,
)
from pamarm.experiments.pareto_report import run_searched_front
from pamarm.experiments.render import DEFAULT_FPS, FPS_RANGE, check_fps, render_run
from pamarm.experiments.reproduce_report import Result, write_report
from pamarm.experiments.returns_report import run_returns_section
from pamarm.experiments.static import run_static
from pamarm.experiments.step_response import run_step_response
from pamarm.experiments.sweep_p0 import run_sweep_p0
from pamarm.experiments.track import run_track
from pamarm.experiments.tuning import (
    DEFAULT_SEED,
    ITERATIONS_OPTION,
    run_config,
    run_tuning,
)
from pamarm.learning.store import DB_NAME, RESULT_NAME, StoreError, TrialStore
from pamarm.learning.tuning import OptimizerFactory, RobotFactory
from pamarm.parallel import Beside
from pamarm.robot.arm_config import ArmConfig, load_arm_config
from pamarm.robot.sim import SimulatedArm

VIDEO_SIZE = (480, 360)
"""Pixels of the video and still in the report (software rendering: a few seconds per 100 frames)."""

# --------------------------------------------------------------------------- the pipeline


def run_learners(
    out: Path,
    tune_dir: Path,
    iterations: int,
    seed: int,
    control: ControlConfig,
    arm: ArmConfig,
    robot_factory: RobotFactory | None,
    progress: bool,
) -> Result:
    """ILC on ``θ_man`` and on the tuning run's ``θ_opt`` (``iterations`` each, resumable in ``out``),
    beside the tuning run's own trials: the dict
    :func:`~pamarm.experiments.reproduce_report.learners_section` reads."""
    from pamarm.experiments.ilc import plot_learners, run_ilc
    from pamarm.learning.comparison import algorithm1_curve, trial_arrays
    from pamarm.learning.store import TrialStore

    with TrialStore.open(tune_dir, read_only=True) as store:
        trials = store.trials()
    theta_opt = np.array(json.loads((tune_dir / RESULT_NAME).read_text())["theta_opt"])
    bo = algorithm1_curve(*trial_arrays(trials))
    options = {
        "seed": seed,
        "control": control,
        "arm": arm,
        "robot_factory": robot_factory,
        "progress": progress,
    }
    ilc = run_ilc(out / "on_manual", iterations, **options)
    after = run_ilc(out / "on_optimized", iterations, theta=theta_opt, theta_source="theta_opt", **options)
    ilc_curve = np.array(ilc["rmse_per_iteration_deg"])
    curves = {
        "BO (Algorithm 1)": bo[None],
        "ILC on θ_man": ilc_curve[None],
        "BO, then ILC on θ_opt": np.concatenate([bo, np.array(after["rmse_per_iteration_deg"])])[None],
    }
    return {
        "rmse_manual_deg": ilc_curve[0].tolist(),
        "rmse_bo_deg": bo[-1].tolist(),
        "rmse_ilc_deg": ilc["rmse_final_deg"],
        "rmse_bo_ilc_deg": after["rmse_final_deg"],
        "hit_saturated_fraction_ilc": ilc["evaluation"]["hit_saturated_fraction_with"],
        "bo_rollouts": len(trials),
        "ilc_iterations": iterations,
        "figure": plot_learners(curves, out),
        "aborts": ilc["aborts"] + after["aborts"],
    }


def _timed_call(job: Callable[[], Result]) -> tuple[Result, float]:
    """``job()`` and its wall time (s)."""
    start = time.perf_counter()
    return job(), time.perf_counter() - start


def _timed(
    experiment: Callable[..., Result],
    make_robot: Callable[[], Any],
    out_dir: Path,
    seed: int,
    options: Mapping[str, Any],
) -> tuple[Result, float]:
    """``experiment`` on a new robot into ``out_dir``, and its wall time (s)."""
    start = time.perf_counter()
    result = experiment(make_robot(), out_dir=out_dir, seed=seed, **options)
    return result, time.perf_counter() - start


def check_tuning_folder(tune_dir: Path, config: Callable[[], Mapping[str, Any]]) -> Path | None:
    """The tuning run in ``tune_dir`` to resume (None: there is none), checked against ``config()``
    (the settings of the run to make, :func:`~pamarm.experiments.tuning.run_config`).

    Raises:
        UsageError: ``tune_dir`` holds a run made with other settings.
    """
    if not (tune_dir / DB_NAME).exists():
        return None
    try:
        with TrialStore.open(tune_dir, read_only=True) as store:
            store.check_compatible(config())
    except StoreError as err:
        raise UsageError(
            f"--out {tune_dir.parent}: its tuning run cannot be resumed with these settings ({err}); "
            "choose another folder, or give the settings it was made with"
        ) from None
    return tune_dir


def reproduce(
    out: str | Path,
    *,
    iterations: int | None = None,
    seed: int = DEFAULT_SEED,
    arm: ArmConfig | None = None,
    control: ControlConfig | None = None,
    optimizer_factory: OptimizerFactory | None = None,
    robot_factory: RobotFactory | None = None,
    video_size: tuple[int, int] | None = VIDEO_SIZE,
    video_fps: int = DEFAULT_FPS,
    progress: bool = True,
    ilc_iterations: int | None = None,
    returns_data: Path | None = None,
) -> dict[str, Any]:
    """Run every experiment into ``out`` (one sub-folder each) and write ``out/report.md``.

    On the simulated arm (``robot_factory`` None) the experiments other than the tuning run in a
    second process beside it (module docstring); their results are the same as in turn.

    Args:
        out: report folder (created); a tuning run already in ``out/tune`` is resumed.
        iterations: Algorithm 1's ``N_it`` per DoF, >= 1 (default ``control.tuning.iterations``).
        seed: seed of every experiment's noise and of the tuning run.
        arm, control: configurations (default: the packaged ``arm.toml`` and ``control.toml``).
        optimizer_factory: Algorithm 1's optimizer per DoF (:func:`~pamarm.experiments.tuning.run_tuning`).
        robot_factory: the robot every experiment runs on (default: a ``SimulatedArm`` with ``arm``;
            with a served arm, ``arm`` should be its configuration: the run records it).
        video_size: ``(width, height)`` in pixels of the video and still of the tuned hit (rendered
            on the simulated arm with the run's configuration); None renders none.
        video_fps: the video's frames per second of simulated time, in [1, 100] (real-time speed;
            the rendering time is proportional to it).
        progress: the tuning's progress bar on stderr.
        ilc_iterations: rollouts of each ILC run beside Algorithm 1 (default ``control.ilc.iterations``);
            0 runs none.
        returns_data: recorded ball flights (a folder per launcher position) for the section "Beyond
            the paper: returning balls" (:mod:`pamarm.experiments.returns_report`: a few flights of
            each launcher on the simulated arm with the racket, beside the tuning like the robot
            experiments); None runs none.

    Returns:
        ``report`` (path), ``time_s`` (wall time per experiment, s) and ``total_s`` (the whole
        run's wall time, s).

    Raises:
        UsageError: ``out/tune`` holds a tuning run made with other settings (nothing is run).
    """
    wall_start = time.perf_counter()
    arm = load_arm_config() if arm is None else arm
    control = load_control_config() if control is None else control
    iterations = control.tuning.iterations if iterations is None else iterations
    if not (isinstance(iterations, int) and iterations >= 1):
        raise ValueError(f"iterations must be an integer >= 1, got {iterations!r}")
    check_fps(video_fps, "video_fps")
    out = Path(out)
    tune_dir = out / "tune"
    resume = check_tuning_folder(
        tune_dir, functools.partial(run_config, control, arm, iterations, seed, optimizer_factory)
    )
    out.mkdir(parents=True, exist_ok=True)
    robot_experiments: dict[str, tuple[Callable[..., Result], dict[str, Any]]] = {
        "step_response": (run_step_response, {}),
        "ballistic": (run_ballistic, {}),
        "static": (run_static, {}),
        "track": (run_track, {"control": control}),
        "sweep_p0": (run_sweep_p0, {"control": control}),
    }
    make_robot = functools.partial(SimulatedArm, arm) if robot_factory is None else robot_factory
    jobs = {
        name: functools.partial(_timed, experiment, make_robot, out / name, seed, options)
        for name, (experiment, options) in robot_experiments.items()
    }
    if returns_data is not None:  # on its own simulated arms holding the racket, even with a served arm
        section = functools.partial(
            run_returns_section, Path(returns_data), out / "returns", seed=seed, arm=arm
        )
        jobs["returns"] = functools.partial(_timed_call, section)
    timed: dict[str, tuple[Result, float]] = {}
    # A served arm does one experiment at a time; the simulated arm is a new one per process.
    beside = Beside(jobs) if robot_factory is None else None
    try:
        if beside is None:
            timed.update({name: job() for name, job in jobs.items()})
        start = time.perf_counter()
        tune = run_tuning(
            tune_dir,
            iterations=iterations,
            seed=seed,
            resume=resume,
            control=control,
            arm=arm,
            progress=progress,
            optimizer_factory=optimizer_factory,
            robot_factory=robot_factory,
        )
        tune_s = time.perf_counter() - start
        start = time.perf_counter()
        tune_mobo = run_searched_front(
            out / "tune_mobo", iterations, seed, control, arm, robot_factory, progress
        )
        tune_mobo_s = time.perf_counter() - start
        if beside is not None:  # collected after the searched front too: the returns' balls take a while
            timed.update(beside.results())
    finally:
        if beside is not None:
            beside.close()  # done, or stopped by an error or Ctrl-C in this process
    results = {name: result for name, (result, _) in timed.items()}
    times = {name: seconds for name, (_, seconds) in timed.items()}
    results["tune"], times["tune"] = tune, tune_s
    results["tune_mobo"], times["tune_mobo"] = tune_mobo, tune_mobo_s
    ilc_iterations = control.ilc.iterations if ilc_iterations is None else ilc_iterations
    if ilc_iterations:
        start = time.perf_counter()
        results["learners"] = run_learners(
            out / "learners", tune_dir, ilc_iterations, seed, control, arm, robot_factory, progress
        )
        times["learners"] = time.perf_counter() - start
    if video_size is not None:
        start = time.perf_counter()
        results["video"] = render_run(tune_dir, out / "video", fps=video_fps, size=video_size)
        times["video"] = time.perf_counter() - start
    hitting = control.hitting.reference(arm.physics.control_period)
    wall_s = time.perf_counter() - wall_start
    report = write_report(
        out,
        results,
        times,
        arm=arm,
        hitting=hitting,
        wall_s=wall_s,
        beside=() if beside is None else beside.names,
    )
    return {"report": report, "time_s": times, "total_s": wall_s}


# --------------------------------------------------------------------------- command line


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_out_option(parser, "results/reproduce")
    add_number(
        parser,
        "--iterations",
        ITERATIONS_OPTION,
        None,
        f"BO iterations per DoF (default [tuning] iterations = {ControlConfig().tuning.iterations})",
    )
    add_number(
        parser,
        "--video-fps",
        bounded_int(*FPS_RANGE),
        DEFAULT_FPS,
        "frames per simulated second of the tuned hit's video (its rendering time grows with it)",
    )
    add_robot_options(parser, control=True, seed_help="seed of every experiment and of the tuning run")
    found = default_launches()
    returns = parser.add_mutually_exclusive_group()
    returns.add_argument(
        "--returns",
        type=Path,
        default=found,
        metavar="DIR",
        help="recorded ball flights (a folder per launcher) for the report's section on returning balls "
        f"(default: {found or 'shared/data/ball-trajectories above the repository, not found here'})",
    )
    returns.add_argument("--no-returns", action="store_true", help="leave the section on returning balls out")


def run(args: argparse.Namespace) -> dict[str, Any]:
    control, arm = control_config(args), arm_config(args)
    # In-process: reproduce's own simulated arm of configuration `arm`, one per process.
    robot = None if args.robot is None else robot_factory(args)
    out = prepare_out(args.out, args.command, args.force)
    return reproduce(
        out,
        iterations=args.iterations,
        seed=args.seed,
        arm=arm,
        control=control,
        robot_factory=robot,
        video_fps=args.video_fps,
        returns_data=None if args.no_returns else args.returns,
    )
