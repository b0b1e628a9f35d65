"""Returning balls: the model-based return and the learners of its correction, balls as the currency.

Recorded flights of both launcher positions (``../shared/data/ball-trajectories``) are split into
training and test balls: with ``--held DIR`` the test balls are the flights of ``DIR`` (a folder per
launcher, e.g. of links) and the training balls all others, else alternately per launcher. Every
ball is played as ``pamarm return-balls`` plays it (:class:`Court`: the plan, the stroke's ILC and
rehearsals on the arm's model, ``returns.toml``) with a correction ``x = (a_x, a_y, dt)`` (the aim's
offset, the hit's timing; :mod:`pamarm.learning.returns`). A learner (``none``: the uncorrected
model-based return; ``aim``: landing feedback; ``aim-launcher``: the same per launcher; ``bo``,
``cmaes``, ``random``, ``tpe`` of the optimizer registry) plays ``--budget`` training balls in trials
of ``--batch``, on each of ``--seeds`` (``bo``: the first ``--bo-seeds``, up to ``--bo-budget``
balls); its learned correction then plays every test ball once (noise seeds from ``--test-seed``, as
``return-balls --seed``). A seed draws the order of the training balls and their noise (ball ``k`` of
a run: noise seed ``(seed + 1) * NOISE_STRIDE + k``), the same for every learner: the learners differ
only in their corrections, and a run does not depend on the runs before it.

The runs go seed by seed (every learner of seed 0, then of seed 1, ...), each finished (learner,
seed) stored at once in ``--cache`` (default ``OUT/runs``) as ``NAME_seedS.json`` (its settings, every
ball's outcome while learning and on the test balls, its policy, CPU seconds, the code's commit). A
rerun with the same settings loads what is stored instead of playing it again, so an interrupted
run (Ctrl-C: stops between trials) resumes where it stopped; ``--rerun NAME ...`` plays those
learners again, ``--cached-only`` plays nothing and summarizes what is stored.

Per learner, over its seeds: the return rate over the last 100 balls after 100, 1 000 and 10 000
balls (``null`` beyond the budget), the balls to 80/90/95 % (the first full window of 100 at or
above the level, fewer balls where the budget is shorter; the median over the seeds with "never" as
infinitely many, so ``null`` unless more than half of the seeds reached it; each seed's in
``per_seed``), the test return rate, hit rate and landing error (median; ``*_range``: the least and
largest seed's), aborts while learning (``aborts``, all seeds) and on the test balls
(``aborts_test``), every ball played, CPU seconds per run (median). ``--ppo-runs [NAME=]DIR[:VARIANT,...]``
folds the runs of ``benchmarks/returns_ppo.py`` found in ``DIR`` (read only) in as ``ppo_<variant>``
with the same fields (:func:`ppo_learner`; a ``NAME`` given again gathers the seeds of its folders).
``--out`` gets ``returns.json`` (``{"learners": {NAME:
{"balls_to_80", "balls_to_90", "balls_to_95", "return_rate_final", "aborts", ...}}}``; rewritten
after each run), ``returns_curves.png`` (at the end) and ``policy_NAME.json`` (each learner's median
correction, for ``pamarm return-balls --policy``).

    python benchmarks/returns.py [--quick] [--json] [--out DIR] [--cache DIR] [--held DIR]
        [--budget N] [--batch N] [--seeds 0 1 2 3 4] [--learners none aim cmaes bo random]
        [--bo-budget N] [--bo-seeds K] [--train N] [--test N] [--rerun NAME ...] [--cached-only]
        [--ppo-runs [NAME=]DIR[:VARIANT,...] ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import importlib.util
import json
import math
import os
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pamarm import interrupt
from pamarm.control.intercept import Correction
from pamarm.control.params import load_control_config
from pamarm.experiments.return_balls import run_returns
from pamarm.learning.returns import EVERY, LEARNERS, THRESHOLDS, LearningCurve, learn, load_learning_config
from pamarm.plots import new_figure, save
from pamarm.provenance import code_version, config_differences
from pamarm.robot.arm_config import load_arm_config
from pamarm.robot.sim import SimulatedArm
from pamarm.world.fit import load_model
from pamarm.world.launcher import handover_reach
from pamarm.world.launches import recorded_balls
from pamarm.world.racket import racket_geoms
from pamarm.world.returner import Ball, BallRecord, ShotModels, load_return_config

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
"""Balls after which the learning curve's return rate is reported."""
WINDOW = 100
"""Balls in the learning curve's window (every learner's, the PPO runs' folded in too)."""
NAMES = (*LEARNERS, "aim-launcher")
"""The learners this benchmark runs (``aim-launcher``: ``aim`` with one aim per launcher)."""
NOISE_STRIDE = 1_000_000
"""Ball ``k`` of a learning run of seed ``s`` takes the noise seed ``(s + 1) * NOISE_STRIDE + k``."""
PPO_BENCHMARK = Path(__file__).resolve().parent / "returns_ppo.py"
"""The PPO runs' benchmark, whose records ``--ppo-runs`` reads (its ``rows`` and ``curve_of``)."""

