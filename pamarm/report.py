"""``pamarm reproduce``: every experiment of the paper into one report directory.

Runs, in order, the step response, the ballistic experiment, the static behaviour, slow
tracking, the co-contraction sweep and Algorithm 1 (with Pareto analysis), each into its own
sub-folder, and writes ``report.md``: the figures, each measured number beside the paper's,
the choices made where the paper is silent, and where the time went. Run again on the same
folder, it resumes the tuning run it finds there (an interrupted reproduce loses no trial).
"""

from __future__ import annotations

import argparse
import importlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from pamarm import cli
from pamarm.control.params import load_control_config
from pamarm.control.trajectories import peak_rates_deg
from pamarm.experiments.common import (
    add_number,
    add_out_option,
    add_robot_options,
    control_config,
    prepare_out,
)
from pamarm.experiments.tuning import DEFAULT_ITERATIONS, ITERATIONS_OPTION, run_tuning
from pamarm.robot.arm_config import load_arm_config

PAPER = {
    "rise_time_s": "≤ 0.25 (fig:step)",
    "ee_speed_peak_mps": "≈ 12",
    "ee_accel_peak_mps2": "≈ 200",
    "dof3_speed_degps": "≈ 1400",
    "dof3_accel_degps2": "≈ 28000",
    "rmse_manual_deg": [12.08, 11.06, 7.22, 3.47],
    "rmse_optimized_deg": [3.29, 2.00, 3.74, 2.11],
    "p0_band": [(0.9, 1.0), (0.5, 0.7), (0.2, 0.5), (0.6, 0.9)],
}

CHOICES = """\
- **Plant.** A MuJoCo model of the Igus arm (geometry and masses after the public pamy1 model) driven
  by Tondu-Lopez muscles fitted to a measured Festo map, braid-geometry chamber volume, ISO 6358
  valves under a 1 kHz proportional pressure loop, one shared supply, compliant tendons that go
  slack, tension-dependent capstan friction in the Bowden cables, joint friction, quantised and
  delayed encoders and noisy pressure sensors (`pamarm/robot`, constants with sources in
  `pamarm/configs/arm.toml`).
- **Ballistic protocol.** The paper does not give the switching times: both pairs switch at once,
  holding each extreme for 1.5 s; peaks are read from the true state at the physics rate (1 kHz).
- **`eq:dpcorr` with `p0 = 0`** has no control authority (`c = 0`); the slow-tracking experiment's
  "p0 = 0" is read as `eq:dp` with zero offset (minimal co-contraction).
- **`u`** is clipped to [-1, 1] before the co-contraction map; `L_act` (`eq:la`) penalises the
  unclipped `u`. Losses are means over time.
- **Algorithm 1's loss** uses only the tuned DoF's errors.
- **Sign convention.** The controller uses `e = q_des - q` so that positive gains stabilise
  (the paper's `q̃ = q - q_des` with negated gains).
- **Hitting trajectory.** No amplitudes are published; ours is in `pamarm/configs/control.toml`
  (its peak reference speeds are in the tuning section).
- **Manual parameters** were tuned by hand by the procedure documented in `pamarm/configs/control.toml`.
"""


def _run_command(command: str, out: Path, *extra: str) -> dict[str, Any]:
    """Run one CLI experiment with its default options into ``out``; its result dict."""
    args = cli.build_parser(command).parse_args([command, "--out", str(out), *extra])
    return importlib.import_module(args.module).run(args)


def _fmt(x: Any, digits: int = 2) -> str:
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


