"""The experiments' measures on synthetic curves, and which robots each experiment accepts."""

from pathlib import Path

import numpy as np
import pytest
from toy_robot import ToyArm

from pamarm.experiments import paper
from pamarm.experiments.ballistic import run_ballistic
from pamarm.experiments.static import run_static
from pamarm.experiments.step_response import rise_time, run_step_response, settling_time
from pamarm.robot.interface import Observation

T = np.arange(1, 2001) * 1e-3  # s, 1 kHz samples after the step
P_START, TARGET, TAU = 0.3, 3.0, 0.05  # bar, bar, s


def first_order() -> np.ndarray:
    return P_START + (TARGET - P_START) * (1.0 - np.exp(-T / TAU))


def test_rise_time_is_10_to_90_percent_of_the_step() -> None:
    assert rise_time(T, first_order(), P_START, TARGET) == pytest.approx(TAU * np.log(9.0), abs=2e-3)
    assert rise_time(T, first_order(), P_START, TARGET, (0.0, 0.5)) == pytest.approx(
        TAU * np.log(2.0), abs=2e-3
    )
    assert rise_time(T, np.full(T.size, P_START), P_START, TARGET) == np.inf


def test_settling_time_is_when_the_pressure_stays_within_5_percent_of_the_target() -> None:
    # |p - target| = h exp(-t / tau) <= 0.05 target
    expected = TAU * np.log((TARGET - P_START) / (0.05 * TARGET))
    assert settling_time(T, first_order(), TARGET) == pytest.approx(expected, abs=2e-3)
    # An overshoot that leaves the band again after first entering it delays the settling time
    # but not the rise time; this bump is above the band until about 0.43 s.
    bump = first_order() + 0.4 * np.exp(-(((T - 0.4) / 0.03) ** 2))
    assert settling_time(T, bump, TARGET) == pytest.approx(0.43, abs=2e-3)
    assert expected < 0.2
    assert rise_time(T, bump, P_START, TARGET) == rise_time(T, first_order(), P_START, TARGET)
    assert settling_time(T, np.full(T.size, TARGET), TARGET) == 0.0
    assert settling_time(T, first_order() * 0.9, TARGET) == np.inf  # never inside the band


class SeedableToyArm(ToyArm):
    """The toy arm with the protocol's ``reset(seed=..., q0=...)`` (it has no noise to seed)."""

    def reset(self, seed: int | None = None, q0: np.ndarray | None = None) -> Observation:
        return super().reset(q0=q0)


def test_the_physics_rate_experiments_use_the_observations_of_another_robot(tmp_path: Path) -> None:
    arm = SeedableToyArm()
    step = run_step_response(arm, out_dir=tmp_path, muscle=4, target=3.0)
    assert step["sample_rate_hz"] == pytest.approx(1.0 / arm.dt)
    assert step["settling_time_5pct_s"] == 0.0  # the toy's pressures follow their commands at once
    assert Path(step["figure"]).is_file()
    swing = run_ballistic(arm, out_dir=tmp_path)
    assert swing["sample_rate_hz"] == pytest.approx(1.0 / arm.dt)
    # the toy joint follows its pressure difference: DoF2 and DoF3 swing, DoF1 and DoF4 stay put
    speed = np.asarray(swing["joint_speed_peak_degps"])
    assert speed[1] > 10.0 and speed[2] > 10.0 and speed[0] == speed[3] == 0.0


def test_the_static_experiment_runs_on_any_robot(tmp_path: Path) -> None:
    result = run_static(SeedableToyArm(), out_dir=tmp_path, branch_s=10.0, seed=0)
    # The toy joint's static angle is gain * d = 1.2 d rad, d in [-1, 1], without friction: the
    # loop's width is only the lag of a 10 s sweep (observed one period late).
    assert result["monotonic"] == [True] * 4
    assert np.all(np.asarray(result["hysteresis_width_deg"]) < 4.0)
    np.testing.assert_allclose(np.asarray(result["static_range_deg"]), [[-68.75, 68.75]] * 4, atol=1.0)
    assert Path(result["figure"]).is_file()


def test_paper_values_carry_their_unit_and_source() -> None:
    assert str(paper.STEP_TIME_S) == "≤ 0.25 (fig:step)"
    assert (paper.DOF3_ACCEL_PEAK.value, paper.DOF3_ACCEL_PEAK.unit) == (28000.0, "deg/s²")
    assert len(paper.RMSE_MANUAL_DEG) == len(paper.RMSE_OPTIMIZED_DEG) == len(paper.P0_BAND) == 4
