"""The report of ``pamarm reproduce``: ``report.md``'s sections from the experiments' result dicts.

Each ``*_section`` function turns one experiment's result dict (what its command prints) into
Markdown lines: a table of the measured numbers beside the paper's
(:mod:`pamarm.experiments.paper`, with the paper's figure and equation labels), a sentence where a
number needs reading, and the experiment's figure linked relative to the report folder.
:func:`write_report` puts them in the order of the paper and adds the choices made where the paper
is silent (:data:`CHOICES`) and where the time went. Pure: nothing here runs an experiment
(:mod:`pamarm.experiments.reproduce` does); only :func:`saturation_section` reads the tuning run's
stored traces and draws a figure.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.control.trace import Trace
from pamarm.control.trajectories import Reference, peak_rates_deg
from pamarm.experiments import paper
from pamarm.experiments.ballistic import HOLD_S, SWITCHED_DOFS
from pamarm.experiments.pareto_report import pareto_section
from pamarm.experiments.returns_report import returns_section
from pamarm.experiments.tuning import TRACE_MANUAL, TRACE_OPTIMIZED
from pamarm.experiments.tuning_figures import plot_saturation
from pamarm.plots import DOF_LABELS
from pamarm.robot.arm_config import ArmConfig
from pamarm.robot.interface import N_DOF

Result = dict[str, Any]
"""One experiment's result dict (what its command prints)."""

CHOICES = f"""\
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
  holding each extreme for {HOLD_S:g} s; peaks are read from the true state at the physics rate (1 kHz).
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


def ballistic_section(out: Path, ba: Result, joint_limit_deg: float) -> list[str]:
    """``ssec:maxvelacc``: peak tool and joint rates, true and measured, against ``fig:highvelacc``;
    the largest angle against the mechanical stops at ``±joint_limit_deg``."""
    speed, accel = ba["joint_speed_peak_degps"], ba["joint_accel_peak_degps2"]
    speed_m, accel_m = ba["joint_speed_peak_measured_degps"], ba["joint_accel_peak_measured_degps2"]
    rows = [
        [
            "tool peak speed [m/s]",
            ba["ee_speed_peak_mps"],
            ba["ee_speed_peak_measured_mps"],
            str(paper.TOOL_SPEED_PEAK),
        ],
        [
            "tool peak acceleration [m/s²]",
            ba["ee_accel_peak_mps2"],
            ba["ee_accel_peak_measured_mps2"],
            str(paper.TOOL_ACCEL_PEAK),
        ],
        [f"{DOF_LABELS[1]} peak speed [deg/s]", speed[1], speed_m[1], f"slower than {DOF_LABELS[2]}"],
        [f"{DOF_LABELS[2]} peak speed [deg/s]", speed[2], speed_m[2], str(paper.DOF3_SPEED_PEAK)],
        [f"{DOF_LABELS[2]} peak acceleration [deg/s²]", accel[2], accel_m[2], str(paper.DOF3_ACCEL_PEAK)],
        ["largest joint angle [deg]", max(ba["max_abs_q_deg"]), "", f"inside ±{joint_limit_deg:g}"],
    ]
    return [
        "## Ballistic movements (ssec:maxvelacc, fig:highvelacc)",
        "",
        f"True: the simulated state at {ba['sample_rate_hz']:.0f} Hz. Measured: the reported encoder angles "
        f"at {ba['measured_sample_rate_hz']:.0f} Hz, differentiated by central differences, as a log of the "
        "real arm gives them (docs/calibration.md, Measured peaks).",
        "",
        *_table(["quantity", "true", "measured", "paper"], rows, 1),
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
        f"Interior minimum on {sw['n_interior']} of {N_DOF} DoFs, at p0 = {_fmt(sw['argmin_p0'])}.",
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


def saturation_section(out: Path, tu: Result, ba: Result, hitting: Reference) -> list[str]:
    """The hit against the arm's authority: per DoF the fraction of the hit with ``|u_raw| >= 1`` under
    θ_man and θ_opt, ``u_raw`` over the hit, and the reference's peak rates beside the ballistic limits."""
    run_dir = Path(tu["run_dir"])
    manual, optimized = (Trace.load(run_dir / f"{name}.npz") for name in (TRACE_MANUAL, TRACE_OPTIMIZED))
    hit = (tu["hit_window_s"][0], tu["hit_window_s"][1])
    figure = plot_saturation({"θ_man": manual, "θ_opt": optimized}, hit, out)
    hit_speed, hit_accel = peak_rates_deg(hitting)
    speed, accel = ba["joint_speed_peak_measured_degps"], ba["joint_accel_peak_measured_degps2"]
    limit_speed = [speed[j] if j in SWITCHED_DOFS else "—" for j in range(len(DOF_LABELS))]
    limit_accel = [accel[j] if j in SWITCHED_DOFS else "—" for j in range(len(DOF_LABELS))]
    return [
        "## Saturation on the hit",
        "",
        f"Fraction of the hit ({hit[0]:g}–{hit[1]:g} s) with |u_raw| ≥ 1, where the co-contraction map "
        "(eq:dpcorr) is saturated and the muscles cannot follow the reference whatever the gains:",
        "",
        *_table(
            ["parameters", *DOF_LABELS],
            [["θ_man", *tu["saturation_manual"]], ["θ_opt", *tu["saturation_optimized"]]],
        ),
        "",
        "The hitting reference's peak rates beside the arm's ballistic limits (min/max switching of DoF2 and "
        "DoF3, measured path; DoF1 and DoF4 are not switched there):",
        "",
        *_table(
            ["", *DOF_LABELS],
            [
                ["reference peak speed [deg/s]", *hit_speed],
                ["ballistic peak speed [deg/s]", *limit_speed],
                ["reference peak acceleration [deg/s²]", *hit_accel],
                ["ballistic peak acceleration [deg/s²]", *limit_accel],
            ],
            0,
        ),
        "",
        _image(out, figure, "u_raw over the hit"),
        "",
    ]


