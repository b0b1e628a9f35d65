"""Options and helpers shared by the experiment commands.

Numeric options are parsed by :func:`bounded_int` / :func:`bounded_float`, which refuse a value
outside the option's documented range at parse time; configuration files named on the command
line are loaded (and so validated) at parse time too. The robot options (``--arm-config``,
``--control-config``, ``--seed``) and the output folder (``--out``, ``--force``) are added by
:func:`add_robot_options` and :func:`add_out_option`; :func:`robot_factory` and :func:`make_robot`
turn the parsed options into the robot, and :func:`prepare_out` checks and claims the output
folder before anything is simulated. Commands that run many independent rollouts or runs take
``--backend``, ``--ray-address`` and ``--workers`` from :func:`add_backend_options`.

A folder is *a run of its own* for a command when it holds the marker file :data:`RUN_MARKER`
naming that command (pamarm writes it into every output folder before it writes anything else).
"""

from __future__ import annotations

import argparse
import functools
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pamarm.config import ConfigError, from_dict
from pamarm.control.params import ControlConfig, load_control_config
from pamarm.errors import UsageError
from pamarm.learning.store import SQLITE_PATH_MAX
from pamarm.parallel import BACKENDS, check_ray_address, import_ray
from pamarm.robot.arm_config import ArmConfig, load_arm_config
from pamarm.robot.interface import SEED_MAX, Robot
from pamarm.robot.model import Geom
from pamarm.robot.protocol import check_endpoint
from pamarm.robot.sim import SimulatedArm

RUN_MARKER = ".pamarm-run"
"""File naming the command that made an output folder (one line, e.g. ``step-response``)."""
RUN_FILE_ROOM = 64
"""Bytes an ``--out`` folder's path leaves for what a run writes inside it (``seed_N/``,
``trials.sqlite.tmp``, ...), under :data:`~pamarm.learning.store.SQLITE_PATH_MAX`."""
SEED_RANGE = (0, SEED_MAX)
"""Allowed ``--seed`` values (inclusive): every robot's range (:data:`pamarm.robot.interface.SEED_MAX`)."""
REMOTE_TIMEOUT_S = 10.0
POLICY_MOTION = "motion_policy.npz"
"""File of an ``rl-eval`` run with the pose per tick of the policy's episode (what ``render`` shows)."""
"""How long a command waits for each reply of a ``--robot`` server before it gives up, s."""


@dataclass(frozen=True)
class Bounded:
    """An argparse ``type``: a number of type ``kind`` in ``[lo, hi]`` (``unit`` for the messages)."""

    kind: type
    lo: float
    hi: float
    unit: str = ""

    @property
    def range_text(self) -> str:
        lo, hi = (str(int(v)) if self.kind is int else f"{v:g}" for v in (self.lo, self.hi))
        return f"[{lo}, {hi}]" + (f" {self.unit}" if self.unit not in ("", "1") else "")

    def __call__(self, text: str) -> Any:
        what = "an integer" if self.kind is int else "a number"
        try:
            value = self.kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what} in {self.range_text}, got {text!r}") from None
        if not self.lo <= value <= self.hi:  # also refuses nan and inf
            raise argparse.ArgumentTypeError(f"allowed range {self.range_text}, got {text!r}")
        return value


def bounded_int(lo: int, hi: int, unit: str = "") -> Bounded:
    """An argparse ``type`` accepting a decimal integer in ``[lo, hi]``."""
    return Bounded(int, lo, hi, unit)


def bounded_float(lo: float, hi: float, unit: str = "") -> Bounded:
    """An argparse ``type`` accepting a finite number in ``[lo, hi]``."""
    return Bounded(float, lo, hi, unit)


def add_number(
    parser: argparse.ArgumentParser, flag: str, kind: Bounded, default: Any, help_text: str
) -> None:
    """Add the numeric option ``flag`` parsed by ``kind``; its range and default go into the help."""
    shown = "" if default is None else f"; default {default}"
    parser.add_argument(
        flag,
        type=kind,
        default=default,
        help=f"{help_text} (range {kind.range_text}{shown})",
    )


def config_file(load: Callable[[Path], Any]) -> Callable[[str], Path]:
    """An argparse ``type`` for a configuration file: the path, after ``load`` accepted the file."""

    def parse(text: str) -> Path:
        path = Path(text)
        try:
            load(path)
        except ConfigError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
        return path

    return parse


def add_config_file(
    parser: argparse.ArgumentParser, flag: str, load: Callable[[Path], Any], what: str, packaged: str
) -> None:
    """Add ``flag``: a TOML file of ``what`` that ``load`` accepts (default None: ``packaged`` of
    ``pamarm/configs/``)."""
    help = f"{what} (default: the packaged pamarm/configs/{packaged})"
    parser.add_argument(flag, type=config_file(load), default=None, metavar="TOML", help=help)


