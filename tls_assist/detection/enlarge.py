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
"""

from __future__ import annotations

import cv2
import numpy as np

from tls_assist.detection.base import in_frame_pixels
from tls_assist.types import Detection

#: The most a frame is enlarged: the training tiles were enlarged up to 2x, so a frame enlarged more shows
#: objects blurrier than any trained on.
MAX_ENLARGEMENT = 2.0
#: Objects at least this tall (frame pixels) are left to the frame as it is: at full size the held-out town's
#: lights and signs of 25 px or more are found 0.98 of the time, smaller ones less often.
SMALL_PX = 25.0


class EnlargingDetector:
    """Wraps a detector's proposals (an ``OnnxDetector``, with its coarse pass): a frame whose longest side is
    under ``min_side`` pixels is also enlarged toward it (aspect kept, bilinear, at most ``MAX_ENLARGEMENT``)
    and its detections there under ``SMALL_PX`` tall join the frame's own, in the frame's pixels. Frames at
    least that large are seen once."""

    def __init__(self, detector, min_side: int) -> None:
        self.inner = detector
        self.min_side = int(min_side)
        self.class_names = detector.class_names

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
        not enlarged)."""
        # anything but an H x W x C array is left to the detector, whose error names what was given
        seen = self.enlarged(image) if isinstance(image, np.ndarray) and image.ndim == 3 else image
        if seen is image:
            return []
        return [d for d in in_frame_pixels(self.inner.detect(seen), seen.shape[:2], image.shape[:2])
                if d.box[3] - d.box[1] < SMALL_PX]

    def detect(self, image: np.ndarray) -> list[Detection]:
        found = self.inner.detect(image)
        small = self.small_in_enlarged(image)
        return sorted(found + small, key=lambda d: -d.conf) if small else found
