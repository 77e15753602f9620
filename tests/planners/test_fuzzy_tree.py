"""The fuzzy decision tree of seed 001 as a unit: sets, the fuzzy test, Fig. 5, centroid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planners.fuzzy_tree import (
    CRISP,
    LEAF_X,
    LEAF_Y,
    NEGATIVE,
    POSITIVE,
    ZERO,
    TreeShape,
    centroid,
    decide,
    defuzzify,
    input_memberships,
    leaf_degrees,
    less,
    output_memberships,
    steering_angle,
)

DEFAULT = TreeShape()


def fig5(a: list[float]) -> int:
    """Fig. 5 as printed (crisp), returning the leaf: 0 left, 1 45° left, 2 front, 3 45° right
    (the repaired branch), 4 right."""
    a1, a2, a3, a4, a5 = a
    if a1 < a2 and a1 < a3 and a1 < a4 and a1 < a5:
        return 0
    if a2 < a3 and a2 < a4 and a2 < a5:
        return 1
    if a3 < a4 and a3 < a5:
        return 2
    if a4 < a5:
        return 3
    return 4


TABLE = [
    # (A1..A5) and the leaf Fig. 5 picks
    ([10, 50, 20, 30, 40], 0),
    ([100, 50, 200, 30, 40], 3),
    ([100, 50, 60, 70, 80], 1),
    ([100, 90, 20, 30, 40], 2),
    ([100, 90, 80, 70, 60], 4),
    ([300, 300, 300, 300, 300], 4),  # all ties: every test false, the else branch
    ([50, 50, 60, 70, 80], 1),  # A1 = A2 is not A1 < A2
    ([60, 40, 40, 70, 80], 2),  # A2 = A3: falls to the front test
    ([60, 70, 40, 40, 80], 3),  # A3 = A4: falls to the 45°-right test
    ([60, 70, 80, 40, 40], 4),  # A4 = A5: falls to the else branch
    ([89, 90, 91, 209, 210], 0),  # across the input breakpoints
    ([300, 299.5, 300, 300, 300], 1),
]


@pytest.mark.parametrize(("a", "leaf"), TABLE)
def test_crisp_limit_is_fig5(a: list[float], leaf: int) -> None:
    assert fig5(a) == leaf  # the table itself is Fig. 5
    w = leaf_degrees(np.array(a, dtype=float), CRISP)
    assert np.array_equal(w, np.eye(5)[leaf])


def test_crisp_limit_matches_fig5_on_random_inputs() -> None:
    rng = np.random.default_rng(5)
    # Coarse values so ties are frequent, and values straddling the breakpoints.
    inputs = np.concatenate(
        [rng.integers(0, 7, (300, 5)) * 50.0, rng.uniform(0, 300, (300, 5))], axis=0
    )
    for a in inputs:
        w = leaf_degrees(a, CRISP)
        assert np.array_equal(w, np.eye(5)[fig5(list(a))]), a


@pytest.mark.parametrize(("a", "leaf"), TABLE)
def test_crisp_direction_points_at_the_chosen_look(a: list[float], leaf: int) -> None:
    x, y = decide(np.array(a, dtype=float), CRISP)
    look_angle = (2 - leaf) * math.pi / 4  # left +90°, ..., right −90°
    assert steering_angle(x, y) == pytest.approx(look_angle, abs=1e-12)


def test_repaired_branch_is_45_degrees_right() -> None:
    assert (LEAF_X[3], LEAF_Y[3]) == (POSITIVE, POSITIVE)
    assert [(LEAF_X[k], LEAF_Y[k]) for k in (0, 1, 2, 4)] == [
        (NEGATIVE, ZERO),
        (NEGATIVE, POSITIVE),
        (ZERO, POSITIVE),
        (POSITIVE, ZERO),
    ]


@pytest.mark.parametrize(
    ("v", "expected"),
    [
        (0.0, (1, 0, 0)),
        (60.0, (1, 0, 0)),  # start of the S|M overlap (90 − 30)
        (75.0, (0.75, 0.25, 0)),
        (90.0, (0.5, 0.5, 0)),  # the printed breakpoint
        (120.0, (0, 1, 0)),
        (180.0, (0, 1, 0)),
        (210.0, (0, 0.5, 0.5)),
        (240.0, (0, 0, 1)),
        (300.0, (0, 0, 1)),
        (1e12, (0, 0, 1)),  # a wall look
    ],
)
def test_input_sets_at_breakpoints(v: float, expected: tuple[float, float, float]) -> None:
    assert input_memberships(v, DEFAULT) == pytest.approx(expected, abs=1e-12)


def test_crisp_input_sets_give_the_breakpoint_to_the_upper_set() -> None:
    assert input_memberships(89.999, CRISP) == (1.0, 0.0, 0.0)
    assert input_memberships(90.0, CRISP) == (0.0, 1.0, 0.0)
    assert input_memberships(210.0, CRISP) == (0.0, 0.0, 1.0)


@pytest.mark.parametrize(
    ("u", "expected"),
    [
        (-1.0, (1, 0, 0)),
        (-0.5, (1, 0, 0)),
        (-0.45, (0.75, 0.25, 0)),
        (-0.4, (0.5, 0.5, 0)),
        (-0.3, (0, 1, 0)),
        (0.0, (0, 1, 0)),
        (0.4, (0, 0.5, 0.5)),
        (0.5, (0, 0, 1)),
        (1.0, (0, 0, 1)),
    ],
)
def test_output_sets_at_breakpoints(u: float, expected: tuple[float, float, float]) -> None:
    assert output_memberships(u, DEFAULT) == pytest.approx(expected, abs=1e-12)


def test_sets_are_partitions_of_unity() -> None:
    for v in np.linspace(-10, 310, 321):
        assert sum(input_memberships(v, DEFAULT)) == pytest.approx(1.0, abs=1e-12)
    for u in np.linspace(-1, 1, 201):
        assert sum(output_memberships(u, DEFAULT)) == pytest.approx(1.0, abs=1e-12)


def test_fuzzy_less() -> None:
    # Same set (both Small): the logistic of the difference, σ(0) = ½ for a tie.
    assert less(10.0, 10.0, DEFAULT) == pytest.approx(0.5)
    assert less(10.0, 12.0, DEFAULT) == pytest.approx(1 / (1 + math.exp(-2.0)))
    # Different sets for sure: the label order decides, whatever s is.
    assert less(20.0, 150.0, DEFAULT) == 1.0
    assert less(150.0, 20.0, DEFAULT) == 0.0
    # In the overlap: P(S<M) + P(same)·σ, by hand: μ(80) = (2/3, 1/3), μ(100) = (1/3, 2/3).
    sigma = 1 / (1 + math.exp(-20.0))
    assert less(80.0, 100.0, DEFAULT) == pytest.approx(4 / 9 + 4 / 9 * sigma)
    rng = np.random.default_rng(2)
    for ai, aj in rng.uniform(0, 300, (200, 2)):
        assert less(ai, aj, DEFAULT) + less(aj, ai, DEFAULT) == pytest.approx(1.0)


def test_leaf_degrees_are_products_along_branches() -> None:
    a = np.array([100.0, 50.0, 20.0, 30.0, 40.0])
    w = leaf_degrees(a, DEFAULT)
    c = [np.prod([less(a[k], a[j], DEFAULT) for j in range(k + 1, 5)]) for k in range(4)]
    expected = [c[0], (1 - c[0]) * c[1], (1 - c[0]) * (1 - c[1]) * c[2]]
    expected.append((1 - c[0]) * (1 - c[1]) * (1 - c[2]) * c[3])
    expected.append(1 - sum(expected))
    assert w == pytest.approx(expected, abs=1e-15)
    rng = np.random.default_rng(3)
    for a in rng.uniform(0, 300, (100, 5)):
        assert leaf_degrees(a, DEFAULT).sum() == pytest.approx(1.0)


def test_centroid_exact_values() -> None:
    # Negative alone: 1 on [−1, −0.5], ramp to 0 at −0.3. Area 0.6, moment −0.4183…
    assert centroid(1.0, 0.0, 0.0, DEFAULT) == pytest.approx(-0.418333333333 / 0.6)
    assert centroid(0.0, 0.0, 1.0, DEFAULT) == pytest.approx(0.418333333333 / 0.6)
    assert centroid(0.0, 1.0, 0.0, DEFAULT) == pytest.approx(0.0, abs=1e-12)
    crisp_out = TreeShape(output_shoulder=0.0)
    # Half of Negative and half of Zero, crisp: uniform 0.5 on [−1, 0.4].
    assert centroid(0.5, 0.5, 0.0, crisp_out) == pytest.approx(-0.3)
    # Clipped: Negative at 0.5 and Positive at 1 (crisp): areas 0.3 and 0.6.
    assert centroid(0.5, 0.0, 1.0, crisp_out) == pytest.approx(
        (0.5 * -0.7 * 0.6 + 1.0 * 0.7 * 0.6) / (0.5 * 0.6 + 0.6)
    )


@pytest.mark.parametrize(
    "shape", [DEFAULT, TreeShape(output_zero=0.5, output_shoulder=0.3), TreeShape(output_zero=0.2)]
)
def test_centroid_matches_fine_sampling(shape: TreeShape) -> None:
    u = np.linspace(-1, 1, 8001)
    sets = np.array([output_memberships(x, shape) for x in u])
    rng = np.random.default_rng(4)
    for c in [*rng.uniform(0, 1, (20, 3)), (1.0, 0.0, 0.0), (0.2, 0.9, 0.0), (0.0, 0.3, 0.3)]:
        mu = np.max(np.minimum(sets, c), axis=1)
        approx = float((u * mu).sum() / mu.sum())
        assert centroid(*c, shape) == pytest.approx(approx, abs=2e-4)


def test_defuzzify_symmetry_and_soft_blend() -> None:
    # Mirror inputs → mirrored direction.
    a = np.array([120.0, 80.0, 95.0, 85.0, 130.0])
    x, y = decide(a, DEFAULT)
    xm, ym = decide(a[::-1].copy(), DEFAULT)
    assert y > 0
    # Mirroring is exact only up to Fig. 5's order of tests; the blend still leans the same.
    assert x < 0 < xm
    # Nearly tied 45° looks: the direction lies between them, closer to the smaller one.
    w = leaf_degrees(np.array([200.0, 50.0, 300.0, 50.5, 200.0]), DEFAULT)
    assert w[1] > w[3] > 0.1
    x, y = defuzzify(w, DEFAULT)
    assert 0 < steering_angle(x, y) < math.pi / 4
