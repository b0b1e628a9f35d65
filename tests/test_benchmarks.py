"""The benchmarks' quick modes run and print their figures (full runs are not tests)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.mark.parametrize(
    ("script", "keys"),
    [
        ("sim_speed.py", {"episode_s", "bare_episode_s", "ratio", "parallel_speedup"}),
        ("tuners.py", {"trials_to_reach_random_final", "median_final_loss", "bo_reaches_random_within_50"}),
    ],
)
def test_quick_benchmark_prints_its_figures(script: str, keys: set[str], tmp_path: Path) -> None:
    out = subprocess.run(
        [
            sys.executable,
            str(BENCHMARKS / script),
            "--quick",
            "--json",
            *(["--out", str(tmp_path)] if script == "tuners.py" else []),
        ],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    )
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert keys <= set(result)
