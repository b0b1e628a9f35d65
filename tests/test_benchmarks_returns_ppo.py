"""PPO on the table-tennis return, quick mode: it learns from the balls it plays, logs every one and
reports the learners' schema; ``--report`` gathers the run."""

import functools
import importlib.util
import json
import types
from pathlib import Path

import pytest
from quick_benchmark import quick

heavy = pytest.mark.heavy


@functools.cache
def _benchmark():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(
        "returns_ppo", Path(__file__).resolve().parent.parent / "benchmarks" / "returns_ppo.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def here(*args: str) -> dict:
    """``benchmarks/returns_ppo.py ARGS`` in this process: the report and the usage errors, which
    train nothing (a fresh interpreter would import torch and stable-baselines3 again for them)."""
    return _benchmark().main(list(args))


def refused(*args: str) -> None:
    """``benchmarks/returns_ppo.py ARGS`` is a usage error: argparse's exit status 2."""
    with pytest.raises(SystemExit) as exit_:
        here(*args)
    assert exit_.value.code == 2


def test_the_curriculum_doubles_its_flights_when_a_stage_is_hit_often_enough() -> None:
    bench = _benchmark()
    balls = types.SimpleNamespace(recorded=[f"flight{i}" for i in range(5)])
    curriculum = bench.Curriculum(balls, seed=0)
    assert len(balls.recorded) == 1 and sorted(curriculum.flights) == [f"flight{i}" for i in range(5)]
    stage = bench.STAGE_BALLS
    hits = [True] * (stage - 1)
    curriculum.update(hits)  # too few balls in the stage
    assert len(balls.recorded) == 1
    hits += [True]
    curriculum.update(hits)
    assert balls.recorded == curriculum.flights[:2]
    hits += [False] * stage  # a stage hit too rarely stays
    curriculum.update(hits)
    assert len(balls.recorded) == 2
    for _ in range(3):  # 4, then all 5, then no further
        hits += [True] * stage
        curriculum.update(hits)
    assert balls.recorded == curriculum.flights
    assert [s["flights"] for s in curriculum.stages] == [1, 2, 4, 5]
    assert curriculum.stages[1]["from_ball"] == stage


@heavy
def test_returns_ppo_quick_learns_from_its_balls_and_reports_the_learners_schema(tmp_path: Path) -> None:
    result, _ = quick(
        "returns_ppo.py", "--balls", "6", "--envs", "2", "--save-every", "3", "--out", str(tmp_path)
    )
    assert result["balls"] >= 6 and result["steps"] > 0 and result["cpu_s"] > 0.0
    for key in ("balls_to_80", "balls_to_90", "balls_to_95", "return_rate_final", "aborts"):
        assert key in result
    run = json.loads((tmp_path / "ppo_scratch.json").read_text())
    assert run["finished"] and len(run["balls"]["hit"]) == result["balls"]
    assert all(0 <= b < len(run["balls"]["names"]) for b in run["balls"]["ball"])
    report = here("--report", "--out", str(tmp_path))
    entry = report["learners"]["ppo_scratch"]
    assert entry["balls"] == result["balls"] and entry["seeds"] == [0]
    assert (tmp_path / "ppo_curves.png").is_file() and (tmp_path / "ppo_scratch.png").is_file()
    policy = tmp_path / "ppo_scratch_policy.zip"
    played, _ = quick(
        "returns_ppo.py", "--evaluate", str(policy), "--balls", "3", "--envs", "2", "--out", str(tmp_path)
    )
    held = json.loads((tmp_path / "eval_ppo_scratch.json").read_text())
    assert played["balls"] >= 3 and held["ppo"] is None and held["evaluate"] == str(policy)
    report = here("--report", "--out", str(tmp_path))
    assert report["learners"]["eval_ppo_scratch"]["balls"] == played["balls"]
    assert report["learners"]["ppo_scratch"]["balls"] == result["balls"]  # not the evaluation's balls
    refused("--evaluate", str(tmp_path / "none.zip"), "--out", str(tmp_path))  # no saved policy there


@heavy
def test_returns_ppo_zero_action_plays_the_stroke_book_and_reports_it(tmp_path: Path) -> None:
    import numpy as np

    from pamarm.envs.return_strokes import StrokeBook

    launches = Path(__file__).parent / "data" / "ball-trajectories"
    from pamarm.envs.table_tennis import ReturnSetup

    setup = ReturnSetup.of(
        launches=launches, ball_model=None, return_config=None, control_config=None, target=None, smash=False
    )
    names = tuple(b.name for b in setup.balls.recorded)
    n, rows = len(names), round(setup.task.duration_s / 0.01) + 1
    ready = np.tile(np.array(setup.control.stroke.ready), (n, rows, 1))
    flags = np.zeros(n, dtype=bool)
    book = StrokeBook(names, ready, 0 * ready, 0 * ready, 0 * ready, flags, flags, flags, flags, 0, 0.0)
    path = book.save(tmp_path / "strokes.npz")
    args = ("--variant", "residual_ilc", "--strokes", str(path), "--launches", str(launches))
    result, _ = quick(
        "returns_ppo.py", *args, "--zero", "--balls", "3", "--envs", "2", "--out", str(tmp_path)
    )
    run = json.loads((tmp_path / "zero_residual_ilc.json").read_text())
    assert result["balls"] >= 3 and run["ppo"] is None and run["strokes"] == str(path)
    assert set(run["balls"]["names"]) <= set(names) and result["aborts"] == 0
    report = here("--report", "--out", str(tmp_path))
    assert report["learners"]["zero_residual_ilc"]["balls"] == result["balls"]
    refused("--variant", "residual_ilc", "--out", str(tmp_path))  # no --strokes


def test_every_balls_abort_reason_is_kept_and_counted_by_rule_and_dof() -> None:
    import math

    import numpy as np

    bench = _benchmark()
    margin = "t=1.030 s: DoF2 at 80.1 deg, beyond the safety margin [-80.0, 80.0] deg"
    growing = "t=2.000 s: DoF1 oscillation growing over 3 windows of 0.5 s (RMS 1, 2, 4 deg), heading past"
    assert bench.reason_kind(margin) == "DoF2 margin" and bench.reason_kind(growing) == "DoF1 oscillation"
    assert bench.reason_kind("t=0.5 s: non-finite q at DoF3") == "non-finite q"
    verdicts = {margin: ("margin", 2), growing: ("oscillation", 1), "": ("", 0)}
    played = [
        {"ball": "a", "arm": 0, "hit": False, "returned": False, "aborted": a, "reward": -0.3,
         "landing_error_m": math.nan, "ball_speed_out_mps": math.nan, "reason": r,
         "abort_rule": verdicts[r][0], "abort_dof": verdicts[r][1]}
        for a, r in ((True, margin), (False, ""), (True, margin), (True, growing))
    ]  # fmt: skip
    balls = json.loads(json.dumps(bench.columns(played)))
    assert balls["reason"] == [margin, "", margin, growing]
    assert balls["abort_rule"] == ["margin", "", "margin", "oscillation"] and balls["abort_dof"] == [
        2,
        0,
        2,
        1,
    ]
    back = bench.rows(balls)
    assert [b["reason"] for b in back] == balls["reason"]
    curve = bench.curve_of(back)
    kinds = [bench.abort_kind(b) for b in back]
    assert kinds == ["DoF2 margin", "", "DoF2 margin", "DoF1 oscillation"]
    summary = bench.summary(curve, kinds)
    assert summary["aborts"] == 3 and summary["abort_reasons"] == {"DoF2 margin": 2, "DoF1 oscillation": 1}
    # the verdict, not the words, decides: a run's words could change, its verdict columns not
    assert bench.abort_kind(back[0] | {"reason": "words"}) == "DoF2 margin"
    assert bench.abort_kind(back[0] | {"abort_rule": "fault", "abort_dof": 0}) == "fault"
    del balls["abort_rule"], balls["abort_dof"]  # runs written before the verdict's columns: the words
    assert [bench.abort_kind(b) for b in bench.rows(balls)] == kinds
    del balls["reason"]  # runs written before the reason column: no reasons, none counted
    assert [b["reason"] for b in bench.rows(balls)] == [""] * 4 and np.sum(curve.aborted) == 3


def test_the_env_logs_the_monitors_verdict_of_an_abort() -> None:
    import gymnasium as gym
    import numpy as np

    import pamarm.envs

    launches = Path(__file__).parent / "data" / "ball-trajectories"
    env = gym.make(pamarm.envs.RETURN_ENV_IDS[0], launches=launches).unwrapped
    env.reset(seed=0)
    slam = np.tile([-1.0, 1.0], 4)  # every antagonist full, every agonist empty: into DoF2's margin
    while True:
        *_, terminated, truncated, info = env.step(slam)
        if terminated or truncated:
            break
    ball = env.played[-1]
    assert info["aborted"] and (ball["abort_rule"], ball["abort_dof"]) == ("margin", 2)
    assert _benchmark().abort_kind(ball) == _benchmark().reason_kind(ball["reason"]) == "DoF2 margin"


def test_the_abort_penalty_charges_only_the_steps_that_end_an_aborted_ball(tmp_path: Path) -> None:
    import gymnasium as gym
    import numpy as np
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    from pamarm.config import ConfigError
    from pamarm.envs.muscle_start import load_return_env_config
    from pamarm.envs.sb3 import AbortPenalty

    class Scripted(VecEnv):  # three arms: arm 1 aborted, arm 2's ball landed (no reason), arm 0 going on
        def __init__(self) -> None:
            box = gym.spaces.Box(-1.0, 1.0, (2,), dtype=np.float32)
            super().__init__(3, box, box)

        def reset(self) -> np.ndarray:
            return np.zeros((3, 2), dtype=np.float32)

        def step_async(self, actions: np.ndarray) -> None:
            pass

        def step_wait(self):  # type: ignore[no-untyped-def]
            infos = [{}, {"reason": "t=1.0 s: DoF3 at 80.2 deg, beyond the safety margin"}, {"reason": ""}]
            rewards = np.array([0.0, -0.25, 0.5], dtype=np.float32)
            return self.reset(), rewards, np.array([False, True, True]), infos

        def get_attr(self, attr_name, indices=None):  # type: ignore[no-untyped-def]
            return [None] * 3  # no render mode

        close = set_attr = env_method = env_is_wrapped = None  # type: ignore[assignment]

    penalty = load_return_env_config().training.abort_penalty
    assert penalty > 0.0
    env = AbortPenalty(Scripted(), penalty)
    env.reset()
    env.step_async(np.zeros((3, 2)))
    _, rewards, dones, infos = env.step_wait()
    assert rewards.dtype == np.float32 and dones.tolist() == [False, True, True] and infos[1]["reason"]
    np.testing.assert_array_equal(rewards, np.array([0.0, -0.25 - penalty, 0.5], dtype=np.float32))
    env = AbortPenalty(Scripted(), 0.0)
    env.step_async(np.zeros((3, 2)))
    np.testing.assert_array_equal(env.step_wait()[1], [0.0, -0.25, 0.5])  # no penalty: the group's reward
    for bad in (-0.1, float("nan"), "1"):
        with pytest.raises(ValueError, match="penalty"):
            AbortPenalty(Scripted(), bad)  # type: ignore[arg-type]
    toml = tmp_path / "return_env.toml"
    toml.write_text("[training]\nabort_penalty = -1.0\n")
    with pytest.raises(ConfigError, match="abort_penalty"):
        load_return_env_config(toml)
    refused("--abort-penalty", "--zero", "--out", str(tmp_path))  # nothing learns from it


def test_an_interrupted_run_resumes_from_its_last_save(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    from pamarm import interrupt

    flag, out = tmp_path / "fired", tmp_path / "run"
    script = Path(__file__).resolve().parent.parent / "benchmarks" / "returns_ppo.py"
    args = ["--quick", "--json", "--balls", "14", "--envs", "2", "--save-every", "5", "--out", str(out)]
    env = {**os.environ, interrupt.HOOK_ENV: f"checkpoint:{flag}"}
    first = subprocess.run(
        [sys.executable, str(script), *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        start_new_session=True,  # the hook's SIGINT goes to the run's process group only
    )
    assert first.returncode == interrupt.EXIT_INTERRUPTED and flag.is_file(), first.stderr[-2000:]
    assert "returns_ppo: interrupted" in first.stderr
    saved = json.loads((out / "ppo_scratch.json").read_text())
    n = len(saved["balls"]["hit"])
    assert not saved["finished"] and 5 <= n < 14 and saved["resumed"] == []
    stem = f"ppo_scratch_checkpoint{n}"
    assert saved["checkpoint"] == {
        "policy": f"{stem}_policy.zip",
        "normalization": f"{stem}_normalization.pkl",
    }
    assert (out / saved["checkpoint"]["policy"]).is_file() and not (out / "ppo_scratch_policy.zip").exists()
    refused("--resume", "--log-std-init", "-2", *args[2:])  # another run's settings: a usage error
    result, _ = quick("returns_ppo.py", "--resume", *args[2:])
    run = json.loads((out / "ppo_scratch.json").read_text())
    assert run["finished"] and result["balls"] >= 14 and run["checkpoint"] is None
    assert run["resumed"] == [{"at_ball": n, "steps": saved["steps"]}] and run["steps"] > saved["steps"]
    for key in ("hit", "returned", "reward", "arm", "abort_rule"):  # the saved balls stay the run's first
        assert run["balls"][key][:n] == saved["balls"][key]
    names, before = run["balls"]["names"], saved["balls"]["names"]
    assert [names[b] for b in run["balls"]["ball"][:n]] == [before[b] for b in saved["balls"]["ball"]]
    assert run["cpu_s"] > saved["cpu_s"]
    assert (out / "ppo_scratch_policy.zip").is_file() and not list(out.glob("*checkpoint*"))

    # a finished run goes on to a larger --balls from its final policy; not past its own balls
    refused("--resume", *args[2:])
    m, more = len(run["balls"]["hit"]), ["--balls", "20", *args[4:]]
    result, _ = quick("returns_ppo.py", "--resume", *more)
    longer = json.loads((out / "ppo_scratch.json").read_text())
    assert longer["finished"] and result["balls"] >= 20 and longer["checkpoint"] is None
    assert longer["resumed"] == [*run["resumed"], {"at_ball": m, "steps": run["steps"]}]
    assert longer["steps"] > run["steps"] and longer["cpu_s"] > run["cpu_s"]
    for key in ("hit", "returned", "reward", "arm", "abort_rule"):
        assert longer["balls"][key][:m] == run["balls"][key]
