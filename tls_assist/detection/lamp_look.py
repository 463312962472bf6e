"""A second look at lit lamps the detector did not propose as lights.

On the held-out CARLA town the detector's misses among lights of 15-45 px were heads it proposed as a sign, or
not at all, while the same detector finds them once the frame is enlarged 1.5x. Enlarging the whole frame costs
2.25x the inference; enlarging only small windows around lit lamps (``lamp_colour.py``) that no light proposal
covers costs a few milliseconds per window. The window's light detections join the frame's proposals, so the
light crop classifier and the thresholds judge them like any other.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import cv2
import numpy as np

from tls_assist.detection.lamp_colour import SMALL_RED_SAT_MIN, lit_mask, lit_masks
from tls_assist.detection.onnx_detector import top_rows
from tls_assist.types import LIGHT_STATES, Detection, iou

#: Network input side of a window (a multiple of the stride 32); the frame window is INPUT_SIDE / zoom pixels.
INPUT_SIDE = 160
#: Lamps larger than this (frame pixels) belong to heads of over ~55 px, which the detector does not miss; larger
#: lit regions are tail lights, signs and sunlit walls.
MAX_LAMP_PX = 12
#: A sign proposal this sure covers the lamp-coloured pixels inside it (a stop sign's red, a speed limit's rim);
#: weaker sign proposals on a lamp were the detector mistaking a head for a sign.
SIGN_COVER_CONF = 0.5
#: A window's light overlapping a proposal (or an earlier window's light) this much is the same head.
SAME_HEAD_IOU = 0.3


def lamp_spots(image: np.ndarray, max_px: int = MAX_LAMP_PX, rows: float = 1.0) -> list[tuple[float, float, int]]:
    """Lit lamp-coloured spots in the top ``rows`` fraction of an RGB frame as (centre x, centre y, lamp-coloured
    pixels), largest first: connected lit regions, at most ``max_px`` on a side and roughly round, with pixels
    of a lamp colour in them. The red bar is the small-head one: a second look verifies each spot, so missing a
    dim lamp costs more than a false spot. The colour rule runs only inside the lit regions' boxes: on the whole
    frame it cost 3x."""
    hsv = cv2.cvtColor(image[: top_rows(image.shape[0], rows)], cv2.COLOR_RGB2HSV)
    contours, _ = cv2.findContours(lit_mask(hsv), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    spots = []
    for contour in contours:
        x, y, w, h = cv2.boundingRect(contour)
        if max(w, h) > max_px or max(w, h) > 2 * min(w, h) + 1:
            continue
        coloured = max(cv2.countNonZero(m) for m in lit_masks(hsv[y:y + h, x:x + w], SMALL_RED_SAT_MIN).values())
        if coloured:
            spots.append((x + (w - 1) / 2, y + (h - 1) / 2, coloured))
    spots.sort(key=lambda s: -s[2])
    return spots


def _grown(box: Sequence[float], frac: float = 0.25) -> tuple[float, float, float, float]:
    x1, y1, x2, y2 = box
    gx, gy = frac * (x2 - x1), frac * (y2 - y1)
    return x1 - gx, y1 - gy, x2 + gx, y2 + gy


def _inside(x: float, y: float, box: Sequence[float]) -> bool:
    return box[0] <= x <= box[2] and box[1] <= y <= box[3]


class LampLookDetector:
    """Wraps an ``OnnxDetector``: after its pass, up to ``max_windows`` windows around uncovered lit lamps are
    enlarged ``zoom`` times and run through the same network; their light detections are added. Same interface
    as the detector it wraps; ``detect_explained`` also says what the second look added."""

    def __init__(self, detector, max_windows: int = 8, zoom: float = 1.5, rows: float = 1.0,
                 cover_floors: Mapping[str, float] | None = None) -> None:
        """``rows``: the top fraction of the frame searched for lamps. ``cover_floors``: the confidence a first-
        pass detection of each class needs to cover a lamp, the operating thresholds (default: the detector's
        own). A light proposed below it, as the two-stage detector's proposals may be, does not cover its lamp:
        on the held-out town such weak proposals sat on heads with a box too loose to match, and the enlarged
        view's box replaces them."""
        self.inner = detector
        self.max_windows = int(max_windows)
        self.zoom = float(zoom)
        self.rows = float(rows)
        self.window = int(round(INPUT_SIDE / self.zoom))
        if cover_floors is None:
            cover_floors = dict(zip(detector.model_classes, detector.thresholds.tolist()))
        self._cover = {c: (float(t) if c in LIGHT_STATES else max(float(t), SIGN_COVER_CONF))
                       for c, t in cover_floors.items()}
        self.class_names = detector.class_names

    def __getattr__(self, name: str):  # session facts (provider, input shape) of the wrapped detector
        return getattr(self.inner, name)

    def detect(self, image: np.ndarray) -> list[Detection]:
        return self.detect_explained(image)[0]

    def _covers(self, d: Detection) -> bool:
        """Whether a first-pass detection is sure enough to cover the lamps under it (and, for a light, to stand
        against a window's light)."""
        return d.conf >= self._cover.get(d.cls, np.inf)

    def windows(self, image: np.ndarray, found: Sequence[Detection]) -> list[tuple[int, int]]:
        """Top-left corners of the windows to look at: one per uncovered lamp, largest lamps first, none whose
        lamp sits in the central half of an earlier window."""
        h, w = image.shape[:2]
        size = self.window
        if self.max_windows <= 0 or h < size or w < size:
            return []
        covers = [_grown(d.box) for d in found if self._covers(d)]
        corners: list[tuple[int, int]] = []
        for cx, cy, _ in lamp_spots(image, rows=self.rows):
            if any(_inside(cx, cy, b) for b in covers):
                continue
            if any(abs(cx - x - size / 2) < size / 4 and abs(cy - y - size / 2) < size / 4 for x, y in corners):
                continue
            corners.append((int(min(max(0, round(cx - size / 2)), w - size)),
                            int(min(max(0, round(cy - size / 2)), h - size))))
            if len(corners) >= self.max_windows:
                break
        return corners

    def detect_explained(self, image: np.ndarray) -> tuple[list[Detection], list[str]]:
        found = self.inner.detect(image)
        corners = self.windows(image, found)
        if not corners:
            return found, []
        # Known lights (at or above the operating floor) always stand; otherwise, of a window light and a
        # first-pass light on the same head, the more confident stays. Decisions depend only on how two
        # confidences compare, so `tls-assist eval`, which runs the detector lower for AP, keeps exactly what
        # the pipeline keeps at the operating thresholds.
        lights = [d for d in found if d.cls in LIGHT_STATES]
        known = [d for d in lights if self._covers(d)]
        weak = [d for d in lights if not self._covers(d)]
        seen = sorted((d for d in self.inner.detect_windows(image, corners, self.window, INPUT_SIDE)
                       if d.cls in LIGHT_STATES), key=lambda d: -d.conf)
        added: list[Detection] = []
        for d in seen:
            if all(iou(d.box, k.box) <= SAME_HEAD_IOU for k in known + added) and \
                    all(w.conf < d.conf or iou(d.box, w.box) <= SAME_HEAD_IOU for w in weak):
                added.append(d)
        replaced = {id(w) for w in weak if any(a.conf > w.conf and iou(a.box, w.box) > SAME_HEAD_IOU for a in added)}
        kept = [d for d in found if id(d) not in replaced]
        notes = [f"{d.cls} {d.conf:.2f} at x={d.box[0]:.0f} found by a second look at a lit lamp" for d in added
                 if self._covers(d)]
        return sorted(kept + added, key=lambda d: -d.conf), notes
