"""The fleet map kinds and gzip bodies through the real app and pool."""

from __future__ import annotations

import base64
import gzip
import json
import math
from typing import Any

import numpy as np
import pytest
from httpx import Client

from service.compression import CHUNK, GzipTooLarge, Inflater
from tests.service.maps import GRID_GOAL, GRID_ROWS, GRID_START, grid_request

# GRID_ROWS as each kind: a wall in column 3 with a gap in the top row
BLOCKED = np.array([[c == "#" for c in row] for row in GRID_ROWS])
H, W = BLOCKED.shape


def occupancy_grid(**extra: Any) -> dict[str, Any]:
    values = np.where(BLOCKED, 100, 0)[::-1]  # bottom row first
    return {
        "kind": "occupancy_grid",
        "header": {"frame_id": "map"},
        "info": {
            "resolution": 1.0,
            "width": W,
            "height": H,
            "origin": {"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"w": 1}},
        },
        "data": values.ravel().tolist(),
        **extra,
    }


def ros_map(negate: int = 0) -> dict[str, Any]:
    pixels = np.where(BLOCKED, 0, 254).astype(np.uint8)
    if negate:
        pixels = 255 - pixels
    pgm = f"P5\n{W} {H}\n255\n".encode() + pixels.tobytes()
    return {
        "kind": "ros_map",
        "yaml": f"image: m.pgm\nresolution: 1.0\norigin: [0.0, 0.0, 0.0]\nnegate: {negate}\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n",
        "image": base64.b64encode(pgm).decode(),
    }


def movingai() -> dict[str, Any]:
    rows = [row.replace("#", "@") for row in GRID_ROWS]
    return {
        "kind": "movingai",
        "text": f"type octile\nheight {H}\nwidth {W}\nmap\n" + "\n".join(rows),
    }


def plan(api: Client, m: dict[str, Any], **headers: str) -> Any:
    return api.post("/v1/plan", json={**grid_request(), "map": m}, headers=headers)


@pytest.mark.parametrize("kind", ["occupancy_grid", "ros_map", "ros_map_negated", "movingai"])
def test_each_kind_plans_like_the_rows_map(api: Client, kind: str) -> None:
    m = {
        "occupancy_grid": occupancy_grid(),
        "ros_map": ros_map(),
        "ros_map_negated": ros_map(negate=1),
        "movingai": movingai(),
    }[kind]
    expected = api.post("/v1/plan", json=grid_request()).json()
    r = plan(api, m)
    assert r.status_code == 200, r.text
    body = r.json()
    assert body["path"] == expected["path"] and body["path"][0] == GRID_START
    assert body["path"][-1] == GRID_GOAL
    assert body["length"] == pytest.approx(expected["length"])


def test_occupancy_grid_rows_start_at_the_bottom(api: Client) -> None:
    flipped = occupancy_grid()
    flipped["data"] = np.where(BLOCKED, 100, 0).ravel().tolist()  # top row first: wrong order
    body = plan(api, flipped).json()
    # the gap is now in the bottom row, so the path goes straight along it
    assert body["path"] is not None and body["length"] == pytest.approx(5.0)


@pytest.mark.parametrize(
    ("m", "field", "text"),
    [
        (
            occupancy_grid(
                info={
                    "resolution": 1.0,
                    "width": W,
                    "height": H,
                    "origin": {"orientation": {"z": math.sin(0.5), "w": math.cos(0.5)}},
                }
            ),
            "map.info.origin.orientation",
            "rotated",
        ),
        (
            {**ros_map(), "yaml": "resolution: 1\norigin: [0, 0, 1.57]\n"},
            "map.yaml.origin",
            "rotated",
        ),
        ({**occupancy_grid(), "data": [0]}, "map.data", "has 1 values"),
        ({**movingai(), "text": "type octile\nheight 1\nwidth 1\nmap\nx"}, "map.text", "'x'"),
        ({"kind": "ros_map", "yaml": "resolution: 1", "image": "@@@"}, "map.image", "base64"),
    ],
)
def test_bad_maps_are_clear_422s(api: Client, m: dict[str, Any], field: str, text: str) -> None:
    r = plan(api, m)
    assert r.status_code == 422, r.text
    doc = r.json()
    assert doc["code"] == "VALIDATION_ERROR" and text in doc["detail"]
    assert [e["field"] for e in doc["errors"]] == [field]


def test_kind_sizes_are_limited_before_decoding(api: Client) -> None:
    big = {
        "kind": "ros_map",
        "yaml": "resolution: 1",
        "image": base64.b64encode(b"P5\n1000 1000\n255\n").decode(),
    }  # limit: 10 000 cells
    doc = plan(api, big).json()
    assert doc["code"] == "LIMIT_EXCEEDED" and "1000x1000" in doc["detail"]
    info = {"resolution": 1.0, "width": 1000, "height": 1000}
    doc = plan(api, {"kind": "occupancy_grid", "info": info, "data": [0]}).json()
    assert doc["code"] == "LIMIT_EXCEEDED" and "PLANNER_MAX_GRID_CELLS" in doc["detail"]


# -- gzip ----------------------------------------------------------------------------------


@pytest.mark.parametrize("path", ["/v1/plan", "/v1/jobs"])
def test_gzip_bodies_are_accepted(api: Client, path: str) -> None:
    body = gzip.compress(json.dumps(grid_request()).encode())
    headers = {"content-type": "application/json", "content-encoding": "gzip"}
    r = api.post(path, content=body, headers=headers)
    assert r.status_code in (200, 202), r.text
    if path == "/v1/plan":
        assert r.json()["path"][-1] == GRID_GOAL


def test_a_gzip_bomb_is_413(api: Client) -> None:
    bomb = gzip.compress(b'{"map": ' + b" " * 20_000_000, compresslevel=9)  # 20 MB -> ~20 kB
    assert len(bomb) < 200_000  # under the raw body limit: only the inflated size is over
    headers = {"content-type": "application/json", "content-encoding": "gzip"}
    r = api.post("/v1/plan", content=bomb, headers=headers)
    assert r.status_code == 413 and r.json()["code"] == "CONTENT_TOO_LARGE"
    assert "decompressed" in r.json()["detail"]


def test_bad_gzip_is_400(api: Client) -> None:
    headers = {"content-type": "application/json", "content-encoding": "gzip"}
    r = api.post("/v1/plan", content=b"not gzip at all", headers=headers)
    assert r.status_code == 400 and r.json()["code"] == "BAD_REQUEST"
    truncated = gzip.compress(json.dumps(grid_request()).encode())[:-12]
    r = api.post("/v1/plan", content=truncated, headers=headers)
    assert r.status_code == 400 and "truncated" in r.json()["detail"]


def test_the_inflater_holds_at_most_the_limit_plus_one_chunk() -> None:
    inflater = Inflater(100_000)
    with pytest.raises(GzipTooLarge):
        inflater.feed(gzip.compress(b"\0" * 50_000_000))
    assert inflater.size <= 100_000 + CHUNK
    assert sum(len(p) for p in inflater.parts) <= 100_000
    two = Inflater(1000)  # concatenated members are one body (RFC 1952)
    two.feed(gzip.compress(b"ab") + gzip.compress(b"cd"))
    assert two.finish() == b"abcd"
