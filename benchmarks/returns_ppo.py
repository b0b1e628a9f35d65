"""PPO on ``pamarm/TableTennisReturn-v0`` (issue 34): balls to 80/90/95 % return, from scratch in
muscle space and as a residual on the model-based stroke.

    python benchmarks/returns_ppo.py --variant scratch --balls 5000 --launches DIR --out OUT --json

Stable-Baselines3 PPO (``MlpPolicy``, ``VecNormalize`` of the observations) on the native vector
env through :class:`pamarm.envs.sb3.SB3VecEnv` (``--envs`` arms, one thread), the group's reward
(:func:`pamarm.learning.returns.reward`; ``--smash`` its smash variant). Every ball played while
learning counts (balls are what a real arm charges for): the curve is the return rate over the
last 500 balls (:class:`pamarm.learning.returns.LearningCurve`), balls to 80/90/95 % its first
crossing (full windows). The run stops at ``--balls`` balls or at ``--stop-at`` (Unix seconds),
whichever comes first, and writes ``OUT/ppo_<variant>.json`` (seed ``s`` > 0:
``ppo_<variant>_seed<s>.json``; the summary in ``returns.json``'s ``learners`` schema, the
settings, CPU time, and every ball's outcome and abort reason, column by column) and ``OUT/ppo_<variant>.png``
(return rate against balls) as it goes (every ``--save-every`` balls), and at the end the policy
beside it (``..._policy.zip``, ``..._normalization.pkl``).
``--report`` gathers the runs found in ``OUT`` (``ppo_<variant>.json``, more seeds as
``ppo_<variant>_seed<s>.json``) into ``OUT/ppo.json`` (``{"learners": {"ppo_scratch": ...,
"ppo_residual": ...}}``, each over its seeds) and ``OUT/ppo_curves.png`` (return rate, hit rate and
mean reward over the last 500 balls against balls, per run).

    python benchmarks/returns_ppo.py --report --out OUT --json

``--variant residual_ilc --strokes FILE`` corrects the strokes ``pamarm return-balls`` plays (its
rehearsals and the stroke's ILC feedforward on the arm's model, one per recorded flight of
``--launches``: :mod:`pamarm.envs.return_strokes`), learned into ``FILE`` (``.npz``) first where it
does not exist (about 1.5 CPU s a flight) and read from it otherwise. ``--zero`` plays ``--balls``
balls with the zero action instead of learning (the base alone; ``OUT/zero_<variant>.json``, the same
layout; ``--report`` lists it as ``zero_<variant>``).

``--evaluate zero|POLICY`` plays ``--balls`` balls of ``--launches`` (flights no run learned on) without
learning: the zero action, or the deterministic action of a policy a run saved
(``OUT/ppo_<variant>_policy.zip``, its observation normalization beside it), into
``OUT/eval_zero_<variant>.json`` or ``OUT/eval_ppo_<variant>.json`` (seed ``s`` > 0:
``..._seed<s>.json``; ``--report`` lists them as ``eval_zero_<variant>`` and ``eval_ppo_<variant>``).
``--log-std-init`` sets PPO's initial exploration (the log of the actions' standard deviation),
``--learning-rate`` its step, ``--sde-sample-freq K`` Stable-Baselines3's generalized state-dependent
exploration (gSDE, Raffin et al., CoRL 2021: the noise a linear function of the policy's features,
its weights redrawn every ``K`` steps, so that it is smooth in time; all recorded in the run's
``ppo`` settings). ``--start-posture`` (scratch) starts the arm facing the balls, the action the
change from the pressures holding it (:mod:`pamarm.envs.muscle_start`). ``--abort-penalty`` trains on
the group's reward minus ``[training] abort_penalty`` of ``return_env.toml`` for a ball the safety
monitor aborted (:class:`pamarm.envs.sb3.AbortPenalty`; the run's ``abort_penalty``); the rewards
logged and reported stay the group's. ``--ball-estimate`` (scratch) adds the ball world's estimate from
the tracker's rows to the observation (the filter's position and velocity, the predicted crossing of the
hitting plane: :mod:`pamarm.envs.ball_estimate`; the run's ``ball_estimate``); a policy learned with it
is evaluated with it. ``--limit-shield`` (scratch) ends the action map in the limit shield, which brakes
a DoF heading into the safety monitor's margin (:mod:`pamarm.envs.limit_shield`; the run's
``limit_shield``, each ball's ``shield_ticks``). ``--aim-reward`` trains on a steeper landing term than
the group's (``[training] landing_scale_m``, ``landing_floor``: :class:`pamarm.envs.sb3.LandingReward`;
the run's ``aim_reward``); the rewards logged and reported stay the group's.

Every ``--save-every`` balls a learning run saves its policy and observation normalization
(``..._checkpoint<n>_policy.zip``, ``..._checkpoint<n>_normalization.pkl``, ``n`` the balls played) and
then its JSON naming them (``checkpoint``; written whole, by a rename). ``--resume`` (the same command
otherwise) continues an unfinished run of ``OUT`` from that save, or a finished one to a larger
``--balls`` from its final policy and normalization: the policy, its optimizer and
normalization, and the balls played, which stay the run's first balls; PPO's generators and the arms'
ball streams are seeded anew from the seed and the save's ball count (:func:`resume_seed`), so a resumed
run is reproducible from its seed and save points, not the ball-for-ball continuation of the run it
resumes (the balls in flight at the save, and the rollout collected since the last update, are
dropped). The JSON lists the resumes (``resumed``) and sums the CPU and wall time. Ctrl-C (SIGINT or
SIGTERM) stops at the next step (:mod:`pamarm.interrupt`; exit 130), a kill anywhere: either leaves the
last save whole.

``--curriculum`` (recorded flights only) draws the balls from a growing share of ``--launches``' flights
(:class:`Curriculum`): one flight at first, twice as many whenever the hit rate of the stage's last
:data:`STAGE_BALLS` balls reaches :data:`STAGE_HIT_RATE`; every ball of every stage counts.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from pamarm import interrupt
from pamarm.learning.returns import THRESHOLDS, LearningCurve

VARIANTS = {
    "scratch": "pamarm/TableTennisReturn-v0",
    "residual": "pamarm/TableTennisReturnResidual-v0",
    "residual_ilc": "pamarm/TableTennisReturnResidual-v0",
}
"""PPO's variants: the env each learns on (``residual_ilc``: the residual env on the strokes of a
stroke book, ``--strokes``: ``return-balls``' strokes with their ILC feedforward learned on the model)."""
WINDOW = 500
"""Balls in the return rate's window (issue 34's "balls to 90 %": a rolling rate over 500 balls first
reaching 0.9; with 100 a rate near 0.6 crosses 0.8 by chance, ``docs/results/returns/ppo/v0.3.0``)."""
PPO_SETTINGS: dict[str, Any] = {
    "n_steps": 256,
    "batch_size": 1024,
    "n_epochs": 10,
    "learning_rate": 3e-4,
    "gamma": 0.995,
    "gae_lambda": 0.95,
    "clip_range": 0.2,
    "ent_coef": 0.0,
    "policy_kwargs": {"log_std_init": -1.0, "net_arch": [64, 64]},
}
"""PPO's settings (choice: a ball's episode is 100-250 steps; gamma 0.995 carries the reward paid at
its end back to the stroke, 0.995^150 = 0.47; 16 arms x 256 steps, about 25 balls per update)."""


