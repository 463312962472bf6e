"""Large frames seen shrunk first, then at full resolution only where small objects may be
(``detection.focus_imgsz``).

The network's work grows with the frame's area: the 576x1280 part of a 720x1280 panorama that the detector sees
costs about four times a 640-wide CARLA frame, and on a 2-core CPU without int8 dot products that one pass is
most of the detection stage. Most of that area holds no small object. So, as in AutoFocus (Najibi et al.,
"AutoFocus: Efficient Multi-Scale Inference", ICCV 2019: a coarse pass, then high resolution only on the chips
likely to hold small objects), a frame whose longest side is over ``max_side`` is seen shrunk to it, where the
lights and signs that are not small are found as in any frame of the training size; each proposal of the shrunk
pass that is small in the frame (under ``SMALL_PX`` tall) and at least ``WINDOW_FLOOR`` sure marks a window of
``WINDOW`` frame pixels that runs at full resolution, as the full frame would have been seen there. A window's
detections replace the shrunk pass's boxes inside it that are small enough to open a window themselves;
taller ones compete with them in the crop classifiers' NMS. Lit lamps that the shrunk pass did not propose at all are
the second look's (:mod:`lamp_look`), which looks at full resolution anyway.
"""

from __future__ import annotations

from typing import Callable, Sequence

import cv2
import numpy as np

from tls_assist.detection.base import in_frame_pixels
from tls_assist.types import Detection, family, iou

#: Side of a full-resolution window, frame pixels (= network pixels: the window is not enlarged). A head or a
#: sign under SMALL_PX tall fits with its surroundings; 160 is also the second look's network side.
WINDOW = 160
#: The network's coarsest stride (YOLO's P5 head).
STRIDE = 32
#: Proposals at least this tall (frame pixels) get no window: at half size they are >= 50 px in the shrunk
#: pass's input, and a window of WINDOW px would hold them with little around. Windows for proposals under 50 px
#: only lost medium heads that the shrunk pass boxes loosely (IoU 0.44 on the held-out frames side by side).
#: Shrunk-pass boxes under this tall inside a window are replaced by the window's detections: the window sees
#: them at full resolution (until the sixteenth session only those under 50 px; replacing up to 100 px:
#: tls_assist/detection/README.md, "Coarse-to-fine").
SMALL_PX = 100.0
#: A shrunk-pass box this far inside a window's edges (frame pixels) was seen whole by the window.
INSIDE_MARGIN = 2.0
#: Shrunk-pass proposals at least this sure mark a window (whatever the detector's own floor): at half size
#: 91.5 % of the held-out town's lights and signs of 15-25 px and 96 % of those of 25-50 px are proposed at
#: 0.01 or more (IoU > 0.1), against 84.5 % and 92 % at the pipeline's floor 0.0625.
WINDOW_FLOOR = 0.01
#: Two window boxes of one family overlapping more than this are one object seen by two windows.
SAME_OBJECT_IOU = 0.5


def _on_grid(start: float, last: int) -> int:
    """A window's first pixel on the network's coarsest stride grid (within [0, last]), so that the window sees
    the frame through the same grid as a full-resolution pass (the network is not shift-invariant)."""
    return int(min(max(0, round(start / STRIDE) * STRIDE), last))


def _small(d: Detection) -> bool:
    """Whether ``d`` is small enough to open a window, and so to be replaced by a window's view of it."""
    return d.box[3] - d.box[1] < SMALL_PX


def _inside(box: Sequence[float], corner: tuple[int, int], size: int, margin: float = INSIDE_MARGIN) -> bool:
    x, y = corner
    return box[0] >= x + margin and box[1] >= y + margin and box[2] <= x + size - margin and \
        box[3] <= y + size - margin


def windows_around(found: Sequence[Detection], wanted: Callable[[Detection], bool], size: int, max_windows: int,
                   place: Callable[[float, float], tuple[int, int]], margin: float = 0.0) -> list[tuple[int, int]]:
    """Top-left corners of up to ``max_windows`` windows of ``size`` pixels: one per detection of ``found`` that
    ``wanted`` accepts, surest first, none for one already inside an earlier window (``margin`` pixels in);
    ``place`` gives the corner of the window around a box centre (x, y)."""
    corners: list[tuple[int, int]] = []
    for d in sorted(found, key=lambda d: -d.conf):
        if len(corners) >= max_windows:
            break
        if not wanted(d) or any(_inside(d.box, c, size, margin) for c in corners):
            continue
        corners.append(place((d.box[0] + d.box[2]) / 2, (d.box[1] + d.box[3]) / 2))
    return corners


