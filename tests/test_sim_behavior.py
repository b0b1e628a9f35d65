"""The paper's measured behavior, on the default simulated arm with every non-ideality on."""

import numpy as np
import pytest

from pamarm.experiments.ballistic import ballistic
from pamarm.experiments.static import equal_pressure_angles, sweep
from pamarm.experiments.step_response import step_response
from pamarm.robot.sim import SimulatedArm

HARD_LIMIT_DEG = 85.0


def test_pressure_step_reaches_3_bar_within_a_quarter_second() -> None:
    resp = step_response(SimulatedArm(), muscle=4, target=3.0)
    assert 0.15 <= resp.settling_time_5pct_s <= 0.25  # paper ssec:software: "within a maximum of 0.25 s"
    assert resp.overshoot_frac <= 0.10


@pytest.fixture(scope="module")
def ballistic_summary() -> dict:
    return ballistic(SimulatedArm()).summary()


def test_ballistic_peaks_on_the_measured_path(ballistic_summary: dict) -> None:
    """The bands that hold on the measured path (docs/calibration.md, Measured peaks), fig:highvelacc."""
    s = ballistic_summary
    assert 25000.0 <= s["joint_accel_peak_measured_degps2"][2] <= 31000.0  # paper ~28000 deg/s^2
    speed = s["joint_speed_peak_measured_degps"]
    assert speed[2] > speed[1]  # DoF3 faster than DoF2
    assert not s["hit_joint_limit"]


def test_ballistic_true_state_peaks_stay_near_the_paper(ballistic_summary: dict) -> None:
    """The looser bands of the true state at the physics rate (docs/calibration.md, Measured peaks)."""
    s = ballistic_summary
    assert 9.0 <= s["ee_speed_peak_mps"] <= 14.0
    assert 150.0 <= s["ee_accel_peak_mps2"] <= 250.0
    assert 1000.0 <= s["joint_speed_peak_degps"][2] <= 1600.0
    assert 20000.0 <= s["joint_accel_peak_degps2"][2] <= 36000.0


KNOWN_MISS = pytest.mark.xfail(
    strict=True,
    reason="known miss of the default arm on the measured path "
    "(docs/calibration.md, Recalibration attempts on the measured path)",
)


@KNOWN_MISS
def test_dof3_measured_speed_matches_the_paper(ballistic_summary: dict) -> None:
    assert 1300.0 <= ballistic_summary["joint_speed_peak_measured_degps"][2] <= 1500.0  # paper ~1400 deg/s


@KNOWN_MISS
def test_tool_measured_speed_matches_the_paper(ballistic_summary: dict) -> None:
    assert 11.0 <= ballistic_summary["ee_speed_peak_measured_mps"] <= 13.0  # paper ~12 m/s


@KNOWN_MISS
def test_tool_measured_acceleration_matches_the_paper(ballistic_summary: dict) -> None:
    assert 180.0 <= ballistic_summary["ee_accel_peak_measured_mps2"] <= 220.0  # paper ~200 m/s^2


def test_measured_path_reads_the_peaks_below_the_true_state(ballistic_summary: dict) -> None:
    """Differencing 100 Hz encoder samples smooths the peaks (docs/calibration.md, Measured peaks)."""
    s = ballistic_summary
    assert s["measured_sample_rate_hz"] == pytest.approx(100.0)
    assert s["joint_speed_peak_measured_degps"][2] < s["joint_speed_peak_degps"][2]
    assert s["joint_accel_peak_measured_degps2"][2] < s["joint_accel_peak_degps2"][2]
    assert s["ee_accel_peak_measured_mps2"] < s["ee_accel_peak_mps2"]