STAGE_BALLS = 200
"""Balls a curriculum stage plays at least, and the window of its hit rate."""
STAGE_HIT_RATE = 0.5
"""Hit rate over a stage's last :data:`STAGE_BALLS` balls that widens the curriculum (choice: a flight
touched every other time is one PPO has found; the landing is learned on the wider sets)."""


class Curriculum:
    """The flights a scratch run draws from: the first ``k`` of the recorded flights in a seeded
    order, ``k = 1, 2, 4, ...`` up to all, doubled when the stage's hit rate reaches
    :data:`STAGE_HIT_RATE` (the env draws from ``balls.recorded``, set here)."""

    def __init__(self, balls: Any, seed: int) -> None:
        self.balls = balls
        self.flights = [
            balls.recorded[i] for i in np.random.default_rng(seed).permutation(len(balls.recorded))
        ]
        self.k, self.start = 1, 0
        self.stages: list[dict[str, int]] = [{"flights": 1, "from_ball": 0}]
        balls.recorded = self.flights[:1]

    def update(self, hits: list[bool]) -> None:
        """Widen after the balls ``hits`` (every ball played so far, in order) where the stage is done."""
        n = len(hits)
        if self.k >= len(self.flights) or n - self.start < STAGE_BALLS:
            return
        if np.mean(hits[-STAGE_BALLS:]) >= STAGE_HIT_RATE:
            self.k, self.start = min(2 * self.k, len(self.flights)), n
            self.balls.recorded = self.flights[: self.k]
            self.stages.append({"flights": self.k, "from_ball": n})


