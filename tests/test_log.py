"""Episode logs: written and read back, summarized by ``pamarm log``, bad files refused clearly."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pyarrow")

from pamarm.cli import main
from pamarm.robot.interface import Observation
from pamarm.robot.log import DOFS, MUSCLES, EpisodeLog, LogError, load, summary


def observation(t: float, q: float, clipped: bool = False) -> Observation:
    return Observation(
        t=t,
        q=np.full(4, q),
        dq=np.arange(4.0),
        p=np.linspace(0.0, 1.0, 8),
        p_des=np.full(8, 0.5),
        clipped=np.full(8, clipped),
    )


@pytest.fixture
def episode(tmp_path: Path) -> Path:
    log = EpisodeLog({"backend": "sim", "mode": "lockstep", "seed": 3, "arm_config_hash": "abc"})
    log.record(10.0, None, observation(0.0, 0.0), vented=False, fault="")
    log.record(
        10.01, np.full(8, 9.0), observation(0.01, np.deg2rad(10.0), clipped=True), vented=False, fault=""
    )
    log.record(10.02, None, observation(0.02, np.deg2rad(-5.0)), vented=True, fault="watchdog")
    return log.write(tmp_path / "episode.parquet", ended="released")


def test_an_episode_log_reads_back_with_its_columns_and_metadata(episode: Path) -> None:
    frame, metadata = load(episode)
    assert metadata["seed"] == 3 and metadata["ended"] == "released" and metadata["periods"] == 3
    assert list(frame["t"]) == [0.0, 0.01, 0.02]
    assert np.isnan(frame[f"p_req_{MUSCLES[0]}"][0]) and frame[f"p_req_{MUSCLES[7]}"][1] == 9.0
    assert MUSCLES[0] == "DoF1_agonist" and MUSCLES[7] == "DoF4_antagonist" and DOFS[0] == "DoF1"
    assert frame["q_DoF1"][1] == pytest.approx(np.deg2rad(10.0)) and frame["dq_DoF4"][0] == 3.0
    assert list(frame["clipped_DoF2_antagonist"]) == [False, True, False]
    assert list(frame["fault"]) == ["", "", "watchdog"] and list(frame["vented"]) == [False, False, True]
    assert frame["t_wall"].is_monotonic_increasing


def test_summary_and_the_log_command(episode: Path, capsys: pytest.CaptureFixture[str]) -> None:
    s = summary(episode)
    assert s["periods"] == 3 and s["vented_periods"] == 1 and s["clipped_periods"] == 1
    assert s["first_fault"] == {"fault": "watchdog", "t": 0.02, "row": 2}
    assert s["q_range_deg"]["DoF1"] == pytest.approx([-5.0, 10.0])
    assert main(["log", str(episode), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["faults"] == {"watchdog": 1}


def test_missing_or_foreign_files_are_refused_clearly(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    with pytest.raises(LogError, match="does not exist"):
        load(tmp_path / "nope.parquet")
    (tmp_path / "text.parquet").write_text("not parquet")
    with pytest.raises(LogError, match="not a readable Parquet file"):
        load(tmp_path / "text.parquet")
    pq.write_table(pa.table({"x": [1.0]}), tmp_path / "foreign.parquet")
    with pytest.raises(LogError, match="without pamarm episode metadata"):
        load(tmp_path / "foreign.parquet")
    assert (
        main(["log", str(tmp_path / "nope.parquet")]) == 1
    )  # a runtime error (pamarm.errors: ValueError, OSError)
    assert "does not exist" in capsys.readouterr().err
