"""``map_server`` maps: a YAML text (``resolution``, ``origin [x, y, yaw]``, ``negate``,
``occupied_thresh``, ``free_thresh``, ``mode``) and its PGM or PNG image.

Pixels become OccupancyGrid values as Nav2's ``map_server`` (``nav2_map_server/map_io``) makes
them: ``shade`` = the mean of the colour channels (in ``trinary`` mode the opacity is averaged in,
as there) scaled to 0..1; ``occ = shade`` if ``negate`` else ``1 − shade``; ``occ >
occupied_thresh`` → 100, ``occ < free_thresh`` → 0, otherwise −1 (``trinary``) or
``rint(100·(occ − free_thresh)/(occupied_thresh − free_thresh))`` (``scale``; a transparent
pixel is −1). The values then follow ``planners.maps.occupancy``'s rule. Image row 0 is the top
of the map. The image's dimensions are read from its header and bounded before any pixel is
decoded.
"""

from __future__ import annotations

import base64
import binascii
import io
import math
import warnings
from typing import Any

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from planners.grid import GridEnv
from planners.maps.occupancy import check_unrotated, occupancy_to_blocked
from planners.problem import InvalidInput

MODES = ("trinary", "scale")
IMAGE_MODES = ("1", "L", "LA", "P", "RGB", "RGBA")
COORDINATE_BOUND = 1e9


def _number(doc: dict[str, Any], key: str, default: float | None = None) -> float:
    value = doc.get(key, default)
    if value is None:
        raise InvalidInput(f"The map YAML has no '{key}'.", field="map.yaml")
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise InvalidInput(
            f"The map YAML's '{key}' is {value!r}; expected a number.", field="map.yaml"
        )
    return float(value)


def parse_map_yaml(text: str) -> dict[str, Any]:
    """The map YAML's settings, checked: resolution, origin, negate, thresholds, mode."""
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InvalidInput(
            f"The map YAML does not parse: {str(exc)[:200]}", field="map.yaml"
        ) from None
    if not isinstance(doc, dict):
        raise InvalidInput(
            "The map YAML must be a mapping (resolution, origin, ...).", field="map.yaml"
        )
    resolution = _number(doc, "resolution")
    if not 0 < resolution <= 1e6:
        raise InvalidInput(
            f"The map YAML's resolution {resolution:g} is not in (0, 1e6] m.", field="map.yaml"
        )
    origin = doc.get("origin", [0.0, 0.0, 0.0])
    if not isinstance(origin, list) or len(origin) not in (2, 3):
        raise InvalidInput(
            f"The map YAML's origin is {origin!r}; expected [x, y, yaw].", field="map.yaml"
        )
    xyz = [_number({"origin": v}, "origin") for v in origin]
    if any(abs(v) > COORDINATE_BOUND for v in xyz[:2]):
        raise InvalidInput(f"The map YAML's origin {xyz} is beyond 1e9 m.", field="map.yaml")
    check_unrotated(xyz[2] if len(xyz) == 3 else 0.0, field="map.yaml.origin")
    negate = doc.get("negate", 0)
    if negate not in (0, 1) or isinstance(negate, float):
        raise InvalidInput(
            f"The map YAML's negate is {negate!r}; expected 0 or 1.", field="map.yaml"
        )
    occupied = _number(doc, "occupied_thresh", 0.65)
    free = _number(doc, "free_thresh", 0.196)
    if not 0 <= free < occupied <= 1:
        raise InvalidInput(
            f"The map YAML's thresholds free_thresh {free:g} and occupied_thresh {occupied:g} "
            "must satisfy 0 <= free_thresh < occupied_thresh <= 1.",
            field="map.yaml",
        )
    mode = doc.get("mode", "trinary")
    if mode not in MODES:
        raise InvalidInput(
            f"The map YAML's mode is {mode!r}; supported: {list(MODES)} ('raw' images carry no "
            "thresholds to plan with).",
            field="map.yaml",
        )
    return {
        "resolution": resolution,
        "origin": (xyz[0], xyz[1]),
        "negate": bool(negate),
        "occupied_thresh": occupied,
        "free_thresh": free,
        "mode": mode,
    }


