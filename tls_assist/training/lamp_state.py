"""Derive a traffic-light state from the lit lamp colour inside a CARLA ``traffic_light`` box.

The CARLA object-detection pack boxes traffic lights without a state. This module counts the *lit* pixels
(``detection/lamp_colour.py``: bright, strongly saturated, per lamp colour band) inside each box. The dominant
colour wins if it has enough lit pixels and clearly beats the runner-up; otherwise the box gets ``None``
(ignore: heads seen from the back or side show a pinkish, weakly saturated top plate and no lit lamp, and tiny
distant heads are often too blurred to tell). ``off`` is never assigned: a dark, facing head cannot be told from
a back view with this rule, so such boxes are ignored too.

Pure numpy / OpenCV; no torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Sequence

import cv2
import numpy as np

from tls_assist.detection.lamp_colour import LAMP_COLOURS, RED_SAT_MIN, SMALL_RED_SAT_MIN, lit_masks

#: Heads under this many pixels tall are read with the lower true-red saturation bar (``SMALL_RED_SAT_MIN``):
#: a back plate that small shows too few pixels to pass MIN_LIT_PIXELS at that brightness.
SMALL_HEAD_PX = 15
MIN_LIT_PIXELS = 2
MIN_LIT_FRACTION = 0.01
DOMINANCE = 2.0
#: A split red/amber vote is red when the lit pixels' centroid lies in the top part of the box.
RED_MAX_CENTROID = 0.42

STATES = LAMP_COLOURS


@dataclass(frozen=True)
class LampReading:
    """Lit-pixel counts per colour and the derived state (``None`` = ignore the box)."""

    state: str | None
    counts: dict
    area: int


def classify_crop(crop_bgr: np.ndarray) -> LampReading:
    """State of one traffic-light crop (BGR uint8)."""
    if crop_bgr.ndim != 3 or crop_bgr.shape[0] == 0 or crop_bgr.shape[1] == 0:
        return LampReading(None, {k: 0 for k in STATES}, 0)
    hsv = cv2.cvtColor(crop_bgr, cv2.COLOR_BGR2HSV)
    masks = lit_masks(hsv, SMALL_RED_SAT_MIN if crop_bgr.shape[0] < SMALL_HEAD_PX else RED_SAT_MIN)
    counts = {k: int(cv2.countNonZero(m)) for k, m in masks.items()}
    area = int(crop_bgr.shape[0] * crop_bgr.shape[1])
    need = max(MIN_LIT_PIXELS, MIN_LIT_FRACTION * area)
    warm = counts["red"] + counts["yellow"]
    if warm >= need and warm >= DOMINANCE * counts["green"]:
        # Red vs amber: the hue bands touch in CARLA's orange-bloomed red lamp, so a split vote is settled by
        # where the lit pixels sit in the head (red lamp on top, amber in the middle).
        if counts["red"] >= DOMINANCE * counts["yellow"]:
            return LampReading("red", counts, area)
        if counts["yellow"] >= DOMINANCE * counts["red"]:
            return LampReading("yellow", counts, area)
        ys, _ = np.nonzero(masks["red"] | masks["yellow"])
        cy = (ys.mean() + 0.5) / crop_bgr.shape[0]
        return LampReading("red" if cy < RED_MAX_CENTROID else "yellow", counts, area)
    if counts["green"] >= need and counts["green"] >= DOMINANCE * warm:
        return LampReading("green", counts, area)
    return LampReading(None, counts, area)


def yolo_to_xyxy(row: Sequence[float], width: int, height: int) -> tuple[int, int, int, int]:
    """Normalised YOLO ``xc yc w h`` to integer pixel ``x1 y1 x2 y2`` (clipped, x2/y2 exclusive)."""
    xc, yc, w, h = (float(v) for v in row)
    x1 = int(np.floor((xc - w / 2) * width))
    y1 = int(np.floor((yc - h / 2) * height))
    x2 = int(np.ceil((xc + w / 2) * width))
    y2 = int(np.ceil((yc + h / 2) * height))
    return max(0, x1), max(0, y1), min(width, x2), min(height, y2)


def classify_box(image_bgr: np.ndarray, box: Sequence[int]) -> LampReading:
    """State of the light in pixel box ``(x1, y1, x2, y2)`` of a BGR image."""
    x1, y1, x2, y2 = (int(v) for v in box)
    return classify_crop(image_bgr[y1:y2, x1:x2])


def mask_boxes(image_bgr: np.ndarray, boxes: Iterable[Sequence[int]], pad: int = 2) -> np.ndarray:
    """Return a copy with each box (grown by ``pad`` px) filled with the mean colour of a ring around it,
    then blurred, so an ignored object is neither a positive nor a hard negative."""
    out = image_bgr.copy()
    H, W = out.shape[:2]
    for box in boxes:
        x1, y1, x2, y2 = (int(v) for v in box)
        x1, y1, x2, y2 = max(0, x1 - pad), max(0, y1 - pad), min(W, x2 + pad), min(H, y2 + pad)
        if x2 <= x1 or y2 <= y1:
            continue
        r = max(3, (x2 - x1) // 3, (y2 - y1) // 6)
        rx1, ry1, rx2, ry2 = max(0, x1 - r), max(0, y1 - r), min(W, x2 + r), min(H, y2 + r)
        ring = out[ry1:ry2, rx1:rx2].astype(np.float32)
        inner = np.zeros(ring.shape[:2], bool)
        inner[y1 - ry1:y2 - ry1, x1 - rx1:x2 - rx1] = True
        pix = ring[~inner]
        mean = pix.mean(axis=0) if len(pix) else ring.reshape(-1, 3).mean(axis=0)
        out[y1:y2, x1:x2] = mean.astype(np.uint8)
        k = 2 * max(1, r // 2) + 1
        region = out[ry1:ry2, rx1:rx2]
        out[ry1:ry2, rx1:rx2] = cv2.GaussianBlur(region, (k, k), 0)
    return out