def learners_section(out: Path, le: Result) -> list[str]:
    """Beyond the paper: Algorithm 1 and ILC side by side on this run's rollouts (table, figure)."""
    rows = [
        [
            label,
            le["rmse_manual_deg"][j],
            le["rmse_bo_deg"][j],
            le["rmse_ilc_deg"][j],
            le["rmse_bo_ilc_deg"][j],
            le["hit_saturated_fraction_ilc"][j],
        ]
        for j, label in enumerate(DOF_LABELS)
    ]
    r, n = le["bo_rollouts"], le["ilc_iterations"]
    return [
        "## Beyond the paper: learners side by side",
        "",
        f"Rollouts on the arm as the currency: Algorithm 1 (BO, the run above, {r} rollouts), iterative "
        f"learning control of a feedforward on top of θ_man ({n} rollouts, `pamarm ilc`, `docs/ilc.md`) "
        f"and on top of that run's θ_opt ({r} + {n} rollouts). Each RMSE is that of the learner's last "
        "rollout (BO: its best trial per DoF). One seed; the full comparison over seeds with CMA-ES and "
        "random search is `docs/results/learners.md` (`benchmarks/learners.py`).",
        "",
        *_table(
            [
                "DoF",
                "θ_man RMSE [deg]",
                f"BO after {r} [deg]",
                f"ILC on θ_man after {n} [deg]",
                f"BO then ILC after {r} + {n} [deg]",
                "hit clipped, ILC on θ_man [fraction]",
            ],
            rows,
        ),
        "",
        _image(out, le["figure"], "RMSE against rollouts per DoF"),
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


def times_section(
    times: Mapping[str, float], tune_times: Mapping[str, float], wall_s: float, beside: tuple[str, ...]
) -> list[str]:
    """Wall time per experiment, the tuning's own split, and the whole run's wall time ``wall_s`` (s);
    the experiments named in ``beside`` ran in a second process during the tuning and its searched front."""
    rows = [[f"{name} (beside the tuning)" if name in beside else name, t] for name, t in times.items()]
    rows += [[f"tune: {k}", v] for k, v in tune_times.items()] + [["whole run (wall)", wall_s]]
    note = (
        [
            f"{', '.join(beside)} ran one after another in a second process while the tuning and its "
            "searched front ran: their times overlap those, so the whole run's wall time is measured, "
            "not summed.",
            "",
        ]
        if beside
        else []
    )
    return ["## Where the time went", "", *_table(["part", "wall time [s]"], rows, 1), "", *note]


def write_report(
    out: Path,
    results: Mapping[str, Result],
    times: Mapping[str, float],
    *,
    arm: ArmConfig,
    hitting: Reference,
    wall_s: float,
    beside: tuple[str, ...] = (),
) -> Path:
    """Write ``out/report.md`` from the experiments' results.

    ``results`` maps ``step_response``, ``ballistic``, ``static``, ``track``, ``sweep_p0`` and
    ``tune`` to each one's result dict, ``tune_mobo`` to the searched front's run
    (:func:`~pamarm.experiments.pareto_report.run_searched_front`), ``learners`` to
    :func:`~pamarm.experiments.reproduce.run_learners`', ``returns`` to
    :func:`~pamarm.experiments.returns_report.run_returns_section`'s and ``video`` to the paths of
    :func:`~pamarm.experiments.render.render_run` (each absent: not run), as
    :func:`~pamarm.experiments.reproduce.reproduce` collects them.

    ``times`` is the wall time per experiment (s), ``wall_s`` the whole run's (s), ``beside`` the
    experiments that ran beside the tuning; ``hitting`` the hitting reference Algorithm 1 tracked
    (its peak rates are tabulated), ``arm`` the arm's configuration (its joint limits).
    """
    lines = [
        "# pamarm: the paper's experiments on the simulated arm",
        "",
        "Every number below was measured by `pamarm reproduce` in this run.",
        "",
        *step_section(out, results["step_response"]),
        *ballistic_section(out, results["ballistic"], arm.physics.joint_limit_deg),
        *static_section(out, results["static"]),
        *tracking_section(out, results["track"]),
        *sweep_section(out, results["sweep_p0"]),
        *tuning_section(out, results["tune"], hitting),
        *(pareto_section(out, results["tune"], results["tune_mobo"]) if "tune_mobo" in results else []),
        *saturation_section(out, results["tune"], results["ballistic"], hitting),
        *(learners_section(out, results["learners"]) if "learners" in results else []),
        *(returns_section(out, results["returns"]) if "returns" in results else []),
        *video_section(out, results.get("video")),
        *choices_section(),
        *times_section(times, results["tune"]["time_s"], wall_s, beside),
    ]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path
