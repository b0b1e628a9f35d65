"""Co-contraction maps eq:dp (symmetric) and eq:dpcorr (adapted): fig:deltap's properties."""

import numpy as np
import pytest

from pamarm.control.cocontraction import adapted, authority, symmetric

P_MIN = np.array([0.3, 0.5, 0.4, 0.6, 0.3, 0.5, 0.2, 0.4])
P_MAX = np.full(8, 3.0)
U = np.array([0.2, -0.3, 0.0, 2.0])
P0 = np.array([0.0, 0.5, 0.3, 0.9])
MAPS = [symmetric, adapted]


def pair(p: np.ndarray, dof: int) -> tuple[float, float]:
    return float(p[2 * dof]), float(p[2 * dof + 1])


def sweep(cmap, u: np.ndarray, p0: float) -> np.ndarray:
    """(len(u), 8) pressures for the same u and p0 on every DoF."""
    return np.array([cmap(np.full(4, x), np.full(4, p0), P_MIN, P_MAX) for x in u])


def test_symmetric_hand_computed():
    p = symmetric(U, P0, P_MIN, P_MAX)
    expected = [0.84, 0.5, 0.92, 2.52, 1.11, 1.25, 3.0, 0.4]
    np.testing.assert_allclose(p, expected, rtol=0, atol=1e-12)


def test_adapted_hand_computed():
    p = adapted(U, P0, P_MIN, P_MAX)
    expected = [0.3, 0.5, 1.31, 2.16, 1.11, 1.25, 3.0, 2.48]
    np.testing.assert_allclose(p, expected, rtol=0, atol=1e-12)


def test_authority():
    np.testing.assert_allclose(authority(np.array([0.0, 0.25, 0.5, 0.8, 1.0])), [0.0, 0.25, 0.5, 0.2, 0.0])


@pytest.mark.parametrize("cmap", MAPS)
def test_agonist_rises_antagonist_falls_with_u(cmap):
    p = sweep(cmap, np.linspace(-1.5, 1.5, 61), 0.4)
    assert np.all(np.diff(p[:, 0::2], axis=0) >= 0.0)
    assert np.all(np.diff(p[:, 1::2], axis=0) <= 0.0)


@pytest.mark.parametrize("p0", [0.05, 0.2, 0.5, 0.7, 0.95])
def test_adapted_effective_range_is_unit_for_every_p0(p0):
    u = np.linspace(-1.0, 1.0, 41)
    p = sweep(adapted, u, p0)
    # Strictly monotonic inside [-1, 1] ...
    assert np.all(np.diff(p[:, 0::2], axis=0) > 0.0)
    assert np.all(np.diff(p[:, 1::2], axis=0) < 0.0)
    # ... and constant outside it.
    np.testing.assert_array_equal(sweep(adapted, np.array([1.0, 1.3, 50.0]), p0), np.tile(p[-1], (3, 1)))
    np.testing.assert_array_equal(sweep(adapted, np.array([-1.0, -1.3, -50.0]), p0), np.tile(p[0], (3, 1)))


@pytest.mark.parametrize(("p0", "u_max"), [(0.0, 1.0), (0.25, 0.75), (0.5, 0.5), (0.8, 0.8), (1.0, 1.0)])
def test_symmetric_effective_range_depends_on_p0(p0, u_max):
    """Under eq:dp at least one pressure changes exactly for |u| < max(p0, 1 - p0) (sfig:deltap)."""
    inside = sweep(symmetric, np.array([-0.999 * u_max, 0.999 * u_max]), p0)
    edge = sweep(symmetric, np.array([-u_max, u_max]), p0)
    outside = sweep(symmetric, np.array([-u_max - 0.3, u_max + 0.3]), p0)
    np.testing.assert_allclose(outside, edge, atol=1e-12)
    assert np.all(np.abs(inside - edge).max(axis=1) > 0.0)


@pytest.mark.parametrize("cmap", MAPS)
@pytest.mark.parametrize("u", [-0.8, -0.2, 0.0, 0.3, 0.9])
def test_pressure_sum_rises_with_p0(cmap, u):
    p0 = np.linspace(0.0, 1.0, 21)
    sums = np.array([cmap(np.full(4, u), np.full(4, x), P_MIN, P_MAX) for x in p0])
    pair_sums = sums[:, 0::2] + sums[:, 1::2]
    assert np.all(np.diff(pair_sums, axis=0) >= -1e-12)
    assert np.all(pair_sums[-1] > pair_sums[0])


def test_adapted_sum_strictly_rises_at_zero_u():
    sums = sweep(adapted, np.array([0.0]), 0.0)[0], sweep(adapted, np.array([0.0]), 0.6)[0]
    assert np.all(sums[1][0::2] + sums[1][1::2] > sums[0][0::2] + sums[0][1::2])


@pytest.mark.parametrize("cmap", MAPS)
@pytest.mark.parametrize("u", [1e12, -1e12, 1e300, -1e300])
def test_bounds_hold_for_huge_u(cmap, u):
    for p0 in (0.0, 0.3, 0.5, 1.0):
        p = cmap(np.full(4, u), np.full(4, p0), P_MIN, P_MAX)
        assert np.all(p >= P_MIN) and np.all(p <= P_MAX)


@pytest.mark.parametrize("cmap", MAPS)
def test_bounds_hold_for_random_inputs(cmap):
    rng = np.random.default_rng(0)
    for _ in range(200):
        p = cmap(rng.normal(0.0, 5.0, 4), rng.uniform(0.0, 1.0, 4), P_MIN, P_MAX)
        assert np.all(p >= P_MIN) and np.all(p <= P_MAX)


def test_p0_zero_under_adapted_has_no_authority_but_symmetric_has():
    for u in (-1.0, 0.5, 1.0):
        np.testing.assert_array_equal(adapted(np.full(4, u), np.zeros(4), P_MIN, P_MAX), P_MIN)
    p = symmetric(np.full(4, 0.5), np.zeros(4), P_MIN, P_MAX)
    assert np.all(p[0::2] > P_MIN[0::2])
    np.testing.assert_array_equal(p[1::2], P_MIN[1::2])


@pytest.mark.parametrize("cmap", MAPS)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_u_is_refused_naming_the_dof(cmap, bad):
    u = np.array([0.0, 0.0, bad, 0.0])
    with pytest.raises(ValueError, match=r"u must be finite; DoF3 got"):
        cmap(u, np.full(4, 0.5), P_MIN, P_MAX)


@pytest.mark.parametrize("cmap", MAPS)
@pytest.mark.parametrize("bad", [-0.1, 1.1, np.nan])
def test_p0_outside_unit_interval_is_refused_naming_the_dof(cmap, bad):
    p0 = np.array([0.5, bad, 0.5, 0.5])
    with pytest.raises(ValueError, match=r"p0 .* DoF2 got"):
        cmap(np.zeros(4), p0, P_MIN, P_MAX)


@pytest.mark.parametrize("cmap", MAPS)
def test_wrong_shapes_and_limits_are_refused(cmap):
    with pytest.raises(ValueError, match="shape"):
        cmap(np.zeros(3), np.full(4, 0.5), P_MIN, P_MAX)
    with pytest.raises(ValueError, match="p_min <= p_max"):
        cmap(np.zeros(4), np.full(4, 0.5), P_MAX, P_MIN)
