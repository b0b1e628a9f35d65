"""``pamarm return-balls``: return recorded or launched balls with the model-based return.

Every ball (``docs/table-tennis.md``) is a recorded flight of ``--launches DIR`` replayed as the
ball world's launcher does (the recorded positions until the ball nears the arm, the fitted
model from there), or one of ``--balls N`` fresh balls of the parametric launcher (``--seed``).
The learned shift of the predicted ball after the bounce (``prediction_shift_m`` of ``returns.toml``,
the real ball's departure from the model) is the planner's for recorded flights only: the parametric
launcher's balls fly the planner's own model (:func:`~pamarm.world.returner.for_balls`).
The arm sees the ball only through the tracker (a recorded flight's own samples, or the
simulated tracker's) and its filter; it plans a hit (:mod:`pamarm.control.intercept`), swings the
stroke (:mod:`pamarm.control.stroke`) under the paper's controller (``θ_man`` of
``control.toml``) plus the stroke's ILC feedforward learned first on the arm's model (``--ilc N``
trials on a separate simulated arm, :class:`~pamarm.world.returner.StrokeLearning`; a stroke that
aborts there is refused) on the in-process arm with its racket, or on the arm served at ``--robot``
(the ball then simulated against its reported pose), and the ball's world judges each ball
(:func:`pamarm.world.returner.play_ball`).

Result: ``n``, ``hit_rate``, ``return_rate`` (one racket touch, over the net, onto the opponent's
half), ``landing_error_median_m`` (returned balls, to the target), ``ball_speed_out_median_mps``
(hit balls), ``aborts``, and the arm's side of it: ``planned`` (balls with a stroke played),
``refused_by_model`` (strokes that aborted in every trial on the model),
``racket_speed_needed_median_mps`` (the plans') against ``racket_speed_reached_median_mps`` (the
arm's at the planned hit; both at the blade's contact point), ``off_centre`` (strokes that meet the
ball off the blade's centre). Files in ``--out``: ``balls.json`` (one record per ball, with its
plan), ``landing_map.png``, ``speeds.png``, and with ``--video N`` ``returns.mp4``, the first ``N``
balls in the table-tennis scene (:mod:`pamarm.experiments.returns_video`).

``--robot ADDRESS``: the arm is the one ``pamarm serve --end-effector racket`` serves (refused when it
holds another end effector than the world's racket); the ball is simulated against the joint angles it
reports, through the same :func:`~pamarm.world.returner.play_ball` as in process, and the strokes' ILC
runs on a simulated arm of the served arm's configuration. Against a lockstep server the run equals
the in-process one ball for ball (``docs/results/returns/served/``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.patches import Rectangle
from tqdm import tqdm

from pamarm.control.controller import PIDFF
from pamarm.control.intercept import Correction
from pamarm.errors import UsageError, require
from pamarm.experiments.common import (
    add_config_file,
    add_number,
    add_out_option,
    add_robot_options,
    arm_config,
    bounded_int,
    control_config,
    prepare_out,
)
from pamarm.experiments.returns_video import (
    MAX_VIDEO_BALLS,
    BallTrail,
    Clip,
    clip,
    write_returns_video,
)
from pamarm.plots import new_figure, save
from pamarm.robot.backend import describe_end_effector
from pamarm.robot.interface import Robot
from pamarm.world.config import RacketConfig, load_table_tennis_config
from pamarm.world.fit import BallModel, load_model
from pamarm.world.launcher import handover_reach
from pamarm.world.launches import MAX_BALLS, filter_estimate, launched_balls, recorded_balls
from pamarm.world.racket import racket_geoms
from pamarm.world.returner import (
    Ball,
    Played,
    ReturnConfig,
    ShotModels,
    StrokeLearning,
    for_balls,
    load_return_config,
    play_ball,
)
from pamarm.world.world import World


def _target(text: str) -> tuple[float, float]:
    """An argparse ``type`` for ``--target X,Y``: two finite numbers, m from the table's centre."""
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected X,Y in m, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y) and abs(x) <= 3.0 and abs(y) <= 3.0):
        raise argparse.ArgumentTypeError(f"X and Y must lie in [-3, 3] m, got {text!r}")
    return x, y


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_out_option(parser, "results/returns")
    add_robot_options(
        parser, control=True, seed=0, seed_help="seed of the launcher, tracker and sensor noise"
    )
    source = parser.add_mutually_exclusive_group()
    source.add_argument(
        "--launches", type=Path, metavar="DIR", help="recorded flights to replay (a folder of JSON files)"
    )
    add_number(source, "--balls", bounded_int(1, MAX_BALLS), None, "fresh balls from the parametric launcher")
    parser.add_argument(
        "--launcher",
        default=None,
        metavar="NAME",
        help="the launcher position whose prior --balls draws from (default: the fit's first)",
    )
    parser.add_argument(
        "--policy",
        default="model",
        metavar="NAME_OR_PATH",
        help="'model' (the model-based return with its packaged aim_offset and correction) or a JSON "
        'file holding {"aim_offset": [ax, ay] (optional), "correction": [dt, dpx, dpy, dpz, dvx, dvy, '
        "dvz]} (benchmarks/returns.py writes them)",
    )
    parser.add_argument(
        "--target",
        type=_target,
        default=None,
        metavar="X,Y",
        help="landing target, m from the table's centre",
    )
    add_number(
        parser,
        "--ilc",
        bounded_int(0, 100),
        None,
        "ILC trials of each planned stroke on the arm's model before it is played "
        "(default: ilc_iterations of returns.toml; 0: none)",
    )
    add_number(
        parser,
        "--rehearsals",
        bounded_int(0, 20),
        None,
        "re-plans of each stroke judged on the arm's model against the predicted ball before it is "
        "played (default: rehearsals of returns.toml; needs --ilc > 0)",
    )
    parser.add_argument("--smash", action="store_true", help="aim for the shorter flight time of a smash")
    add_config_file(parser, "--ball-model", load_model, "the fitted ball model", "ball.toml")
    add_config_file(
        parser, "--world-config", load_table_tennis_config, "the table-tennis world", "table_tennis.toml"
    )
    add_config_file(parser, "--return-config", load_return_config, "the return task", "returns.toml")
    add_number(
        parser,
        "--video",
        bounded_int(0, MAX_VIDEO_BALLS),
        0,
        "draw the first N balls into OUT/returns.mp4 (the table-tennis scene, headless: MUJOCO_GL=egl); "
        "0: no video",
    )


