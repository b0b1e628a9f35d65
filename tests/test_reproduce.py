"""`pamarm reproduce` end to end with a tiny tuning budget: every section lands in report.md."""

import json
from pathlib import Path
from typing import ClassVar

import imageio.v2 as imageio
import numpy as np
import pytest
from file_tree import tree

from pamarm.errors import UsageError
from pamarm.experiments import paper
from pamarm.experiments.reproduce import reproduce
from pamarm.learning.bo import BayesianOptimizer

pytestmark = pytest.mark.heavy


class CountingOptimizer(BayesianOptimizer):
    """The stock optimizer, counting how often Algorithm 1 builds one."""

    built: ClassVar[list[int]] = []

    def __init__(self, bounds: np.ndarray, seed: int) -> None:
        CountingOptimizer.built.append(seed)
        super().__init__(bounds, seed=seed)


def test_reproduce_writes_a_report_with_every_experiment(tmp_path: Path) -> None:
    result = reproduce(
        tmp_path,
        iterations=2,
        progress=False,
        optimizer_factory=CountingOptimizer,
        video_size=(96, 72),
        video_fps=5,
        ilc_iterations=2,
    )
    assert result["report"] == tmp_path / "report.md"
    experiments = {"step_response", "ballistic", "static", "track", "sweep_p0", "tune", "tune_mobo"}
    experiments |= {"learners", "video"}
    assert set(result["time_s"]) == experiments
    report = (tmp_path / "report.md").read_text()
    for section in ("Pressure step", "Ballistic", "Static", "Slow tracking", "Co-contraction", "Algorithm 1"):
        assert section in report
    assert "## Beyond the paper: learners side by side" in report and "ILC on θ_man after 2 [deg]" in report
    assert "## The hit (fig:video)" in report and (tmp_path / "video" / "hit_optimized.mp4").is_file()
    with imageio.get_reader(tmp_path / "video" / "hit_optimized.mp4") as reader:
        assert reader.get_meta_data()["fps"] == 5  # video_fps reaches the video
    for line in report.splitlines():
        if line.startswith("!["):
            assert (tmp_path / line.split("(")[1].rstrip(")")).is_file(), line
    assert "10-90 % rise time [s]" in report and "±5 % settling time at 3 bar [s]" in report
    for published in (paper.STEP_TIME_S, paper.TOOL_SPEED_PEAK, paper.DOF3_ACCEL_PEAK):
        assert str(published) in report
    assert "12.08 → 3.29" in report and "| DoF4 |" in report
    assert "## Saturation on the hit" in report and (tmp_path / "saturation.png").is_file()
    assert "## The searched front beside the post-hoc one" in report and "| DoF4 | " in report
    assert json.loads((tmp_path / "tune_mobo" / "result.json").read_text())["iterations"] == 2
    tune = json.loads((tmp_path / "tune" / "result.json").read_text())
    for key in ("saturation_manual", "saturation_optimized"):
        assert len(tune[key]) == 4 and all(0.0 <= f <= 1.0 for f in tune[key])
    # One optimizer per DoF for the trials, and one for the run's recorded settings.
    assert len(CountingOptimizer.built) == 5 and len(set(CountingOptimizer.built[1:])) == 4
    # The other experiments ran beside the tuning; the report says so and gives the whole wall time.
    assert "| step_response (beside the tuning) |" in report and "| whole run (wall) |" in report
    assert "inside ±85" in report and "holding each extreme for 1.5 s" in report
    # A rerun with other settings is refused before anything is simulated or written.
    before = tree(tmp_path)
    with pytest.raises(UsageError, match="iterations"):
        reproduce(tmp_path, iterations=3, progress=False, video_size=None)
    assert tree(tmp_path) == before


def test_the_returns_section_runs_by_default_on_the_shared_flights_unless_left_out(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from pamarm.cli import main
    from pamarm.experiments import reproduce as command
    from pamarm.experiments.ball_fit import default_launches

    given: list[object] = []

    def record(out: Path, **options: object) -> dict[str, object]:
        given.append(options["returns_data"])
        return {"report": str(out / "report.md")}

    monkeypatch.setattr(command, "reproduce", record)
    assert main(["reproduce", "--out", str(tmp_path / "a"), "--json"]) == 0
    assert main(["reproduce", "--out", str(tmp_path / "b"), "--no-returns", "--json"]) == 0
    assert main(["reproduce", "--out", str(tmp_path / "c"), "--returns", str(tmp_path), "--json"]) == 0
    assert given == [default_launches(), None, tmp_path]
    assert main(["reproduce", "--returns", str(tmp_path), "--no-returns"]) == 2
    capsys.readouterr()
