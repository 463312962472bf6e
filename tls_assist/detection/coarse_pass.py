"""A coarse pass for objects too large for the detector's first pass.

The detector learned lights and signs of 8-80 px, enlarged up to 2x in training. Held-out real signs pasted into
1280x760 frames (``python -m tls_assist.evaluation.large_objects``) were found, right class at IoU >= 0.5, in 48
of 48 frames at 120 px tall, 25 at 240 px and none at 360 or 480 px; real heads 23, 19, 2, 0 of 24. A car camera
rarely sees a light or sign that close, but a photo taken at a crossing does. So the frame is run a second time
shrunk ``factor`` times further than the first pass's own letterbox scale, where such an object is of a size the
network knows; the coarse pass's detections at least ``LARGE_PX`` tall (in the first pass's network pixels) join
the first pass's and replace its less confident boxes of the same family on the same object (decided by
comparing two confidences only, so ``tls-assist eval``, which runs the detector lower, keeps what the pipeline
keeps at the operating thresholds). At the default factor 8 the coarse input of a 720x1280 panorama is 96x160
pixels: ~1/60 of the first pass's work (64x96 when the panorama is seen coarse-to-fine, its first pass at half
size).
"""

from __future__ import annotations

import cv2
import numpy as np

from tls_assist.detection.base import in_frame_pixels
from tls_assist.detection.focus import first_pass_scale
from tls_assist.types import Detection, family, iou

#: The smallest object (first-pass network pixels) the coarse pass reports: the first pass finds every held-out
#: sign at 120 px and half of them at 240 px; below, a box from 8x fewer pixels would be the looser one.
LARGE_PX = 200
#: A coarse detection overlapping a first-pass detection of its family this much is the same object; the coarse
#: box replaces it when more confident: at 240 px the first pass boxed held-out GTSRB signs with IoU 0.4-0.55 and
#: often the wrong class (stop for a speed limit), the coarse pass with IoU 0.8-0.94 and the right one.
SAME_OBJECT_IOU = 0.3


class CoarsePassDetector:
    """Wraps an ``OnnxDetector``: its pass, then one over the frame shrunk ``factor`` times more, whose large
    detections are added in place of the first pass's less confident boxes on the same objects. Same interface
    as the detector it wraps (the second look reaches the session's window method through it)."""

    def __init__(self, detector, factor: int = 8) -> None:
        self.inner = detector
        self.factor = int(factor)
        self.class_names = detector.class_names

    def __getattr__(self, name: str):  # session facts and methods (detect_windows, seen) of the wrapped detector
        return getattr(self.inner, name)

    def coarse(self, image: np.ndarray) -> list[Detection]:
        """The coarse pass's large detections, in frame pixels."""
        h, w = image.shape[:2]
        first = first_pass_scale(self.inner, (h, w))
        scale = first / self.factor
        small_w, small_h = round(w * scale), round(h * scale)
        if min(small_w, small_h) < 8 or self.inner.fixed_hw is not None:
            return []  # a frame this small holds no object too large for the first pass
        small = cv2.resize(image, (small_w, small_h), interpolation=cv2.INTER_AREA)
        return [d for d in in_frame_pixels(self.inner.detect(small), small.shape[:2], (h, w))
                if (d.box[3] - d.box[1]) * first >= LARGE_PX]

    def detect(self, image: np.ndarray) -> list[Detection]:
        return self._with_large(image, self.inner.detect(image))

    def detect_at(self, image: np.ndarray, floors: np.ndarray) -> list[Detection]:
        """The first pass at ``floors`` (one per model class) instead of its own, with the coarse pass's large
        detections at its own: filtered at the own floors, what ``detect`` gives (a box under a floor suppresses
        no surer one in NMS, nor does it outrank a coarse box)."""
        return self._with_large(image, self.inner.detect_at(image, floors))

    def _with_large(self, image: np.ndarray, found: list[Detection]) -> list[Detection]:
        if self.factor <= 1:
            return found
        large = self.coarse(image)
        if not large:
            return found
        kept = [d for d in found if all(family(d.cls) != family(c.cls) or d.conf >= c.conf
                                        or iou(d.box, c.box) <= SAME_OBJECT_IOU for c in large)]
        return sorted(kept + large, key=lambda d: -d.conf)
