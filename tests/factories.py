"""Small builders for test values (importable because pytest puts this folder on sys.path via conftest.py)."""

from __future__ import annotations

import cv2
import numpy as np

from tls_assist.detection.stage import StageOptions
from tls_assist.types import ALL_CLASSES, Detection

#: the second look as shipped (detection.lamp_look_*), every other layer of the stage off
LAMP_LOOK = StageOptions(lamp_look_windows=8, lamp_look_zoom=1.5, lamp_look_rows=0.65)


def det(cls: str, conf: float = 0.9, box: tuple[float, float, float, float] = (100, 100, 110, 125)) -> Detection:
    return Detection(cls, conf, box)


def at(cls: str, x: float, conf: float = 0.9, size: float = 20) -> Detection:
    """A detection whose box starts at column ``x`` (so boxes of one test do not overlap unless meant to)."""
    return Detection(cls, conf, (x, 100, x + size * 0.5, 100 + size))


def hsv_colour(h: int, s: int, v: int) -> tuple[int, int, int]:
    """BGR tuple of an OpenCV HSV colour."""
    px = cv2.cvtColor(np.uint8([[[h, s, v]]]), cv2.COLOR_HSV2BGR)[0, 0]
    return tuple(int(c) for c in px)


def head(lamps: list[tuple[float, tuple[int, int, int]]], h: int = 30, w: int = 12,
         housing=(40, 30, 30)) -> np.ndarray:
    """A traffic-light head: dark housing (BGR) with lit discs at relative heights ``fy`` in the given HSV
    colours."""
    img = np.full((h, w, 3), housing, np.uint8)
    for fy, hsv in lamps:
        cv2.circle(img, (w // 2, int(fy * h)), max(1, w // 4), hsv_colour(*hsv), -1)
    return img


class WindowSession:
    """A session double for the layers that open windows (coarse-to-fine, small-light windows): ``proposed`` is
    what a pass at the floors asked for finds, ``windowed`` what the windows find, each box kept when it lies
    inside one of them; remembers the shapes, floors and corners it was asked for, and checks each window's sizes
    (frame and network pixels) against ``window``."""

    model_classes = class_names = list(ALL_CLASSES)
    fixed_hw = None

    def __init__(self, proposed=(), windowed=(), floor=0.0625, rows=0.8, window=(None, None)):
        self.proposed, self.windowed, self.window = list(proposed), list(windowed), window
        self.thresholds = np.full(len(ALL_CLASSES), floor, np.float32)
        self.rows = rows
        self.shapes, self.floors, self.corners = [], [], []

    def seen_height(self, height):
        return int(round(height * self.rows))

    def detect_at(self, image, floors):
        self.shapes.append(image.shape[:2])
        self.floors.append(np.asarray(floors))
        return [d for d in self.proposed if d.conf >= floors[ALL_CLASSES.index(d.cls)]]

    def detect_windows(self, image, corners, size, side):
        assert (size, side) == self.window
        self.corners.append(list(corners))
        return [d for d in self.windowed if any(x <= d.box[0] and d.box[2] <= x + size and y <= d.box[1] and
                                                d.box[3] <= y + size for x, y in corners)]


class FixedDetector:
    """A detector double that reports the same detections for every image."""

    class_names = list(ALL_CLASSES)

    def __init__(self, found):
        self.found = found

    def detect(self, image):
        return list(self.found)
