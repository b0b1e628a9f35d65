"""``pamarm reproduce``: every experiment of the paper into one report directory.

Runs, in order, the step response, the ballistic experiment, the static behavior, slow
tracking, the co-contraction sweep and Algorithm 1 (with Pareto analysis), each into its own
sub-folder, and writes ``report.md``: the figures, each measured number beside the paper's
(:mod:`pamarm.experiments.paper`), the choices made where the paper is silent, and where the
time went. Run again on the same folder, it resumes the tuning run it finds there (an
interrupted reproduce loses no trial).
"""

from __future__ import annotations

import argparse
import functools
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.control.params import ControlConfig, load_control_config
from pamarm.control.trajectories import Reference, peak_rates_deg
from pamarm.experiments import paper
from pamarm.experiments.ballistic import run_ballistic
from pamarm.experiments.common import (
    add_number,
    add_out_option,
    add_robot_options,
    arm_config,
    control_config,
    prepare_out,
    robot_factory,
)
from pamarm.experiments.render import render_run
from pamarm.experiments.slow_tracking import run_track
from pamarm.experiments.static import run_static
from pamarm.experiments.step_response import run_step_response
from pamarm.experiments.sweep_p0 import run_sweep_p0
from pamarm.experiments.tuning import DEFAULT_SEED, ITERATIONS_OPTION, run_tuning
from pamarm.learning.store import DB_NAME
from pamarm.learning.tuning import OptimizerFactory, RobotFactory
from pamarm.plots import DOF_LABELS
from pamarm.robot.arm_config import ArmConfig, load_arm_config
from pamarm.robot.sim import SimulatedArm

Result = dict[str, Any]
"""One experiment's result dict (what its command prints)."""
VIDEO_SIZE = (480, 360)
"""Pixels of the video and still in the report (software rendering: a few seconds per 100 frames)."""

CHOICES = """\
- **Plant.** A MuJoCo model of the Igus arm (geometry and masses after the public pamy1 model) driven
  by Tondu-Lopez muscles fitted to a measured Festo map, braid-geometry chamber volume, ISO 6358
  valves under a 1 kHz proportional pressure loop, one shared supply, compliant tendons that go
  slack, tension-dependent capstan friction in the Bowden cables, joint friction, quantized and
  delayed encoders and noisy pressure sensors (`pamarm/robot`, constants in
  `pamarm/configs/arm.toml`, their sources in `docs/calibration.md`).
- **Pressure step.** The paper's "reached within approximately 250 ms" gives no band; it is read
  as the ±5 % settling time (the time after which the pressure stays within 5 % of the target).
  The 10-90 % rise time is reported beside it.
- **Ballistic protocol.** The paper does not give the switching times: both pairs switch at once,
  holding each extreme for 1.5 s; peaks are read from the true state at the physics rate (1 kHz).
- **`eq:dpcorr` with `p0 = 0`** has no control authority (`c = 0`); the slow-tracking experiment's
  "p0 = 0" is read as `eq:dp` with zero offset (minimal co-contraction).
- **`u`** is clipped to [-1, 1] before the co-contraction map; `L_act` (`eq:la`) penalizes the
  unclipped `u`. Losses are means over time.
- **Algorithm 1's loss** uses only the tuned DoF's errors.
- **Sign convention.** The controller uses `e = q_des - q` so that positive gains stabilize
  (the paper's `q̃ = q - q_des` with negated gains).
- **Hitting trajectory.** No amplitudes are published; ours is in `pamarm/configs/control.toml`
  (its peak reference speeds are in the tuning section).
- **Manual parameters** were tuned by hand by the procedure in `docs/manual-tuning.md`; the result
  is in `pamarm/configs/control.toml`.
"""


# --------------------------------------------------------------------------- formatting


def _fmt(x: Any, digits: int = 2) -> str:
    if isinstance(x, np.ndarray | np.generic):
        x = x.tolist()
    if isinstance(x, bool | int) or x is None:
        return str(x)
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    if isinstance(x, list | tuple):
        return ", ".join(_fmt(v, digits) for v in x)
    return str(x)


def _table(header: list[str], rows: list[list[Any]], digits: int = 2) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(_fmt(c, digits) for c in row) + " |" for row in rows]


def _image(out: Path, path: Any, caption: str) -> str:
    return f"![{caption}]({Path(path).resolve().relative_to(out.resolve())})"


# --------------------------------------------------------------------------- sections


def step_section(out: Path, st: Result) -> list[str]:
    """``fig:step``: the 10-90 % rise time and the ±5 % settling time, the latter against the paper."""
    settling, published = st["settling_time_5pct_s"], paper.STEP_TIME_S
    return [
        "## Pressure step (fig:step)",
        "",
        *_table(
            ["quantity", "measured", "paper"],
            [
                ["10-90 % rise time [s]", st["rise_time_10_90_s"], "—"],
                [f"±5 % settling time at {st['target_bar']:g} bar [s]", settling, str(published)],
                ["overshoot [fraction of the step]", st["overshoot_frac"], "—"],
            ],
            3,
        ),
        "",
        f"The paper's figure is the time in which the desired pressure is reached, read here as the "
        f"±5 % settling time: measured {settling:.3f} s, {settling / published.value:.2f} times the "
        f"paper's {published.value:g} s. The 10-90 % rise time has no published counterpart.",
        "",
        _image(out, st["figure"], "step response"),
        "",
    ]