def load_policy(text: str, task: ReturnConfig) -> tuple[ReturnConfig, Correction]:
    """``--policy``: ``task`` and its packaged correction for ``model``, else ``task`` with a JSON
    file's ``aim_offset`` (2,), m (optional) and its ``correction`` (7,)."""
    if text == "model":
        return task, Correction.of(np.array(task.correction))
    path = Path(text)
    try:
        policy = json.loads(path.read_text())
        values = np.asarray(policy["correction"], dtype=float)
        aim = np.asarray(policy.get("aim_offset", task.aim_offset), dtype=float)
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        raise UsageError(f"--policy {text}: not 'model' nor a readable correction file ({err})") from None
    if values.shape != (7,) or not np.isfinite(values).all():
        raise UsageError(f"--policy {text}: 'correction' must hold 7 finite numbers, got {values.tolist()}")
    if aim.shape != (2,) or not np.all(np.abs(aim) <= 1.0):
        raise UsageError(
            f"--policy {text}: 'aim_offset' must hold 2 numbers in [-1, 1] m, got {aim.tolist()}"
        )
    return dataclasses.replace(task, aim_offset=tuple(aim.tolist())), Correction.of(values)


def check_served_racket(description: dict[str, Any], racket: RacketConfig, address: str) -> None:
    """Refuse (UsageError) a served arm whose hand does not hold ``racket`` (its ``describe()``'s
    ``end_effector``)."""
    held = description.get("end_effector")
    if held == describe_end_effector(racket_geoms(racket)):
        return
    what = "arm.xml's box" if held is None else "another racket than the table-tennis world's [racket]"
    raise UsageError(
        f"--robot {address}: the served arm holds {what}; serve it with "
        "`pamarm serve --end-effector racket` (and the same pamarm/configs/table_tennis.toml)"
    )


