"""Options and helpers shared by the experiment commands."""

from __future__ import annotations

import argparse
from pathlib import Path

from pamarm.robot.sim import SimulatedArm


def add_common(parser: argparse.ArgumentParser, out: str) -> None:
    """Add ``--out``, ``--seed`` and ``--arm-config`` (default output folder ``out``)."""
    parser.add_argument("--out", type=Path, default=Path(out), help=f"folder for figures (default {out})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the sensor noise (default 0)")
    parser.add_argument(
        "--arm-config",
        type=Path,
        default=None,
        help="arm configuration TOML (default: the packaged pamarm/configs/arm.toml)",
    )


def make_arm(args: argparse.Namespace, log_physics: bool = False) -> SimulatedArm:
    """The simulated arm the command line asked for, its noise seeded with ``--seed``."""
    arm = SimulatedArm(args.arm_config, log_physics=log_physics)
    arm.reset(seed=args.seed)
    return arm
