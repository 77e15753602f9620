"""The fuzzy decision tree of seed 001 (Iswanto et al., Fig. 3-5): fuzzify, tree, aggregate,
defuzzify – five environment-matrix values in, a steering direction out.

Iswanto, Wahyunggoro, Cahyadi, "Path Planning Based on Fuzzy Decision Trees and Potential
Field", IJECE 6(1), 2016 (``shared/seeds/001_d48d1542b73ab44c.txt``). Repairs (ALGORITHMS.md §5):
- Fig. 5's fourth branch ("45° right") prints ``x = Positive, y = Negative``; it is
  ``y = Positive`` (a negative y would point backwards, outside the five looks).
- Fig. 4 gives only the ranges of the sets; here they are trapezoids whose neighbours overlap
  linearly over ``±shoulder`` around each printed breakpoint (a Ruspini partition: degrees sum
  to 1). With ``shoulder = 0`` a breakpoint belongs to the upper set.
- Fig. 5 tests ``A_i < A_j`` crisply and never uses the input sets; here the test is a fuzzy
  degree that uses both: P(label_i < label_j) + P(label_i = label_j)·σ((A_j − A_i)/s), the
  memberships read as a distribution over the ordered labels S < M < B and σ the logistic.
  With ``s = 0`` and ``shoulder = 0`` it is exactly the crisp test, so the tree is Fig. 5.

Inputs ``a[0..4]`` are A1..A5 (left, 45° left, front, 45° right, right). Leaf k fires with
the product along its branch: ``w_k = c_k · Π_{i<k} (1 − c_i)`` with ``c_k`` the degree of
branch k's conjunction (product t-norm); the degrees sum to 1. Outputs are agent-frame
``x`` (right positive) and ``y`` (forward positive) over [−1, 1] with sets Negative, Zero,
Positive (boundaries ``±output_zero``); Mamdani aggregation (max of leaf-clipped sets) and the
exact centroid over [−1, 1]. Every function is numba-compiled and pure.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

NEGATIVE, ZERO, POSITIVE = 0, 1, 2
# Consequents of Fig. 5's five leaves (the fourth repaired): left, 45° left, front, 45° right,
# right.
LEAF_X = (NEGATIVE, NEGATIVE, ZERO, POSITIVE, POSITIVE)
LEAF_Y = (ZERO, POSITIVE, POSITIVE, POSITIVE, ZERO)


class TreeShape(NamedTuple):
    """Breakpoints and softness of the tree (all floats, so numba takes it as one argument)."""

    small_medium: float = 90.0  # S|M breakpoint of the input universe [0, cap]
    medium_big: float = 210.0  # M|B breakpoint
    input_shoulder: float = 30.0  # half-width of the linear overlap at each input breakpoint
    output_zero: float = 0.4  # Negative|Zero and Zero|Positive breakpoints at ∓output_zero
    output_shoulder: float = 0.1  # half-width of the output overlaps
    softness: float = 1.0  # s of the logistic comparison, in environment-matrix units


CRISP = TreeShape(input_shoulder=0.0, softness=0.0)  # the crisp limit: exactly Fig. 5


@njit(cache=True)
def rise(v: float, breakpoint: float, shoulder: float) -> float:
    """0 well below ``breakpoint``, 1 well above, linear over ``breakpoint ± shoulder``."""
    if shoulder <= 0.0:
        return 1.0 if v >= breakpoint else 0.0
    t = (v - (breakpoint - shoulder)) / (2.0 * shoulder)
    return min(1.0, max(0.0, t))


@njit(cache=True)
def input_memberships(v: float, shape: TreeShape) -> tuple[float, float, float]:
    """Degrees of Small, Medium, Big (Fig. 4a) of one environment-matrix value."""
    up_m = rise(v, shape.small_medium, shape.input_shoulder)
    up_b = rise(v, shape.medium_big, shape.input_shoulder)
    return 1.0 - up_m, up_m - up_b, up_b


@njit(cache=True)
def output_memberships(u: float, shape: TreeShape) -> tuple[float, float, float]:
    """Degrees of Negative, Zero, Positive (Fig. 4b) of one output value in [−1, 1]."""
    up_z = rise(u, -shape.output_zero, shape.output_shoulder)
    up_p = rise(u, shape.output_zero, shape.output_shoulder)
    return 1.0 - up_z, up_z - up_p, up_p


@njit(cache=True)
def logistic(d: float, softness: float) -> float:
    """σ(d/s), numerically stable; the crisp step ``d > 0`` when ``s = 0``."""
    if softness <= 0.0:
        return 1.0 if d > 0.0 else 0.0
    z = d / softness
    if z >= 0.0:
        return 1.0 / (1.0 + math.exp(-z))
    e = math.exp(z)
    return e / (1.0 + e)


@njit(cache=True)
def _less(
    ai: float, aj: float, mi: tuple[float, float, float], mj: tuple[float, float, float], s: float
) -> float:
    lower = mi[0] * (mj[1] + mj[2]) + mi[1] * mj[2]
    same = mi[0] * mj[0] + mi[1] * mj[1] + mi[2] * mj[2]
    return lower + same * logistic(aj - ai, s)


@njit(cache=True)
def less(ai: float, aj: float, shape: TreeShape) -> float:
    """Fuzzy degree of ``A_i < A_j`` (see the module docstring)."""
    mi = input_memberships(ai, shape)
    mj = input_memberships(aj, shape)
    return _less(ai, aj, mi, mj, shape.softness)


@njit(cache=True)
def leaf_degrees_into(a: np.ndarray, shape: TreeShape, w: np.ndarray) -> np.ndarray:
    """Firing degree of each of Fig. 5's five leaves for inputs A1..A5, written to ``w[:5]``
    (they sum to 1)."""
    m = (
        input_memberships(a[0], shape),
        input_memberships(a[1], shape),
        input_memberships(a[2], shape),
        input_memberships(a[3], shape),
        input_memberships(a[4], shape),
    )
    rest = 1.0  # degree of having reached this branch (all earlier conditions false)
    for k in range(4):
        c = 1.0
        for j in range(k + 1, 5):
            c *= _less(a[k], a[j], m[k], m[j], shape.softness)
        w[k] = rest * c
        rest *= 1.0 - c
    w[4] = rest
    return w


@njit(cache=True)
def leaf_degrees(a: np.ndarray, shape: TreeShape) -> np.ndarray:
    return leaf_degrees_into(a, shape, np.zeros(5))


@njit(cache=True)
def _overlap(lo: float, width: float, c_fall: float, c_rise: float) -> tuple[float, float]:
    """Area and moment of ``max(min(c_fall, 1 − t), min(c_rise, t))`` over ``[lo, lo + width]``
    (``t`` from 0 to 1 across it): one overlap of two neighbouring output sets.

    Strategy: ``max(p, q) = p + q − min(p, q)``, and each of the three terms is a clipped
    ramp or a clipped triangle with a closed-form area and first moment in ``t``.
    """
    if width <= 0.0:
        return 0.0, 0.0
    a = c_fall
    b = c_rise
    c = min(a, b, 0.5)
    area_t = (a - 0.5 * a * a) + (b - 0.5 * b * b) - (c - c * c)
    r = 1.0 - a
    moment_fall = 0.5 * a * r * r + 1.0 / 6.0 - (0.5 * r * r - r * r * r / 3.0)
    moment_rise = b * b * b / 3.0 + 0.5 * b * (1.0 - b * b)
    moment_t = moment_fall + moment_rise - 0.5 * (c - c * c)  # the triangle is symmetric
    return width * area_t, width * (lo * area_t + width * moment_t)


@njit(cache=True)
def centroid(c0: float, c1: float, c2: float, shape: TreeShape) -> float:
    """Exact centroid over [−1, 1] of the aggregate of Negative, Zero and Positive clipped at
    degrees ``c0, c1, c2`` (Mamdani max-min).

    Strategy: the aggregate is constant on the three plateaus and piecewise linear in the two
    overlaps, so area and moment are closed-form sums (``_overlap``).
    """
    z = shape.output_zero
    g = shape.output_shoulder
    outer = 1.0 - z - g  # length of each outer plateau
    area = (c0 + c2) * outer + c1 * 2.0 * (z - g)
    moment = (c2 - c0) * 0.5 * (1.0 - (z + g) ** 2)  # the Zero plateau is symmetric
    a_left, m_left = _overlap(-z - g, 2.0 * g, c0, c1)
    a_right, m_right = _overlap(z - g, 2.0 * g, c1, c2)
    area += a_left + a_right
    moment += m_left + m_right
    return moment / area if area > 0.0 else 0.0


@njit(cache=True)
def defuzzify(w: np.ndarray, shape: TreeShape) -> tuple[float, float]:
    """Mamdani max-min aggregation of the leaves' x and y sets, then the centroid of each.

    The max over leaves of ``min(w_k, set_k(u))`` is the max over the three sets of
    ``min(W_set, set(u))``, ``W_set`` the largest degree among the leaves naming that set.
    """
    x0 = x1 = x2 = y1 = y2 = 0.0
    for k in range(5):
        if LEAF_X[k] == NEGATIVE:
            x0 = max(x0, w[k])
        elif LEAF_X[k] == ZERO:
            x1 = max(x1, w[k])
        else:
            x2 = max(x2, w[k])
        if LEAF_Y[k] == ZERO:  # no leaf points backwards (Negative y)
            y1 = max(y1, w[k])
        else:
            y2 = max(y2, w[k])
    return centroid(x0, x1, x2, shape), centroid(0.0, y1, y2, shape)


@njit(cache=True)
def decide_into(a: np.ndarray, shape: TreeShape, w: np.ndarray) -> tuple[float, float]:
    """``decide`` with the caller's buffer ``w`` (5 floats) for the leaf degrees."""
    return defuzzify(leaf_degrees_into(a, shape, w), shape)


@njit(cache=True)
def decide(a: np.ndarray, shape: TreeShape) -> tuple[float, float]:
    """Fuzzify → tree → aggregate → defuzzify: the agent-frame direction ``(x, y)``."""
    return decide_into(a, shape, np.empty(5))


@njit(cache=True)
def steering_angle(x: float, y: float) -> float:
    """Angle of the agent-frame direction from straight ahead, radians, left positive
    (so A1..A5 sit at +90°, +45°, 0°, −45°, −90°)."""
    return math.atan2(-x, y)