def refusal(path: Path, why: str) -> str:
    """Why the recorded flight ``path`` was refused, a broken symbolic link named as such."""
    if path.is_symlink() and not path.exists():
        return (
            f"{path} is a symbolic link to {os.readlink(path)}, which is no file from {path.parent} "
            "(a relative link is read from the link's own folder)"
        )
    return why


def record(item: Ball, played: Played) -> dict[str, Any]:
    """One ball's JSON record: its outcome, its plan, the racket speeds needed and reached."""
    o, plan = played.outcome, played.plan
    hit = plan.hit
    return {
        "ball": item.name,
        "hit": o.hit,
        "racket_hits": o.racket_hits,
        "returned": o.returned,
        "landing": None if not np.isfinite(o.landing[0]) else o.landing.tolist(),
        "landing_error_m": None if math.isnan(o.landing_error_m) else o.landing_error_m,
        "speed_out_mps": None if math.isnan(o.speed_out_mps) else o.speed_out_mps,
        "top_speed_mps": None if math.isnan(o.top_speed_mps) else o.top_speed_mps,
        "closest_m": o.closest_m,
        "edge_m": None if math.isnan(o.edge_m) else o.edge_m,
        "net": o.net,
        "aborted": o.aborted,
        "reason": o.reason,
        "stroke": plan.reference is not None,
        "plan_reason": plan.reason,
        "plan": None
        if hit is None
        else {
            "t_hit_s": hit.t,
            "q_deg": np.rad2deg(hit.q).tolist(),
            "dq_degps": np.rad2deg(hit.dq).tolist(),
            "racket_velocity_mps": hit.racket_velocity.tolist(),
            "speed_ratio": hit.speed_ratio,
            "demand": hit.demand,
            "feasible": hit.feasible,
            "contact_m": list(hit.contact),
        },
        "racket_speed_needed_mps": None if hit is None else float(np.linalg.norm(hit.racket_velocity)),
        "racket_speed_reached_mps": None
        if math.isnan(played.racket_speed_reached_mps)
        else played.racket_speed_reached_mps,
        "prediction_moved_m": None if math.isnan(played.prediction_moved_m) else played.prediction_moved_m,
        "replanned": played.replanned,
        "rehearsals": [
            {
                "aim": r.aim.tolist(),
                "returned": r.outcome.returned,
                "hit": r.outcome.hit,
                "landing_error_m": None
                if math.isnan(r.outcome.landing_error_m)
                else r.outcome.landing_error_m,
                "closest_m": r.outcome.closest_m,
                "edge_m": None if math.isnan(r.outcome.edge_m) else r.outcome.edge_m,
                "contact_m": list(r.plan.hit.contact),
            }
            for r in played.rehearsals
        ],
    }


def _median(values: list[float | None]) -> float | None:
    v = [x for x in values if x is not None]
    return float(np.median(v)) if v else None


def summarize(records: list[dict[str, Any]]) -> dict[str, Any]:
    """The figures of the module docstring over the ball ``records``."""
    n = len(records)
    returned = [r for r in records if r["returned"]]
    hits = [r for r in records if r["hit"]]
    return {
        "n": n,
        "hit_rate": len(hits) / n if n else None,
        "return_rate": len(returned) / n if n else None,
        "landing_error_median_m": _median([r["landing_error_m"] for r in returned]),
        "ball_speed_out_median_mps": _median([r["speed_out_mps"] for r in hits]),
        "aborts": sum(r["aborted"] for r in records),
        "planned": sum(r["stroke"] for r in records),
        "refused_by_model": sum(r["plan_reason"].startswith("refused") for r in records),
        "racket_speed_needed_median_mps": _median(
            [r["racket_speed_needed_mps"] for r in records if r["stroke"]]
        ),
        "racket_speed_reached_median_mps": _median(
            [r["racket_speed_reached_mps"] for r in records if r["stroke"]]
        ),
        "off_centre": sum(bool(r["stroke"] and any(r["plan"]["contact_m"])) for r in records),
        "replanned": sum(bool(r.get("replanned")) for r in records),
    }