def output_path(text: str) -> Path:
    """An argparse ``type`` for ``--out``: a non-empty path (checked further by :func:`prepare_out`)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a folder, got an empty path")
    return Path(text)


def robot_address(text: str) -> str:
    """An argparse ``type`` for ``--robot``: a robot-server endpoint (``tcp://HOST:PORT``, ``ipc://PATH``,
    ``shm://NAME``)."""
    try:
        return check_endpoint(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def add_robot_options(
    parser: argparse.ArgumentParser,
    *,
    control: bool,
    seed: int | None = 0,
    seed_help: str = "seed of the sensor noise",
    remote: bool = True,
) -> None:
    """Add :func:`add_config_options`, ``--seed`` and (``remote``) ``--robot``."""
    add_config_options(parser, control=control)
    add_number(parser, "--seed", bounded_int(*SEED_RANGE), seed, seed_help)
    if remote:
        parser.add_argument(
            "--robot",
            metavar="ADDRESS",
            type=robot_address,
            default=None,
            help="drive the arm served by `pamarm serve` at ADDRESS (tcp://HOST:PORT, e.g. "
            "tcp://127.0.0.1:5555, or ipc://PATH or shm://NAME on this host) instead of the "
            "in-process simulated arm; the arm's configuration is the server's",
        )


def add_config_options(parser: argparse.ArgumentParser, *, control: bool) -> None:
    """Add ``--arm-config`` and (``control``) ``--control-config``."""
    add_config_file(parser, "--arm-config", load_arm_config, "arm configuration", "arm.toml")
    if control:
        add_config_file(
            parser, "--control-config", load_control_config, "control configuration", "control.toml"
        )


def add_out_option(parser: argparse.ArgumentParser, default: str | None, default_text: str = "") -> None:
    """Add ``--out`` (default ``default``) and ``--force``."""
    parser.add_argument(
        "--out",
        type=output_path,
        default=None if default is None else Path(default),
        metavar="DIR",
        help=f"output folder (default {default_text or default}); it must be new, empty or a run of "
        f"the same command (a folder holding a {RUN_MARKER} file naming it)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="write into a non-empty --out folder that is not a run of this command (files of the "
        "same name are replaced)",
    )


def add_common(parser: argparse.ArgumentParser, out: str, *, control: bool = False) -> None:
    """The options of an experiment that builds a robot: :func:`add_out_option`, :func:`add_robot_options`."""
    add_out_option(parser, out)
    add_robot_options(parser, control=control)


def prepare_out(out: Path, command: str, force: bool = False) -> Path:
    """Check and claim the output folder ``out`` for ``command`` before anything is simulated.

    Creates ``out`` if needed and writes :data:`RUN_MARKER` into it.

    Raises:
        UsageError: ``out``'s path is longer than ``SQLITE_PATH_MAX - RUN_FILE_ROOM`` bytes, ``out``
            is not a folder, cannot be created or written, or is a non-empty
            folder that is not a run of ``command`` (and ``force`` is false).
    """
    marker = out / RUN_MARKER
    size, most = len(os.fsencode(out.absolute())), SQLITE_PATH_MAX - RUN_FILE_ROOM
    if size > most:
        raise UsageError(
            f"--out {out}: the path is {size} bytes long, at most {most} allowed (the trial databases "
            f"a run keeps in it must stay within SQLite's {SQLITE_PATH_MAX}); choose a shorter folder"
        )
    try:
        if out.exists() and not out.is_dir():
            raise UsageError(f"--out {out}: not a folder")
        if out.is_dir() and not force and any(out.iterdir()):
            owner = run_owner(out)
            if owner != command:
                made_by = "no pamarm run" if owner is None else f"a run of `pamarm {owner}`"
                raise UsageError(
                    f"--out {out}: the folder is not empty and holds {made_by}; choose another folder "
                    "or give --force"
                )
        out.mkdir(parents=True, exist_ok=True)
        marker.write_text(command + "\n")
    except OSError as err:
        raise UsageError(f"--out {out}: cannot write there: {err.strerror or err}") from None
    return out


def run_owner(folder: Path) -> str | None:
    """The command named in ``folder``'s run marker; None if there is no readable marker."""
    marker = folder / RUN_MARKER
    try:
        return marker.read_text().strip() if marker.is_file() else None
    except (OSError, UnicodeDecodeError):
        return None


def _robot_address(args: argparse.Namespace) -> str | None:
    """``--robot``'s address, or None for the in-process arm.

    Raises:
        UsageError: ``--robot`` given together with ``--arm-config``.
    """
    address = getattr(args, "robot", None)
    if address is not None and args.arm_config is not None:
        raise UsageError(
            "--robot and --arm-config exclude each other: the served arm has its own configuration "
            "(give --arm-config to pamarm serve)"
        )
    return address


END_EFFECTORS = ("box", "racket")
"""``--end-effector``: ``arm.xml``'s light box (the arm as the paper measured it) or the table-tennis
racket of ``[racket]`` in ``pamarm/configs/table_tennis.toml``."""


def add_end_effector_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--end-effector {box,racket}`` (default box) for the simulated arm (in process or served)."""
    parser.add_argument(
        "--end-effector",
        choices=END_EFFECTORS,
        default="box",
        help="what the simulated arm holds: box, the light end effector the paper measured (default), "
        "or racket, the table-tennis racket of pamarm/configs/table_tennis.toml (more moving mass)",
    )


def end_effector_geoms(name: str) -> tuple[Geom, ...] | None:
    """The parts of :data:`END_EFFECTORS` ``name`` on the hand: None for ``arm.xml``'s box, the packaged
    ``[racket]``'s (:func:`pamarm.world.racket.racket_geoms`) for ``racket``."""
    if name not in END_EFFECTORS:
        raise ValueError(f"end effector must be one of {END_EFFECTORS}, got {name!r}")
    if name == "box":
        return None
    from pamarm.world.config import load_table_tennis_config
    from pamarm.world.racket import racket_geoms

    return racket_geoms(load_table_tennis_config().racket)


def robot_factory(args: argparse.Namespace) -> Callable[[], Robot]:
    """A zero-argument, picklable factory of the robot the command line names (unseeded).

    Without ``--robot`` it builds a :class:`SimulatedArm` from ``--arm-config`` holding
    ``--end-effector`` (where the command has that option); with it, it returns this process's one
    connection to the server (:func:`pamarm.robot.remote.connect`).

    Raises:
        UsageError: ``--robot`` with ``--end-effector racket`` (the served arm holds what it holds).
    """
    address = _robot_address(args)
    end_effector = getattr(args, "end_effector", "box")
    if address is not None and end_effector != "box":
        raise UsageError(
            "--robot and --end-effector racket exclude each other: the served arm holds what it was "
            "served with (pamarm serve --end-effector racket)"
        )
    if address is None:
        geoms = end_effector_geoms(end_effector)
        if geoms is not None:
            return functools.partial(SimulatedArm, args.arm_config, end_effector=geoms)
        return functools.partial(SimulatedArm, args.arm_config)
    from pamarm.robot.remote import connect

    return functools.partial(connect, address, REMOTE_TIMEOUT_S)


def arm_config(args: argparse.Namespace) -> ArmConfig:
    """The configuration of the arm the command line names: ``--arm-config``'s, or the served arm's."""
    address = _robot_address(args)
    if address is None:
        return load_arm_config(args.arm_config)
    from pamarm.robot.remote import connect

    return from_dict(ArmConfig, connect(address, REMOTE_TIMEOUT_S).describe()["arm_config"])


def make_robot(args: argparse.Namespace) -> Robot:
    """The robot of :func:`robot_factory`, its noise seeded with ``--seed``.

    This is the one place where the command line's seed reaches a robot.
    """
    robot = robot_factory(args)()
    robot.reset(seed=args.seed)
    return robot


def control_config(args: argparse.Namespace) -> ControlConfig:
    """The control configuration the command line names (``--control-config``)."""
    return load_control_config(args.control_config)


def add_backend_options(parser: argparse.ArgumentParser, workers: int | None = None) -> None:
    """Add ``--backend {process,ray}``, ``--ray-address`` and (``workers`` not None) ``--workers``.

    ``workers`` is the ``--workers`` default: processes of the process backend, Ray actors or
    tasks at once (and the CPUs of the local Ray instance started without ``--ray-address``).
    """
    parser.add_argument(
        "--backend",
        choices=BACKENDS,
        default="process",
        help="where independent rollouts or runs go: worker processes on this machine, or Ray "
        "(a local instance, or the cluster at --ray-address); default process",
    )
    parser.add_argument(
        "--ray-address",
        default=None,
        metavar="ADDRESS",
        help="HOST:PORT of a running Ray cluster's head (ray start --head) for --backend ray; "
        "default: start a local Ray instance and stop it at the end",
    )
    if workers is not None:
        add_number(parser, "--workers", bounded_int(1, 1024), workers, "parallel workers")


def check_backend_options(args: argparse.Namespace) -> None:
    """Refuse ``--ray-address`` without ``--backend ray`` or not ``HOST:PORT``, and ``--backend ray``
    without Ray (UsageError); a head that accepts no connection there within
    :data:`~pamarm.parallel.RAY_CONNECT_TIMEOUT_S` is refused before anything is written
    (``ConnectionError``, a runtime error: the option is well formed, the cluster is not up)."""
    if args.backend == "ray":
        try:
            import_ray()
        except ImportError as err:
            raise UsageError(f"--backend ray: {err}") from None
    if args.ray_address is not None and args.backend != "ray":
        raise UsageError(
            f"--ray-address {args.ray_address} needs --backend ray, got --backend {args.backend}"
        )
    if args.ray_address is not None:
        try:
            check_ray_address(args.ray_address)
        except ValueError as err:
            raise UsageError(str(err)) from None