PREFIXES = {
    "ppo": "PPO",
    "zero": "zero action",
    "eval_ppo": "held out: PPO",
    "eval_zero": "held out: zero action",
}
"""Result files' prefixes (``<prefix>_<variant>.json``) and their runs' labels."""


def curve_of(played: list[dict[str, Any]]) -> LearningCurve:
    """The learning curve of the balls ``played`` (the env's log, in order)."""
    return LearningCurve(
        returned=np.array([p["returned"] for p in played], dtype=bool),
        reward=np.array([p["reward"] for p in played], dtype=float),
        landing_error_m=np.array(
            [p["landing_error_m"] if p["returned"] else math.nan for p in played], dtype=float
        ),
        aborted=np.array([p["aborted"] for p in played], dtype=bool),
        x=np.zeros((0, 3)),
        policy={},  # PPO learns no correction of the stroke
    )


def columns(played: list[dict[str, Any]]) -> dict[str, list[Any]]:
    """The balls ``played`` column by column (floats to 4 decimals, NaN as None; ``ball`` an index into
    ``names``, the balls' names; ``reason`` the abort's, "" where none, ``abort_rule`` and ``abort_dof``
    the monitor's verdict, ``shield_ticks`` the ticks the limit shield braked,
    :meth:`pamarm.envs.table_tennis.ReturnReadout.finish`; a column the log lacks is left out)."""
    keys = (
        "arm",
        "hit",
        "returned",
        "aborted",
        "reward",
        "landing_error_m",
        "ball_speed_out_mps",
        "reason",
        "abort_rule",
        "abort_dof",
        "shield_ticks",
    )
    names = sorted({str(p["ball"]) for p in played})
    index = {name: i for i, name in enumerate(names)}
    out: dict[str, list[Any]] = {"names": names, "ball": [index[str(p["ball"])] for p in played]}
    for key in [k for k in keys if not played or k in played[0]]:
        values = [p[key] for p in played]
        if key in ("hit", "returned", "aborted"):
            values = [int(bool(v)) for v in values]
        elif key in ("reason", "abort_rule"):  # the safety monitor's words and rule where it aborted
            values = [str(v) for v in values]
        elif key not in ("arm", "abort_dof", "shield_ticks"):
            values = [None if v is None or math.isnan(v) else round(float(v), 4) for v in values]
        out[key] = values
    return out


def abort_kind(ball: dict[str, Any]) -> str:
    """The safety monitor's rule and DoF of an aborted ``ball`` (a row of the played log): ``"DoF2
    margin"``, ``"DoF1 oscillation"``, ``"DoF3 non-finite"``, ``"fault"``, from the verdict the env logs
    (``abort_rule``, ``abort_dof``); for runs written before those columns, from the monitor's words
    (:func:`reason_kind`). "" where the ball was not aborted."""
    if "abort_rule" not in ball:
        return reason_kind(ball["reason"]) if ball["reason"] else ""
    rule, dof = ball["abort_rule"], int(ball["abort_dof"])
    return f"DoF{dof} {rule}" if rule and dof else rule


def reason_kind(reason: str) -> str:
    """The rule and DoF of an abort's ``reason`` (:func:`pamarm.control.compiled_loop.verdict_reason`'s
    words; the runs' JSONs before ``abort_rule``): ``"DoF2 margin"``, ``"non-finite q"`` ..."""
    words = reason.split(": ", 1)[-1]
    dof = words.split(" ", 1)[0]
    if "beyond the safety margin" in words:
        return f"{dof} margin"
    if "oscillation growing" in words:
        return f"{dof} oscillation"
    return " ".join(words.split(" ")[:2])


def rows(balls: dict[str, list[Any]]) -> list[dict[str, Any]]:
    """:func:`columns` back to one dict per ball (NaN for None)."""
    n, names = len(balls["hit"]), balls.get("names")
    keys = [k for k in balls if k not in ("names", "ball", "reason", "abort_rule")]
    texts = [k for k in ("abort_rule",) if k in balls]
    return [
        {k: (math.nan if balls[k][i] is None else balls[k][i]) for k in keys}
        | {k: balls[k][i] for k in texts}
        | {"reason": balls["reason"][i] if "reason" in balls else ""}
        | {"returned": bool(balls["returned"][i])}
        | {"ball": balls["ball"][i] if names is None else names[balls["ball"][i]]}
        for i in range(n)
    ]


