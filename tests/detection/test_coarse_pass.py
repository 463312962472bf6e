"""The coarse pass for objects too large for the first: which of its detections join (a recording test double
for the session), and a real sign far larger than any trained on, found by the shipped model only with it."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tls_assist.config import DEFAULT_MODEL
from tls_assist.detection import CoarsePassDetector, OnnxDetector, StageOptions, detection_stage, layers
from tls_assist.detection.coarse_pass import LARGE_PX
from tls_assist.detection.focus import first_pass_scale
from tls_assist.detection.lamp_look import LampLookDetector
from tls_assist.detection.yolo_decode import plan_letterbox
from tls_assist.training.dataset import default_data_root
from tls_assist.types import ALL_CLASSES, Detection


class Session:
    """A session double: the first pass (full-size frame) returns ``fine``; the shrunk frame returns ``coarse``,
    in the shrunk frame's pixels. Remembers the shapes it was given."""

    model_classes = class_names = list(ALL_CLASSES)
    thresholds = None
    imgsz, fixed_hw, rows = 1280, None, 1.0

    def __init__(self, fine=(), coarse=()):
        self.fine, self.coarse, self.seen = list(fine), list(coarse), []

    def seen_height(self, height):
        return height

    def plan(self, hw):
        return plan_letterbox(hw, self.imgsz, self.fixed_hw)

    def detect(self, image):
        self.seen.append(image.shape[:2])
        return list(self.fine if len(self.seen) == 1 else self.coarse)


FRAME = np.zeros((720, 1280, 3), np.uint8)
BIG_STOP = Detection("stop", 0.8, (40.0, 10.0, 80.0, 50.0))  # 40 px in the 90x160 coarse frame = 320 px


LOOSE_SPEED = Detection("speed_60", 0.5, (330.0, 90.0, 630.0, 390.0))  # the first pass on the same sign
SURE_SPEED = Detection("speed_60", 0.9, (330.0, 90.0, 630.0, 390.0))
SMALL_RED = Detection("red", 0.7, (100.0, 100.0, 110.0, 125.0))


@pytest.mark.parametrize("fine, coarse, expected", [
    ([], [BIG_STOP], ["stop"]),  # a large sign the first pass missed
    ([], [Detection("stop", 0.8, (40.0, 10.0, 50.0, 20.0))], []),  # 80 px: the first pass's job
    ([LOOSE_SPEED], [BIG_STOP], ["stop"]),  # the coarse box replaces a less confident one on the same object
    ([SURE_SPEED], [BIG_STOP], ["speed_60", "stop"]),  # ... and joins a more confident one
    ([Detection("red", 0.6, (330.0, 90.0, 630.0, 390.0))], [BIG_STOP], ["stop", "red"]),  # another family stays
    ([SMALL_RED, LOOSE_SPEED], [BIG_STOP], ["stop", "red"]),  # a small object elsewhere stays
])
def test_large_coarse_detections_join_the_first_pass(fine, coarse, expected):
    session = Session(fine, coarse)
    found = CoarsePassDetector(session, 8).detect(FRAME)
    assert session.seen == [(720, 1280), (90, 160)]  # the frame, then shrunk 8x
    assert [d.cls for d in found] == expected  # most confident first
    assert all(d.box == pytest.approx((320.0, 80.0, 640.0, 400.0)) for d in found if d.cls == "stop")
    assert 320 >= LARGE_PX > 80


@pytest.mark.parametrize("focus, first_scale, coarse_hw", [
    (0, 1.0, (90, 160)),  # the panorama at full resolution: shrunk 8x
    (640, 0.5, (45, 80)),  # seen coarse-to-fine at half size first: 8x further than that half size
])
def test_the_coarse_pass_shrinks_from_the_first_pass_scale(focus, first_scale, coarse_hw):
    session = Session([], [])
    session.thresholds = np.full(len(ALL_CLASSES), 0.25, np.float32)
    session.detect_windows = lambda image, corners, size, side: []
    session.detect_at = lambda image, floors: session.detect(image)
    stage = detection_stage(session, [], {c: 0.25 for c in ALL_CLASSES}, 0.5,
                            StageOptions(focus_imgsz=focus, coarse_factor=8))
    coarse = layers(stage)[0]
    assert isinstance(coarse, CoarsePassDetector) and first_pass_scale(coarse.inner, (720, 1280)) == first_scale
    stage.detect(FRAME)
    assert session.seen[-1] == coarse_hw


def test_off_runs_the_first_pass_only():
    session = Session([], [BIG_STOP])
    assert CoarsePassDetector(session, 1).detect(FRAME) == [] and session.seen == [(720, 1280)]


def test_the_stage_puts_the_coarse_pass_next_to_the_session():
    stage = detection_stage(Session(), [], {c: 0.25 for c in ALL_CLASSES}, 0.5,
                            StageOptions(lamp_look_windows=8, coarse_factor=8))
    assert [type(d) for d in layers(stage)] == [LampLookDetector, CoarsePassDetector, Session]
    assert not any(isinstance(d, CoarsePassDetector) for d in layers(
        detection_stage(Session(), [], {c: 0.25 for c in ALL_CLASSES}, 0.5, StageOptions(lamp_look_windows=8))))


def test_a_sign_larger_than_any_trained_on_is_found_with_the_coarse_pass(example_frames):
    """The shipped model: a GTSRB stop sign 480 px tall pasted into an enlarged CARLA frame."""
    crops = sorted((Path(default_data_root()) / "gtsrb_crops" / "stop").glob("*.png"))
    if not crops:
        pytest.skip("the gtsrb_crops pack is not here")
    frame = cv2.resize(cv2.imread(str(example_frames[0])), (1280, 760))
    sign = cv2.resize(cv2.imread(str(crops[0])), (480, 480))
    frame[40:520, 400:880] = sign
    rgb = cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
    session = OnnxDetector(DEFAULT_MODEL, {c: 0.25 for c in ALL_CLASSES}, rows=0.8)

    def big_stops(stage):
        return [d for d in stage.detect(rgb) if d.cls == "stop" and d.box[3] - d.box[1] > 300]

    assert not big_stops(detection_stage(session, [], {}, 0.5))
    assert big_stops(detection_stage(session, [], {}, 0.5, StageOptions(coarse_factor=8)))
