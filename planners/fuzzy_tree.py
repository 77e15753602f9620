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
def less(ai: float, aj: float, shape: TreeShape) -> float:
    """Fuzzy degree of ``A_i < A_j`` (see the module docstring)."""
    si, mi, bi = input_memberships(ai, shape)
    sj, mj, bj = input_memberships(aj, shape)
    lower = si * (mj + bj) + mi * bj
    same = si * sj + mi * mj + bi * bj
    return lower + same * logistic(aj - ai, shape.softness)


@njit(cache=True)
def leaf_degrees_into(a: np.ndarray, shape: TreeShape, w: np.ndarray) -> np.ndarray:
    """Firing degree of each of Fig. 5's five leaves for inputs A1..A5, written to ``w[:5]``
    (they sum to 1)."""
    rest = 1.0  # degree of having reached this branch (all earlier conditions false)
    for k in range(4):
        c = 1.0
        for j in range(k + 1, 5):
            c *= less(a[k], a[j], shape)
        w[k] = rest * c
        rest *= 1.0 - c
    w[4] = rest
    return w


@njit(cache=True)
def leaf_degrees(a: np.ndarray, shape: TreeShape) -> np.ndarray:
    return leaf_degrees_into(a, shape, np.zeros(5))


@njit(cache=True)
def _aggregate(u: float, c0: float, c1: float, c2: float, shape: TreeShape) -> float:
    """Mamdani aggregation at ``u``: the max over the three sets of ``min(degree, set(u))``."""
    neg, zero, pos = output_memberships(u, shape)
    return max(min(c0, neg), min(c1, zero), min(c2, pos))


@njit(cache=True)
def centroid(c0: float, c1: float, c2: float, shape: TreeShape, work: np.ndarray) -> float:
    """Exact centroid over [−1, 1] of the aggregate of Negative, Zero and Positive clipped at
    degrees ``c0, c1, c2``; ``work`` is scratch space of at least 20 floats.

    Strategy: the aggregate is linear between the sets' breakpoints, the crossings of
    neighbouring ramps (at ∓output_zero) and the points where a ramp meets a clip level, so
    two-point Gauss-Legendre on each piece (exact to degree 3, interior nodes only, so the
    jumps of crisp sets do no harm) integrates the area and the moment exactly.
    """
    z = shape.output_zero
    g = shape.output_shoulder
    pts = work
    pts[0] = -1.0
    pts[1] = 1.0
    pts[2] = -z - g
    pts[3] = -z + g
    pts[4] = z - g
    pts[5] = z + g
    pts[6] = -z
    pts[7] = z
    n = 8
    for c in (float(c0), float(c1), float(c2)):
        for lo in (-z - g, z - g):
            pts[n] = lo + 2.0 * g * c  # a rising ramp (Zero at -z, Positive at +z) meets c
            pts[n + 1] = lo + 2.0 * g * (1.0 - c)  # a falling ramp (Negative, Zero) meets c
            n += 2
    for i in range(1, n):  # insertion sort: 20 points
        v = pts[i]
        j = i - 1
        while j >= 0 and pts[j] > v:
            pts[j + 1] = pts[j]
            j -= 1
        pts[j + 1] = v
    half = 0.5 / math.sqrt(3.0)
    area = 0.0
    moment = 0.0
    for i in range(n - 1):
        a = max(-1.0, pts[i])
        width = min(1.0, pts[i + 1]) - a
        if width <= 0.0:
            continue
        for t in (0.5 - half, 0.5 + half):
            u = a + t * width
            m = _aggregate(u, c0, c1, c2, shape) * 0.5 * width
            area += m
            moment += u * m
    return moment / area if area > 0.0 else 0.0


@njit(cache=True)
def defuzzify_into(w: np.ndarray, shape: TreeShape, work: np.ndarray) -> tuple[float, float]:
    """Mamdani max-min aggregation of the leaves' x and y sets, then the centroid of each.

    The max over leaves of ``min(w_k, set_k(u))`` is the max over the three sets of
    ``min(W_set, set(u))``, ``W_set`` the largest degree among the leaves naming that set.
    """
    x0 = x1 = x2 = y0 = y1 = y2 = 0.0
    for k in range(5):
        if LEAF_X[k] == NEGATIVE:
            x0 = max(x0, w[k])
        elif LEAF_X[k] == ZERO:
            x1 = max(x1, w[k])
        else:
            x2 = max(x2, w[k])
        if LEAF_Y[k] == NEGATIVE:
            y0 = max(y0, w[k])
        elif LEAF_Y[k] == ZERO:
            y1 = max(y1, w[k])
        else:
            y2 = max(y2, w[k])
    return centroid(x0, x1, x2, shape, work), centroid(y0, y1, y2, shape, work)


@njit(cache=True)
def defuzzify(w: np.ndarray, shape: TreeShape) -> tuple[float, float]:
    return defuzzify_into(w, shape, np.empty(20))


@njit(cache=True)
def decide_into(a: np.ndarray, shape: TreeShape, work: np.ndarray) -> tuple[float, float]:
    """``decide`` with caller-provided scratch space (``work``: at least 25 floats)."""
    w = leaf_degrees_into(a, shape, work[20:25])
    return defuzzify_into(w, shape, work[:20])


@njit(cache=True)
def decide(a: np.ndarray, shape: TreeShape) -> tuple[float, float]:
    """Fuzzify → tree → aggregate → defuzzify: the agent-frame direction ``(x, y)``."""
    return decide_into(a, shape, np.empty(25))


@njit(cache=True)
def steering_angle(x: float, y: float) -> float:
    """Angle of the agent-frame direction from straight ahead, radians, left positive
    (so A1..A5 sit at +90°, +45°, 0°, −45°, −90°)."""
    return math.atan2(-x, y)