def _timed(times: dict[str, float], name: str, fn: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    start = time.perf_counter()
    result = fn()
    times[name] = time.perf_counter() - start
    return result


def _image(out: Path, path: Any, caption: str) -> str:
    return f"![{caption}]({Path(path).resolve().relative_to(out.resolve())})"


def write_report(out: Path, results: dict[str, dict[str, Any]], times: dict[str, float]) -> Path:
    """Write ``out/report.md`` from the experiments' results (the dicts their commands print)."""
    st, ba, sta, tr, sw, tu = (
        results[k] for k in ("step_response", "ballistic", "static", "track", "sweep_p0", "tune")
    )
    speed, accel = ba["joint_speed_peak_degps"], ba["joint_accel_peak_degps2"]
    ballistic_rows = [
        ["tool peak speed [m/s]", ba["ee_speed_peak_mps"], PAPER["ee_speed_peak_mps"]],
        ["tool peak acceleration [m/s²]", ba["ee_accel_peak_mps2"], PAPER["ee_accel_peak_mps2"]],
        ["DoF2 peak speed [deg/s]", speed[1], "slower than DoF3"],
        ["DoF3 peak speed [deg/s]", speed[2], PAPER["dof3_speed_degps"]],
        ["DoF3 peak acceleration [deg/s²]", accel[2], PAPER["dof3_accel_degps2"]],
        ["largest joint angle [deg]", max(ba["max_abs_q_deg"]), "inside ±85"],
    ]
    static_rows = [
        [j + 1, sta["hysteresis_width_deg"][j], sta["monotonic"][j], sta["static_range_deg"][j]]
        for j in range(4)
    ]
    track_rows = [[name, *c["rmse_deg"], *c["max_error_deg"]] for name, c in tr["cases"].items()]
    sweep_rows = [[p, *r] for p, r in zip(sw["p0"], sw["rmse_deg"], strict=True)]
    tune_rows = [
        [
            j + 1,
            tu["rmse_manual_deg"][j],
            tu["rmse_optimized_deg"][j],
            tu["rmse_optimized_deg"][j] / tu["rmse_manual_deg"][j],
            f"{PAPER['rmse_manual_deg'][j]} → {PAPER['rmse_optimized_deg'][j]}",
            tu["tenfold_iteration"][j],
            tu["p0_band"][j],
            PAPER["p0_band"][j],
        ]
        for j in range(4)
    ]
    figures = tu["files"]
    hit_speed, hit_accel = peak_rates_deg(load_control_config().hitting.reference())
    lines = [
        "# pamarm: the paper's experiments on the simulated arm",
        "",
        "Every number below was measured by `pamarm reproduce` in this run.",
        "",
        "## Pressure step (fig:step)",
        "",
        *_table(
            ["quantity", "measured", "paper"],
            [
                ["rise time to within 5 % of 3 bar [s]", st["rise_time_s"], PAPER["rise_time_s"]],
                ["overshoot [fraction of the step]", st["overshoot_frac"], "—"],
            ],
            3,
        ),
        "",
        _image(out, st["figure"], "step response"),
        "",
        "## Ballistic movements (ssec:maxvelacc, fig:highvelacc)",
        "",
        *_table(["quantity", "measured", "paper"], ballistic_rows, 1),
        "",
        _image(out, ba["figure"], "ballistic"),
        "",
        "## Static behaviour",
        "",
        *_table(["DoF", "hysteresis width [deg]", "monotonic", "static range [deg]"], static_rows, 1),
        "",
        _image(out, sta["figure"], "static"),
        "",
        "## Slow tracking with the manual PID (ssec:pidtracking, fig:tracking)",
        "",
        *_table(
            ["case", *(f"RMSE DoF{j + 1} [deg]" for j in range(4)), *(f"max DoF{j + 1}" for j in range(4))],
            track_rows,
        ),
        "",
        _image(out, tr["figure"], "slow tracking"),
        "",
        "## Co-contraction sweep on the hitting motion (eq:dpcorr)",
        "",
        f"Interior minimum on {sw['n_interior']} of 4 DoFs, at p0 = {_fmt(sw['argmin_p0'])}.",
        "",
        *_table(["p0", *(f"RMSE DoF{j + 1} [deg]" for j in range(4))], sweep_rows),
        "",
        _image(out, sw["figure"], "p0 sweep"),
        "",
        "## Bayesian optimization, Algorithm 1 (tab:perfcomp, fig:mintrace, fig:botrack, fig:pareto)",
        "",
        f"{tu['iterations']} iterations per DoF; run directory `{tu['run_dir']}`.",
        "",
        *_table(
            ["hitting reference", *(f"DoF{j + 1}" for j in range(4))],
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
                "paper",
                "10x drop at iteration",
                "p0 band near the front",
                "paper band",
            ],
            tune_rows,
        ),
        "",
        *(_image(out, figures[k], k) for k in ("mintrace", "botrack", "pareto") if k in figures),
        "",
        "## Choices where the paper is silent",
        "",
        CHOICES,
        "## Where the time went",
        "",
        *_table(
            ["part", "wall time [s]"],
            [[name, t] for name, t in times.items()] + [[f"tune: {k}", v] for k, v in tu["time_s"].items()],
            1,
        ),
        "",
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_out_option(parser, "results/reproduce")
    add_number(parser, "--iterations", ITERATIONS_OPTION, DEFAULT_ITERATIONS, "BO iterations per DoF")
    add_robot_options(parser, control=True, seed_help="seed of every experiment and of the tuning run")


def run(args: argparse.Namespace) -> dict:
    out = prepare_out(args.out, args.command, args.force)
    control, arm = control_config(args), load_arm_config(args.arm_config)
    robot_options = [f"--seed={args.seed}", *(["--force"] if args.force else [])]
    if args.arm_config is not None:
        robot_options.append(f"--arm-config={args.arm_config}")
    control_options = [] if args.control_config is None else [f"--control-config={args.control_config}"]
    times: dict[str, float] = {}
    results = {
        name: _timed(
            times,
            name,
            lambda c=command, n=name, o=extra: _run_command(c, out / n, *robot_options, *o),
        )
        for name, command, extra in (
            ("step_response", "step-response", []),
            ("ballistic", "ballistic", []),
            ("static", "static", []),
            ("track", "track", control_options),
            ("sweep_p0", "sweep-p0", control_options),
        )
    }
    tune_dir = out / "tune"
    resume = tune_dir if (tune_dir / "trials.sqlite").exists() else None  # an interrupted reproduce
    results["tune"] = _timed(
        times,
        "tune",
        lambda: run_tuning(
            tune_dir, iterations=args.iterations, seed=args.seed, resume=resume, control=control, arm=arm
        ),
    )
    report = write_report(out, results, times)
    return {"report": report, "time_s": times, "total_s": sum(times.values())}
