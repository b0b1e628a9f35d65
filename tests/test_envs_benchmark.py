"""The reinforcement-learning benchmark's quick mode runs and prints its figures."""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_rl_benchmark_quick_prints_speeds_rmses_and_its_learning_curve(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "rl.py"), "--quick", "--json", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    result = json.loads(out.stdout.strip().splitlines()[-1])
    for key in ("env_steps_per_s", "vector_env_steps_per_s", "rollout_steps_per_s"):
        assert result[key] > 0.0
    for key in ("rmse_rl_deg", "rmse_manual_deg", "rmse_bo_deg"):
        assert len(result[key]) == 4 and all(0.0 < v < 90.0 for v in result[key])
    assert "short tune run" in result["theta_opt_from"] and "short tune run" in out.stderr
    assert Path(result["figure"]).is_file()