OnRun = Callable[[str, int], None]
"""``on_run(name, seed)``: called after each (learner, seed) run is stored (a test's hook)."""


def _flights(folder: Path) -> set[str]:
    """The recorded flights under ``folder`` (a folder per launcher) as ``launcher/file`` names."""
    return {f"{p.parent.name}/{p.name}" for p in folder.glob("*/*.json")}


class Court:
    """The arm, the world and the training and test balls, played as ``pamarm return-balls`` plays
    them (:func:`pamarm.experiments.return_balls.run_returns`: the same plan, stroke ILC and
    rehearsals on the arm's model) with any correction ``x = (a_x, a_y, dt)`` per ball.

    Without ``held``, the recorded flights of ``data`` are split alternately (per launcher) into
    training and test balls; with it, the test balls are the flights of ``held`` and the training
    balls every other flight of ``data``."""

    def __init__(
        self,
        data: Path,
        ball_model: Path | None,
        n_train: int | None,
        n_test: int | None,
        held: Path | None = None,
    ) -> None:
        self.model = load_model(ball_model)
        self.task, self.control = load_return_config(), load_control_config()
        self.arm = SimulatedArm(end_effector=racket_geoms(self.model.config.racket))
        self.model_arm = SimulatedArm(end_effector=racket_geoms(self.model.config.racket))
        arm = load_arm_config()
        self.delay = arm.report_delay_cycles
        balls: list[Ball] = []
        for folder in sorted(p for p in data.iterdir() if p.is_dir()):
            found, _ = recorded_balls(
                folder,
                self.model,
                handover_reach(self.model.config),
                self.task.duration_s,
            )
            balls += found
        self.launcher_of = {b.name: b.name.split("/")[0] for b in balls}
        if held is None:
            train = [b for i, b in enumerate(balls) if i % 2 == 0]
            test = [b for i, b in enumerate(balls) if i % 2 == 1]
        else:
            names = _flights(held)
            train = [b for b in balls if b.name not in names]
            test = [b for b in balls if b.name in names]
        self.train, self.test = train[:n_train], test[:n_test]
        models = ShotModels(self.model.config)
        self.target = models.to_world(models.target(self.task))[:2]

    def play(self, x: np.ndarray, balls: list[Ball], seed: int) -> list[BallRecord]:
        """Each ball of ``balls`` played with its correction ``x[i]`` (3,), noise seed ``seed + i``."""
        out: list[BallRecord] = []
        for i, (b, xi) in enumerate(zip(balls, np.atleast_2d(x), strict=True)):
            task = dataclasses.replace(self.task, aim_offset=(float(xi[0]), float(xi[1])))
            run_returns(
                self.arm,
                [b],
                self.launcher_of,
                self.model,
                task,
                control=self.control,
                correction=Correction(dt=float(xi[2])),
                smash=False,
                delay=self.delay,
                seed=seed + i,
                model_robot=self.model_arm if task.ilc_iterations > 0 else None,
                progress=False,
                on_played=lambda _i, _b, played, _r: out.append(played.outcome),
            )
        return out


def _nan_none(v: float) -> float | None:
    return None if v is None or math.isnan(v) else float(v)


