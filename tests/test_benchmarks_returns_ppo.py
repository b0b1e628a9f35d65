"""PPO on the table-tennis return, quick mode: it learns from the balls it plays, logs every one and
reports the learners' schema; ``--report`` gathers the run."""

import json
from pathlib import Path

import pytest
from quick_benchmark import quick

pytestmark = pytest.mark.heavy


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
    report, _ = quick("returns_ppo.py", "--report", "--out", str(tmp_path))
    entry = report["learners"]["ppo_scratch"]
    assert entry["balls"] == result["balls"] and entry["seeds"] == [0]
    assert (tmp_path / "ppo_curves.png").is_file() and (tmp_path / "ppo_scratch.png").is_file()
