"""Colour conversion of incoming frames to the RGB the detectors were trained on."""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from tls_assist.errors import InputError

# channels expected per order, and the single cv2 conversion to RGB (None: already RGB, nothing to convert)
_ORDERS: dict[str, tuple[int, int | None]] = {
    "rgb": (3, None),
    "bgr": (3, cv2.COLOR_BGR2RGB),
    "bgra": (4, cv2.COLOR_BGRA2RGB),
    "rgba": (4, cv2.COLOR_RGBA2RGB),
}


def to_rgb(image: Any, colour_order: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Return ``image`` as a contiguous H x W x 3 uint8 RGB array.

    ``image`` is an H x W x C uint8 array in ``colour_order`` (rgb, bgr, bgra, rgba). CARLA hands out flat BGRA
    byte buffers (``carla.Image.raw_data``); those, or a 1-D uint8 array, are accepted when ``shape=(height,
    width)`` says how to read them. An RGB input that is already contiguous is returned as is, not copied.
    Anything else raises InputError saying what was given and what is expected.
    """
    if colour_order not in _ORDERS:
        raise InputError(f"unknown colour_order {colour_order!r}; expected one of {', '.join(_ORDERS)}")
    channels, code = _ORDERS[colour_order]
    expected = f"an H x W x {channels} uint8 {colour_order.upper()} array for colour_order {colour_order!r}"
    array = _as_array(image, channels, shape, expected)
    if array.dtype != np.uint8:
        raise InputError(f"expected {expected}, got dtype {array.dtype}")
    if array.ndim != 3 or array.shape[2] != channels:
        raise InputError(f"expected {expected}, got shape {tuple(array.shape)}")
    if array.shape[0] == 0 or array.shape[1] == 0:
        raise InputError(f"expected {expected}, got an empty image of shape {tuple(array.shape)}")
    if code is None:
        return np.ascontiguousarray(array)
    return cv2.cvtColor(array, code)


def _as_array(image: Any, channels: int, shape: tuple[int, int] | None, expected: str) -> np.ndarray:
    if isinstance(image, (bytes, bytearray, memoryview)):
        image = np.frombuffer(image, dtype=np.uint8)
    if not isinstance(image, np.ndarray):
        raise InputError(f"expected {expected}, got {type(image).__name__}")
    if image.ndim != 1:
        return image
    if shape is None:
        raise InputError(
            f"expected {expected}, got a flat buffer of {image.size} values; pass shape=(height, width) to read it"
        )
    height, width = (int(v) for v in shape[:2])
    if image.dtype != np.uint8 or image.size != height * width * channels:
        raise InputError(
            f"expected a flat uint8 buffer of {height} x {width} x {channels} = {height * width * channels} bytes "
            f"for shape {tuple(shape)}, got {image.size} values of dtype {image.dtype}"
        )
    return image.reshape(height, width, channels)