def test_no_pressure_pattern_reaches_the_hard_limits() -> None:
    """Passive safety (paper ssec:pam): 100 seeded random step-pressure sequences.

    Muscles switch between their limits at random times; the antagonists' pretension and
    stretch, not MuJoCo's limit constraint, must stop every joint before +-85 deg.
    """
    arm = SimulatedArm()
    worst = np.zeros(4)
    for seed in range(100):
        rng = np.random.default_rng(seed)
        arm.reset(seed=seed)
        p = np.where(rng.random(8) < 0.5, arm.p_min, arm.p_max)
        for _ in range(300):
            flip = rng.random(8) < 0.02
            p = np.where(flip, np.where(p == arm.p_min, arm.p_max, arm.p_min), p)
            arm.step(p)
            worst = np.maximum(worst, np.degrees(np.abs(arm.q_true)))
    print(f"largest |q| over 100 sequences: {worst.round(1).tolist()} deg")
    assert worst.max() < HARD_LIMIT_DEG - 1.0


def bang_bang_worst(
    arm: SimulatedArm, freq_hz: float, dofs: tuple[int, ...], anti: bool, duration_s: float
) -> np.ndarray:
    """(4,) largest |q| in deg while the pairs of ``dofs`` (0-based) are switched between their pressure
    limits as a square wave of ``freq_hz``; with ``anti`` every second DoF of ``dofs`` is in anti-phase.
    DoFs not in ``dofs`` stay at ``p_min`` on both muscles."""
    arm.reset(seed=0)
    worst = np.zeros(4)
    for i in range(round(duration_s / arm.dt)):
        up = int(2.0 * freq_hz * i * arm.dt) % 2 == 0
        p = arm.p_min.copy()
        for k, j in enumerate(dofs):
            m = 2 * j if up != (anti and k % 2 == 1) else 2 * j + 1
            p[m] = arm.p_max[m]
        arm.step(p)
        worst = np.maximum(worst, np.degrees(np.abs(arm.q_true)))
    return worst


ALL = (0, 1, 2, 3)


@pytest.mark.parametrize(
    ("freq_hz", "dofs", "anti"),
    [
        (0.7, ALL, False),
        (0.7, ALL, True),
        (0.7, (1, 2), False),  # the ballistic pattern (fig:highvelacc)
        (0.7, (1, 2), True),
        (2.2, (0, 2), False),  # DoF2's worst case (Passive safety): DoF2 itself not driven
        (8.0, (0, 1), False),  # DoF3's worst case (Passive safety): DoF3 itself not driven
        (12.0, ALL, False),
        (12.0, ALL, True),
    ],
)
def test_no_bang_bang_pattern_reaches_the_hard_limits(
    freq_hz: float, dofs: tuple[int, ...], anti: bool
) -> None:
    """Passive safety (paper ssec:pam, issue 19): bang-bang pressure patterns at 0.7-12 Hz.

    The sample is the worst cases of the full sweep (0.7-12 Hz at ten frequencies, every group of DoFs,
    in and anti-phase: docs/calibration.md, Passive safety) plus the slowest and fastest patterns of all
    four DoFs; 2.5 s each, in which the two resonant cases reach within 0.1 deg of their 8 s maximum.
    """
    worst = bang_bang_worst(SimulatedArm(), freq_hz, dofs, anti, duration_s=2.5)
    assert worst.max() < HARD_LIMIT_DEG - 1.0, worst.round(1).tolist()


def test_equal_pressures_hold_the_joint_near_neutral() -> None:
    arm = SimulatedArm()
    for dof in range(4):
        settled = np.degrees(equal_pressure_angles(arm, dof))
        assert np.abs(settled[1:]).max() < 6.0  # mid and high co-contraction, started at +-30 deg


def test_static_angle_rises_with_the_pressure_difference_and_shows_hysteresis() -> None:
    arm = SimulatedArm()
    for dof in range(4):
        s = sweep(arm, dof, branch_s=15.0)
        assert s.monotonic
        assert s.hysteresis_deg > 0.5
        assert np.degrees(s.q.max() - s.q.min()) > 90.0