def ballistic_section(out: Path, ba: Result) -> list[str]:
    """``ssec:maxvelacc``: peak tool and joint rates against ``fig:highvelacc``."""
    speed, accel = ba["joint_speed_peak_degps"], ba["joint_accel_peak_degps2"]
    rows = [
        ["tool peak speed [m/s]", ba["ee_speed_peak_mps"], str(paper.TOOL_SPEED_PEAK)],
        ["tool peak acceleration [m/s²]", ba["ee_accel_peak_mps2"], str(paper.TOOL_ACCEL_PEAK)],
        [f"{DOF_LABELS[1]} peak speed [deg/s]", speed[1], f"slower than {DOF_LABELS[2]}"],
        [f"{DOF_LABELS[2]} peak speed [deg/s]", speed[2], str(paper.DOF3_SPEED_PEAK)],
        [f"{DOF_LABELS[2]} peak acceleration [deg/s²]", accel[2], str(paper.DOF3_ACCEL_PEAK)],
        ["largest joint angle [deg]", max(ba["max_abs_q_deg"]), "inside ±85"],
    ]
    return [
        "## Ballistic movements (ssec:maxvelacc, fig:highvelacc)",
        "",
        *_table(["quantity", "measured", "paper"], rows, 1),
        "",
        _image(out, ba["figure"], "ballistic"),
        "",
    ]


def static_section(out: Path, sta: Result) -> list[str]:
    """Hysteresis width, monotonicity and static range per DoF."""
    rows = [
        [label, sta["hysteresis_width_deg"][j], sta["monotonic"][j], sta["static_range_deg"][j]]
        for j, label in enumerate(DOF_LABELS)
    ]
    return [
        "## Static behavior",
        "",
        *_table(["DoF", "hysteresis width [deg]", "monotonic", "static range [deg]"], rows, 1),
        "",
        _image(out, sta["figure"], "static"),
        "",
    ]


def tracking_section(out: Path, tr: Result) -> list[str]:
    """``fig:tracking``: RMSE and largest error per case and DoF."""
    rows = [[name, *c["rmse_deg"], *c["max_error_deg"]] for name, c in tr["cases"].items()]
    header = ["case", *(f"RMSE {d} [deg]" for d in DOF_LABELS), *(f"max {d}" for d in DOF_LABELS)]
    return [
        "## Slow tracking with the manual PID (ssec:pidtracking, fig:tracking)",
        "",
        *_table(header, rows),
        "",
        _image(out, tr["figure"], "slow tracking"),
        "",
    ]


def sweep_section(out: Path, sw: Result) -> list[str]:
    """``eq:dpcorr``: hitting-motion RMSE per ``p0`` grid point and DoF."""
    rows = [[p, *r] for p, r in zip(sw["p0"], sw["rmse_deg"], strict=True)]
    return [
        "## Co-contraction sweep on the hitting motion (eq:dpcorr)",
        "",
        f"Interior minimum on {sw['n_interior']} of 4 DoFs, at p0 = {_fmt(sw['argmin_p0'])}.",
        "",
        *_table(["p0", *(f"RMSE {d} [deg]" for d in DOF_LABELS)], rows),
        "",
        _image(out, sw["figure"], "p0 sweep"),
        "",
    ]


def tuning_section(out: Path, tu: Result, hitting: Reference) -> list[str]:
    """Algorithm 1: the hitting reference's peak rates, ``tab:perfcomp`` and the ``p0`` bands, figures."""
    hit_speed, hit_accel = peak_rates_deg(hitting)
    rows = [
        [
            label,
            tu["rmse_manual_deg"][j],
            tu["rmse_optimized_deg"][j],
            tu["rmse_optimized_deg"][j] / tu["rmse_manual_deg"][j],
            f"{paper.RMSE_MANUAL_DEG[j]:.2f} → {paper.RMSE_OPTIMIZED_DEG[j]:.2f}",
            tu["tenfold_iteration"][j],
            tu["p0_band"][j],
            paper.P0_BAND[j],
        ]
        for j, label in enumerate(DOF_LABELS)
    ]
    figures = tu["files"]
    return [
        "## Bayesian optimization, Algorithm 1 (tab:perfcomp, fig:mintrace, fig:botrack, fig:pareto)",
        "",
        f"{tu['iterations']} iterations per DoF; run directory `{tu['run_dir']}`.",
        "",
        *_table(
            ["hitting reference", *DOF_LABELS],
            [["peak speed [deg/s]", *hit_speed], ["peak acceleration [deg/s²]", *hit_accel]],
            0,
        ),
        "",
        *_table(
            [
                "DoF",
                "RMSE manual [deg]",
                "RMSE optimized [deg]",
                "ratio",
                "paper (tab:perfcomp)",
                "10x drop at iteration",
                "p0 band near the front",
                "paper band (fig:pareto)",
            ],
            rows,
        ),
        "",
        *(_image(out, figures[k], k) for k in ("mintrace", "botrack", "pareto") if k in figures),
        "",
    ]


