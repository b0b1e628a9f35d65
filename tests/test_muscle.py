"""Muscle force against the Tondu & Lopez formula and a measured Festo force map (docs/calibration.md)."""

import math

import numpy as np
import pytest

from pamarm.robot.muscle import BAR, force
from pamarm.robot.pneumatics import iso6358_mass_flow, volume_ratio, volume_ratio_slope

FIT = dict(r0=0.010, alpha0_deg=25.2, k=0.77, p_threshold_bar=0.5, k_elastic=2800.0)

# Measured map of a 20 mm, 0.296 m Festo muscle: force in N.
MAP_P_KPA = np.array([312.5, 600.0])
MAP_EPS = np.array([0.0, 0.047, 0.098, 0.155, 0.199])
MAP_F = np.array([[709, 380, 221, 81, 0], [1460, 1004, 715, 444, 188]], dtype=float)


def test_force_matches_the_formula() -> None:
    p, eps = 2.3, 0.07
    a0 = math.radians(FIT["alpha0_deg"])
    a, b = 3 / math.tan(a0) ** 2, 1 / math.sin(a0) ** 2
    expected = math.pi * 0.01**2 * (p - 0.5) * BAR * (a * (1 - 0.77 * eps) ** 2 - b) - 2800 * eps
    assert force(p, eps, **FIT) == pytest.approx(expected, rel=1e-12)


def test_pure_tondu_lopez_gives_1200_newton_at_6_bar() -> None:
    f = force(6.0, 0.0, r0=0.010, alpha0_deg=27.5, k=1.40, p_threshold_bar=0.0, k_elastic=0.0)
    assert f == pytest.approx(1200, rel=0.05)


def test_fit_reproduces_the_measured_map() -> None:
    p, eps = np.meshgrid(MAP_P_KPA / 100.0, MAP_EPS, indexing="ij")
    model = force(p, eps, **FIT)
    err = model - MAP_F
    rmse = float(np.sqrt(np.mean(err**2)))
    # Measured here: RMSE 55 N, worst 86 N (the published fit quoted 37 N; the gap is the
    # 15.5 % point at 3.1 bar, where the fit predicts slack and the muscle still pulls 81 N).
    assert rmse <= 60.0, f"RMSE {rmse:.1f} N against the measured map"
    assert np.abs(err).max() <= 90.0


def test_muscles_only_pull_and_need_threshold_pressure() -> None:
    assert force(0.4, 0.0, **FIT) == 0.0  # below the threshold pressure
    assert force(3.0, 0.3, **FIT, stroke_max=0.25) == 0.0  # past the stroke limit
    assert force(1.0, 0.15, **FIT) == 0.0  # cannot contract that far at 1 bar: slack
    assert np.all(force(np.linspace(0, 3, 31), 0.05, **FIT) >= 0.0)


def test_force_grows_with_pressure_and_falls_with_contraction() -> None:
    assert np.all(np.diff(force(np.linspace(1.3, 3, 20), 0.05, **FIT)) > 0)
    assert np.all(np.diff(force(2.5, np.linspace(0, 0.12, 20), **FIT)) < 0)


def test_braid_lock_resists_stretch() -> None:
    soft = force(1.0, -0.02, **FIT)
    locked = force(1.0, -0.02, **FIT, k_extension=3.8e4)
    assert locked == pytest.approx(soft + 3.8e4 * 0.02)


def test_volume_roughly_doubles_by_18_percent_contraction() -> None:
    c0 = math.cos(math.radians(25.2))
    assert volume_ratio(0.0, c0) == pytest.approx(1.0)
    assert 1.7 < volume_ratio(0.18, c0) < 2.2
    h = 1e-6
    numeric = (volume_ratio(0.1 + h, c0) - volume_ratio(0.1 - h, c0)) / (2 * h)
    assert volume_ratio_slope(0.1, c0) == pytest.approx(numeric, rel=1e-6)


def test_iso6358_flow_is_choked_below_the_critical_ratio() -> None:
    c, b, p_up = 1e-8, 0.3, 7e5
    choked = iso6358_mass_flow(c, b, p_up, 1e5)
    assert choked == pytest.approx(c * 1.185 * p_up)
    assert iso6358_mass_flow(c, b, p_up, 0.2 * p_up) == pytest.approx(choked)
    assert 0 < iso6358_mass_flow(c, b, p_up, 0.8 * p_up) < choked
    assert iso6358_mass_flow(c, b, p_up, p_up) == 0.0
