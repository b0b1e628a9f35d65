"""Slow tracking (``pamarm track``) on the default arm: the paper's cases, the worst case, the period."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from pamarm.control.params import load_control_config
from pamarm.experiments.track import run_track, select_references, summarize, track
from pamarm.robot.arm_config import load_arm_config
from pamarm.robot.sim import SimulatedArm

CONTROL = load_control_config()
SLOW = CONTROL.slow_tracking
DT = 0.01  # s, the default arm's control period


def test_select_references_gives_the_paper_cases_and_refuses_options_that_do_not_apply():
    assert list(select_references(SLOW, DT)) == ["sine_0.05Hz", "sine_0.1Hz", "ramp_20s", "ramp_10s"]
    assert list(select_references(SLOW, DT, "sine")) == ["sine_0.05Hz", "sine_0.1Hz"]
    assert list(select_references(SLOW, DT, "ramp")) == ["ramp_20s", "ramp_10s"]
    (one,) = select_references(SLOW, DT, "ramp", duration=6.0).values()
    assert one.duration == pytest.approx(6.0)
    for kwargs in ({"frequency": 0.1}, {"duration": 5.0}):
        with pytest.raises(ValueError, match="need --reference"):
            select_references(SLOW, DT, **kwargs)
    with pytest.raises(ValueError, match="sine only"):
        select_references(SLOW, DT, "ramp", frequency=0.1)
    with pytest.raises(ValueError, match="sine_frequencies"):
        select_references(SLOW, DT, "sine", frequency=-1.0)
    assert [ref.dt for ref in select_references(SLOW, 0.005).values()] == pytest.approx([0.005] * 4)


def test_track_follows_a_short_sine_and_ramp_and_reports_the_worst_case():
    arm = SimulatedArm()
    refs = select_references(SLOW, arm.dt, "sine", frequency=0.1, duration=4.0)
    refs |= select_references(SLOW, arm.dt, "ramp", duration=4.0)
    traces = {name: track(arm, ref, SLOW.pid.array(), CONTROL.safety.monitor()) for name, ref in refs.items()}
    result = summarize(traces)
    assert set(result["cases"]) == {"sine_0.1Hz", "ramp_4s"}
    for case in result["cases"].values():
        assert case["status"] == "ok"
        assert np.all(np.isfinite(case["rmse_deg"])) and np.all(case["rmse_deg"] < 10.0)
    per_case = np.array([case["rmse_deg"] for case in result["cases"].values()])
    np.testing.assert_array_equal(result["rmse_deg"], per_case.max(axis=0))
    assert result["max_error_deg"].shape == (4,) and len(result["worst_case"]) == 4


def test_track_takes_the_control_period_from_the_robot(tmp_path: Path) -> None:
    config = load_arm_config()
    physics = dataclasses.replace(config.physics, control_period=0.005)
    arm = SimulatedArm(dataclasses.replace(config, physics=physics))
    assert arm.dt == 0.005
    tracked = run_track(arm, out_dir=tmp_path, kind="sine", frequency=0.1, duration=2.0, seed=0)
    (case,) = tracked["cases"].values()
    assert case["status"] == "ok" and case["duration_s"] == pytest.approx(2.0)
    assert np.all(np.asarray(tracked["rmse_deg"]) < 10.0)
    assert Path(tracked["figure"]).is_file()