def summary(curve: LearningCurve, kinds: list[str]) -> dict[str, Any]:
    """``returns.json``'s learner entry, the return rate after 100/1 000/10 000 balls, and the aborts
    counted by the monitor's rule and DoF (every ball's :func:`abort_kind`, "": none)."""
    n = int(curve.returned.size)
    rate = curve.rate(WINDOW) if n else np.zeros(0)
    out: dict[str, Any] = {
        f"balls_to_{round(100 * level)}": curve.balls_to(level, WINDOW) for level in THRESHOLDS
    }
    out["return_rate_final"] = float(rate[-1]) if n else None
    out["aborts"] = int(curve.aborted.sum())
    out["abort_reasons"] = dict(Counter(k for k in kinds if k))
    out["balls"] = n
    for balls in (100, 1000, 10000):
        out[f"return_rate_after_{balls}"] = float(rate[balls - 1]) if n >= balls else None
    out["hit_rate_final"] = None
    return out


def plot(curve: LearningCurve, variant: str, out: Path, stem: str) -> Path:
    """Return rate over the last :data:`WINDOW` balls against balls played."""
    from pamarm.plots import new_figure, save

    fig, ax = new_figure(1, 1, width=7, height=4)
    n = curve.returned.size
    if n:
        ax.plot(np.arange(1, n + 1), curve.rate(WINDOW), label=f"PPO {variant}")
    for level in THRESHOLDS:
        ax.axhline(level, color="k", lw=0.5, ls=":")
    ax.set(xlabel="balls played", ylabel=f"return rate (last {WINDOW})", ylim=(0, 1), title=f"PPO {variant}")
    ax.legend(loc="upper left")
    return save(fig, out, stem)


def _aggregate(runs: list[dict[str, Any]]) -> dict[str, Any]:
    """One learner's entry over its seeds' runs: balls to a level the median over the seeds (None
    unless every seed reached it), rates the mean, aborts, balls, CPU seconds and steps the sums."""
    entry: dict[str, Any] = {}
    for level in THRESHOLDS:
        key = f"balls_to_{round(100 * level)}"
        reached = [r[key] for r in runs]
        entry[key] = None if None in reached else int(np.median(reached))
    for key in ("return_rate_final", "hit_rate_final"):
        entry[key] = float(np.mean([r[key] for r in runs]))
    for key in ("aborts", "balls", "cpu_s", "steps"):
        entry[key] = sum(r[key] for r in runs)
    for balls in (100, 1000, 10000):
        key = f"return_rate_after_{balls}"
        values = [r[key] for r in runs if r[key] is not None]
        entry[key] = float(np.mean(values)) if values else None
    return entry | {"seeds": [r["seed"] for r in runs], "per_seed": runs}


def report(out: Path) -> dict[str, Any]:
    """``OUT/ppo.json`` and ``OUT/ppo_curves.png`` from the runs in ``out`` (``ppo_<variant>.json``
    and ``ppo_<variant>_seed<s>.json``; one entry per variant over its seeds, :func:`_aggregate`)."""
    from pamarm.plots import new_figure, save

    learners: dict[str, Any] = {}
    fig, axes = new_figure(1, 3, width=15, height=4)
    window = np.ones(WINDOW) / WINDOW
    for variant, prefix in [(v, prefix) for prefix in PREFIXES for v in VARIANTS]:
        runs = []
        for path in [out / f"{prefix}_{variant}.json", *sorted(out.glob(f"{prefix}_{variant}_seed*.json"))]:
            if not path.is_file():
                continue
            result = json.loads(path.read_text())
            balls = result["balls"] if isinstance(result["balls"], dict) else columns(result["balls"])
            played = rows(balls)
            curve = curve_of(played)
            hits = np.array(balls["hit"], dtype=float)
            entry = summary(curve, [abort_kind(r) for r in played]) | {
                "hit_rate_final": float(hits[-WINDOW:].mean()) if hits.size else None
            }
            runs.append(entry | {k: result[k] for k in ("seed", "cpu_s", "wall_s", "steps", "finished")})
            x = np.arange(1, curve.returned.size + 1)
            label = f"{PREFIXES[prefix]} {variant}, seed {result['seed']}"
            axes[0].plot(x, curve.rate(WINDOW), label=label)
            if x.size >= WINDOW:
                axes[1].plot(x[WINDOW - 1 :], np.convolve(hits, window, "valid"), label=label)
                axes[2].plot(x[WINDOW - 1 :], np.convolve(curve.reward, window, "valid"), label=label)
        if runs:
            learners[f"{prefix}_{variant}"] = _aggregate(runs)
    for ax, label in zip(axes, ("return rate", "hit rate", "mean reward"), strict=True):
        ax.set(xlabel="balls played", ylabel=f"{label} (last {WINDOW})")
        ax.legend(loc="best", fontsize="small")
    for level in THRESHOLDS:
        axes[0].axhline(level, color="k", lw=0.5, ls=":")
    axes[0].set_ylim(0, 1)
    save(fig, out, "ppo_curves")
    result = {"learners": learners}
    (out / "ppo.json").write_text(json.dumps(result, indent=1))
    return result


