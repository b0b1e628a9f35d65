"""``pamarm return-balls`` on two recorded flights, and the report's section from its figures."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from pamarm.cli import main
from pamarm.experiments.returns_report import returns_section
from pamarm.world.config import load_table_tennis_config
from pamarm.world.fit import BallModel, initial_state, launcher_priors, model_toml
from pamarm.world.recordings import load_flights

DATA = Path(__file__).parent / "data" / "ball-trajectories"


def _launches(tmp_path: Path) -> tuple[Path, Path]:
    """Two recorded flights of one launcher, and a ball model: the packaged constants with the
    launcher's prior from these flights' first samples (no fit: fast)."""
    folder = tmp_path / "launches" / "ball_gun_pos_2"
    folder.mkdir(parents=True)
    for f in sorted((DATA / "ball_gun_pos_2").glob("*.json"))[:2]:
        shutil.copy(f, folder)
    flights, _ = load_flights([folder.parent])
    states = np.array([initial_state(f) for f in flights])
    model = tmp_path / "ball.toml"
    model.write_text(
        model_toml(BallModel(load_table_tennis_config(), launcher_priors(flights, states)), "test")
    )
    return folder.parent, model


def test_return_balls_plays_recorded_flights_and_writes_its_records(tmp_path, capsys):
    launches, model = _launches(tmp_path)
    out = tmp_path / "run"
    argv = [
        "return-balls",
        "--launches",
        str(launches),
        "--ball-model",
        str(model),
        "--out",
        str(out),
        "--json",
        "--ilc",
        "2",  # the stroke's ILC and rehearsals as packaged, with fewer trials: fast
    ]
    assert main(argv) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["n"] == 2 and 0.0 <= result["return_rate"] <= result["hit_rate"] <= 1.0
    assert result["aborts"] == 0
    records = json.loads((out / "balls.json").read_text())
    assert [r["ball"] for r in records] == sorted(r["ball"] for r in records)
    assert {"ball", "returned", "landing_error_m", "plan", "racket_speed_needed_mps", "rehearsals"} <= set(
        records[0]
    )
    played = [r for r in records if r["stroke"]]
    assert all(len(r["rehearsals"]) >= 1 for r in played)
    assert (out / "landing_map.png").is_file() and (out / "speeds.png").is_file()
    lines = returns_section(out, result)
    assert lines[0] == "## Beyond the paper: returning balls"
    assert any("landing_map.png" in line for line in lines)


def test_return_balls_refuses_a_bad_target(tmp_path, capsys):
    code = main(["return-balls", "--balls", "2", "--target", "9,0", "--out", str(tmp_path / "x")])
    assert code == 2
    assert "--target" in capsys.readouterr().err


def test_the_launchers_balls_are_planned_without_the_real_balls_shift():
    """The learned shift of the predicted ball is the real ball's departure from the model: kept for
    recorded flights, dropped for the parametric launcher's balls, which the model itself flies."""
    from pamarm.world.returner import for_balls, load_return_config, prediction_shift

    task = load_return_config()
    assert prediction_shift(task) is not None
    assert for_balls(task, recorded=True) is task
    launched = for_balls(task, recorded=False)
    assert prediction_shift(launched) is None
    assert launched.target == task.target and launched.t_plan_s == task.t_plan_s
