"""The reinforcement-learning benchmark's quick mode runs and prints its figures."""

from pathlib import Path

from quick_benchmark import quick


def test_rl_benchmark_quick_prints_speeds_rmses_and_its_learning_curve(tmp_path: Path) -> None:
    result, stderr = quick("rl.py", "--out", str(tmp_path))
    for key in ("env_steps_per_s", "vector_env_steps_per_s", "rollout_steps_per_s"):
        assert result[key] > 0.0
    for key in ("rmse_rl_deg", "rmse_manual_deg", "rmse_bo_deg"):
        assert len(result[key]) == 4 and all(0.0 < v < 90.0 for v in result[key])
    assert "short tune run" in result["theta_opt_from"] and "short tune run" in stderr
    assert Path(result["figure"]).is_file()
