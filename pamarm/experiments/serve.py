"""``pamarm serve``: the arm behind a robot server (:mod:`pamarm.robot.server`).

Serves the simulated arm (``--robot sim``, ``--arm-config``, ``--seed``) on ``--address``
(loopback unless ``--allow-remote``), in ``--mode lockstep`` (one period per command) or
``--mode realtime`` (the 10 ms period against the wall clock, with the watchdog), writing
episode logs into ``--log-dir``. SIGINT/SIGTERM vent the arm, write the open log and end the
command with exit status 0. Any command's ``--robot ADDRESS`` (or
``pamarm.robot.remote.RemoteArm(ADDRESS)``) then drives this arm.
"""

from __future__ import annotations

import argparse
import signal
from pathlib import Path
from typing import Any

from pamarm.robot.backend import SimBackend
from pamarm.robot.server import DEFAULT_ADDRESS, MODES, RobotServer, ServerConfig

BACKENDS = ("sim",)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--robot", choices=BACKENDS, default="sim", help="backend to serve (default sim)")
    parser.add_argument("--arm-config", type=Path, default=None, help="arm configuration TOML (sim backend)")
    parser.add_argument(
        "--seed", type=int, default=0, help="initial seed of the sim's noise streams (default 0)"
    )
    parser.add_argument(
        "--address", default=DEFAULT_ADDRESS, help=f"ZeroMQ endpoint to bind (default {DEFAULT_ADDRESS})"
    )
    parser.add_argument("--allow-remote", action="store_true", help="allow binding a non-loopback address")
    parser.add_argument("--mode", choices=MODES, default="lockstep", help="lockstep (default) or realtime")
    parser.add_argument("--log-dir", type=Path, default=None, help="folder for one Parquet log per episode")
    parser.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        help="realtime: SCHED_FIFO priority 1..99 (needs CAP_SYS_NICE; default: normal scheduling)",
    )
    defaults = ServerConfig()
    parser.add_argument(
        "--watchdog-s",
        type=float,
        default=None,
        help="realtime: vent after this long without a valid command, s (default one control period)",
    )
    parser.add_argument(
        "--limit-margin-deg",
        type=float,
        default=defaults.limit_margin_deg,
        help=f"vent when a joint is this close to its hard limit, deg (default {defaults.limit_margin_deg})",
    )
    parser.add_argument(
        "--lease-s",
        type=float,
        default=defaults.lease_s,
        help=f"a silent client loses the arm after this long, s (default {defaults.lease_s})",
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    config = ServerConfig(
        address=args.address,
        mode=args.mode,
        watchdog_s=args.watchdog_s,
        limit_margin_deg=args.limit_margin_deg,
        lease_s=args.lease_s,
        log_dir=args.log_dir,
        allow_remote=args.allow_remote,
        rt_priority=args.rt_priority,
    )
    if args.seed < 0:
        raise ValueError(f"--seed must be an integer >= 0, got {args.seed}")
    server = RobotServer(SimBackend(args.arm_config, seed=args.seed), config)
    stopped_by: list[str] = []

    def stop(signum: int, _frame: object) -> None:
        stopped_by.append(signal.Signals(signum).name)
        server.stop()

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        result = server.serve()
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return {**result, "stopped_by": stopped_by[0] if stopped_by else None}
