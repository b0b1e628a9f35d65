"""``pamarm return-balls --robot``: a recorded ball returned on a served arm (lockstep, loopback) equals
the in-process run; the served arm must hold the world's racket; ``--video`` draws the balls played;
``--launches`` given as symbolic links."""

from __future__ import annotations

import dataclasses
import functools
import json
import shutil
from collections.abc import Iterator
from pathlib import Path

import imageio.v2 as imageio
import numpy as np
import pytest

pytest.importorskip("zmq")
pytest.importorskip("pyarrow")

from test_server import Server, serving

from pamarm.cli import main
from pamarm.errors import UsageError
from pamarm.experiments import return_balls
from pamarm.experiments.common import REMOTE_TIMEOUT_S, end_effector_geoms
from pamarm.experiments.return_balls import check_served_racket
from pamarm.robot.backend import describe_end_effector
from pamarm.robot.remote import RemoteArm, connect
from pamarm.world.config import load_table_tennis_config
from pamarm.world.fit import load_model
from pamarm.world.launches import recorded_balls
from pamarm.world.returner import load_return_config

DATA = Path(__file__).parent / "data" / "ball-trajectories"
FLIGHT = DATA / "ball_gun_pos_2" / "20190715-190656.json"
"""A recorded flight whose planned stroke is played (not refused on the model)."""


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    args = ("--mode", "lockstep", "--end-effector", "racket")
    with serving(tmp_path_factory.mktemp("served_racket"), *args) as server:
        yield server


def _launches(tmp_path: Path) -> Path:
    folder = tmp_path / "launches" / FLIGHT.parent.name
    folder.mkdir(parents=True)
    shutil.copy(FLIGHT, folder)
    return folder.parent


def test_the_served_arm_reports_the_racket_it_holds(served: Server) -> None:
    racket = load_table_tennis_config().racket
    with RemoteArm(served.address, timeout_s=10) as remote:
        description = remote.describe()
    assert description["end_effector"] == describe_end_effector(end_effector_geoms("racket"))
    check_served_racket(description, racket, served.address)  # accepted
    with pytest.raises(UsageError, match=r"holds arm\.xml.s box; serve it with `pamarm serve --end-effector"):
        check_served_racket({**description, "end_effector": None}, racket, served.address)
    wider = dataclasses.replace(racket, blade_radius=racket.blade_radius + 0.01)
    with pytest.raises(UsageError, match="another racket"):
        check_served_racket(description, wider, served.address)


def test_a_ball_returned_on_the_served_arm_equals_the_in_process_run_and_its_video(
    served: Server, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    small = functools.partial(return_balls.write_returns_video, fps=10, size=(160, 120))
    monkeypatch.setattr(return_balls, "write_returns_video", small)  # software rendering: keep it short
    line = ["return-balls", "--launches", str(_launches(tmp_path)), "--ilc", "1", "--seed", "3", "--json"]
    assert main([*line, "--video", "1", "--out", str(tmp_path / "in_process")]) == 0
    in_process = json.loads(capsys.readouterr().out)
    try:
        assert main([*line, "--robot", served.address, "--out", str(tmp_path / "served")]) == 0
    finally:
        connect(served.address, REMOTE_TIMEOUT_S).close()  # release the arm for the other tests
    on_server = json.loads(capsys.readouterr().out)
    assert in_process["n"] == on_server["n"] == 1
    records = [json.loads((tmp_path / run / "balls.json").read_text()) for run in ("in_process", "served")]
    assert records[0] == records[1]  # lockstep: the same arm, period for period
    for key in ("hit_rate", "return_rate", "aborts", "racket_speed_reached_median_mps"):
        assert in_process[key] == on_server[key], key
    # the video of the in-process run: one ball, from the launch until after its judge stopped
    assert in_process["video_balls"] == 1 and "video" not in on_server
    reader = imageio.get_reader(in_process["video"])
    frames = [frame for frame in reader]  # not list(reader): its length hint is infinite
    reader.close()
    assert len(frames) >= 15 and frames[0].shape == (120, 160, 3)  # >= 1.5 s at 10 frames/s
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).max() > 50  # the arm and the ball moved


def test_return_balls_refuses_a_served_racket_other_than_its_world_s_before_writing(
    served: Server, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    world = tmp_path / "table_tennis.toml"
    world.write_text("[racket]\nblade_radius = 0.08\n")
    line = ["return-balls", "--launches", str(_launches(tmp_path)), "--world-config", str(world)]
    try:
        code = main([*line, "--robot", served.address, "--out", str(tmp_path / "run")])
    finally:
        connect(served.address, REMOTE_TIMEOUT_S).close()
    assert code == 2
    err = capsys.readouterr().err
    assert "another racket" in err and "--end-effector racket" in err and not (tmp_path / "run").exists()


def test_launches_given_as_symbolic_links_are_played_and_a_broken_link_is_named(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    launches = tmp_path / "links"
    (launches / "ball_gun_pos_2").mkdir(parents=True)
    (launches / "ball_gun_pos_2" / FLIGHT.name).symlink_to(FLIGHT.resolve())  # a linked file
    (launches / "ball_gun_pos_3").symlink_to((DATA / "ball_gun_pos_3").resolve())  # a linked folder
    model, task = load_model(), load_return_config()
    reach = float(np.linalg.norm(model.config.placement.base)) + 1.0
    balls, refused = recorded_balls(launches, model, reach, task.duration_s)
    assert refused == [] and len(balls) == 1 + len(list((DATA / "ball_gun_pos_3").glob("*.json")))
    assert {b.name.split("/")[0] for b in balls} == {"ball_gun_pos_2", "ball_gun_pos_3"}
    broken = tmp_path / "broken" / "ball_gun_pos_2"
    broken.mkdir(parents=True)
    (broken / FLIGHT.name).symlink_to(Path("..") / "nowhere" / FLIGHT.name)  # relative to broken/
    assert main(["return-balls", "--launches", str(broken.parent), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "no usable flight (1 refused" in err and "is a symbolic link to ../nowhere/" in err
