"""Recorded flights (pamarm/world/recordings.py): time axis, flagged and refused samples."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pamarm.world.config import RecordingConfig
from pamarm.world.recordings import RecordingError, crossing, load_flight, load_flights

DATA = Path(__file__).parent / "data" / "ball-trajectories"
ONE = sorted((DATA / "ball_gun_pos_2").glob("*.json"))[0]


def _write(tmp_path: Path, rows) -> Path:
    path = tmp_path / "launcher" / "flight.json"
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps({"ob": rows}))
    return path


def test_time_axis_of_recorded_flights():
    flights, refused = load_flights([DATA])
    assert len(flights) == 8 and refused == []
    for f in flights:
        assert np.all(np.diff(f.t) > 0)
        assert f.tick == pytest.approx(0.0054, rel=0.03)
        # whole ticks: every interval is a multiple of the tick
        np.testing.assert_allclose(np.diff(f.t) / f.tick, np.rint(np.diff(f.t) / f.tick), atol=1e-9)
        # the time axis agrees with the reported horizontal speed to a few percent
        speed = np.linalg.norm(np.diff(f.position[:, :2], axis=0), axis=1) / np.diff(f.t)
        reported = np.linalg.norm(f.velocity[1:, :2], axis=1)
        assert np.median(speed / reported) == pytest.approx(1.0, abs=0.05)
    assert {f.launcher for f in flights} == {"ball_gun_pos_2", "ball_gun_pos_3"}


def test_near_duplicate_sample_is_merged(tmp_path):
    rows = json.loads(ONE.read_text())["ob"]
    with_copy = [*rows[:10], rows[9], *rows[10:]]
    f = load_flight(_write(tmp_path, with_copy))
    g = load_flight(ONE)
    assert f.duplicates == g.duplicates + 1
    assert len(f.t) == len(g.t) and f.flags == ()


def test_corrupted_sample_is_flagged_and_named(tmp_path):
    rows = json.loads(ONE.read_text())["ob"]
    rows[40] = [rows[40][0], rows[40][1], rows[40][2] + 0.3, *rows[40][3:]]  # a 30 cm jump
    rows[60] = [*rows[60][:3], 30.0, -40.0, 5.0]  # a speed far beyond a launcher's
    f = load_flight(_write(tmp_path, rows))
    assert [g.sample for g in f.flags] == [40, 60]
    assert "jump" in f.flags[0].reason and "speed" in f.flags[1].reason
    assert 40 not in f.sample and 60 not in f.sample


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("not json", "not a JSON file"),
        ('{"x": []}', 'key "ob"'),
        ('{"ob": [[1, 2, 3]]}', "sample 0: expected"),
        ('{"ob": [[0, 0, 0, 0, -4, 0]]}', "fewer than recording.min_samples"),
    ],
)
def test_unusable_file_is_refused_in_one_line(tmp_path, content, match):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(RecordingError, match=match) as err:
        load_flight(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_mostly_corrupt_flight_is_refused(tmp_path):
    rows = json.loads(ONE.read_text())["ob"]
    rows = [[*r[:3], 50.0, 0.0, 0.0] if i % 2 else r for i, r in enumerate(rows)]
    with pytest.raises(RecordingError, match="non-physical"):
        load_flight(_write(tmp_path, rows), RecordingConfig())


def test_load_flights_reports_refused_files_beside_good_ones(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("[]")
    flights, refused = load_flights([ONE, bad])
    assert len(flights) == 1 and refused[0][0] == bad


def test_crossing_interpolates_the_recorded_plane():
    f = load_flight(ONE)
    t, where = crossing(f, -0.2)
    assert where[1] == pytest.approx(-0.2)
    assert 0.8 < t < f.t[-1]
    assert crossing(f, -5.0) is None


def test_time_axis_is_whole_ticks_across_a_bounce(tmp_path):
    """The horizontal speed drops at the table bounce and the tracker reports it three samples late;
    the intervals after the bounce keep their ticks."""
    from pamarm.world import ball
    from pamarm.world.config import load_table_tennis_config
    from pamarm.world.recordings import bounces

    config = load_table_tennis_config()
    p = ball.physics_params(config)
    ticks = np.array([0] + [1 if k % 5 == 4 else 2 for k in range(110)])
    t = np.cumsum(ticks) * 0.0054
    path = ball.simulate(np.array([0.85, 3.08, 0.17, 0.3, -4.6, 2.1, 0.0, 0.0, 0.0]), p, t, 0.001)
    k = bounces(path[:, 2], config.recording.bounce_depth)
    assert len(k) == 1 and path[k[0] - 1, 4] < 1.2 * path[k[0] + 1, 4]  # the bounce slows it
    rows = path[:, :6].copy()
    rows[3:, 3:] = path[:-3, 3:6]  # the reported velocity, three samples late
    flight = load_flight(_write(tmp_path, rows.tolist()), config.recording)
    assert len(flight.t) == len(t)
    np.testing.assert_array_equal(np.rint(np.diff(flight.t) / flight.tick), ticks[1:])
