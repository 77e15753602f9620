"""Poses, quaternions, nav_path spacing and VDA 5050 sequence ids on hand-made paths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planners import metrics
from planners.fleet import poses
from planners.problem import InvalidInput

L_PATH = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0]])


def test_yaw_is_the_heading_of_the_leaving_segment_and_the_last_takes_the_last() -> None:
    assert poses.headings(L_PATH).tolist() == [0.0, math.pi / 2, math.pi / 2]
    back = L_PATH[::-1]
    assert poses.headings(back) == pytest.approx([-math.pi / 2, math.pi, math.pi])


def test_the_goal_yaw_sets_the_last_pose_only_normalised() -> None:
    out = poses.poses(L_PATH, goal_yaw=3 * math.pi)  # 3π ≡ π
    assert out[:, :2].tolist() == L_PATH.tolist()
    assert out[:, 2].tolist() == [0.0, math.pi / 2, math.pi]
    assert poses.poses(L_PATH, goal_yaw=-0.5)[-1, 2] == -0.5


def test_zero_length_segments_take_the_next_heading_then_the_previous() -> None:
    path = np.array([[0, 0], [0, 0], [0, 1], [0, 1]], dtype=float)
    assert poses.headings(path) == pytest.approx([math.pi / 2] * 4)
    assert poses.headings(np.array([[1.0, 1.0]]), goal_yaw=0.3).tolist() == [0.3]
    assert poses.headings(np.array([[1.0, 1.0]])).tolist() == [0.0]


def test_quaternion_is_a_unit_rotation_about_z() -> None:
    q = poses.quaternion(np.array([0.0, math.pi / 2, math.pi, -math.pi / 2]))
    half = math.sqrt(0.5)
    expected = [[0, 0, 0, 1], [0, 0, half, half], [0, 0, 1, 0], [0, 0, -half, half]]
    assert q == pytest.approx(np.array(expected), abs=1e-15)
    yaws = np.linspace(-math.pi + 1e-9, math.pi, 101)
    assert poses.yaw_of(poses.quaternion(yaws)) == pytest.approx(yaws, abs=1e-12)
    assert np.linalg.norm(poses.quaternion(yaws), axis=1) == pytest.approx(np.ones(101))


def test_nav_path_is_a_nav_msgs_path_with_poses_no_further_apart_than_the_spacing() -> None:
    dense = poses.densify(poses.poses(L_PATH), 0.4, max_poses=100)
    # 2 m in 5 pieces of 0.4, 1 m in 3 of 1/3, plus the last vertex
    assert len(dense) == 5 + 3 + 1
    gaps = np.hypot(*np.diff(dense[:, :2], axis=0).T)
    assert gaps.max() <= 0.4 + 1e-12
    assert metrics.length(dense[:, :2]) == pytest.approx(3.0)
    assert dense[:5, 2].tolist() == [0.0] * 5 and dense[5:, 2] == pytest.approx([math.pi / 2] * 4)
    doc = poses.nav_path(dense, frame_id="site")
    assert doc["header"] == {"frame_id": "site"}
    first, corner = doc["poses"][0]["pose"], doc["poses"][5]["pose"]
    assert first["position"] == {"x": 0.0, "y": 0.0, "z": 0.0}
    assert first["orientation"] == {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
    assert corner["position"] == {"x": 2.0, "y": 0.0, "z": 0.0}
    assert corner["orientation"]["z"] == pytest.approx(math.sqrt(0.5))
    assert corner["orientation"]["w"] == pytest.approx(math.sqrt(0.5))


def test_densify_is_bounded() -> None:
    with pytest.raises(InvalidInput) as err:
        poses.densify(poses.poses(L_PATH), 0.001, max_poses=1000)
    assert err.value.code == "LIMIT_EXCEEDED" and err.value.field == "pose_spacing"


def test_vda5050_nodes_have_even_and_edges_odd_sequence_ids() -> None:
    order = poses.vda5050(poses.poses(L_PATH, goal_yaw=1.0), map_id="hall")
    nodes, edges = order["nodes"], order["edges"]
    assert [n["sequenceId"] for n in nodes] == [0, 2, 4]
    assert [e["sequenceId"] for e in edges] == [1, 3]
    assert all(n["released"] and e["released"] for n, e in zip(nodes, edges, strict=False))
    assert [(e["startNodeId"], e["endNodeId"]) for e in edges] == [
        (nodes[0]["nodeId"], nodes[1]["nodeId"]),
        (nodes[1]["nodeId"], nodes[2]["nodeId"]),
    ]
    assert [e["length"] for e in edges] == [2.0, 1.0]
    assert nodes[1]["nodePosition"] == {"x": 2.0, "y": 0.0, "theta": math.pi / 2, "mapId": "hall"}
    assert nodes[2]["nodePosition"]["theta"] == 1.0


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-50, 50), st.floats(-50, 50)), min_size=2, max_size=12),
    st.floats(0.05, 5.0),
)
def test_densified_poses_keep_the_vertices_the_length_and_the_spacing(
    points: list[tuple[float, float]], spacing: float
) -> None:
    path = np.array(points)
    p = poses.poses(path)
    dense = poses.densify(p, spacing, max_poses=1_000_000)
    gaps = np.hypot(*np.diff(dense[:, :2], axis=0).T)
    assert gaps.max() <= spacing * (1 + 1e-9)
    assert metrics.length(dense[:, :2]) == pytest.approx(metrics.length(path), rel=1e-9, abs=1e-9)
    # every original vertex is a pose with its own yaw
    for vertex in p:
        hits = np.flatnonzero(np.all(np.isclose(dense[:, :2], vertex[:2], atol=1e-9), axis=1))
        assert hits.size and np.isclose(dense[hits, 2], vertex[2]).any()
