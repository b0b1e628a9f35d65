"""The reinforcement-learning benchmark's quick mode runs and prints its speed figures from one run."""

from pathlib import Path

import pytest
from quick_benchmark import quick

pytestmark = pytest.mark.heavy


def test_rl_benchmark_quick_prints_speeds_and_their_ratios(tmp_path: Path) -> None:
    result, _ = quick("rl.py", "--out", str(tmp_path))
    for key in ("single_env_steps_per_s", "async_vector_steps_per_s", "vector_steps_per_s"):
        assert result[key] > 0.0
    assert result["bare_physics_periods_per_s"] > 0.0 and result["arms"] == 64
    assert result["vector_vs_single"] == pytest.approx(
        result["vector_steps_per_s"] / result["single_env_steps_per_s"]
    )
    assert result["vector_vs_bare"] == pytest.approx(
        result["vector_steps_per_s"] / result["bare_physics_periods_per_s"]
    )
    assert result["return_single_env_steps_per_s"] > 0.0 and result["return_vector_steps_per_s"] > 0.0
    assert result["return_vector_vs_single"] == pytest.approx(
        result["return_vector_steps_per_s"] / result["return_single_env_steps_per_s"]
    )
