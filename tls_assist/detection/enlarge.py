"""Small frames seen a second time, enlarged to the scale the detector was trained at (``detection.min_imgsz``).

The detector never enlarges a frame by itself (``plan_letterbox``: upscaling a 640-wide frame to 1280 costs 4x
and, measured on the held-out town, loses more large lights than it gains small ones). But it was trained on
tiles of 640-wide CARLA frames at their own scale, and in street scenes smaller than that it misses small
objects it finds once the frame is enlarged back. Enlarging the whole frame, though, loses what is already
large: an image that one object fills (a photo of a sign) grows past every object size trained on (GTSRB crops
enlarged to 640 px: 1489 -> 372 of 1600 read right). So, as in scale-normalised image pyramids (SNIP), each view
reports only the sizes it sees well: frames whose longest side is under ``min_side`` are seen as they are *and*
enlarged toward it (at most ``MAX_ENLARGEMENT``), and the enlarged view adds its detections under ``SMALL_PX``
tall in the frame's pixels. The two views' boxes on one object are settled by the crop classifiers' NMS after
this layer. Measured (``tls-assist eval --min-imgsz 640`` against ``0``; ``tls-assist run <crop folder>
--no-validation --set detection.min_imgsz=...``): the held-out frames at half size, lights of 15 px or more
0.912 / 0.876 -> 0.989 / 0.938 (recall / precision), all classes F1 0.809 -> 0.868; at three-quarter size F1
0.895 -> 0.900 (light precision 0.932 -> 0.905); whole crop photos read right, GTSRB 1489 -> 1551 of 1600,
``tl_crops`` 1455 -> 1450 of 1484 (enlarged to 640 without the 2x limit: 1466 and 1349).

Frames of at least ``min_side`` that the first pass sees at their own scale (not letterboxed down, not shrunk
coarse-to-fine) are not enlarged whole: a 640x380 frame enlarged 2x costs four times its own pass. Its small
objects are the lights, though: a CARLA head of 10-15 px is 2.5-4 px wide, where a box one pixel too wide misses
IoU 0.5. So only the places that may hold one are enlarged: each light proposal under ``SMALL_PX`` tall and at
least ``WINDOW_FLOOR`` sure opens a window of ``WINDOW`` frame pixels (at most ``light_windows``, surest first)
seen enlarged ``MAX_ENLARGEMENT`` times, whose light detections under ``SMALL_PX`` join the frame's (the
enlarged whole frame's small signs were mostly false alarms: 10 -> 17 on the held-out frames). Measured on the
held-out town at full size (``tls-assist eval --small-light-windows 8`` against ``0``, eleventh session): real
heads of 10-15 px 0.750 -> 0.844 of 64, lights of 15 px or more 0.991 / 0.990 -> 1.000 / 0.991; the whole
frame enlarged 2x instead (``--min-imgsz 1280``): 0.875 and 1.000 / 1.000, at four times the cost. The enlarged
view of a small frame is a frame at the detector's scale like any other, and gets light windows too (twelfth
session, against windows on frames at their own scale only): CARLA's heads of 10-15 px at half size 0.6 -> 0.7 of
10, real ones 0.844 -> 0.857 of 77; at three-quarter size lights of 15 px or more 0.990 / 0.934 -> 1.000 / 0.925.
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from tls_assist.detection.base import in_frame_pixels
from tls_assist.detection.focus import INSIDE_MARGIN, first_pass_scale, windows_around
from tls_assist.types import LIGHT_STATES, Detection

#: The most a frame is enlarged: the training tiles were enlarged up to 2x, so a frame enlarged more shows
#: objects blurrier than any trained on.
MAX_ENLARGEMENT = 2.0
#: Objects at least this tall (frame pixels) are left to the frame as it is: at full size the held-out town's
#: lights and signs of 25 px or more are found 0.98 of the time, smaller ones less often.
SMALL_PX = 25.0
#: Network input side of a light window (a multiple of the stride 32); the window is WINDOW_SIDE /
#: MAX_ENLARGEMENT = 80 frame pixels, room for a head under SMALL_PX tall and its surroundings.
WINDOW_SIDE = 160
WINDOW = int(WINDOW_SIDE / MAX_ENLARGEMENT)
#: Light proposals at least this sure open a window (whatever the detector's own floors, so that an evaluation
#: run lower opens the same windows as the pipeline): on the held-out real heads 0.03 found what 0.01 found with
#: two thirds of the windows; at the pipeline's own light floor (0.0625) 10-15 px recall was 0.781 against 0.844.
WINDOW_FLOOR = 0.03


def _centred(centre: float, extent: int) -> int:
    """The first pixel of a light window centred on ``centre``, moved inside [0, ``extent``)."""
    return int(min(max(0, round(centre - WINDOW / 2)), extent - WINDOW))


class EnlargingDetector:
    """Wraps a detector's proposals (an ``OnnxDetector``, with its coarse pass): a frame whose longest side is
    under ``min_side`` pixels is also enlarged toward it (aspect kept, bilinear, at most ``MAX_ENLARGEMENT``)
    and its detections there under ``SMALL_PX`` tall join the frame's own, in the frame's pixels. A frame the
    detector sees at its own scale (one at least that large, or the enlarged view) has up to ``light_windows``
    windows around its small light proposals seen enlarged, their small lights joining its own (0 = none)."""

    def __init__(self, detector, min_side: int, light_windows: int = 0) -> None:
        self.inner = detector
        self.min_side = int(min_side)
        self.light_windows = int(light_windows)
        self.class_names = detector.class_names
        thresholds = getattr(detector, "thresholds", None)
        if self.light_windows > 0 and thresholds is not None:
            lights = np.array([c in LIGHT_STATES for c in detector.model_classes])
            # the lights are proposed down to the window floor, whatever the detector's own floors (an
            # evaluation's are lower, the pipeline's higher): both open the same windows
            self._proposal_floors = np.where(lights & np.isfinite(thresholds),
                                             np.minimum(thresholds, WINDOW_FLOOR), thresholds).astype(np.float32)
            self._own_floors = dict(zip(detector.model_classes, thresholds.tolist()))
        else:
            self.light_windows = 0  # a test double without the session's floors: no windows

    def __getattr__(self, name: str):  # session facts and methods (detect_windows, seen) of the wrapped detector
        return getattr(self.inner, name)

    def scale(self, hw: tuple[int, int]) -> float:
        """The enlargement of a frame of ``hw`` pixels (1.0 = none)."""
        longest = max(hw)
        return min(self.min_side / longest, MAX_ENLARGEMENT) if 0 < longest < self.min_side else 1.0

    def enlarged(self, image: np.ndarray) -> np.ndarray:
        """``image`` as the enlarged view sees it (``image`` itself when it is not enlarged)."""
        s = self.scale(image.shape[:2])
        if s == 1.0:
            return image
        h, w = image.shape[:2]
        return cv2.resize(image, (max(1, round(w * s)), max(1, round(h * s))), interpolation=cv2.INTER_LINEAR)

    def small_in_enlarged(self, image: np.ndarray) -> list[Detection]:
        """The enlarged view's detections under ``SMALL_PX`` tall, in ``image``'s pixels ([] when the frame is
        not enlarged). The enlarged view is a frame at the detector's scale like any other: its small light
        proposals get light windows too."""
        seen = self.enlarged(image)
        if seen is image:
            return []
        return [d for d in in_frame_pixels(self.seen_as_it_is(seen), seen.shape[:2], image.shape[:2])
                if d.box[3] - d.box[1] < SMALL_PX]

    def has_light_windows(self, hw: tuple[int, int]) -> bool:
        """Whether a frame of ``hw`` pixels gets light windows as it is: not enlarged whole (a smaller frame gets
        them in its enlarged view), and seen by the first pass at its own scale (a frame letterboxed down or shrunk
        coarse-to-fine is not enlarged here)."""
        return self.light_windows > 0 and self.scale(hw) == 1.0 and self.inner.fixed_hw is None and \
            first_pass_scale(self.inner, hw) == 1.0

    def windows(self, image: np.ndarray, proposed: Sequence[Detection]) -> list[tuple[int, int]]:
        """Top-left corners of the light windows: one per light proposal under ``SMALL_PX`` tall and at least
        ``WINDOW_FLOOR`` sure, surest first, none for a proposal inside an earlier window."""
        h, w = image.shape[:2]
        bottom = self.inner.seen_height(h)  # no window reaches below what the detector sees
        if bottom < WINDOW or w < WINDOW:
            return []
        return windows_around(
            proposed, lambda d: d.cls in LIGHT_STATES and d.box[3] - d.box[1] < SMALL_PX and d.conf >= WINDOW_FLOOR,
            WINDOW, self.light_windows, lambda cx, cy: (_centred(cx, w), _centred(cy, bottom)), INSIDE_MARGIN)

    def small_lights_in_windows(self, image: np.ndarray, proposed: Sequence[Detection]) -> list[Detection]:
        """The light windows' detections of lights under ``SMALL_PX`` tall, in ``image``'s pixels."""
        corners = self.windows(image, proposed)
        return [d for d in self.inner.detect_windows(image, corners, WINDOW, WINDOW_SIDE)
                if d.cls in LIGHT_STATES and d.box[3] - d.box[1] < SMALL_PX]

    def seen_as_it_is(self, image: np.ndarray) -> list[Detection]:
        """The detector's detections of ``image`` at its own scale, with the small lights of its light windows
        where it gets them (:meth:`has_light_windows`)."""
        if not self.has_light_windows(image.shape[:2]):
            return self.inner.detect(image)
        proposed = self.inner.detect_at(image, self._proposal_floors)
        found = [d for d in proposed if d.conf >= self._own_floors[d.cls]]  # what the detector reports
        return _joined(found, self.small_lights_in_windows(image, proposed))

    def detect(self, image: np.ndarray) -> list[Detection]:
        if not (isinstance(image, np.ndarray) and image.ndim == 3):
            return self.inner.detect(image)  # left to the detector, whose error names what was given
        return _joined(self.seen_as_it_is(image), self.small_in_enlarged(image))


def _joined(found: list[Detection], small: list[Detection]) -> list[Detection]:
    """``found`` with ``small`` added, surest first (``found`` itself when there is nothing to add)."""
    return sorted(found + small, key=lambda d: -d.conf) if small else found
