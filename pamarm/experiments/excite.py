"""``pamarm excite``: identification experiments on any robot, logged as episode logs.

Runs the experiments of ``[excite]`` in ``pamarm/configs/identification.toml`` on the in-process
arm (``--arm-config``) or the arm served at ``--robot ADDRESS`` (``pamarm serve``): the open-loop
patterns of :mod:`pamarm.learning.excitation` (pressure steps, chirps, a co-contraction sweep,
ballistic switches) and the hitting motion under ``theta_man`` (closed loop, ``alg:bo``'s start).
Each experiment is one episode written to ``--out`` as ``episode-NAME.parquet`` by
:class:`pamarm.robot.log.EpisodeLog`, the robot server's own format (metadata ``excitation``
names the experiment). An open-loop pattern that takes a joint beyond ``max_abs_q_deg`` vents
the arm for the rest of its episode (logged as a ``joint_limit`` fault); one the arm itself stops
(a robot fault, e.g. a served arm's joint-limit guard) ends there (``ended``: ``fault``).
"""

from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.config import to_dict
from pamarm.control.controller import PIDFF
from pamarm.control.params import ControlConfig
from pamarm.control.rollout import rollout
from pamarm.errors import UsageError
from pamarm.experiments.common import (
    add_config_file,
    add_out_option,
    add_robot_options,
    control_config,
    prepare_out,
    robot_factory,
)
from pamarm.learning.episodes import UNITS
from pamarm.learning.excitation import OPEN_LOOP, pattern, pressures
from pamarm.learning.identification_config import ExciteConfig, load_identification_config
from pamarm.provenance import code_version
from pamarm.robot.backend import config_hash
from pamarm.robot.interface import Observation, Robot, RobotFault
from pamarm.robot.log import EpisodeLog
from pamarm.robot.remote import end_motion

logger = logging.getLogger(__name__)

EXPERIMENTS = (*OPEN_LOOP, "hitting")


class _Recorder:
    """A :class:`Robot` that records every observation of ``robot`` into an :class:`EpisodeLog`."""

    def __init__(self, robot: Robot, log: EpisodeLog) -> None:
        self.robot, self.log = robot, log
        self.dt, self.p_min, self.p_max = robot.dt, robot.p_min, robot.p_max
        self.q_min, self.q_max = robot.q_min, robot.q_max

    def reset(self, seed: int | None = None, q0: np.ndarray | None = None) -> Observation:
        obs = self.robot.reset(seed=seed, q0=q0)  # type: ignore[call-arg]
        self.log.record(time.perf_counter(), None, obs, False, "")
        return obs

    def step(self, p_des: np.ndarray) -> Observation:
        obs = self.robot.step(p_des)
        self.log.record(time.perf_counter(), np.asarray(p_des, dtype=float), obs, False, "")
        return obs

    def vent(self, fault: str = "") -> Observation:
        obs = self.robot.vent()
        self.log.record(time.perf_counter(), None, obs, True, fault)
        return obs


def _describe(robot: Robot) -> dict[str, Any]:
    describe = getattr(robot, "describe", None)
    if describe is not None:
        return dict(describe())
    config = getattr(robot, "config", None)
    if config is None:
        return {"backend": type(robot).__name__}
    table = to_dict(config)
    return {"backend": type(robot).__name__, "arm_config": table, "arm_config_hash": config_hash(table)}


def _open_loop(recorder: _Recorder, p_des: np.ndarray, seed: int, max_abs_q: float) -> str:
    """Drive ``p_des`` (n, 8) bar from rest at zero; vent for the rest beyond ``max_abs_q`` rad.

    A fault of the robot (:class:`RobotFault`: e.g. a served arm's own joint-limit guard, which
    vents it) ends the episode there (``"fault"``); the rows logged until then are kept.
    """
    obs = recorder.reset(seed=seed, q0=np.zeros(4))
    try:
        for k in range(1, p_des.shape[0]):
            if np.abs(obs.q).max() > max_abs_q:
                for _ in range(k, p_des.shape[0]):
                    recorder.vent("joint_limit")
                return "joint_limit"
            obs = recorder.step(p_des[k])
    except RobotFault as err:
        logger.warning("the arm faulted during the open-loop pattern (the episode ends there): %s", err)
        return "fault"
    return "done"


def excite(
    robot: Robot,
    out_dir: Path,
    settings: ExciteConfig,
    control: ControlConfig,
    experiments: Sequence[str] | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Run ``experiments`` (default ``settings.experiments``) on ``robot``; one log per experiment.

    Returns ``{"logs": [paths], "episodes": {name: {"periods", "ended"}}}``.
    """
    names = list(settings.experiments if experiments is None else experiments)
    unknown = [n for n in names if n not in EXPERIMENTS]
    if unknown:
        raise ValueError(f"unknown experiment(s) {unknown}; allowed {list(EXPERIMENTS)}")
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"experiment(s) {repeated} listed more than once in {names} (each is one log)")
    out_dir.mkdir(parents=True, exist_ok=True)
    described = _describe(robot)
    logs, episodes = [], {}
    for i, name in enumerate(names):
        episode_seed = seed + i
        log = EpisodeLog(
            {
                **described,
                "excitation": name,
                "seed": episode_seed,
                "q0": None,
                "mode": "excite",
                "dt": robot.dt,
                "units": UNITS,
                "episode": i,
                "code_version": code_version(),
            }
        )
        recorder = _Recorder(robot, log)
        if name == "hitting":
            reference = control.hitting.reference(robot.dt)
            log.metadata["q0"] = reference.q[0].tolist()
            controller = PIDFF(control.manual.array(), robot.dt)
            trace = rollout(
                recorder, controller, reference, monitor=control.safety.monitor(), seed=episode_seed
            )
            ended = str(trace.status)
        else:
            log.metadata["q0"] = [0.0] * 4
            u = pattern(name, settings, robot.dt, episode_seed)
            p_des = pressures(u, robot.p_min, robot.p_max)
            ended = _open_loop(recorder, p_des, episode_seed, np.radians(settings.max_abs_q_deg))
        end_motion(robot)  # a realtime served arm rests vented while the log is written
        path = log.write(out_dir / f"episode-{name}.parquet", ended)
        logs.append(path)
        episodes[name] = {"periods": len(log), "ended": ended}
    return {"logs": logs, "episodes": episodes}


def add_identification_config_option(parser: argparse.ArgumentParser) -> None:
    """Add ``--identification-config`` (``excite`` and ``identify``)."""
    add_config_file(
        parser,
        "--identification-config",
        load_identification_config,
        "identification configuration",
        "identification.toml",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_out_option(parser, "runs/excite")
    add_robot_options(parser, control=True, seed_help="seed of the experiments' patterns and noise streams")
    parser.add_argument(
        "--experiments",
        nargs="+",
        choices=EXPERIMENTS,
        default=None,
        help="experiments to run (default: [excite])",
    )
    add_identification_config_option(parser)


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.experiments is not None and len(set(args.experiments)) < len(args.experiments):
        raise UsageError(f"--experiments: each experiment once (one log each), got {args.experiments}")
    out = prepare_out(args.out, args.command, args.force)
    settings = load_identification_config(args.identification_config).excite
    return excite(robot_factory(args)(), out, settings, control_config(args), args.experiments, args.seed)
