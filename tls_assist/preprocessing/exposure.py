"""Underexposed frames brightened before detection, as a camera's auto-exposure would.

The detectors learned daylight CARLA frames, whose brightest pixels are near white (the 99th percentile of
luminance is at least 145 in every frame of the CARLA pack). Real photographs are not always so: of the GTSRB
sign crops the pipeline missed, a third are nearly black (99th percentile under 80: dusk, shade, a sign against
the sun), and the detector finds most of them once they are brightened. So a frame whose 99th percentile is
under ``dark_below`` is scaled by one gain that brings it to ``TARGET_P99``, at most ``MAX_GAIN``, lowered per
pixel where a channel would pass 255, so that every pixel keeps its hue (a lit lamp in a night scene stays red).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

#: the 99th-percentile luminance a dark frame is brought to: that of a well-exposed daylight frame, short of
#: white, so that little saturates
TARGET_P99 = 200.0
#: the most a frame is brightened: beyond it, sensor noise becomes texture the detector has never seen
MAX_GAIN = 4.0
#: luminance is measured on about this many pixels (a regular subsample): ~1 ms on a 720 x 1280 panorama
SAMPLE_PIXELS = 50_000


def luminance_p99(image: np.ndarray) -> int:
    """The 99th percentile of an RGB frame's luminance (0-255), from a regular subsample of its pixels."""
    h, w = image.shape[:2]
    step = max(1, int(math.sqrt(h * w / SAMPLE_PIXELS)))
    gray = cv2.cvtColor(np.ascontiguousarray(image[::step, ::step]), cv2.COLOR_RGB2GRAY)
    counts = np.cumsum(cv2.calcHist([gray], [0], None, [256], [0, 256]).ravel())
    return int(np.searchsorted(counts, 0.99 * counts[-1]))


def brighten_if_dark(image: np.ndarray, dark_below: float) -> tuple[np.ndarray, str]:
    """(``image``, "") for a frame exposed well enough (or ``dark_below`` <= 0); for an underexposed one a
    brightened copy and the reason. ``image`` itself is never changed."""
    if dark_below <= 0:
        return image, ""
    p99 = luminance_p99(image)
    if p99 >= dark_below:
        return image, ""
    gain = min(MAX_GAIN, TARGET_P99 / max(p99, 1))
    return (_scaled_keeping_hue(image, gain),
            f"underexposed (99th-percentile luminance {p99} < {dark_below:g}): brightened {gain:.1f}x")


def _scaled_keeping_hue(image: np.ndarray, gain: float) -> np.ndarray:
    """``image`` x ``gain``, each pixel's gain lowered so that its brightest channel just reaches 255: clipping
    channels apart would turn a lit red lamp (255, 60, 40) in a night scene into a pale yellow (255, 240, 160)."""
    out = cv2.convertScaleAbs(image, alpha=gain)
    # in a dark frame few pixels are bright enough to clip: only those are recomputed (~3 ms on a panorama)
    r, g, b = cv2.split(image)
    clipping = np.flatnonzero(cv2.max(cv2.max(r, g), b).ravel() * gain > 255.0)
    if clipping.size:
        pixels = image.reshape(-1, 3)[clipping].astype(np.float32)
        out.reshape(-1, 3)[clipping] = np.rint(pixels * (255.0 / pixels.max(axis=1, keepdims=True)))
    return out
