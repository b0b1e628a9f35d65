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


def rewrite(episode: Path, out: Path, change) -> Path:
    """``episode`` with its Arrow table changed by ``change(table) -> table``, written to ``out``."""
    import pyarrow.parquet as pq

    pq.write_table(change(pq.read_table(episode)), out)
    return out


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda t: t.drop(["q_DoF1"]), "missing column(s) q_DoF1"),
        (
            lambda t: t.set_column(t.column_names.index("p_DoF2_agonist"), "p_DoF2_agonist", t["fault"]),
            "column p_DoF2_agonist must be of type float",
        ),
        (
            lambda t: t.replace_schema_metadata({b"pamarm": json.dumps([1, 2]).encode()}),
            "must be a JSON object, got a list",
        ),
    ],
)
def test_a_damaged_log_is_refused_in_one_line(
    episode: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], change, message: str
) -> None:
    damaged = rewrite(episode, tmp_path / "damaged.parquet", change)
    with pytest.raises(LogError, match=message.replace("(", r"\(").replace(")", r"\)")):
        load(damaged)
    assert main(["log", str(damaged)]) == 1
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err


def test_log_json_is_valid_json_when_values_are_not_finite(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log = EpisodeLog({"backend": "sim", "mode": "lockstep"})
    log.record(0.0, None, observation(0.0, 0.0), vented=False, fault="")
    log.record(0.01, np.full(8, 1.0), observation(np.nan, np.nan), vented=False, fault="")
    path = log.write(tmp_path / "nan.parquet", ended="released")
    assert main(["log", str(path), "--json"]) == 0
    out = capsys.readouterr().out
    summary = json.loads(out, parse_constant=lambda name: pytest.fail(f"{name} is not JSON"))
    assert summary["duration_s"] is None and summary["periods"] == 2


def test_a_folder_is_named_as_a_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["log", str(tmp_path)]) == 1
    assert "is a folder" in capsys.readouterr().err


def test_the_streaming_writer_keeps_blocks_and_drops_episodes_without_a_step(tmp_path: Path) -> None:
    from pamarm.robot.log import BLOCK_ROWS, LogWriter

    writer = LogWriter(tmp_path)
    empty = writer.episode("episode-empty", {"backend": "sim"})
    empty.record(0.0, None, observation(0.0, 0.0), vented=False, fault="")
    empty.close("reset", {})
    full = writer.episode("episode-full", {"backend": "sim"})
    full.record(0.0, None, observation(0.0, 0.0), vented=False, fault="")
    for k in range(1, 2 * BLOCK_ROWS + 5):
        late = k % 7 == 0
        full.record(
            0.01 * k, None if late else np.full(8, 1.0), observation(0.01 * k, 0.0), False, "", late, not late
        )
    full.close("released", {"late_periods": 3})
    (path,) = writer.close()
    frame, metadata = load(path)
    assert path.name == "episode-full.parquet" and sorted(p.name for p in tmp_path.iterdir()) == [path.name]
    assert len(frame) == 2 * BLOCK_ROWS + 5 and metadata["periods"] == len(frame)
    assert metadata["ended"] == "released" and metadata["late_periods"] == 3 and metadata["rows_dropped"] == 0
    assert frame["late"].sum() == sum(1 for k in range(1, 2 * BLOCK_ROWS + 5) if k % 7 == 0)
    assert np.allclose(frame["t"], 0.01 * np.arange(len(frame)))


def test_a_full_writer_queue_drops_and_counts_rows_never_waits(tmp_path: Path) -> None:
    from pamarm.robot.log import BLOCK_ROWS, LogWriter

    writer = LogWriter(tmp_path, max_blocks=0)
    stream = writer.episode("episode-x", {"backend": "sim"})
    for k in range(BLOCK_ROWS):
        stream.record(0.01 * k, np.full(8, 1.0), observation(0.01 * k, 0.0), False, "", commanded=True)
    assert stream.rows_dropped == BLOCK_ROWS and writer.rows_dropped == BLOCK_ROWS
    stream.close("released", {})
    writer.close()