def decode_image(data: str, *, max_cells: int | None) -> np.ndarray:
    """The base64 PGM/PNG as an ``(H, W)`` or ``(H, W, C)`` uint8 array (size checked first)."""
    try:
        raw = base64.b64decode(data, validate=True)
    except (binascii.Error, ValueError):
        raise InvalidInput("The map image is not valid base64.", field="map.image") from None
    try:
        with warnings.catch_warnings():  # pillow's own bomb guard: a limit error, not a warning
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            image = Image.open(io.BytesIO(raw), formats=["PNG", "PPM"])  # header only, lazily
    except (Image.DecompressionBombError, Image.DecompressionBombWarning):
        raise InvalidInput(
            f"The map image's header declares more pixels than the limit of {max_cells} cells.",
            code="LIMIT_EXCEEDED",
            field="map.image",
        ) from None
    except (UnidentifiedImageError, OSError, ValueError):
        raise InvalidInput("The map image is neither a PGM nor a PNG.", field="map.image") from None
    with image:
        width, height = image.size
        if width < 1 or height < 1:
            raise InvalidInput("The map image is empty.", field="map.image")
        if max_cells is not None and width * height > max_cells:
            raise InvalidInput(
                f"The map image is {width}x{height} = {width * height} pixels; the limit is "
                f"{max_cells} cells.",
                code="LIMIT_EXCEEDED",
                field="map.image",
            )
        if image.mode not in IMAGE_MODES:
            raise InvalidInput(
                f"The map image has pixel mode {image.mode!r}; supported: 8-bit grey, grey + "
                "alpha, palette, RGB, RGBA.",
                field="map.image",
            )
        try:
            decoded: Image.Image = image
            if image.mode == "1":
                decoded = image.convert("L")
            elif image.mode == "P":
                decoded = image.convert("RGBA" if "transparency" in image.info else "RGB")
            pixels = np.asarray(decoded)
        except (OSError, ValueError, SyntaxError):  # truncated or corrupt pixel data
            raise InvalidInput(
                "The map image's pixel data is corrupt or truncated.", field="map.image"
            ) from None
    return pixels


def image_occupancy(pixels: np.ndarray, settings: dict[str, Any]) -> np.ndarray:
    """OccupancyGrid values (−1, 0..100) of image pixels, top row first (see module docstring)."""
    if pixels.ndim == 2:
        channels = pixels[..., None].astype(np.float64)
        alpha = None
    else:
        channels = pixels.astype(np.float64)
        has_alpha = pixels.shape[2] in (2, 4)
        alpha = pixels[..., -1] if has_alpha else None
        if has_alpha and settings["mode"] != "trinary":
            channels = channels[..., :-1]
    shade = channels.mean(axis=2) / 255.0
    occ = shade if settings["negate"] else 1.0 - shade
    occupied, free = settings["occupied_thresh"], settings["free_thresh"]
    values = np.full(occ.shape, -1, dtype=np.int64)
    if settings["mode"] == "scale":
        ratio = (occ - free) / (occupied - free)
        values[:] = np.rint(ratio * 100.0).astype(np.int64)
    values[occ > occupied] = 100
    values[occ < free] = 0
    if settings["mode"] == "scale" and alpha is not None:
        values[alpha != 255] = -1
    return values


def parse_ros_map(
    yaml_text: str,
    image: str,
    *,
    occupied_threshold: int = 65,
    unknown: str = "blocked",
    max_cells: int | None = None,
) -> GridEnv:
    """The grid of a ``map_server`` map (YAML text + base64 PGM/PNG)."""
    settings = parse_map_yaml(yaml_text)
    pixels = decode_image(image, max_cells=max_cells)
    values = image_occupancy(pixels, settings)
    blocked = occupancy_to_blocked(
        values, occupied_threshold=occupied_threshold, unknown=unknown, field="map.image"
    )
    return GridEnv(blocked, settings["resolution"], settings["origin"])
