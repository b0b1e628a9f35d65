"""`pamarm reproduce` end to end with a tiny tuning budget: every section lands in report.md."""

import json
from pathlib import Path
from typing import ClassVar

import numpy as np

from pamarm.experiments import paper
from pamarm.experiments.reproduce import reproduce
from pamarm.learning.bo import BayesianOptimizer


class CountingOptimizer(BayesianOptimizer):
    """The stock optimizer, counting how often Algorithm 1 builds one."""

    built: ClassVar[list[int]] = []

    def __init__(self, bounds: np.ndarray, seed: int) -> None:
        CountingOptimizer.built.append(seed)
        super().__init__(bounds, seed=seed)


def test_reproduce_writes_a_report_with_every_experiment(tmp_path: Path) -> None:
    result = reproduce(
        tmp_path, iterations=2, progress=False, optimizer_factory=CountingOptimizer, video_size=(96, 72)
    )
    assert result["report"] == tmp_path / "report.md"
    experiments = {"step_response", "ballistic", "static", "track", "sweep_p0", "tune", "video"}
    assert set(result["time_s"]) == experiments
    report = (tmp_path / "report.md").read_text()
    for section in ("Pressure step", "Ballistic", "Static", "Slow tracking", "Co-contraction", "Algorithm 1"):
        assert section in report
    assert "## The hit (fig:video)" in report and (tmp_path / "video" / "hit_optimized.mp4").is_file()
    for line in report.splitlines():
        if line.startswith("!["):
            assert (tmp_path / line.split("(")[1].rstrip(")")).is_file(), line
    assert "10-90 % rise time [s]" in report and "±5 % settling time at 3 bar [s]" in report
    for published in (paper.STEP_TIME_S, paper.TOOL_SPEED_PEAK, paper.DOF3_ACCEL_PEAK):
        assert str(published) in report
    assert "12.08 → 3.29" in report and "| DoF4 |" in report
    assert "## Saturation on the hit" in report and (tmp_path / "saturation.png").is_file()
    tune = json.loads((tmp_path / "tune" / "result.json").read_text())
    for key in ("saturation_manual", "saturation_optimized"):
        assert len(tune[key]) == 4 and all(0.0 <= f <= 1.0 for f in tune[key])
    # One optimizer per DoF for the trials, and one for the run's recorded settings.
    assert len(CountingOptimizer.built) == 5 and len(set(CountingOptimizer.built[1:])) == 4
