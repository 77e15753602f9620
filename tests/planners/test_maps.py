"""Map ingestion parsers on hand-computed tiny maps (planners.maps)."""

from __future__ import annotations

import base64
import io
import math

import numpy as np
import pytest
from PIL import Image

from planners.maps import parse_movingai, parse_occupancy_grid, parse_ros_map, quaternion_yaw
from planners.problem import InvalidInput

YAML = (
    "image: map.pgm\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\nnegate: {negate}\n"
    "occupied_thresh: 0.65\nfree_thresh: 0.196\n{extra}"
)


def png(pixels: np.ndarray, mode: str | None = None) -> str:
    buf = io.BytesIO()
    Image.fromarray(pixels, mode=mode).save(buf, format="PNG")
    return base64.b64encode(buf.getvalue()).decode()


def pgm(pixels: np.ndarray) -> str:
    h, w = pixels.shape
    return base64.b64encode(f"P5\n{w} {h}\n255\n".encode() + pixels.tobytes()).decode()


# -- occupancy_grid ------------------------------------------------------------------------


def test_occupancy_grid_data_starts_at_the_bottom_left_cell() -> None:
    # 3 wide, 2 high; data[0] = bottom-left, data[3] = top-left
    data = [100, 0, 0, 0, 0, 70]
    env = parse_occupancy_grid(data, width=3, height=2, resolution=0.5, origin=(1.0, 2.0))
    assert env.blocked.tolist() == [[False, False, True], [True, False, False]]
    assert env.origin == (1.0, 2.0) and env.resolution == 0.5
    # the bottom-left cell's centre is (1.25, 2.25): blocked
    assert env.cell_of((1.25, 2.25)) == (1, 0)


def test_occupancy_grid_threshold_and_unknown() -> None:
    data = [-1, 64, 65, 0]
    blocked = parse_occupancy_grid(data, width=4, height=1, resolution=1, origin=(0, 0)).blocked
    assert blocked.tolist() == [[True, False, True, False]]
    free_unknown = parse_occupancy_grid(
        data,
        width=4,
        height=1,
        resolution=1,
        origin=(0, 0),
        occupied_threshold=50,
        unknown="free",
    ).blocked
    assert free_unknown.tolist() == [[False, True, True, False]]


@pytest.mark.parametrize(
    ("data", "width", "message"),
    [([0, 0, 0], 2, "has 3 values"), ([0, 101], 2, "Value 101"), ([-2, 0], 2, "Value -2")],
)
def test_occupancy_grid_bad_data(data: list[int], width: int, message: str) -> None:
    with pytest.raises(InvalidInput, match=message):
        parse_occupancy_grid(data, width=width, height=1, resolution=1, origin=(0, 0))


def test_occupancy_grid_refuses_a_rotated_origin_and_a_big_grid() -> None:
    z, w = math.sin(0.25), math.cos(0.25)  # yaw 0.5 rad
    yaw = quaternion_yaw(0, 0, z, w, field="f")
    assert yaw == pytest.approx(0.5)
    with pytest.raises(InvalidInput, match="rotated"):
        parse_occupancy_grid([0], width=1, height=1, resolution=1, origin=(0, 0), yaw=yaw)
    with pytest.raises(InvalidInput, match="tilted"):
        quaternion_yaw(0.3, 0, 0, 0.95, field="f")
    with pytest.raises(InvalidInput, match="limit is 10") as info:
        parse_occupancy_grid([0] * 12, width=4, height=3, resolution=1, origin=(0, 0), max_cells=10)
    assert info.value.code == "LIMIT_EXCEEDED"


# -- ros_map -------------------------------------------------------------------------------

# top row: white (free), black (occupied), map_saver's unknown grey 205
PIXELS = np.array([[254, 0, 205], [254, 254, 0]], dtype=np.uint8)


@pytest.mark.parametrize("encode", [png, pgm])
def test_ros_map_trinary_image_rows_are_top_first(encode: object) -> None:
    env = parse_ros_map(YAML.format(negate=0, extra=""), encode(PIXELS))  # type: ignore[operator]
    assert env.blocked.tolist() == [[False, True, True], [False, False, True]]
    assert env.resolution == 0.5 and env.origin == (1.0, 2.0)
    free = parse_ros_map(YAML.format(negate=0, extra=""), pgm(PIXELS), unknown="free")
    assert free.blocked.tolist() == [[False, True, False], [False, False, True]]


def test_ros_map_negate_swaps_black_and_white() -> None:
    env = parse_ros_map(YAML.format(negate=1, extra=""), pgm(PIXELS))
    # negate: occ = shade; white 254 -> 0.996 occupied, black -> 0 free, 205 -> 0.80 occupied
    assert env.blocked.tolist() == [[True, False, True], [True, True, False]]


