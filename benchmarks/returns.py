"""Returning balls: the model-based return and the learners of its correction, balls as the currency.

Recorded flights of both launcher positions (``/work/shared/data/ball-trajectories``) are split
by flight, alternately per launcher, into training and test balls. Every ball is observed and
planned once (the plan depends on the ball and the model only, :func:`candidate_hits`) and played
as ``pamarm return-balls`` plays it (the stroke's ILC and rehearsals on the arm's model,
``returns.toml``); a learner
(:func:`pamarm.learning.returns.learn`: ``none`` is the uncorrected model-based return, ``bo``,
``cmaes``, ``random`` of the optimizer registry) proposes a correction per trial of ``--batch``
training balls for ``--budget`` balls, on each of ``--seeds``; its best correction then plays every
test ball once. Per learner, medians over seeds: the return rate over the last 100 balls after 100,
1 000 and 10 000 balls (``null`` beyond the budget), the balls to 80/90/95 % (``null``: never
reached), the test return rate and landing error, aborts while learning (``aborts``, all seeds) and
on the test balls (``aborts_test``), CPU seconds. ``--out`` gets
``returns.json`` (``{"learners": {NAME: {"balls_to_80", "balls_to_90", "balls_to_95",
"return_rate_final", "aborts", ...}}}``), ``returns_curves.png`` and ``policy_NAME.json`` (each
learner's median best correction, for ``pamarm return-balls --policy``).

    python benchmarks/returns.py [--quick] [--json] [--out DIR] [--budget N] [--seeds 0 1 2 3 4]
        [--learners none cmaes random bo] [--bo-budget N] [--bo-seeds K] [--train N] [--test N]
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from pamarm.control.controller import PIDFF
from pamarm.control.intercept import Correction
from pamarm.control.params import load_control_config
from pamarm.learning.returns import LearningCurve, learn
from pamarm.plots import new_figure, save
from pamarm.robot.arm_config import load_arm_config
from pamarm.robot.sim import SimulatedArm
from pamarm.world.fit import load_model
from pamarm.world.launches import filter_estimate, recorded_balls
from pamarm.world.racket import racket_geoms
from pamarm.world.returner import (
    Ball,
    BallRecord,
    ShotModels,
    StrokeLearning,
    candidate_hits,
    load_return_config,
    play_ball,
)
from pamarm.world.world import World

DATA = next(
    (
        d
        for d in (
            Path(__file__).resolve().parents[1].parent / "shared" / "data" / "ball-trajectories",
            Path("/work/shared/data/ball-trajectories"),
        )
        if d.is_dir()
    ),
    Path("../shared/data/ball-trajectories"),
)
"""The recorded flights (``../shared/data/ball-trajectories`` beside the repository; ``--data``)."""
AT = (100, 1000, 10000)


class Court:
    """The arm, the world and the planned training and test balls, played with any correction."""

    def __init__(self, data: Path, ball_model: Path | None, n_train: int | None, n_test: int | None) -> None:
        self.model = load_model(ball_model)
        self.task, self.control = load_return_config(), load_control_config()
        self.models, self.world = ShotModels(self.model.config), World(self.model.config)
        self.arm = SimulatedArm(end_effector=racket_geoms(self.model.config.racket))
        arm = load_arm_config()
        self.delay = arm.sensors.feedback_delay_cycles if arm.nonideal.feedback_delay else 0
        balls: list[Ball] = []
        for folder in sorted(p for p in data.iterdir() if p.is_dir()):
            found, _ = recorded_balls(
                folder,
                self.model,
                self.model.config.placement.handover_reach_m,
                self.task.duration_s,
            )
            balls += found
        self.launcher_of = {b.name: b.name.split("/")[0] for b in balls}
        train = [b for i, b in enumerate(balls) if i % 2 == 0]
        test = [b for i, b in enumerate(balls) if i % 2 == 1]
        self.train, self.test = train[:n_train], test[:n_test]
        self.estimate = estimate = filter_estimate(self.model, self.launcher_of)
        t_plan = self.task.t_plan_s
        self.hits = {
            b.name: candidate_hits(estimate(b, t_plan), t_plan, self.models, self.task, self.control.stroke)
            for b in self.train + self.test
        }
        self.controller = PIDFF(self.control.manual.array(), self.arm.dt)
        # the stroke's ILC and rehearsals on the arm's model, as pamarm return-balls plays them
        self.learning = None
        if self.task.ilc_iterations > 0:
            model = SimulatedArm(end_effector=racket_geoms(self.model.config.racket))
            law = self.control.ilc.law(self.controller.theta, self.arm.dt)
            self.learning = StrokeLearning(model, law, self.task.ilc_iterations)
        self.plays = 0

    def play(self, correction: Correction, balls: list[Ball]) -> list[BallRecord]:
        out = []
        for b in balls:
            self.plays += 1
            played = play_ball(
                self.arm,
                self.controller,
                b,
                self.models,
                self.world,
                self.task,
                self.control.stroke,
                self.estimate,
                self.control.safety.monitor(),
                delay=self.delay,
                correction=correction,
                seed=self.plays,
                hits=self.hits[b.name],
                learning=self.learning,
            )
            out.append(played.outcome)
        return out


def _median(values: list[Any]) -> Any:
    v = [x for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))]
    return float(np.median(v)) if v else None


def run(args: argparse.Namespace) -> dict[str, Any]:
    start = time.process_time()
    court = Court(args.data, args.ball_model, args.train, args.test)
    plan_cpu = time.process_time() - start
    results: dict[str, Any] = {}
    curves: dict[str, list[LearningCurve]] = {}
    for name in args.learners:
        runs = []
        budget = min(args.budget, args.bo_budget) if name == "bo" else args.budget
        for seed in args.seeds[: args.bo_seeds] if name == "bo" else args.seeds:
            t0 = time.process_time()
            curve = learn(
                name,
                lambda c, idx: court.play(c, [court.train[i] for i in idx]),
                len(court.train),
                budget,
                args.batch,
                seed,
            )
            test = court.play(Correction.of(curve.best), court.test)
            aborts = int(sum(r.aborted for r in test))
            runs.append(
                {
                    "curve": curve,
                    "test_rate": float(np.mean([r.returned for r in test])),
                    "test_error": _median([r.landing_error_m for r in test if r.returned]),
                    "test_hit": float(np.mean([r.hit for r in test])),
                    "cpu_s": time.process_time() - t0,
                    "aborts": aborts,
                }
            )
            print(f"{name} seed {seed}: test return {runs[-1]['test_rate']:.3f}", file=sys.stderr)
        curves[name] = [r["curve"] for r in runs]
        results[name] = {
            **{
                f"balls_to_{round(100 * lv)}": _median([r["curve"].balls_to(lv) for r in runs])
                for lv in (0.8, 0.9, 0.95)
            },
            "return_rate_final": _median([r["test_rate"] for r in runs]),
            "hit_rate_final": _median([r["test_hit"] for r in runs]),
            "landing_error_median_m": _median([r["test_error"] for r in runs]),
            "aborts": int(sum(r["curve"].aborted.sum() for r in runs)),
            "aborts_test": int(sum(r["aborts"] for r in runs)),
            "return_rate_after": {
                str(n): _median(
                    [float(r["curve"].rate()[n - 1]) if r["curve"].returned.size >= n else None for r in runs]
                )
                for n in AT
            },
            "best_correction": np.median([r["curve"].best for r in runs], axis=0).tolist(),
            "cpu_s": _median([r["cpu_s"] for r in runs]),
            "seeds": list(args.seeds[: args.bo_seeds] if name == "bo" else args.seeds),
            "budget_balls": budget,
        }
    out = {
        "learners": results,
        "train_balls": len(court.train),
        "test_balls": len(court.test),
        "budget_balls": args.budget,
        "batch": args.batch,
        "planning_cpu_s": plan_cpu,
    }
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "returns.json").write_text(json.dumps(out, indent=2))
        for name, result in results.items():  # each learner's correction, for return-balls --policy
            (args.out / f"policy_{name}.json").write_text(
                json.dumps({"correction": result["best_correction"]})
            )
        fig, ax = new_figure(1, 1, width=8, height=4.5)
        for name, runs in curves.items():
            for k, c in enumerate(runs):
                ax.plot(
                    np.arange(1, c.returned.size + 1),
                    c.rate(),
                    color=f"C{list(curves).index(name)}",
                    alpha=0.7,
                    label=name if k == 0 else None,
                )
        ax.set(
            xlabel="balls played",
            ylabel="return rate (last 100 balls)",
            ylim=(0, 1),
            title="Learning to return",
        )
        ax.legend()
        out["figure"] = str(save(fig, args.out, "returns_curves"))
    return out


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="1 seed, 8+8 balls, 24 balls of learning")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--ball-model", type=Path, default=None)
    p.add_argument("--data", type=Path, default=DATA, help="recorded flights, a folder per launcher")
    p.add_argument("--learners", nargs="+", default=["none", "cmaes", "bo"])
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    p.add_argument("--budget", type=int, default=300)
    p.add_argument("--batch", type=int, default=10)
    p.add_argument("--bo-budget", type=int, default=500, help="BO's budget (its GP grows with the trials)")
    p.add_argument("--bo-seeds", type=int, default=3, help="BO runs on the first this many seeds")
    p.add_argument("--train", type=int, default=None)
    p.add_argument("--test", type=int, default=None)
    args = p.parse_args(argv)
    if args.quick:
        args.seeds, args.budget, args.batch, args.train, args.test = [0], 24, 4, 8, 8
        args.bo_budget, args.bo_seeds = 24, 1
    result = run(args)
    print(json.dumps(result, indent=None if args.json else 2))
    return result


if __name__ == "__main__":
    main()
