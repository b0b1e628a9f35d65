"""``benchmarks/returns.py``: runs stored per (learner, seed) and resumed after an interrupt, the
medians over seeds, and the PPO runs' records folded in (toy courts and records: no arm is played)."""

from __future__ import annotations

import importlib.util
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from pamarm import interrupt
from pamarm.world.returner import BallRecord

BENCHMARK = Path(__file__).resolve().parent.parent / "benchmarks" / "returns.py"
TARGET = np.array([0.4, 2.255])


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("returns_benchmark", BENCHMARK)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@dataclass(frozen=True)
class _Ball:
    name: str


class ToyCourt:
    """A court whose balls land at ``target + (0.1, -0.1) m + aim`` with noise drawn from each ball's
    noise seed and name (returned within 0.3 m of the target); counts the balls it plays."""

    def __init__(self) -> None:
        self.train = [_Ball(f"pos_{k % 2}/{k}.json") for k in range(12)]
        self.test = [_Ball(f"pos_{k % 2}/t{k}.json") for k in range(6)]
        self.launcher_of = {b.name: b.name.split("/")[0] for b in self.train + self.test}
        self.target = TARGET
        self.plays = 0

    def play(self, x, balls, seed):
        out = []
        for i, (b, xi) in enumerate(zip(balls, np.atleast_2d(x), strict=True)):
            rng = np.random.default_rng([seed + i, sum(map(ord, b.name))])
            landing = np.r_[TARGET + np.array([0.1, -0.1]) + xi[:2] + rng.normal(0, 0.1, 2), 0.0]
            error = float(np.linalg.norm(landing[:2] - TARGET))
            out.append(
                BallRecord(
                    racket_hits=1,
                    returned=error < 0.3,
                    landing=landing,
                    landing_error_m=error,
                    speed_out_mps=5.0,
                    top_speed_mps=5.0,
                    closest_m=0.0,
                    net=False,
                    aborted=False,
                    reason="",
                )
            )
        self.plays += len(out)
        return out


SMALL = ("--learners", "none", "aim", "random", "--seeds", "0", "1", "--budget", "8", "--batch", "4")
"""Three learners on two seeds, two trials of four balls each."""


def _args(bench, out: Path, *extra: str):
    return bench.parse_args(["--out", str(out), *SMALL, *extra])


def _figures(result):
    """What a run measured (not its CPU time or commit)."""
    drop = {"cpu_s", "commit"}
    return {
        name: {k: v for k, v in e.items() if k not in {"cpu_s", "per_seed"}}
        | {"per_seed": [{k: v for k, v in s.items() if k not in drop} for s in e["per_seed"]]}
        for name, e in result["learners"].items()
    }


def test_an_interrupted_run_keeps_what_finished_and_resumes_without_replaying_it(bench, tmp_path):
    whole = bench.run(_args(bench, tmp_path / "whole"), court=ToyCourt())
    assert whole["runs_played"] == 6 and set(whole["learners"]) == {"none", "aim", "random"}
    assert all(e["seeds"] == [0, 1] for e in whole["learners"].values())

    def stop_after_three(name, seed):  # the hook: as Ctrl-C reaching the safe point after a run
        if (name, seed) == ("none", 1):
            raise interrupt.Interrupted

    court = ToyCourt()
    with pytest.raises(interrupt.Interrupted):
        bench.run(_args(bench, tmp_path / "cut"), court=court, on_run=stop_after_three)
    stored = sorted(p.name for p in (tmp_path / "cut" / "runs").glob("*.json"))
    assert stored == ["aim_seed0.json", "none_seed0.json", "none_seed1.json", "random_seed0.json"]
    kept = json.loads((tmp_path / "cut" / "returns.json").read_text())
    assert kept["learners"]["none"]["seeds"] == [0, 1] and kept["learners"]["aim"]["seeds"] == [0]

    again = ToyCourt()
    resumed = bench.run(_args(bench, tmp_path / "cut"), court=again)
    # the two runs left: 8 training balls each; their tests (6 balls) differ from those played before
    assert resumed["runs_played"] == 2 and again.plays == 2 * (8 + 6)
    assert _figures(resumed) == _figures(whole)

    idle = ToyCourt()
    summary = bench.run(_args(bench, tmp_path / "cut", "--cached-only"), court=idle)
    assert idle.plays == 0 and _figures(summary) == _figures(whole)
    replayed = ToyCourt()
    bench.run(_args(bench, tmp_path / "cut", "--rerun", "aim"), court=replayed)
    assert replayed.plays == 2 * (8 + 6)


def test_a_stored_run_of_other_settings_is_played_again(bench, tmp_path):
    bench.run(_args(bench, tmp_path), court=ToyCourt())
    court = ToyCourt()
    result = bench.run(_args(bench, tmp_path, "--test-seed", "5"), court=court)
    assert result["runs_played"] == 6 and court.plays > 0