def plot_landings(records: list[dict[str, Any]], models: ShotModels, target: np.ndarray, out: Path) -> Path:
    """The table from above with the target and where every hit ball first came down."""
    table = models.config.table
    fig, ax = new_figure(1, 1, width=6, height=8)
    x0, y0 = table.center[0] - table.width / 2, table.center[1] - table.length / 2
    ax.add_patch(Rectangle((x0, y0), table.width, table.length, fill=False))
    ax.plot([x0, x0 + table.width], [table.center[1]] * 2, "k-", lw=2, label="net")
    for r in records:
        if r["landing"] is not None:
            x, y, _ = r["landing"]
            ax.plot(x, y, "o", color="tab:green" if r["returned"] else "tab:red", ms=4)
    ax.plot(target[0], target[1], "k*", ms=14, label="target")
    ax.set(xlabel="x [m]", ylabel="y [m]", aspect="equal", title="Landing points (green: returned)")
    ax.legend(loc="lower right")
    return save(fig, out, "landing_map")


def plot_speeds(records: list[dict[str, Any]], out: Path) -> Path:
    """Racket speed needed by each plan against reached at its hit, and the balls' outgoing speeds."""
    fig, (a, b) = new_figure(1, 2, width=11, height=4.5)
    pairs = [(r["racket_speed_needed_mps"], r["racket_speed_reached_mps"]) for r in records if r["stroke"]]
    if pairs:
        need, got = np.array(pairs, dtype=float).T
        a.plot(need, got, "o", ms=4)
        top = float(np.nanmax([need.max(), np.nanmax(got), 1.0]))
        a.plot([0, top], [0, top], "k--", lw=1)
    a.set(xlabel="racket speed planned [m/s]", ylabel="racket speed reached [m/s]", title="The arm's stroke")
    speeds = [r["speed_out_mps"] for r in records if r["speed_out_mps"] is not None]
    b.hist(speeds, bins=20)
    b.set(xlabel="ball speed after the hit [m/s]", ylabel="balls", title="Outgoing speeds")
    return save(fig, out, "speeds")


