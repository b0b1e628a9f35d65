"""Replay chosen balls of a ``return-balls`` run with the noise seeds they had in it (ball ``i`` of the
run's folder: seed ``SEED + i``), so one ball's record is reproduced without the whole run.

    PYTHONPATH=. python docs/results/returns/probes/replay_balls.py LAUNCHES RETURNS_TOML NAME... [--seed S]

LAUNCHES: the run's ``--launches`` folder; RETURNS_TOML: the ``--return-config`` (``-``: the packaged);
NAME: a substring of a ball's name (``143436``). Prints one JSON record per ball (``return_balls``'s).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from pamarm.control.controller import PIDFF
from pamarm.control.params import load_control_config
from pamarm.experiments.return_balls import record
from pamarm.robot.arm_config import load_arm_config
from pamarm.robot.sim import SimulatedArm
from pamarm.world.config import load_table_tennis_config
from pamarm.world.fit import load_model
from pamarm.world.launcher import handover_reach
from pamarm.world.launches import filter_estimate, recorded_balls
from pamarm.world.racket import racket_geoms
from pamarm.world.returner import ShotModels, StrokeLearning, load_return_config, play_ball
from pamarm.world.world import World


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("launches", type=Path)
    parser.add_argument("returns")
    parser.add_argument("names", nargs="+")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    control = load_control_config()
    task = load_return_config(None if args.returns == "-" else args.returns)
    model = load_model(None, load_table_tennis_config())
    balls, _ = recorded_balls(
        args.launches, model, handover_reach(model.config), task.duration_s, seen_world=True
    )
    arm = load_arm_config()

    def simulated() -> SimulatedArm:
        return SimulatedArm(arm, end_effector=racket_geoms(model.config.racket))

    robot, model_robot = simulated(), simulated()
    controller = PIDFF(control.manual.array(), robot.dt)
    learning = StrokeLearning(model_robot, control.ilc.law(controller.theta, robot.dt), task.ilc_iterations)
    estimate = filter_estimate(model, {b.name: b.name.split("/")[0] for b in balls})
    models, world = ShotModels(model.config), World(model.config)
    for i, item in enumerate(balls):
        if not any(n in item.name for n in args.names):
            continue
        played = play_ball(
            robot,
            controller,
            item,
            models,
            world,
            task,
            control.stroke,
            estimate,
            control.safety.monitor(),
            delay=arm.report_delay_cycles,
            seed=args.seed + i,
            learning=learning,
        )
        print(json.dumps(record(item, played)), flush=True)


if __name__ == "__main__":
    sys.exit(main())