def choices_section() -> list[str]:
    """The choices made where the paper is silent."""
    return ["## Choices where the paper is silent", "", CHOICES]


def video_section(out: Path, video: Result | None) -> list[str]:
    """``fig:video``: the still of the tuned hit (zero, start, hit, back to zero) and its video."""
    if video is None:
        return ["## The hit (fig:video)", "", "Not rendered (`reproduce(video_size=None)`).", ""]
    link = Path(video["video"]).resolve().relative_to(out.resolve())
    return [
        "## The hit (fig:video)",
        "",
        _image(out, video["still"], "fig:video: zero position, start position, hit, back to zero; θ_opt"),
        "",
        f"The whole motion at real-time speed, the desired pose as a ghost arm: [{link}]({link}).",
        "",
    ]


def times_section(times: Mapping[str, float], tune_times: Mapping[str, float]) -> list[str]:
    """Wall time per experiment, and the tuning's own split."""
    rows = [[name, t] for name, t in times.items()] + [[f"tune: {k}", v] for k, v in tune_times.items()]
    return ["## Where the time went", "", *_table(["part", "wall time [s]"], rows, 1), ""]


def write_report(
    out: Path, results: Mapping[str, Result], times: Mapping[str, float], hitting: Reference
) -> Path:
    """Write ``out/report.md`` from the experiments' results.

    ``results`` maps ``step_response``, ``ballistic``, ``static``, ``track``, ``sweep_p0`` and
    ``tune`` to each one's result dict, and ``video`` to the paths of :func:`render_run` (absent:
    not rendered), as :func:`reproduce` collects them.

    ``times`` is the wall time per experiment (s); ``hitting`` the hitting reference Algorithm 1
    tracked (its peak rates are tabulated).
    """
    lines = [
        "# pamarm: the paper's experiments on the simulated arm",
        "",
        "Every number below was measured by `pamarm reproduce` in this run.",
        "",
        *step_section(out, results["step_response"]),
        *ballistic_section(out, results["ballistic"]),
        *static_section(out, results["static"]),
        *tracking_section(out, results["track"]),
        *sweep_section(out, results["sweep_p0"]),
        *tuning_section(out, results["tune"], hitting),
        *video_section(out, results.get("video")),
        *choices_section(),
        *times_section(times, results["tune"]["time_s"]),
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


# --------------------------------------------------------------------------- the pipeline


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
    progress: bool = True,
) -> dict[str, Any]:
    """Run every experiment into ``out`` (one sub-folder each) and write ``out/report.md``.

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
        progress: the tuning's progress bar on stderr.

    Returns:
        ``report`` (path), ``time_s`` (wall time per experiment, s) and ``total_s``.
    """
    arm = load_arm_config() if arm is None else arm
    control = load_control_config() if control is None else control
    iterations = control.tuning.iterations if iterations is None else iterations
    if not (isinstance(iterations, int) and iterations >= 1):
        raise ValueError(f"iterations must be an integer >= 1, got {iterations!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tune_dir = out / "tune"
    resume = tune_dir if (tune_dir / DB_NAME).exists() else None  # an interrupted reproduce
    robot_experiments: dict[str, tuple[Callable[..., Result], dict[str, Any]]] = {
        "step_response": (run_step_response, {}),
        "ballistic": (run_ballistic, {}),
        "static": (run_static, {}),
        "track": (run_track, {"control": control}),
        "sweep_p0": (run_sweep_p0, {"control": control}),
    }
    make_robot = functools.partial(SimulatedArm, arm) if robot_factory is None else robot_factory
    times: dict[str, float] = {}
    results: dict[str, Result] = {}
    for name, (experiment, options) in robot_experiments.items():
        start = time.perf_counter()
        results[name] = experiment(make_robot(), out_dir=out / name, seed=seed, **options)
        times[name] = time.perf_counter() - start
    start = time.perf_counter()
    results["tune"] = run_tuning(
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
    times["tune"] = time.perf_counter() - start
    if video_size is not None:
        start = time.perf_counter()
        results["video"] = render_run(tune_dir, out / "video", size=video_size)
        times["video"] = time.perf_counter() - start
    hitting = control.hitting.reference(arm.physics.control_period)
    report = write_report(out, results, times, hitting)
    return {"report": report, "time_s": times, "total_s": sum(times.values())}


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
    add_robot_options(parser, control=True, seed_help="seed of every experiment and of the tuning run")


def run(args: argparse.Namespace) -> dict[str, Any]:
    control, arm, robot = control_config(args), arm_config(args), robot_factory(args)
    out = prepare_out(args.out, args.command, args.force)
    return reproduce(
        out, iterations=args.iterations, seed=args.seed, arm=arm, control=control, robot_factory=robot
    )