def _venv(args: argparse.Namespace) -> Any:
    """The SB3 vector env of ``--variant`` on ``--launches`` (its book learned first where needed)."""
    from pamarm.envs.sb3 import SB3VecEnv

    options: dict[str, Any] = {"smash": args.smash}
    if args.start_posture:
        options["start_posture"] = True
    if args.ball_estimate:
        options["ball_estimate"] = True
    if args.limit_shield:
        options["limit_shield"] = True
    if args.launches is not None:
        options["launches"] = str(args.launches)
    if args.variant == "residual_ilc":
        options["strokes"] = strokes(args, options)
    venv = SB3VecEnv.make(VARIANTS[args.variant], n_envs=args.envs, parallel=False, **options)
    venv.seed(1000 * (args.seed + 1))
    return venv


def _result_file(args: argparse.Namespace) -> Path:
    """Where the run writes: ``OUT/<prefix>_<variant>[_seed<s>].json`` (:data:`PREFIXES`)."""
    if args.evaluate is not None:
        prefix = "eval_zero" if args.evaluate == "zero" else "eval_ppo"
    else:
        prefix = "zero" if args.zero else "ppo"
    return args.out / f"{prefix}_{args.variant}{f'_seed{args.seed}' if args.seed else ''}.json"


def train(args: argparse.Namespace) -> dict[str, Any]:
    """One run (module docstring): PPO learning, or ``--zero`` / ``--evaluate`` playing without it."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import VecNormalize

    from pamarm.envs.muscle_start import load_return_env_config
    from pamarm.envs.sb3 import AbortPenalty, LandingReward

    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    playing = args.zero or args.evaluate is not None
    settings = PPO_SETTINGS | ({"n_steps": 32, "batch_size": 64, "n_epochs": 2} if args.quick else {})
    if args.log_std_init is not None:
        settings["policy_kwargs"] = settings["policy_kwargs"] | {"log_std_init": args.log_std_init}
    if args.learning_rate is not None:
        settings["learning_rate"] = args.learning_rate
    if args.sde_sample_freq is not None:  # gSDE: noise a function of the policy's features
        settings |= {"use_sde": True, "sde_sample_freq": args.sde_sample_freq}
    training = load_return_env_config().training
    penalty = training.abort_penalty if args.abort_penalty else None
    aim = (
        {"landing_scale_m": training.landing_scale_m, "landing_floor": training.landing_floor}
        if args.aim_reward
        else None
    )
    policy: Any = None
    model: Any = None
    result_file = _result_file(args)
    last = resumable(args, result_file, settings, penalty, aim) if args.resume else None
    venv = _venv(args)
    env = venv.env
    learned = venv if aim is None else LandingReward(venv, aim["landing_scale_m"], aim["landing_floor"])
    learned = learned if penalty is None else AbortPenalty(learned, penalty)
    if args.evaluate not in (None, "zero"):
        policy = PPO.load(args.evaluate, device="cpu")
        norm = VecNormalize.load(str(_normalization_of(args.evaluate)), venv)
        norm.training, norm.norm_reward = False, False
    elif last is not None:  # the run's last save: its policy, normalization and balls (module docstring)
        norm = VecNormalize.load(str(args.out / last["checkpoint"]["normalization"]), learned)
        model = PPO.load(args.out / last["checkpoint"]["policy"], env=norm, device="cpu")
        model.set_random_seed(resume_seed(args.seed, len(last["balls"]["hit"])))  # torch, numpy, the arms
        env.played.extend(rows(last["balls"]))
    else:
        norm = VecNormalize(learned, gamma=PPO_SETTINGS["gamma"], norm_reward=False, clip_obs=10.0)
        if not playing:
            model = PPO("MlpPolicy", norm, seed=args.seed, device="cpu", verbose=0, **settings)
    curriculum = Curriculum(env.setup.balls, args.seed) if args.curriculum else None
    start, cpu_start = time.perf_counter(), time.process_time()
    before = {"wall_s": 0.0, "cpu_s": 0.0} if last is None else {k: last[k] for k in ("wall_s", "cpu_s")}
    resumed = (
        []
        if last is None
        else [*last.get("resumed", []), {"at_ball": len(env.played), "steps": model.num_timesteps}]
    )
    saved = [len(env.played)]
    played_steps = [0]
    checkpoint: dict[str, Any] = {}

    def write(final: bool) -> dict[str, Any]:
        curve = curve_of(env.played)
        result = {
            "variant": args.variant,
            "env": VARIANTS[args.variant],
            "command": " ".join(sys.argv),
            "seed": args.seed,
            "envs": args.envs,
            "smash": args.smash,
            "launches": None if args.launches is None else Path(args.launches).name,
            "ppo": None if model is None else settings,
            "curriculum": None if curriculum is None else curriculum.stages,
            "start_posture": args.start_posture,
            "ball_estimate": args.ball_estimate,
            "limit_shield": args.limit_shield,
            "abort_penalty": penalty,
            "aim_reward": aim,
            "evaluate": args.evaluate,
            "strokes": None if args.strokes is None else str(args.strokes),
            "steps": played_steps[0] if model is None else int(model.num_timesteps),
            "wall_s": before["wall_s"] + time.perf_counter() - start,
            "cpu_s": before["cpu_s"] + time.process_time() - cpu_start,
            "finished": final,
            "checkpoint": None if final or not checkpoint else dict(checkpoint),
            "resumed": resumed,
            "summary": summary(curve, [abort_kind(p) for p in env.played]),
            "balls": columns(env.played),
        }
        hits = [p["hit"] for p in env.played]
        result["summary"]["hit_rate_final"] = float(np.mean(hits[-WINDOW:])) if hits else None
        partial = result_file.with_name(result_file.name + ".partial")
        partial.write_text(json.dumps(result, indent=1, default=float))
        partial.replace(result_file)  # the run's JSON is whole at every moment (a resume reads it)
        if model is not None:
            plot(curve, args.variant, args.out, result_file.stem)
        return result

    def going() -> bool:
        return len(env.played) < args.balls and (args.stop_at is None or time.time() < args.stop_at)

    if playing:  # every arm's zero action, or the policy's deterministic one, until --balls balls ended
        obs = norm.reset()
        zeros = np.zeros((args.envs, 8), dtype=np.float32)
        while going():
            interrupt.check()
            actions = zeros if policy is None else policy.predict(obs, deterministic=True)[0]
            obs = norm.step(actions)[0]
            played_steps[0] += args.envs
        result = write(True)
        return result["summary"] | {"cpu_s": result["cpu_s"], "steps": result["steps"]}

    class Balls(BaseCallback):
        def _on_step(self) -> bool:
            n = len(env.played)
            if curriculum is not None:
                curriculum.update([p["hit"] for p in env.played])
            interrupt.check()  # a safe point: the run resumes from its last save
            if n - saved[0] >= args.save_every:
                saved[0] = n
                save_checkpoint(n)
                s = write(False)["summary"]
                interrupt.hook("checkpoint")
                for old in args.out.glob(f"{result_file.stem}_checkpoint*"):
                    if old.name not in checkpoint.values():
                        old.unlink()
                print(
                    f"ppo {args.variant}: {n} balls, {model.num_timesteps} steps, return rate "
                    f"{s['return_rate_final']:.3f}, aborts {s['aborts']}",
                    file=sys.stderr,
                    flush=True,
                )
            return going()

    def save_checkpoint(n: int) -> None:
        """The policy and normalization after ``n`` balls, named by ``n`` (the run's JSON, written after
        them, names the last whole pair)."""
        assert model is not None
        stem = f"{result_file.stem}_checkpoint{n}"
        model.save(args.out / f"{stem}_policy.zip")
        norm.save(str(args.out / f"{stem}_normalization.pkl"))
        checkpoint.update(policy=f"{stem}_policy.zip", normalization=f"{stem}_normalization.pkl")

    assert model is not None
    model.learn(total_timesteps=10**9, callback=Balls(), reset_num_timesteps=last is None)
    result = write(True)
    stem = result_file.stem
    model.save(args.out / f"{stem}_policy.zip")
    norm.save(str(args.out / f"{stem}_normalization.pkl"))
    for old in args.out.glob(f"{stem}_checkpoint*"):
        old.unlink()
    return result["summary"] | {"cpu_s": result["cpu_s"], "steps": result["steps"]}


class ResumeError(ValueError):
    """``--resume`` of a run made with other settings (a usage error)."""


RESUMED_SETTINGS = (
    "variant",
    "seed",
    "envs",
    "smash",
    "launches",
    "start_posture",
    "ball_estimate",
    "limit_shield",
    "abort_penalty",
    "aim_reward",
)
"""A run's settings a resume must repeat (and ``ppo``, PPO's own)."""


def resumable(
    args: argparse.Namespace,
    result_file: Path,
    settings: dict[str, Any],
    penalty: float | None,
    aim: dict[str, float] | None,
) -> dict[str, Any] | None:
    """``--resume``: the run's JSON at its last save (a finished run's: at its end, its final policy and
    normalization as the save, where ``--balls`` asks for more balls than it played), or None where
    ``result_file`` holds no run with a save (the run starts); ``ValueError`` naming the first setting
    the command changed, or a finished run's balls not below ``--balls`` (:class:`ResumeError`)."""
    if not result_file.is_file():
        return None
    last = json.loads(result_file.read_text())
    if last["finished"]:
        played = len(last["balls"]["hit"])
        if played >= args.balls:
            raise ResumeError(
                f"--resume: {result_file} finished its {played} balls; --balls must exceed them, "
                f"got {args.balls}"
            )
        policy = f"{result_file.stem}_policy.zip"
        last["checkpoint"] = {"policy": policy, "normalization": _normalization_of(policy).name}
        if not all((result_file.parent / name).is_file() for name in last["checkpoint"].values()):
            raise ResumeError(
                f"--resume: {result_file} finished, but its final policy or normalization is missing"
            )
    elif not last.get("checkpoint"):
        return None
    now = {k: getattr(args, k) for k in RESUMED_SETTINGS} | {
        "launches": None if args.launches is None else Path(args.launches).name,
        "abort_penalty": penalty,
        "aim_reward": aim,
        "ppo": json.loads(json.dumps(settings)),
    }
    for key, value in now.items():
        if last.get(key) != value:
            raise ResumeError(f"--resume: {result_file} was run with {key} {last.get(key)!r}, not {value!r}")
    return last


