"""Small street scenes enlarged to the scale the detector was trained at (``detection.min_imgsz``, off by default).

The detector never enlarges a frame by itself (``plan_letterbox``: upscaling a 640-wide frame to 1280 costs 4x
and, measured on the held-out town, loses more large lights than it gains small ones). But it was trained on
tiles of 640-wide CARLA frames at their own scale, and in street scenes smaller than that it misses what it finds
once the frame is enlarged back (held-out frames at half size, enlarged 2x: lights of 15 px or more 0.912 ->
0.978 recall). This layer enlarges frames whose longest side is under ``min_side`` to it before everything else
of the stage (the second look and the crop classifiers see the enlarged frame too) and hands the boxes back in
the frame's own pixels. It is off by default: an image that one object fills (a photo of a sign) is enlarged
past every object size trained on, and the object is lost (GTSRB crops: 1489 -> 372 of 1600 read right).
"""

from __future__ import annotations

import re

import cv2
import numpy as np

from tls_assist.detection.base import detect_explained
from tls_assist.types import Detection

#: The notes of the inner layers name positions as "at x=<pixels>" of the frame they saw.
_POSITION = re.compile(r"at x=(-?\d+)")


class EnlargingDetector:
    """Wraps a detection stage: frames whose longest side is under ``min_side`` pixels are enlarged to it
    (aspect kept, bilinear) before ``detector`` sees them; boxes and notes come back in the frame's pixels. Frames
    at least that large reach ``detector`` untouched."""

    def __init__(self, detector, min_side: int) -> None:
        self.inner = detector
        self.min_side = int(min_side)
        self.class_names = detector.class_names

    def __getattr__(self, name: str):  # session facts (provider, input shape) of the wrapped detector
        return getattr(self.inner, name)

    def scale(self, hw: tuple[int, int]) -> float:
        """The enlargement of a frame of ``hw`` pixels (1.0 = none)."""
        longest = max(hw)
        return self.min_side / longest if 0 < longest < self.min_side else 1.0

    def enlarged(self, image: np.ndarray) -> np.ndarray:
        """``image`` as the inner layers see it."""
        s = self.scale(image.shape[:2])
        if s == 1.0:
            return image
        h, w = image.shape[:2]
        return cv2.resize(image, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_LINEAR)

    def detect(self, image: np.ndarray) -> list[Detection]:
        return self.detect_explained(image)[0]

    def detect_explained(self, image: np.ndarray) -> tuple[list[Detection], list[str]]:
        # anything but an H x W x C array goes through untouched, so the detector's error names what was given
        seen = self.enlarged(image) if isinstance(image, np.ndarray) and image.ndim == 3 else image
        found, notes = detect_explained(self.inner, seen)
        if seen is image:
            return found, notes
        # the exact ratios of the two sizes, not the nominal scale: rounding made the enlarged frame's sides
        sx, sy = seen.shape[1] / image.shape[1], seen.shape[0] / image.shape[0]
        boxes = [Detection(d.cls, d.conf, (d.box[0] / sx, d.box[1] / sy, d.box[2] / sx, d.box[3] / sy))
                 for d in found]
        return boxes, [_POSITION.sub(lambda m: f"at x={int(m.group(1)) / sx:.0f}", n) for n in notes]
