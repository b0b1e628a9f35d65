"""Reference trajectories: analytic derivatives, shapes, the hitting motion's speeds."""

import numpy as np
import pytest

from pamarm.control.params import ControlConfig
from pamarm.control.trajectories import (
    Reference,
    hitting,
    min_jerk,
    peak_rates_deg,
    sine,
    time_grid,
    truncated_ramp,
    via_points,
)

DT = 0.01
"""The paper's 100 Hz control period, s."""


def central_difference(x: np.ndarray, dt: float) -> np.ndarray:
    return (x[2:] - x[:-2]) / (2.0 * dt)


def test_time_grid_includes_both_ends():
    t = time_grid(5.0, DT)
    assert t.size == 501 and t[0] == 0.0 and t[-1] == pytest.approx(5.0)
    with pytest.raises(ValueError, match="multiple"):
        time_grid(5.005, DT)


def test_sine_values_and_derivatives():
    amp, off = np.array([0.5, 0.4, 0.3, 0.2]), np.array([0.0, 0.1, -0.1, 0.0])
    ref = sine(0.1, amp, off, 20.0, DT)
    assert ref.t.size == 2001 and ref.dt == pytest.approx(DT)
    np.testing.assert_allclose(ref.q[0], off)
    np.testing.assert_allclose(ref.q[-1], off, atol=1e-12)
    np.testing.assert_allclose(ref.q[250], off + amp, atol=1e-12)  # quarter period, 2.5 s
    np.testing.assert_allclose(ref.dq[0], amp * 2 * np.pi * 0.1)
    np.testing.assert_allclose(central_difference(ref.q, DT), ref.dq[1:-1], atol=1e-5)
    np.testing.assert_allclose(central_difference(ref.dq, DT), ref.ddq[1:-1], atol=1e-5)


def test_truncated_ramp_shape():
    amp = np.deg2rad([30.0, 25.0, 30.0])
    rect = np.deg2rad(20.0)
    ref = truncated_ramp(20.0, amp, 0.5, rect, DT)
    t = ref.t
    np.testing.assert_allclose(ref.q[0], [0.0, 0.0, 0.0, rect])
    np.testing.assert_allclose(ref.q[-1, :3], 0.0, atol=1e-9)
    # Plateaus at +-amplitude: the triangle crosses half its peak at 1/8 and 3/8 of the period.
    np.testing.assert_allclose(ref.q[(t > 2.5) & (t < 7.5), :3], np.tile(amp, (499, 1)))
    np.testing.assert_allclose(ref.q[(t > 12.5) & (t < 17.5), :3], np.tile(-amp, (499, 1)))
    assert np.all(np.abs(ref.q[:, :3]) <= amp + 1e-12)
    # DoF4 rectangle: +rect in the first half, -rect in the second.
    np.testing.assert_array_equal(ref.q[t < 10.0 - 1e-9, 3], rect)
    np.testing.assert_array_equal(ref.q[(t >= 10.0 - 1e-9) & (t < 20.0 - 1e-9), 3], -rect)
    np.testing.assert_array_equal(ref.dq[:, 3], 0.0)
    np.testing.assert_array_equal(ref.ddq, 0.0)
    # Ramp slope: amplitude / (truncation * period / 4).
    np.testing.assert_allclose(ref.dq[100, :3], amp / (0.5 * 5.0))
    np.testing.assert_allclose(ref.dq[1000, :3], -amp / (0.5 * 5.0))


def test_truncated_ramp_derivative_matches_finite_differences_away_from_corners():
    ref = truncated_ramp(20.0, np.deg2rad([30.0, 25.0, 30.0]), 0.5, np.deg2rad(20.0), DT)
    fd = central_difference(ref.q[:, :3], DT)
    corners = np.array([2.5, 7.5, 12.5, 17.5])
    smooth = np.min(np.abs(ref.t[1:-1, None] - corners), axis=1) > 1.5 * DT
    np.testing.assert_allclose(fd[smooth], ref.dq[1:-1][smooth, :3], atol=1e-9)


def test_fast_ramp_is_the_slow_one_twice_as_fast():
    amp, rect = np.deg2rad([30.0, 25.0, 30.0]), np.deg2rad(20.0)
    slow, fast = truncated_ramp(20.0, amp, 0.5, rect, DT), truncated_ramp(10.0, amp, 0.5, rect, DT)
    np.testing.assert_allclose(fast.q, slow.q[::2], atol=1e-12)
    np.testing.assert_allclose(fast.dq, 2.0 * slow.dq[::2], atol=1e-12)


def test_truncated_ramp_is_validated():
    with pytest.raises(ValueError, match="truncation"):
        truncated_ramp(10.0, np.zeros(3), 0.0, 0.1, DT)
    with pytest.raises(ValueError, match="DoF1-3"):
        truncated_ramp(10.0, np.zeros(4), 0.5, 0.1, DT)


def test_min_jerk_endpoints_and_peaks():
    s, ds, dds = min_jerk(np.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0])
    np.testing.assert_allclose(ds, [0.0, 1.875, 0.0])
    np.testing.assert_allclose(dds, [0.0, 0.0, 0.0])
    tau = 0.5 - np.sqrt(3.0) / 6.0
    assert min_jerk(np.array([tau]))[2][0] == pytest.approx(10.0 / np.sqrt(3.0))


