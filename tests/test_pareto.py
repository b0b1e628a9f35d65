"""Pareto front (eq:pareto) and the p0 band near it (fig:pareto), on hand-made point sets."""

import numpy as np
import pytest

from pamarm.learning.pareto import dominates, front_gap, near_front_mask, p0_band, pareto_front, pareto_mask

# A staircase front (1, 5), (2, 3), (4, 1) and points behind it.
POINTS = np.array(
    [
        [1.0, 5.0],  # front
        [2.0, 3.0],  # front
        [4.0, 1.0],  # front
        [2.0, 5.0],  # dominated by (1, 5) and (2, 3)
        [3.0, 3.0],  # dominated by (2, 3)
        [5.0, 6.0],  # dominated by all
        [4.0, 2.0],  # dominated by (4, 1) (equal in L_pos, worse in L_vel)
    ]
)


def test_dominates_follows_eq_pareto() -> None:
    assert dominates([1.0, 1.0], [1.0, 2.0])
    assert dominates([0.0, 0.0], [1.0, 1.0])
    assert not dominates([1.0, 2.0], [1.0, 2.0])  # equal: not strictly better anywhere
    assert not dominates([1.0, 3.0], [2.0, 2.0])  # a trade-off
    assert not dominates([2.0, 2.0], [1.0, 2.0])


def test_pareto_mask_of_a_staircase() -> None:
    assert pareto_mask(POINTS).tolist() == [True, True, True, False, False, False, False]


def test_pareto_front_is_sorted_by_the_first_objective() -> None:
    np.testing.assert_array_equal(pareto_front(POINTS[::-1]), [[1.0, 5.0], [2.0, 3.0], [4.0, 1.0]])


def test_equal_points_do_not_dominate_each_other() -> None:
    pts = np.array([[1.0, 2.0], [1.0, 2.0], [2.0, 1.0], [3.0, 3.0], [3.0, 3.0]])
    assert pareto_mask(pts).tolist() == [True, True, True, False, False]
    assert len(pareto_front(pts)) == 3


def test_single_point_and_identical_points_are_all_on_the_front() -> None:
    assert pareto_mask(np.array([[3.0, 4.0]])).tolist() == [True]
    assert pareto_mask(np.ones((4, 2))).all()
    assert pareto_mask(np.empty((0, 2))).shape == (0,)


def test_three_objectives() -> None:
    pts = np.array([[1.0, 2.0, 3.0], [2.0, 1.0, 3.0], [1.0, 2.0, 4.0], [3.0, 3.0, 0.5]])
    assert pareto_mask(pts).tolist() == [True, True, False, True]


def test_inputs_are_validated() -> None:
    with pytest.raises(ValueError, match=r"shape \(N, M\)"):
        pareto_mask(np.array([1.0, 2.0]))
    with pytest.raises(ValueError, match="finite; row 1"):
        pareto_mask(np.array([[1.0, 2.0], [np.nan, 1.0]]))


def test_front_gap_is_the_multiplicative_epsilon_to_the_front() -> None:
    front = pareto_front(POINTS)
    gap = front_gap(POINTS, front)
    # (2, 5) vs (1, 5): max(1, 0) = 1; vs (2, 3): max(0, 2/3) = 2/3 -> 2/3.
    # (3, 3) vs (2, 3): 0.5. (5, 6) vs (2, 3): max(1.5, 1) = 1.5 (the others are worse: 4 and 5).
    # (4, 2) vs (4, 1): 1; vs (2, 3): max(1, -1/3) = 1 -> 1.
    np.testing.assert_allclose(gap, [0.0, 0.0, 0.0, 2.0 / 3.0, 0.5, 1.5, 1.0])
    assert near_front_mask(POINTS, 0.5).tolist() == [True, True, True, False, True, False, False]
    with pytest.raises(ValueError, match="objectives > 0"):
        front_gap(np.array([[0.0, 1.0]]), np.array([[1.0, 1.0]]))
    with pytest.raises(ValueError, match="rel_tol must be"):
        near_front_mask(POINTS, -0.1)


def test_p0_band_over_points_near_the_front() -> None:
    p0 = np.array([0.9, 0.95, 1.0, 0.1, 0.92, 0.2, 0.3])
    # Within 0.5 of the front: rows 0, 1, 2, 4 -> p0 0.9, 0.95, 1.0, 0.92.
    assert p0_band(POINTS, p0, rel_tol=0.5, quantiles=(0.0, 1.0)) == (0.9, 1.0)
    lo, hi = p0_band(POINTS, p0, rel_tol=0.5)
    np.testing.assert_allclose([lo, hi], np.quantile([0.9, 0.95, 1.0, 0.92], [0.1, 0.9]))
    # Only the front itself at tolerance 0.
    assert p0_band(POINTS, p0, rel_tol=0.0, quantiles=(0.0, 1.0)) == (0.9, 1.0)
    # Everything at a large tolerance.
    assert p0_band(POINTS, p0, rel_tol=10.0, quantiles=(0.0, 1.0)) == (0.1, 1.0)


def test_p0_band_validates_its_arguments() -> None:
    with pytest.raises(ValueError, match=r"p0 must have shape \(7,\)"):
        p0_band(POINTS, np.zeros(3), 0.1)
    with pytest.raises(ValueError, match="quantiles"):
        p0_band(POINTS, np.zeros(7), 0.1, quantiles=(0.9, 0.1))
    with pytest.raises(ValueError, match="at least one point"):
        p0_band(np.empty((0, 2)), np.zeros(0), 0.1)
