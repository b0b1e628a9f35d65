"""The benchmarks' quick modes run and print their figures (full runs are not tests)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BENCHMARKS = ROOT / "benchmarks"


def _quick(script: str, *args: str) -> dict:
    out = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), "--quick", "--json", *args],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize(
    ("script", "keys"),
    [
        ("sim_speed.py", {"episode_s", "bare_episode_s", "ratio", "parallel_speedup"}),
        ("tuners.py", {"trials_to_reach_random_final", "median_final_loss", "bo_reaches_random_within_50"}),
        ("end_to_end.py", {"ours", "stock", "ratio_total", "ratio_optimizer"}),
    ],
)
def test_quick_benchmark_prints_its_figures(script: str, keys: set[str], tmp_path: Path) -> None:
    out_args = ["--out", str(tmp_path)] if script in ("tuners.py", "end_to_end.py") else []
    assert keys <= set(_quick(script, *out_args))


def test_tuning_floor_starts_at_bo_and_never_ends_above_it(tmp_path: Path) -> None:
    run = tmp_path / "run"
    subprocess.run(
        [sys.executable, "-m", "pamarm.cli", "tune", "--iterations", "2", "--out", str(run), "--json"],
        capture_output=True,
        check=True,
        timeout=300,
        cwd=ROOT,
    )
    result = _quick("tuning_floor.py", "--run", str(run), "--out", str(tmp_path))
    (dof,) = result["dofs"].values()
    assert dof["rmse_floor_deg"] <= dof["rmse_bo_deg"]
    assert 0.0 < dof["rmse_manual_deg"] < 90.0