def test_the_uncorrected_return_plays_its_test_balls_once_and_learners_share_the_noise(bench, tmp_path):
    court = ToyCourt()
    result = bench.run(_args(bench, tmp_path), court=court)
    none = result["learners"]["none"]
    # the same zero correction on the same test balls: played for seed 0, its records reused for seed 1
    assert court.plays == 6 * 8 + 5 * 6
    assert none["per_seed"][0]["test_return_rate"] == none["per_seed"][1]["test_return_rate"]
    first = json.loads((tmp_path / "runs" / "none_seed0.json").read_text())
    aim = json.loads((tmp_path / "runs" / "aim_seed0.json").read_text())
    # every learner of a seed plays the same balls in the same order with the same noise: the first
    # trial (aim starts at zero) is ball for ball the uncorrected return's
    assert first["learning"]["landing_error_m"][:4] == aim["learning"]["landing_error_m"][:4]


def test_balls_to_a_level_is_the_median_with_never_as_infinitely_many(bench):
    assert bench.median_balls([100, 120, None]) == 120
    assert bench.median_balls([100, None, None]) is None
    assert bench.median_balls([100, None]) is None  # half never reached it
    assert bench.median_balls([100, 140]) == 120
    assert bench.median_balls([]) is None


def _ppo_record(path: Path, returned: list[int], aborted: list[int] | None = None, cpu_s: float = 2.0):
    n = len(returned)
    aborted = aborted or [0] * n
    balls = {
        "names": ["pos_0/a.json"],
        "ball": [0] * n,
        "arm": list(range(n)),
        "hit": [1] * n,
        "returned": returned,
        "aborted": aborted,
        "reward": [0.5] * n,
        "landing_error_m": [0.2 if r else None for r in returned],
        "ball_speed_out_mps": [5.0 if r else None for r in returned],
        "reason": ["DoF3: beyond the safety margin" if a else "" for a in aborted],
    }
    path.write_text(json.dumps({"command": f"returns_ppo.py {path.name}", "cpu_s": cpu_s, "balls": balls}))


def test_ppo_runs_fold_in_on_the_same_window(bench, tmp_path):
    ppo = tmp_path / "ppo"
    ppo.mkdir()
    # seed 0: 0 returns for 150 balls, then all (a window of 100 reaches 0.8 at ball 230); one abort
    _ppo_record(ppo / "ppo_scratch.json", [0] * 150 + [1] * 150, aborted=[0] * 10 + [1] + [0] * 289)
    _ppo_record(ppo / "ppo_scratch_seed1.json", [0] * 300)  # never
    _ppo_record(ppo / "eval_ppo_scratch.json", [1, 1, 1, 0], cpu_s=1.0)
    _ppo_record(ppo / "eval_ppo_scratch_seed1.json", [1, 0, 0, 0], cpu_s=1.0)
    _ppo_record(ppo / "ppo_residual_ilc.json", [1] * 120)
    entries, curves = bench.ppo_learners([f"{ppo}:scratch"], tmp_path)
    assert set(entries) == {"ppo_scratch"} and len(curves["ppo_scratch"]) == 2
    e = entries["ppo_scratch"]
    assert e["per_seed"][0]["balls_to_80"] == 230 and e["per_seed"][1]["balls_to_80"] is None
    assert e["balls_to_80"] is None  # one of two seeds never reached it
    assert e["return_rate_after"]["100"] == 0.0 and e["return_rate_after"]["10000"] is None
    assert e["per_seed"][0]["return_rate_after"]["1000"] is None
    assert e["return_rate_final"] == pytest.approx(0.5)  # the held-out plays: 0.75 and 0.25
    assert e["aborts"] == 1 and e["aborts_test"] == 0 and e["seeds"] == [0, 1]
    assert e["cpu_s"] == pytest.approx(3.0) and e["per_seed"][0]["eval_file"] == "ppo/eval_ppo_scratch.json"
    assert e["window_500"]["window_balls"] == 500 and e["window_500"]["balls_to_80"] is None
    both, _ = bench.ppo_learners([str(ppo)], tmp_path)
    assert set(both) == {"ppo_scratch", "ppo_residual_ilc"}
    assert both["ppo_residual_ilc"]["return_rate_final"] is None and not math.isnan(
        both["ppo_residual_ilc"]["return_rate_learning"]
    )
    with pytest.raises(ValueError, match="found twice"):
        bench.ppo_learners([str(ppo), f"{ppo}:scratch"], tmp_path)
    named, _ = bench.ppo_learners([f"{ppo}:scratch", f"ppo_again={ppo}:scratch"], tmp_path)
    assert named["ppo_again"]["per_seed"] == named["ppo_scratch"]["per_seed"]
    with pytest.raises(ValueError, match="names one variant"):
        bench.ppo_learners([f"x={ppo}"], tmp_path)


def test_a_ppo_name_given_again_gathers_the_seeds_of_its_folders(bench, tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    first.mkdir(), second.mkdir()
    _ppo_record(first / "ppo_scratch.json", [1] * 120)
    _ppo_record(second / "ppo_scratch_seed2.json", [0] * 120)
    entries, curves = bench.ppo_learners([f"g={first}:scratch", f"g={second}:scratch"], tmp_path)
    assert set(entries) == {"g"} and entries["g"]["seeds"] == [0, 2] and len(curves["g"]) == 2
    assert [s["return_rate_learning"] for s in entries["g"]["per_seed"]] == [1.0, 0.0]
    with pytest.raises(ValueError, match="seed 0 twice"):
        bench.ppo_learners([f"g={first}:scratch", f"g={first}:scratch"], tmp_path)