def resume_seed(seed: int, balls: int) -> int:
    """The seed of a run resumed after ``balls`` balls (PPO's generators and the arms' ball streams):
    reproducible from the run's seed and the save, a stream none of the run's earlier ones is."""
    return int(np.random.SeedSequence([seed, balls]).generate_state(1)[0] >> 1)


def _normalization_of(policy: str | Path) -> Path:
    """The observation normalization beside a policy (``X_policy.zip``: ``X_normalization.pkl``)."""
    path = Path(policy)
    return path.with_name(path.name.removesuffix("_policy.zip") + "_normalization.pkl")


def strokes(args: argparse.Namespace, options: dict[str, Any]) -> str:
    """``--strokes``: the stroke book's path, learned first where the file does not exist."""
    from pamarm.envs.return_strokes import learn_strokes
    from pamarm.envs.table_tennis import ReturnSetup

    path = args.strokes
    if not path.is_file():
        setup = ReturnSetup.of(
            launches=options["launches"],
            ball_model=None,
            return_config=None,
            control_config=None,
            target=None,
            smash=args.smash,
        )
        book = learn_strokes(setup, seed=args.seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        book.save(path)
        print(f"strokes: {len(book.names)} flights learned in {book.cpu_s:.0f} CPU s", file=sys.stderr)
    return str(path)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--variant", choices=sorted(VARIANTS), default="scratch")
    p.add_argument("--balls", type=int, default=5000, help="balls to learn from, >= 1")
    p.add_argument("--launches", type=Path, default=None, help="recorded flights (default: the launcher's)")
    p.add_argument("--envs", type=int, default=16, help="arms PPO collects from, >= 1")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--smash", action="store_true", help="the smash variant of the reward")
    p.add_argument("--stop-at", type=float, default=None, help="stop at this Unix time, s")
    p.add_argument("--save-every", type=int, default=200, help="balls between saves")
    p.add_argument("--quick", action="store_true", help="tiny PPO updates (a smoke test)")
    p.add_argument("--strokes", type=Path, default=None, help="residual_ilc: the stroke book (.npz)")
    p.add_argument("--zero", action="store_true", help="play the zero action instead of learning")
    p.add_argument(
        "--evaluate",
        default=None,
        metavar="zero|POLICY",
        help="play the zero action or a saved policy (ppo_<variant>_policy.zip) on --launches, no learning",
    )
    p.add_argument("--log-std-init", type=float, default=None, help="PPO's initial log standard deviation")
    p.add_argument("--learning-rate", type=float, default=None, help="PPO's learning rate (default 3e-4)")
    p.add_argument(
        "--sde-sample-freq",
        type=int,
        default=None,
        metavar="K",
        help="gSDE: state-dependent exploration, its noise redrawn every K steps (-1: once per rollout)",
    )
    p.add_argument("--curriculum", action="store_true", help="a growing share of the recorded flights")
    p.add_argument(
        "--start-posture",
        action="store_true",
        help="scratch: start facing the balls (return_env.toml), the action about the holding pressures",
    )
    p.add_argument(
        "--ball-estimate",
        action="store_true",
        help="scratch: observe the filter's estimate of the ball and its predicted crossing",
    )
    p.add_argument(
        "--limit-shield",
        action="store_true",
        help="scratch: brake a DoF heading into the safety monitor's margin (return_env.toml [shield])",
    )
    p.add_argument(
        "--aim-reward",
        action="store_true",
        help="train on return_env.toml's steeper landing term (the reported reward stays the group's)",
    )
    p.add_argument(
        "--abort-penalty",
        action="store_true",
        help="train on the group's reward minus return_env.toml's abort_penalty for an aborted ball",
    )
    p.add_argument("--out", type=Path, default=Path("docs/results/returns/ppo"))
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the run in --out from its last save (policy, normalization, balls)",
    )
    p.add_argument("--report", action="store_true", help="gather the variants of --out (module docstring)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)
    if args.report:
        result = report(args.out)
        if args.json:
            print(json.dumps(result))
        return result
    if args.learning_rate is not None and not 0.0 < args.learning_rate < 1.0:
        p.error(f"--learning-rate must lie in (0, 1), got {args.learning_rate}")
    if args.balls < 1 or args.envs < 1:
        p.error(f"--balls and --envs must be >= 1, got {args.balls} and {args.envs}")
    if args.evaluate not in (None, "zero") and not (
        Path(args.evaluate).is_file() and _normalization_of(args.evaluate).is_file()
    ):
        p.error(f"--evaluate {args.evaluate}: no saved policy with its normalization beside it")
    if args.curriculum and (args.launches is None or args.zero or args.evaluate is not None):
        p.error("--curriculum needs --launches DIR and learning (not --zero or --evaluate)")
    if args.abort_penalty and (args.zero or args.evaluate is not None):
        p.error("--abort-penalty is an option of learning (not --zero or --evaluate)")
    if args.aim_reward and (args.zero or args.evaluate is not None or args.smash):
        p.error("--aim-reward is an option of learning the return (not --zero, --evaluate or --smash)")
    if args.resume and (args.zero or args.evaluate is not None or args.curriculum):
        p.error("--resume continues a learning run (not --zero, --evaluate or --curriculum)")
    if args.zero and args.evaluate is not None:
        p.error("--zero and --evaluate exclude each other")
    for flag in ("start_posture", "ball_estimate", "limit_shield"):
        if getattr(args, flag) and args.variant != "scratch":
            p.error(
                f"--{flag.replace('_', '-')} is an option of --variant scratch, got --variant {args.variant}"
            )
    if args.variant == "residual_ilc" and (args.strokes is None or args.launches is None):
        p.error("--variant residual_ilc needs --strokes FILE and --launches DIR")
    try:
        with interrupt.install("returns_ppo"):
            result = train(args)
    except ResumeError as err:
        p.error(str(err))
    except interrupt.Interrupted:
        interrupt.announce("returns_ppo")
        raise SystemExit(interrupt.EXIT_INTERRUPTED) from None
    if args.json:
        print(json.dumps(result))
    return result


if __name__ == "__main__":
    main()