def run_returns(
    robot: Robot,
    balls: list[Ball],
    launcher_of: dict[str, str],
    model: BallModel,
    task: ReturnConfig,
    *,
    control: Any,
    correction: Correction | None,
    smash: bool,
    delay: int,
    seed: int,
    model_robot: Robot | None = None,
    progress: bool = True,
    world: World | None = None,
    on_played: Callable[[int, Ball, Played, dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Play every ball of ``balls`` on ``robot`` (noise seed ``seed + i`` for ball ``i``); their records.

    With ``task.ilc_iterations`` > 0 each stroke's feedforward is first learned on ``model_robot``
    (:class:`~pamarm.world.returner.StrokeLearning`), which must then be given. ``world``: the ball's
    world that judges (None: a new :class:`World` of ``model.config``); ``on_played(i, ball, played,
    record)`` is called after each ball (the video keeps its clips so)."""
    models = ShotModels(model.config)
    world = World(model.config) if world is None else world
    estimate = filter_estimate(model, launcher_of)
    controller = PIDFF(control.manual.array(), robot.dt)
    learning = None
    if task.ilc_iterations > 0:
        if model_robot is None:
            raise ValueError("ilc_iterations > 0 needs the arm's model (model_robot)")
        law = control.ilc.law(controller.theta, robot.dt)
        learning = StrokeLearning(model_robot, law, task.ilc_iterations)
    records = []
    for i, item in enumerate(
        tqdm(balls, desc="return-balls", unit="ball", file=sys.stderr, disable=not progress)
    ):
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
            delay=delay,
            smash=smash,
            correction=correction,
            seed=seed + i,
            learning=learning,
        )
        records.append(record(item, played))
        if on_played is not None:
            on_played(i, item, played, records[-1])
    return records


def run(args: argparse.Namespace) -> dict[str, Any]:
    if args.launches is None and args.balls is None:
        raise UsageError("give the balls: --launches DIR (recorded flights) or --balls N (the launcher's)")
    control = control_config(args)
    task = load_return_config(args.return_config)
    if args.target is not None:
        task = dataclasses.replace(task, target=args.target)
    if args.ilc is not None:
        task = dataclasses.replace(task, ilc_iterations=args.ilc)
    if args.rehearsals is not None:
        task = dataclasses.replace(task, rehearsals=args.rehearsals)
    task, correction = load_policy(args.policy, task)
    task = for_balls(task, args.launches is not None)
    world_config = load_table_tennis_config(args.world_config)
    model = load_model(args.ball_model, world_config)
    arm = arm_config(args)
    if args.robot is not None:
        from pamarm.experiments.common import REMOTE_TIMEOUT_S
        from pamarm.robot.remote import connect

        check_served_racket(connect(args.robot, REMOTE_TIMEOUT_S).describe(), model.config.racket, args.robot)
    if args.launches is not None and not args.launches.is_dir():
        raise UsageError(f"--launches {args.launches}: not a folder")
    if args.video:  # the video's encoder, before any ball is played
        require("imageio.v2", "gym")
        require("imageio_ffmpeg", "gym")
    out = prepare_out(args.out, args.command, args.force)
    reach = handover_reach(model.config)
    if args.launches is not None:
        balls, refused = recorded_balls(args.launches, model, reach, task.duration_s, seen_world=True)
        launcher_of = {b.name: b.name.split("/")[0] for b in balls}
    else:
        name = args.launcher or next(iter(model.launchers))
        if name not in model.launchers:
            raise UsageError(f"--launcher {name}: the ball model knows {sorted(model.launchers)}")
        balls, refused = launched_balls(model, name, args.balls, args.seed, task.duration_s), []
        launcher_of = {b.name: name for b in balls}
    if not balls:
        first = f"; the first: {refusal(*refused[0])}" if refused else ""
        raise UsageError(f"--launches {args.launches}: no usable flight ({len(refused)} refused{first})")
    from pamarm.robot.sim import SimulatedArm

    def simulated() -> Robot:
        return SimulatedArm(arm, end_effector=racket_geoms(model.config.racket))

    if args.robot is None:
        robot = simulated()
    else:
        from pamarm.experiments.common import make_robot

        robot = make_robot(args)
    # the arm's model the strokes are learned on: a separate simulated arm of the arm's configuration
    # (in process the plant's copy; on a served arm the served configuration's)
    model_robot = simulated() if task.ilc_iterations > 0 else None
    delay = arm.report_delay_cycles
    trail = BallTrail(model.config) if args.video else None
    clips: list[Clip] = []

    def keep(i: int, item: Ball, played: Played, rec: dict[str, Any]) -> None:
        if trail is not None and i < args.video:
            clips.append(clip(item, played, trail.trail, rec, robot.dt, delay))

    records = run_returns(
        robot,
        balls,
        launcher_of,
        model,
        task,
        control=control,
        correction=correction,
        smash=args.smash,
        delay=delay,
        seed=args.seed,
        model_robot=model_robot,
        world=trail,
        on_played=keep,
    )
    (out / "balls.json").write_text(json.dumps(records, indent=1))
    models = ShotModels(model.config)
    target = models.to_world(models.target(task))
    video = {}
    if clips:
        video = write_returns_video(clips, out / "returns.mp4", model.config)
    return {
        **summarize(records),
        "refused": [[str(p), why] for p, why in refused],
        "records": out / "balls.json",
        "landing_map": plot_landings(records, models, target, out),
        "speeds": plot_speeds(records, out),
        **({"video": video["video"], "video_balls": video["balls"]} if video else {}),
    }
