"""``pamarm serve``: the arm behind a robot server (:mod:`pamarm.robot.server`).

Serves the simulated arm (``--backend sim``, ``--arm-config``, ``--seed``, holding ``--end-effector``:
``arm.xml``'s box or the table-tennis racket, as the in-process arm of ``return-balls`` does) on ``--address``
(``tcp://`` loopback unless ``--allow-remote``; on the same host ``ipc://PATH``, a Unix socket, or
the fastest, ``shm://NAME``, shared memory and a futex), in
``--mode lockstep`` (one period per command) or ``--mode realtime`` (the 10 ms period against
the wall clock, with the watchdog's grace ``--watchdog-s``), streaming episode logs into
``--log-dir``. The address, the log folder and the settings are checked before the server
binds (exit 2 when they are unusable, 1 when the address is taken). SIGINT/SIGTERM vent the
arm, write the open log and end the command with exit status 0. Any command's
``--robot ADDRESS`` (or ``pamarm.robot.remote.RemoteArm(ADDRESS)``) then drives this arm.
"""

from __future__ import annotations

import argparse
import signal
from pathlib import Path
from typing import Any

from pamarm.errors import UsageError
from pamarm.experiments.common import (
    add_end_effector_option,
    add_number,
    add_robot_options,
    bounded_float,
    bounded_int,
    end_effector_geoms,
)
from pamarm.robot.backend import SimBackend
from pamarm.robot.server import (
    DEFAULT_ADDRESS,
    DEFAULT_GRACE_S,
    MODES,
    RobotServer,
    ServerConfig,
    check_address,
    check_log_dir,
)

SERVED_BACKENDS = ("sim",)
"""What ``pamarm serve --backend`` can serve (not the process/Ray backends of ``--backend`` elsewhere)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--backend", choices=SERVED_BACKENDS, default="sim", help="the arm to serve (default sim)"
    )
    add_robot_options(
        parser, control=False, seed_help="initial seed of the sim's noise streams", remote=False
    )
    add_end_effector_option(parser)
    parser.add_argument(
        "--address",
        default=DEFAULT_ADDRESS,
        help=f"endpoint to bind: tcp://HOST:PORT, or for clients on this host ipc://PATH (a Unix socket) "
        f"or shm://NAME (shared memory, the fastest) (default {DEFAULT_ADDRESS})",
    )
    parser.add_argument("--allow-remote", action="store_true", help="allow binding a non-loopback address")
    parser.add_argument("--mode", choices=MODES, default="lockstep", help="lockstep (default) or realtime")
    parser.add_argument(
        "--log-dir",
        type=Path,
        default=None,
        help="folder for one log per episode (created; streamed while the episode runs)",
    )
    add_number(
        parser,
        "--rt-priority",
        bounded_int(1, 99),
        None,
        "realtime only: SCHED_FIFO priority (needs CAP_SYS_NICE; default: normal scheduling)",
    )
    defaults = ServerConfig()
    add_number(
        parser,
        "--watchdog-s",
        bounded_float(0.001, 10.0, "s"),
        None,
        f"realtime: the watchdog's grace, how long the last command is held when no new one arrives "
        f"before the arm is vented (default {DEFAULT_GRACE_S} s)",
    )
    add_number(
        parser,
        "--limit-margin-deg",
        bounded_float(0.0, 90.0, "deg"),
        defaults.limit_margin_deg,
        "vent when a joint is this close to its hard limit",
    )
    add_number(
        parser,
        "--lease-s",
        bounded_float(0.01, 3600.0, "s"),
        defaults.lease_s,
        "a silent client loses the arm after this long",
    )


def run(args: argparse.Namespace) -> dict[str, Any]:
    try:
        check_address(args.address, args.allow_remote)
    except ValueError as err:
        raise UsageError(f"--address: {err}") from None
    if args.mode == "lockstep":
        for flag, value in (("--watchdog-s", args.watchdog_s), ("--rt-priority", args.rt_priority)):
            if value is not None:
                raise UsageError(
                    f"{flag} {value} applies to --mode realtime only (in lockstep nothing moves between "
                    "commands); drop it or add --mode realtime"
                )
    if args.log_dir is not None:
        try:
            check_log_dir(args.log_dir)
        except ValueError as err:
            raise UsageError(f"--log-dir: {err}") from None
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
    backend = SimBackend(args.arm_config, seed=args.seed, end_effector=end_effector_geoms(args.end_effector))
    try:
        server = RobotServer(backend, config)
    except ValueError as err:
        raise UsageError(
            f"--limit-margin-deg: {err}" if "limit_margin_deg" in str(err) else str(err)
        ) from None
    stopped_by: list[str] = []

    def stop(signum: int, _frame: object) -> None:
        stopped_by.append(signal.Signals(signum).name)
        server.stop()

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    # A signal is this command's normal end (vent, write the log, exit 0): not seen by the watchdog
    # of pamarm.interrupt, which would count it as an interrupt and force the exit mid-shutdown.
    wakeup = signal.set_wakeup_fd(-1)
    try:
        result = server.serve()
    finally:
        signal.set_wakeup_fd(wakeup)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return {**result, "stopped_by": stopped_by[0] if stopped_by else None}