def first_pass_scale(detector, hw: tuple[int, int]) -> float:
    """The scale at which the first pass of ``detector`` (an ``OnnxDetector``, or a layer over one) sees a frame
    of ``hw`` pixels: its letterbox scale, times the coarse-to-fine shrinking where a ``FocusDetector`` among its
    layers sees the frame shrunk first."""
    focus = detector
    while not isinstance(focus, FocusDetector) and "inner" in vars(focus):
        focus = vars(focus)["inner"]
    shrink = focus.scale(hw) if isinstance(focus, FocusDetector) else 1.0
    h, w = round(hw[0] * shrink), round(hw[1] * shrink)
    return shrink * detector.plan((detector.seen_height(h), w)).scale


class FocusDetector:
    """Wraps an ``OnnxDetector``: frames whose longest side is over ``max_side`` are seen shrunk to it, and up
    to ``max_windows`` full-resolution windows around its small proposals of at least ``window_floor`` (whatever
    the detector's own floors, so that an evaluation run lower opens the same windows as the pipeline) see those
    places as the full frame would. Frames no larger than ``max_side`` are seen as they are. Same interface as
    the detector it wraps."""

    def __init__(self, detector, max_side: int, max_windows: int = 8, window_floor: float = WINDOW_FLOOR) -> None:
        self.inner = detector
        self.max_side = int(max_side)
        self.max_windows = int(max_windows)
        # the shrunk pass proposes down to the window floor for the classes the detector reports, whatever its
        # own floors (an evaluation's are lower, the pipeline's higher): both pick the same windows
        self._shrunk_floors = np.where(np.isfinite(detector.thresholds),
                                       np.minimum(detector.thresholds, window_floor), np.inf).astype(np.float32)
        self._own_floors = dict(zip(detector.model_classes, detector.thresholds.tolist()))
        self.window_floor = float(window_floor)
        self.class_names = detector.class_names

    def __getattr__(self, name: str):  # session facts and methods (detect_windows, seen, plan) of the wrapped one
        return getattr(self.inner, name)

    def scale(self, hw: tuple[int, int]) -> float:
        """The shrinking of a frame of ``hw`` pixels for the first pass (1.0 = seen as it is; always for a model
        with a fixed input shape, which would letterbox the shrunk frame back to that shape)."""
        longest = max(hw)
        if self.max_side <= 0 or longest <= self.max_side or self.inner.fixed_hw is not None:
            return 1.0
        return self.max_side / longest

    def shrunk_hw(self, hw: tuple[int, int]) -> tuple[int, int]:
        """The size of a frame of ``hw`` pixels as the first pass sees it (before the detector's top rows)."""
        s = self.scale(hw)
        return max(1, round(hw[0] * s)), max(1, round(hw[1] * s))

    def shrunk(self, image: np.ndarray) -> np.ndarray:
        """The frame as the first pass sees it (``image`` itself when it is not shrunk)."""
        h, w = self.shrunk_hw(image.shape[:2])
        return image if (h, w) == image.shape[:2] else cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)

    def shrunk_pass(self, image: np.ndarray) -> list[Detection]:
        """The first pass over the frame shrunk to ``max_side``, down to the window floor, boxes in the frame's
        pixels."""
        small = self.shrunk(image)
        return in_frame_pixels(self.inner.detect_at(small, self._shrunk_floors), small.shape[:2], image.shape[:2])

    def windows(self, image: np.ndarray, found: Sequence[Detection]) -> list[tuple[int, int]]:
        """Top-left corners of the full-resolution windows: one per small proposal of at least the window floor,
        surest first, none for a proposal already inside an earlier window."""
        h, w = image.shape[:2]
        bottom = self.inner.seen_height(h)  # no window reaches below what the detector sees
        if bottom < WINDOW or w < WINDOW:
            return []
        return windows_around(
            found, lambda d: _small(d) and d.conf >= self.window_floor, WINDOW,
            self.max_windows, lambda cx, cy: (_on_grid(cx - WINDOW / 2, w - WINDOW), _on_grid(cy - WINDOW / 2,
                                                                                             bottom - WINDOW)))

    def detect(self, image: np.ndarray) -> list[Detection]:
        if not isinstance(image, np.ndarray) or image.ndim != 3 or self.scale(image.shape[:2]) == 1.0:
            return self.inner.detect(image)  # the detector's own error names a wrong input
        proposed = self.shrunk_pass(image)
        corners = self.windows(image, proposed)
        found = [d for d in proposed if d.conf >= self._own_floors[d.cls]]  # what the detector itself reports
        kept = [d for d in found if not (_small(d) and any(_inside(d.box, c, WINDOW) for c in corners))]
        seen: list[Detection] = []
        for d in sorted(self.inner.detect_windows(image, corners, WINDOW, WINDOW), key=lambda d: -d.conf):
            if all(family(d.cls) != family(s.cls) or iou(d.box, s.box) <= SAME_OBJECT_IOU for s in seen):
                seen.append(d)
        return sorted(kept + seen, key=lambda d: -d.conf)
