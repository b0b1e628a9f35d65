"""``pamarm track``: slow references with the hand-tuned PID (paper ``ssec:pidtracking``, ``fig:tracking``).

All four DoFs track together: sines (0.05 and 0.1 Hz, ``fig:tracking`` a, b) and truncated
ramps with a DoF4 rectangle (20 s and 10 s, c, d), with the slow-tracking PID of
``pamarm/configs/control.toml`` (``[slow_tracking.pid]``: feedback ``eq:compfb`` only, no feedforward)
and minimal co-contraction: the ``symmetric`` map (``eq:dp``) at ``p0 = 0``, the paper's
"``p0 = 0``" (see :func:`pamarm.control.cocontraction.symmetric`).

Result layout: ``cases`` maps each case name (``sine_0.05Hz``, ``sine_0.1Hz``, ``ramp_20s``,
``ramp_10s``) to its ``rmse_deg`` (4), ``max_error_deg`` (4), ``duration_s`` and ``status``;
the top-level ``rmse_deg`` and ``max_error_deg`` (4 each) are the worst over the cases run,
per DoF (for a single case, that case's values), and ``worst_case`` names the case that set
each DoF's RMSE. Every reference is sampled at the robot's control period; only the
:class:`~pamarm.robot.interface.Robot` protocol is used.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.config import field_range, validate
from pamarm.control.cocontraction import symmetric
from pamarm.control.controller import PIDFF
from pamarm.control.params import ControlConfig, SlowTrackingConfig, load_control_config
from pamarm.control.rollout import SafetyMonitor, rollout
from pamarm.control.trace import Trace
from pamarm.control.trajectories import Reference
from pamarm.errors import UsageError
from pamarm.experiments.common import (
    add_common,
    add_number,
    bounded_float,
    control_config,
    make_robot,
    prepare_out,
)
from pamarm.learning.losses import max_error_deg, rmse_deg
from pamarm.plots import DOF_LABELS, new_figure, save
from pamarm.robot.interface import Robot

KINDS = ("sine", "ramp")
MAX_DURATION_S = 3600.0
"""Longest ``--duration`` (s) the command line accepts."""


def select_references(
    cfg: SlowTrackingConfig,
    dt: float,
    kind: str | None = None,
    frequency: float | None = None,
    duration: float | None = None,
) -> dict[str, Reference]:
    """The cases to run, keyed as :meth:`SlowTrackingConfig.references`, rad, sampled every ``dt`` s.

    ``kind`` None runs the paper's four cases; ``"sine"`` the configured sines, or only
    ``frequency`` (Hz); ``"ramp"`` the configured ramps, or only one of ``duration`` s.
    ``duration`` (s) sets a sine's length too. Raises ``ValueError`` for an option that does
    not apply (``frequency`` with ramps, either without ``kind``) or is out of range.
    """
    if kind is None:
        if frequency is not None or duration is not None:
            raise ValueError("--frequency and --duration need --reference sine or ramp")
        return cfg.references(dt)
    if kind not in KINDS:
        raise ValueError(f"reference must be one of {KINDS}, got {kind!r}")
    changes: dict[str, object] = {}
    if kind == "ramp":
        if frequency is not None:
            raise ValueError("--frequency applies to --reference sine only")
        if duration is not None:
            changes["ramp_durations"] = (duration,)
    else:
        if frequency is not None:
            changes["sine_frequencies"] = (frequency,)
        if duration is not None:
            changes["sine_duration"] = duration
    chosen = dataclasses.replace(cfg, **changes)
    validate(chosen, "slow_tracking")
    return {name: ref for name, ref in chosen.references(dt).items() if name.startswith(kind + "_")}


def track(robot: Robot, reference: Reference, theta: np.ndarray, monitor: SafetyMonitor) -> Trace:
    """One slow-tracking rollout: PID ``theta`` (4, 7) under ``eq:dp`` (``symmetric``) on ``robot``."""
    return rollout(robot, PIDFF(theta, reference.dt), reference, symmetric, monitor)


def summarize(traces: dict[str, Trace]) -> dict[str, Any]:
    """Per-case and worst-case figures (deg) of the traces, in the layout of the module docstring."""
    if not traces:
        raise ValueError("no tracking case to summarize")
    cases = {
        name: {
            "rmse_deg": rmse_deg(tr),
            "max_error_deg": max_error_deg(tr),
            "duration_s": float(tr.t[-1]),
            "status": str(tr.status),
            "reason": tr.reason,
        }
        for name, tr in traces.items()
    }
    names = list(cases)
    rmse = np.array([cases[n]["rmse_deg"] for n in names])
    max_err = np.array([cases[n]["max_error_deg"] for n in names])
    return {
        "cases": cases,
        "rmse_deg": rmse.max(axis=0),
        "max_error_deg": max_err.max(axis=0),
        "worst_case": [names[i] for i in rmse.argmax(axis=0)],
    }


def plot(traces: dict[str, Trace], out_dir: str | Path) -> Path:
    """``fig:tracking``: desired vs measured angle, one row per case, one panel per DoF."""
    n = len(traces)
    fig, axes = new_figure(n, 4, width=16, height=3.0 * n, squeeze=False)
    for row, (name, tr) in zip(axes, traces.items(), strict=True):
        rmse = rmse_deg(tr)
        for i, ax in enumerate(row):
            ax.plot(tr.t, np.rad2deg(tr.q_des[:, i]), "k--", lw=1.0, label=r"$q^{des}$")
            ax.plot(tr.t, np.rad2deg(tr.q[:, i]), lw=1.0, label="$q$")
            ax.set(title=f"{name}: {DOF_LABELS[i]} (RMSE {rmse[i]:.2f}°)", xlabel="t [s]", ylabel="deg")
        row[0].legend(loc="upper right")
    fig.suptitle("Slow tracking with the hand-tuned PID, p0 = 0 (paper fig:tracking)")
    return save(fig, out_dir, "tracking")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_common(parser, "results/tracking", control=True)
    parser.add_argument(
        "--reference", choices=KINDS, default=None, help="sine or ramp only (default: all four paper cases)"
    )
    low, high = field_range(SlowTrackingConfig, "sine_frequencies")
    add_number(parser, "--frequency", bounded_float(low, high, "Hz"), None, "one sine at this frequency")
    low, _ = field_range(SlowTrackingConfig, "sine_duration")
    add_number(
        parser,
        "--duration",
        bounded_float(low, MAX_DURATION_S, "s"),
        None,
        "length of the sine(s), or one ramp of this length",
    )


def run_track(
    robot: Robot,
    *,
    out_dir: str | Path,
    control: ControlConfig | None = None,
    kind: str | None = None,
    frequency: float | None = None,
    duration: float | None = None,
    seed: int | None = None,
) -> dict[str, Any]:
    """Slow tracking on ``robot``: the cases of :func:`select_references`, figure in ``out_dir``.

    Args:
        robot: any robot; the references are sampled at its ``dt``.
        out_dir: folder of ``tracking.png``.
        control: control configuration (default: the packaged ``pamarm/configs/control.toml``).
        kind, frequency, duration: which cases (:func:`select_references`).
        seed: restarts the robot's noise streams once at the start (None: they continue).

    Returns:
        The layout of the module docstring, and ``figure`` (path).
    """
    control = load_control_config() if control is None else control
    cfg = control.slow_tracking
    refs = select_references(cfg, robot.dt, kind, frequency, duration)
    theta = cfg.pid.array()
    robot.reset(seed=seed)
    traces = {name: track(robot, ref, theta, control.safety.monitor()) for name, ref in refs.items()}
    return {**summarize(traces), "figure": plot(traces, out_dir)}


def run(args: argparse.Namespace) -> dict[str, Any]:
    control, robot = control_config(args), make_robot(args)
    try:
        select_references(control.slow_tracking, robot.dt, args.reference, args.frequency, args.duration)
    except ValueError as err:  # options that do not fit together
        raise UsageError(str(err)) from None
    out = prepare_out(args.out, args.command, args.force)
    return run_track(
        robot,
        out_dir=out,
        control=control,
        kind=args.reference,
        frequency=args.frequency,
        duration=args.duration,
    )
