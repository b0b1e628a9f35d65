"""The identification benchmark's quick mode: the twin is recovered, prediction and transfer improve."""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("zmq")

SCRIPT = Path(__file__).resolve().parent.parent / "benchmarks" / "identify.py"
KEYS = {
    "rmse_default_deg",
    "rmse_fitted_deg",
    "rmse_reduction",
    "params",
    "transfer_ratio_fitted",
    "transfer_ratio_default",
    "wall_s",
}


def test_quick_identification_benchmark() -> None:
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--quick", "--json"],
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
    )
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert set(result) >= KEYS
    assert result["rmse_reduction"] >= 3.0
    assert result["rmse_reduction"] == pytest.approx(result["rmse_default_deg"] / result["rmse_fitted_deg"])
    assert len(result["params"]) == 5
    for name, row in result["params"].items():
        assert set(row) >= {"twin", "start", "fitted", "uncertainty", "determined"}
        assert 0.2 <= abs(row["twin"] / row["start"] - 1.0) <= 0.4 + 1e-9, name
        if row["determined"]:
            assert abs(row["fitted"] / row["twin"] - 1.0) <= 0.10, name
    assert any(row["determined"] for row in result["params"].values())
    assert 0.0 < result["transfer_ratio_fitted"] <= 1.2
    assert math.isfinite(result["transfer_ratio_default"]) and result["transfer_ratio_default"] > 0