def _floats(values: Any) -> np.ndarray:
    return np.array([math.nan if v is None else v for v in values], dtype=float)


def median_balls(values: list[int | None]) -> float | None:
    """The median of balls to a level over seeds, ``None`` (never) counted as infinitely many:
    ``None`` unless more than half of the seeds reached the level."""
    v = np.sort([math.inf if b is None else float(b) for b in values])
    if v.size == 0:
        return None
    m = float(np.median(v)) if np.isfinite(v[(v.size - 1) // 2 : v.size // 2 + 1]).all() else math.inf
    return None if math.isinf(m) else m


def _known(values: list[Any]) -> list[Any]:
    """The values that are not None/NaN."""
    return [x for x in values if x is not None and not (isinstance(x, float) and math.isnan(x))]


def _median(values: list[Any]) -> float | None:
    """The median of the values that are not None/NaN (None if none is)."""
    v = _known(values)
    return float(np.median(v)) if v else None


def _range(values: list[Any]) -> list[float] | None:
    """``[least, largest]`` of the values that are not None/NaN."""
    v = _known(values)
    return [float(min(v)), float(max(v))] if v else None


def _digest(names: list[str]) -> str:
    """A short fingerprint of a list of balls (their names in order)."""
    return hashlib.sha1("\n".join(names).encode()).hexdigest()[:12]


def _settings(court: Court, args: argparse.Namespace, name: str, seed: int, budget: int) -> dict[str, Any]:
    """What a stored run must have been played with to be reused."""
    config = load_learning_config()
    return {
        "learner": name,
        "seed": seed,
        "budget": budget,
        "batch": args.batch,
        "train": {"n": len(court.train), "digest": _digest([b.name for b in court.train])},
        "test": {"n": len(court.test), "digest": _digest([b.name for b in court.test])},
        "test_seed": args.test_seed,
        "noise_seed_base": (seed + 1) * NOISE_STRIDE,
        "learning": dataclasses.asdict(config),
        "ball_model": None if args.ball_model is None else str(args.ball_model),
    }


def _policy(policy: dict[str, np.ndarray]) -> dict[str, Any]:
    """A learned correction (3,) per context as ``pamarm return-balls --policy`` reads it (the one for
    every ball; those per launcher under ``launchers``)."""

    def one(x: np.ndarray) -> dict[str, Any]:
        return {"aim_offset": [float(x[0]), float(x[1])], "correction": [float(x[2])] + [0.0] * 6}

    extra = {c: one(x) for c, x in policy.items() if c != EVERY}
    return {**one(policy[EVERY]), **({"launchers": extra} if extra else {})}


def _balls(records: list[BallRecord]) -> dict[str, list[Any]]:
    """Balls' outcomes column by column (NaN as None; ``landing_xy`` m, the landing's (x, y))."""
    return {
        "hit": [bool(r.hit) for r in records],
        "returned": [bool(r.returned) for r in records],
        "aborted": [bool(r.aborted) for r in records],
        "landing_error_m": [_nan_none(r.landing_error_m) for r in records],
        "landing_xy": [[_nan_none(v) for v in r.landing[:2]] for r in records],
    }


def curve_of(record: dict[str, Any]) -> LearningCurve:
    """A stored run's learning curve (``policy`` as learned, per context)."""
    learning = record["learning"]
    return LearningCurve(
        returned=np.array(learning["returned"], dtype=bool),
        reward=np.array(learning["reward"], dtype=float),
        landing_error_m=_floats(learning["landing_error_m"]),
        aborted=np.array(learning["aborted"], dtype=bool),
        x=np.array(learning["x"], dtype=float).reshape(-1, 3),
        policy={c: np.array(x, dtype=float) for c, x in record["policy_x"].items()},
    )


def _play_run(
    court: Court,
    name: str,
    seed: int,
    budget: int,
    args: argparse.Namespace,
    settings: dict[str, Any],
    tests: dict[bytes, tuple[list[BallRecord], float]],
    code: dict[str, Any],
) -> dict[str, Any]:
    """One learner's run on ``court``'s training balls (``aim-launcher``: ``aim`` per launcher), its
    policy played on every test ball; the stored record. ``tests``: the test balls' records and CPU s
    per correction already played (the same correction plays them the same); ``code``: the code's
    version when the benchmark started (:func:`pamarm.provenance.code_version`)."""
    t0 = time.process_time()
    contextual = name == "aim-launcher"
    played = [0]

    def play(x: np.ndarray, idx: list[int]) -> list[BallRecord]:
        records = court.play(x, [court.train[i] for i in idx], seed=settings["noise_seed_base"] + played[0])
        played[0] += len(idx)
        return records

    curve = learn(
        "aim" if contextual else name,
        play,
        len(court.train),
        budget,
        args.batch,
        seed,
        contexts=[court.launcher_of[b.name] for b in court.train] if contextual else None,
        target=court.target,
        on_trial=lambda _trial, _value: interrupt.check(),
    )
    learn_cpu = time.process_time() - t0
    x = np.array([curve.correction_for(court.launcher_of[b.name]) for b in court.test])
    key = x.tobytes()
    shared = key in tests
    if not shared:
        t1 = time.process_time()
        tests[key] = (court.play(x, court.test, seed=args.test_seed), time.process_time() - t1)
    test, test_cpu = tests[key]
    return {
        "settings": settings,
        "code": code,
        "command": "python benchmarks/returns.py " + " ".join(args.argv),
        "learning": {
            "returned": curve.returned.tolist(),
            "reward": curve.reward.tolist(),
            "landing_error_m": [_nan_none(v) for v in curve.landing_error_m],
            "aborted": curve.aborted.tolist(),
            "x": curve.x.tolist(),
        },
        "policy_x": {c: np.asarray(v, dtype=float).tolist() for c, v in curve.policy.items()},
        "policy": _policy(curve.policy),
        "test": {**_balls(test), "names": [b.name for b in court.test]},
        "cpu_s_learning": learn_cpu,
        "cpu_s_test": test_cpu,
        "test_shared": shared,
    }


def _run_path(cache: Path, name: str, seed: int) -> Path:
    return cache / f"{name}_seed{seed}.json"


def _stored(path: Path, settings: dict[str, Any]) -> dict[str, Any] | None:
    """The run stored at ``path`` if it was played with ``settings`` (else None, saying why on stderr)."""
    if not path.is_file():
        return None
    record = json.loads(path.read_text())
    differ = config_differences(record.get("settings", {}), settings)
    if differ:
        print(f"{path.name}: played again, its settings differ ({'; '.join(differ[:3])})", file=sys.stderr)
        return None
    return record


def _store(path: Path, record: dict[str, Any]) -> None:
    """Write ``record`` to ``path`` atomically (a killed run leaves no half-written file)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(record))
    os.replace(tmp, path)


def _median_offset(test: dict[str, list[Any]], target: np.ndarray) -> list[float] | None:
    """(2,) m, the returned test balls' median landing point less the target (x across, y along)."""
    points = [
        np.array(p, float) - target for p, ok in zip(test["landing_xy"], test["returned"], strict=True) if ok
    ]
    return np.median(points, axis=0).tolist() if points else None


def learner_entry(records: list[dict[str, Any]], target: np.ndarray) -> dict[str, Any]:
    """``returns.json``'s entry of one learner from its stored runs (one per seed; module docstring)."""
    curves = [curve_of(r) for r in records]
    per_seed = []
    for r, c in zip(records, curves, strict=True):
        test = r["test"]
        errors = [e for e, ok in zip(test["landing_error_m"], test["returned"], strict=True) if ok]
        per_seed.append(
            {
                "seed": r["settings"]["seed"],
                **{f"balls_to_{round(100 * lv)}": c.balls_to(lv, WINDOW) for lv in THRESHOLDS},
                "return_rate_after": {
                    str(n): float(c.rate(WINDOW)[n - 1]) if c.returned.size >= n else None for n in AT
                },
                "return_rate_learning": float(c.returned.mean()) if c.returned.size else None,
                "aborts": int(c.aborted.sum()),
                "test_return_rate": float(np.mean(test["returned"])),
                "test_hit_rate": float(np.mean(test["hit"])),
                "test_landing_error_median_m": _median(errors),
                "test_landing_offset_median_m": _median_offset(test, target),
                "aborts_test": int(sum(test["aborted"])),
                "policy": r["policy"],
                "cpu_s": r["cpu_s_learning"] + r["cpu_s_test"],
                "balls_played": int(c.returned.size + len(test["returned"])),
                "commit": r["code"]["git_commit"],
            }
        )
    return _summary(per_seed, records[0]["settings"]["budget"]) | {
        "policy_median": _policy(
            {
                ctx: np.median([c.correction_for(ctx) for c in curves], axis=0)
                for ctx in {k for c in curves for k in c.policy}
            }
        ),
    }


def _summary(per_seed: list[dict[str, Any]], budget: int) -> dict[str, Any]:
    """A learner's figures over its seeds (``per_seed``: each seed's, :func:`learner_entry`'s fields)."""

    def each(key: str) -> list[Any]:
        return [s[key] for s in per_seed]

    return {
        **{
            f"balls_to_{round(100 * lv)}": median_balls(each(f"balls_to_{round(100 * lv)}"))
            for lv in THRESHOLDS
        },
        "return_rate_final": _median(each("test_return_rate")),
        "return_rate_final_range": _range(each("test_return_rate")),
        "hit_rate_final": _median(each("test_hit_rate")),
        "landing_error_median_m": _median(each("test_landing_error_median_m")),
        "landing_error_median_m_range": _range(each("test_landing_error_median_m")),
        "aborts": int(sum(each("aborts"))),
        "aborts_test": int(sum(each("aborts_test"))),
        "return_rate_learning": _median(each("return_rate_learning")),
        "return_rate_after": {
            str(n): _median([s["return_rate_after"][str(n)] for s in per_seed]) for n in AT
        },
        "return_rate_after_range": {
            str(n): _range([s["return_rate_after"][str(n)] for s in per_seed]) for n in AT
        },
        "window_balls": WINDOW,
        "per_seed": per_seed,
        "cpu_s": _median(each("cpu_s")),
        "seeds": each("seed"),
        "budget_balls": budget,
        "balls_played": int(sum(each("balls_played"))),
    }


def _ppo_module() -> Any:
    spec = importlib.util.spec_from_file_location("returns_ppo_benchmark", PPO_BENCHMARK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


PPO_FILE = re.compile(r"^(?P<kind>ppo|eval_ppo)_(?P<variant>[a-z_]+?)(?:_seed(?P<seed>\d+))?\.json$")
"""``benchmarks/returns_ppo.py``'s run files: ``ppo_<variant>[_seed<s>].json`` (learning) and
``eval_ppo_<variant>[_seed<s>].json`` (its final policy on held-out flights, ``--evaluate``)."""


def ppo_runs(folder: Path, variants: list[str] | None = None) -> dict[str, dict[int, dict[str, Path]]]:
    """The PPO runs in ``folder`` (not below it): ``{variant: {seed: {"learning": path, "eval": path}}}``
    (``variants``: only these)."""
    found: dict[str, dict[int, dict[str, Path]]] = {}
    for path in sorted(folder.glob("*.json")):
        m = PPO_FILE.match(path.name)
        if m is None or (variants is not None and m["variant"] not in variants):
            continue
        kind = "learning" if m["kind"] == "ppo" else "eval"
        found.setdefault(m["variant"], {}).setdefault(int(m["seed"] or 0), {})[kind] = path
    return found


def ppo_learner(
    runs: dict[int, dict[str, Path]], root: Path | None = None, module: Any = None
) -> tuple[dict[str, Any], list[LearningCurve]]:
    """``returns.json``'s entry of one PPO variant from ``benchmarks/returns_ppo.py``'s records of
    its seeds (``runs``: :func:`ppo_runs`' of one variant), on this benchmark's window of
    :data:`WINDOW` balls: balls to 80/90/95 % and the return rate after 100/1 000/10 000 balls from
    every ball played while learning, ``return_rate_final`` and the landing error from its
    ``--evaluate`` run (the final policy's deterministic action on held-out flights, drawn at random:
    ``test_balls`` of them, not each flight once). ``window_500``: the same from the PPO benchmark's
    own window (its ``WINDOW``). Files named relative to ``root``. With the seeds' learning curves."""
    module = _ppo_module() if module is None else module
    per_seed, window, curves = [], {}, []
    for seed, files in sorted(runs.items()):
        if "learning" not in files:
            continue
        learning = json.loads(files["learning"].read_text())
        rows = module.rows(learning["balls"])
        curve = module.curve_of(rows)
        curves.append(curve)
        evaluation = json.loads(files["eval"].read_text()) if "eval" in files else None
        test = module.rows(evaluation["balls"]) if evaluation else []
        wide = module.WINDOW
        window.setdefault("window_balls", wide)
        for lv in THRESHOLDS:
            window.setdefault(f"balls_to_{round(100 * lv)}", []).append(curve.balls_to(lv, wide))
        errors = [r["landing_error_m"] for r in test if r["returned"]]

        def name(p: Path) -> str:
            return str(p.relative_to(root)) if root is not None and p.is_relative_to(root) else str(p)

        per_seed.append(
            {
                "seed": seed,
                **{f"balls_to_{round(100 * lv)}": curve.balls_to(lv, WINDOW) for lv in THRESHOLDS},
                "return_rate_after": {
                    str(n): float(curve.rate(WINDOW)[n - 1]) if curve.returned.size >= n else None for n in AT
                },
                "return_rate_learning": float(curve.returned.mean()) if curve.returned.size else None,
                "aborts": int(curve.aborted.sum()),
                "test_return_rate": float(np.mean([r["returned"] for r in test])) if test else None,
                "test_hit_rate": float(np.mean([bool(r["hit"]) for r in test])) if test else None,
                "test_landing_error_median_m": _median(errors),
                "test_landing_offset_median_m": None,  # the PPO records keep no landing point
                "aborts_test": int(sum(bool(r["aborted"]) for r in test)),
                "test_balls": len(test),
                "cpu_s": learning["cpu_s"] + (evaluation["cpu_s"] if evaluation else 0.0),
                "balls_played": int(curve.returned.size + len(test)),
                "learning_file": name(files["learning"]),
                "eval_file": name(files["eval"]) if evaluation else None,
                "command": learning.get("command"),
                "eval_command": evaluation.get("command") if evaluation else None,
            }
        )
    if not per_seed:
        raise ValueError("no learning run (ppo_<variant>.json) among the PPO records")
    budget = max(s["balls_played"] - s["test_balls"] for s in per_seed)
    entry = _summary(per_seed, budget)
    entry["window_500"] = {
        "window_balls": window["window_balls"],
        **{k: median_balls(v) for k, v in window.items() if k.startswith("balls_to_")},
    }
    return entry, curves


def ppo_learners(
    specs: list[str], root: Path | None
) -> tuple[dict[str, dict[str, Any]], dict[str, list[LearningCurve]]]:
    """``--ppo-runs``' entries (``[NAME=]DIR[:VARIANT,...]`` each: ``ppo_<variant>`` per variant
    found, or ``NAME`` where one variant is; a ``NAME`` given again gathers the seeds of each of its
    folders, a run per seed) and their seeds' learning curves."""
    module = _ppo_module()
    gathered: dict[str, dict[int, dict[str, Path]]] = {}
    named: set[str] = set()
    for spec in specs:
        given, _, rest = spec.rpartition("=")
        folder, _, wanted = rest.partition(":")
        found = ppo_runs(Path(folder), wanted.split(",") if wanted else None)
        if given and len(found) != 1:
            raise ValueError(f"--ppo-runs: {given}= names one variant, {rest} has {len(found)}")
        for variant, runs in found.items():
            name = given or f"ppo_{variant}"
            if name in gathered and name not in named:
                raise ValueError(f"--ppo-runs: {name} found twice (name it: NAME=DIR:{variant})")
            seeds = gathered.setdefault(name, {})
            if set(seeds) & set(runs):
                raise ValueError(f"--ppo-runs: {name} has seed {min(set(seeds) & set(runs))} twice")
            seeds.update(runs)
            if given:
                named.add(name)
    out: dict[str, dict[str, Any]] = {}
    curves: dict[str, list[LearningCurve]] = {}
    for name, runs in gathered.items():
        out[name], curves[name] = ppo_learner(runs, root, module)
    return out, curves


def _plan(args: argparse.Namespace) -> list[tuple[str, int, int]]:
    """``(learner, seed, budget)`` of every run, seed by seed (``bo``: its first ``--bo-seeds``)."""
    plan = []
    for k, seed in enumerate(args.seeds):
        for name in args.learners:
            if name == "bo" and k >= args.bo_seeds:
                continue
            plan.append((name, seed, min(args.budget, args.bo_budget) if name == "bo" else args.budget))
    return plan


def run(args: argparse.Namespace, court: Court | None = None, on_run: OnRun | None = None) -> dict[str, Any]:
    """Every run of :func:`_plan` (loaded where stored), the PPO runs folded in; ``returns.json``'s
    object (written to ``--out`` after each run)."""
    start = time.process_time()
    court = Court(args.data, args.ball_model, args.train, args.test, args.held) if court is None else court
    setup_cpu = time.process_time() - start
    cache = args.cache if args.cache is not None else (None if args.out is None else args.out / "runs")
    records: dict[str, list[dict[str, Any]]] = {}
    tests: dict[bytes, tuple[list[BallRecord], float]] = {}
    code = code_version()  # what plays the runs, whatever is committed while they play
    ppo, ppo_curves = ppo_learners(args.ppo_runs, Path.cwd()) if args.ppo_runs else ({}, {})
    played = 0
    for name, seed, budget in _plan(args):
        settings = _settings(court, args, name, seed, budget)
        path = None if cache is None else _run_path(cache, name, seed)
        fresh = name in args.rerun or path is None
        record = None if fresh else _stored(path, settings)
        if record is None:
            if args.cached_only:
                continue
            record = _play_run(court, name, seed, budget, args, settings, tests, code)
            played += 1
            if path is not None:
                _store(path, record)
            r = record
            print(
                f"{name} seed {seed}: learning return {np.mean(r['learning']['returned']):.3f}, test return "
                f"{np.mean(r['test']['returned']):.3f}, policy {r['policy']}, "
                f"{r['cpu_s_learning'] + r['cpu_s_test']:.0f} CPU s",
                file=sys.stderr,
            )
        records.setdefault(name, []).append(record)
        # after each run: a long run keeps its figures (the plot at the end, or from --cached-only)
        _write(args, court, records, (ppo, ppo_curves), setup_cpu, played, figure=False)
        if on_run is not None:
            on_run(name, seed)
        interrupt.check()
    return _write(args, court, records, (ppo, ppo_curves), setup_cpu, played)


def _write(
    args: argparse.Namespace,
    court: Court,
    records: dict[str, list[dict[str, Any]]],
    ppo: tuple[dict[str, dict[str, Any]], dict[str, list[LearningCurve]]],
    setup_cpu: float,
    played: int,
    figure: bool = True,
) -> dict[str, Any]:
    """The benchmark's JSON object; with ``--out``, written there with the policies (and the figure)."""
    learners = {name: learner_entry(rs, court.target) for name, rs in records.items()}
    commits = sorted({s["commit"] or "?" for e in learners.values() for s in e["per_seed"]})
    out = {
        "learners": learners | ppo[0],
        "train_balls": len(court.train),
        "test_balls": len(court.test),
        "test_set": None if args.held is None else "held-out flights (--held)",
        "budget_balls": args.budget,
        "batch": args.batch,
        "window_balls": WINDOW,
        "bounds": load_learning_config().bounds().tolist(),
        "setup_cpu_s": setup_cpu,
        "runs_played": played,
        "commits": commits,
        "run_commands": sorted({r.get("command", "?") for rs in records.values() for r in rs}),
        "command": "python benchmarks/returns.py " + " ".join(args.argv),
    }
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "returns.json").write_text(json.dumps(out, indent=2))
        for name, entry in learners.items():  # each learner's median correction, for return-balls --policy
            (args.out / f"policy_{name}.json").write_text(json.dumps(entry["policy_median"], indent=1))
        if figure:
            out["figure"] = str(plot(records, args.out, ppo[1]))
    return out


def plot(
    records: dict[str, list[dict[str, Any]]], out: Path, ppo_curves: dict[str, list[LearningCurve]]
) -> Path:
    """``returns_curves.png``: the return rate over the last :data:`WINDOW` balls against balls played,
    every run; left the model-based learners over their budget, right every learner (the PPO runs
    folded in too) on a log axis."""
    fig, axes = new_figure(1, 2, width=12, height=4.5)
    curves = {name: [curve_of(r) for r in rs] for name, rs in records.items()} | ppo_curves
    for k, (name, runs) in enumerate(curves.items()):
        for j, c in enumerate(runs):
            n = np.arange(1, c.returned.size + 1)
            for ax in axes if name in records else axes[1:]:
                ax.plot(n, c.rate(WINDOW), color=f"C{k}", alpha=0.6, lw=1, label=name if j == 0 else None)
    axes[0].set(xlabel="balls played", title="the model-based return's correction")
    axes[1].set(xlabel="balls played (log)", xscale="log", title="every learner")
    for ax in axes:
        ax.set(ylabel=f"return rate (last {WINDOW} balls)", ylim=(0, 1.02))
        ax.legend(fontsize=8)
    return save(fig, out, "returns_curves")


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The benchmark's options (``argv``: None for the command line's); exits 2 on a bad one."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true", help="1 seed, 8+8 balls, 24 balls of learning")
    p.add_argument("--json", action="store_true")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument(
        "--cache", type=Path, default=None, help="the stored (learner, seed) runs (default OUT/runs)"
    )
    p.add_argument("--ball-model", type=Path, default=None)
    p.add_argument("--data", type=Path, default=DATA, help="recorded flights, a folder per launcher")
    p.add_argument(
        "--held", type=Path, default=None, help="the test flights (a folder per launcher); the others train"
    )
    p.add_argument("--learners", nargs="+", default=["none", "aim", "cmaes", "bo", "random"], choices=NAMES)
    p.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2, 3, 4])
    p.add_argument("--test-seed", type=int, default=0, help="the test balls' noise seeds start here")
    p.add_argument("--budget", type=int, default=300, help="training balls per run, >= --batch")
    p.add_argument("--batch", type=int, default=10, help="balls per trial, >= 1")
    p.add_argument("--bo-budget", type=int, default=500, help="BO's budget (its GP grows with the trials)")
    p.add_argument("--bo-seeds", type=int, default=3, help="BO runs on the first this many seeds")
    p.add_argument("--train", type=int, default=None)
    p.add_argument("--test", type=int, default=None)
    p.add_argument(
        "--rerun", nargs="+", default=[], choices=NAMES, help="play these learners' stored runs again"
    )
    p.add_argument("--cached-only", action="store_true", help="play nothing: summarize the stored runs")
    p.add_argument(
        "--ppo-runs",
        nargs="+",
        default=[],
        metavar="[NAME=]DIR[:VARIANT,...]",
        help="fold in benchmarks/returns_ppo.py's runs in DIR (ppo_<variant>[_seed<s>].json and their "
        "eval_ppo_* on held-out flights) as ppo_<variant> (or NAME); only the variants named after ':'; "
        "a NAME given again gathers the seeds of each of its folders",
    )
    args = p.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    if args.quick:
        args.seeds, args.budget, args.batch, args.train, args.test = [0], 24, 4, 8, 8
        args.bo_budget, args.bo_seeds = 24, 1
    if args.batch < 1 or args.budget < args.batch:
        p.error(f"--budget must be at least --batch >= 1, got --budget {args.budget} --batch {args.batch}")
    for spec in args.ppo_runs:
        folder = spec.rpartition("=")[2].partition(":")[0]
        if not Path(folder).is_dir():
            p.error(f"--ppo-runs: not a folder: {folder}")
    return args


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args = parse_args(argv)
    try:
        with interrupt.install("benchmarks/returns.py"):
            result = run(args)
    except interrupt.Interrupted:
        interrupt.announce()
        sys.exit(interrupt.EXIT_INTERRUPTED)
    print(json.dumps(result, indent=None if args.json else 2))
    return result


if __name__ == "__main__":
    main()