def test_via_points_pass_through_and_have_exact_derivatives():
    times = np.array([0.0, 0.5, 1.2, 2.0])
    poses = np.array(
        [[0.0, 0.1, 0.0, 0.0], [0.3, 0.1, -0.2, 0.5], [0.3, -0.4, 0.2, 0.5], [0.0, 0.0, 0.0, 0.0]]
    )
    ref = via_points(times, poses, DT)
    for tk, pose in zip(times, poses, strict=True):
        k = round(tk / DT)
        np.testing.assert_allclose(ref.q[k], pose, atol=1e-12)
        np.testing.assert_allclose(ref.dq[k], 0.0, atol=1e-12)
    # Exact analytic derivatives: the central-difference error vanishes with dt, like dt^2 for the
    # velocity and like dt for the acceleration (min-jerk's jerk steps at the via points).
    fine = via_points(times, poses, dt=DT / 10)
    for x, dx, fine_x, fine_dx, ratio in (
        (ref.q, ref.dq, fine.q, fine.dq, 50.0),
        (ref.dq, ref.ddq, fine.dq, fine.ddq, 8.0),
    ):
        coarse_err = np.abs(central_difference(x, DT) - dx[1:-1]).max()
        fine_err = np.abs(central_difference(fine_x, DT / 10) - fine_dx[1:-1]).max()
        assert fine_err < coarse_err / ratio
        assert coarse_err < 0.05 * np.abs(dx).max()
    with pytest.raises(ValueError, match="strictly increasing"):
        via_points(np.array([0.0, 1.0, 1.0]), np.zeros((3, 4)), DT)


def test_hitting_trajectory_from_config():
    ref = ControlConfig().hitting.reference(DT)
    t = ref.t
    assert ref.t.size == 501 and ref.duration == pytest.approx(5.0)
    np.testing.assert_array_equal(ref.q[t <= 1.0], 0.0)
    np.testing.assert_allclose(ref.q[-1], 0.0, atol=1e-12)
    np.testing.assert_allclose(ref.q[300], np.deg2rad([-20.0, -30.0, -40.0, -30.0]), atol=1e-12)
    np.testing.assert_allclose(ref.q[350], np.deg2rad([20.0, 40.0, 50.0, 30.0]), atol=1e-12)
    assert np.all(np.abs(np.rad2deg(ref.q)) <= 60.0)
    peak_dq, peak_ddq = peak_rates_deg(ref)
    assert peak_dq[1] >= 400.0 and peak_dq[2] >= 400.0
    assert np.all(peak_dq > 100.0)  # all four DoFs move fast
    np.testing.assert_allclose(peak_dq, 1.875 * np.array([40.0, 70.0, 90.0, 60.0]) / 0.3)
    # Peak acceleration 10/sqrt(3) * delta / T^2, sampled at 100 Hz (within 1 %).
    np.testing.assert_allclose(
        peak_ddq, 10.0 / np.sqrt(3.0) * np.array([40.0, 70.0, 90.0, 60.0]) / 0.09, rtol=0.01
    )
    # The fastest motion lies within the hit phase, 3-4 s.
    hit = (t >= 3.0) & (t <= 4.0)
    np.testing.assert_allclose(np.rad2deg(np.abs(ref.dq[hit]).max(axis=0)), peak_dq)
    np.testing.assert_allclose(central_difference(ref.q, DT), ref.dq[1:-1], atol=0.05)


def test_hitting_without_holds():
    ref = hitting(np.full(4, -0.2), np.full(4, 0.3), 1.0, 2.0, 2.0, 0.5, 2.5, 1.0, 3.5, DT)
    np.testing.assert_allclose(ref.q[200], -0.2)
    np.testing.assert_allclose(ref.q[250], 0.3)
    np.testing.assert_allclose(ref.q[-1], 0.0, atol=1e-12)


def test_reference_is_validated():
    t = np.arange(3) * DT
    with pytest.raises(ValueError, match=r"dq must have shape \(3, 4\)"):
        Reference(t=t, q=np.zeros((3, 4)), dq=np.zeros((3, 3)), ddq=np.zeros((3, 4)))
    with pytest.raises(ValueError, match="finite"):
        Reference(t=t, q=np.full((3, 4), np.nan), dq=np.zeros((3, 4)), ddq=np.zeros((3, 4)))


@pytest.mark.parametrize("dt", [0.0, -0.01, float("nan"), float("inf")])
def test_a_bad_period_is_refused_naming_it(dt):
    with pytest.raises(ValueError, match="dt must be a finite sample period > 0 s"):
        sine(0.1, np.zeros(4), np.zeros(4), 1.0, dt)


def test_references_follow_the_given_period():
    cfg = ControlConfig()
    for dt in (0.005, 0.01, 0.02):
        assert cfg.hitting.reference(dt).dt == pytest.approx(dt)
        assert all(ref.dt == pytest.approx(dt) for ref in cfg.slow_tracking.references(dt).values())