def test_ros_map_scale_mode_values() -> None:
    # occ = 1 - p/255; scale value = rint(100 (occ - 0.196) / (0.65 - 0.196))
    pixels = np.array([[128, 150]], dtype=np.uint8)  # occ 0.498 -> 67; occ 0.412 -> 48
    text = YAML.format(negate=0, extra="mode: scale\n")
    assert parse_ros_map(text, pgm(pixels)).blocked.tolist() == [[True, False]]
    assert parse_ros_map(text, pgm(pixels), occupied_threshold=48).blocked.tolist() == [
        [True, True]
    ]
    assert parse_ros_map(
        YAML.format(negate=0, extra=""), pgm(pixels), unknown="free"
    ).blocked.tolist() == [[False, False]]  # trinary: both unknown


def test_ros_map_rgb_and_alpha() -> None:
    rgba = np.zeros((1, 2, 4), dtype=np.uint8)
    rgba[0, 0] = (255, 255, 255, 255)  # opaque white: free
    rgba[0, 1] = (255, 255, 255, 0)  # transparent white: unknown in scale mode
    text = YAML.format(negate=0, extra="mode: scale\n")
    assert parse_ros_map(text, png(rgba), unknown="free").blocked.tolist() == [[False, False]]
    assert parse_ros_map(text, png(rgba)).blocked.tolist() == [[False, True]]


@pytest.mark.parametrize(
    ("yaml_text", "image", "message"),
    [
        ("resolution: 0.5\norigin: [0, 0, 0.3]\n", None, "rotated"),
        ("origin: [0, 0, 0]\n", None, "no 'resolution'"),
        ("resolution: 1\nmode: raw\n", None, "mode"),
        ("resolution: 1\nfree_thresh: 0.9\n", None, "thresholds"),
        ("[1, 2]", None, "mapping"),
        ("resolution: 1\n", "not base64!", "base64"),
        ("resolution: 1\n", base64.b64encode(b"GIF89a....").decode(), "neither a PGM nor a PNG"),
    ],
)
def test_ros_map_bad_input(yaml_text: str, image: str | None, message: str) -> None:
    with pytest.raises(InvalidInput, match=message):
        parse_ros_map(yaml_text, image if image is not None else pgm(PIXELS))


def test_ros_map_image_size_is_checked_before_its_pixels_are_decoded() -> None:
    # a PGM header claiming 100000 x 100000 pixels with no pixel data at all
    for size in (b"100000 100000", b"2000 2000"):
        header = base64.b64encode(b"P5\n" + size + b"\n255\n").decode()
        with pytest.raises(InvalidInput, match="1000 cells") as info:
            parse_ros_map("resolution: 1\n", header, max_cells=1000)
        assert info.value.code == "LIMIT_EXCEEDED"
    truncated = base64.b64encode(b"P5\n4 4\n255\n\x00\x00").decode()
    with pytest.raises(InvalidInput, match="corrupt or truncated"):
        parse_ros_map("resolution: 1\n", truncated)


# -- movingai ------------------------------------------------------------------------------


def test_movingai_text() -> None:
    text = "type octile\nheight 2\nwidth 3\nmap\n.@T\nSGW\n"
    env = parse_movingai(text, resolution=2.0, origin=(-1.0, 0.0))
    assert env.blocked.tolist() == [[False, True, True], [False, False, True]]
    assert env.resolution == 2.0 and env.origin == (-1.0, 0.0)
    crlf = text.replace("\n", "\r\n")
    assert parse_movingai(crlf).blocked.tolist() == env.blocked.tolist()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("type octile\nheight 2\nwidth 3\nmap\n...\n", "has 1 rows"),
        ("type octile\nheight 1\nwidth 3\nmap\n..\n", "has 2 characters"),
        ("type octile\nheight 1\nwidth 3\nmap\n..x\n", "character 'x'"),
        ("type octile\nheight two\nwidth 3\nmap\n...\n", "height <integer>"),
        ("hello", "header"),
    ],
)
def test_movingai_bad_text(text: str, message: str) -> None:
    with pytest.raises(InvalidInput, match=message):
        parse_movingai(text)


def test_movingai_size_is_checked_before_the_rows() -> None:
    with pytest.raises(InvalidInput, match="limit is 100") as info:
        parse_movingai("type octile\nheight 1000\nwidth 1000\nmap\n", max_cells=100)
    assert info.value.code == "LIMIT_EXCEEDED"
