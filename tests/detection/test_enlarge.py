"""Small frames also seen enlarged to the detector's training scale: the views the inner detector gets, and which
of the enlarged view's boxes come back, in the frame's pixels."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from factories import LAMP_LOOK as LOOK
from tls_assist.config import DEFAULT_MODEL, LIGHT_CLASSIFIER
from tls_assist.detection import (CropClassifier, EnlargingDetector, OnnxDetector, StageOptions, TwoStageDetector,
                                  detection_stage, layers)
from tls_assist.detection.enlarge import SMALL_PX
from tls_assist.types import ALL_CLASSES, LIGHT_STATES, Detection, iou


class Recording:
    """A detector that reports one box at fixed pixels of whatever it is given, and remembers the shapes."""

    model_classes = class_names = list(ALL_CLASSES)
    thresholds = None

    def __init__(self):
        self.seen = []

    def detect(self, image):
        self.seen.append(image.shape)
        return [Detection("red", 0.9, (100.0, 40.0, 110.0, 80.0))]


@pytest.mark.parametrize("hw, min_side, seen, boxes", [
    # half size: also seen 2x, where the box is 40 px tall: 20 px in the frame, small, so it joins
    ((190, 320), 640, [(190, 320, 3), (380, 640, 3)], [(100, 40, 110, 80), (50.0, 20.0, 55.0, 40.0)]),
    # 1.6x: 25 px in the frame, not under SMALL_PX: the frame's own view alone reports it
    ((300, 400), 640, [(300, 400, 3), (480, 640, 3)], [(100, 40, 110, 80)]),
    # portrait: the longest side is the height
    ((320, 240), 640, [(320, 240, 3), (640, 480, 3)], [(100, 40, 110, 80), (50.0, 20.0, 55.0, 40.0)]),
    # a crop photo: enlarged 2x at most (MAX_ENLARGEMENT), not 640 / 48
    ((48, 45), 640, [(48, 45, 3), (96, 90, 3)], [(100, 40, 110, 80), (50.0, 20.0, 55.0, 40.0)]),
    ((380, 640), 640, [(380, 640, 3)], [(100, 40, 110, 80)]),  # the training scale already: seen once
    ((720, 1280), 640, [(720, 1280, 3)], [(100, 40, 110, 80)]),  # larger frames are never shrunk here
])
def test_small_frames_are_also_seen_enlarged_for_small_objects(hw, min_side, seen, boxes):
    inner = Recording()
    found = EnlargingDetector(inner, min_side).detect(np.zeros((*hw, 3), np.uint8))
    assert inner.seen == seen
    assert [d.box for d in found] == [pytest.approx(b) for b in boxes]
    assert all(d.cls == "red" and d.conf == 0.9 for d in found)


def test_the_frame_handed_in_is_not_changed():
    frame = np.full((190, 320, 3), 7, np.uint8)
    EnlargingDetector(Recording(), 640).detect(frame)
    assert frame.shape == (190, 320, 3) and (frame == 7).all()


@pytest.mark.parametrize("min_side, kinds", [
    (640, [TwoStageDetector, EnlargingDetector, Recording]),
    (0, [TwoStageDetector, Recording]),
])
def test_the_enlarged_view_is_a_proposal_layer_under_the_crop_classifiers(min_side, kinds):
    stage = detection_stage(Recording(), [CropClassifier(LIGHT_CLASSIFIER)], {c: 0.25 for c in ALL_CLASSES}, 0.5,
                            StageOptions(min_imgsz=min_side))
    assert [type(d) for d in layers(stage)] == kinds


def test_a_wrong_input_reaches_the_detector_as_given():
    class Strict(Recording):
        def detect(self, image):
            raise ValueError(f"got {image.shape}")

    with pytest.raises(ValueError, match=r"got \(10, 10\)"):  # a grey frame is not enlarged into another shape
        EnlargingDetector(Strict(), 640).detect(np.zeros((10, 10), np.uint8))


def test_the_shipped_stage_on_a_half_size_frame_finds_more_lights_and_keeps_the_large_objects(example_frames):
    """On the real model: with the enlarged view a half-size frame gives more lights than seen as it is, and
    every object of SMALL_PX or more the frame's own view reports is still there."""
    thresholds = {c: 0.25 for c in ALL_CLASSES}
    full = cv2.cvtColor(cv2.imread(str(example_frames[0])), cv2.COLOR_BGR2RGB)
    half = cv2.resize(full, (full.shape[1] // 2, full.shape[0] // 2), interpolation=cv2.INTER_AREA)
    session = OnnxDetector(DEFAULT_MODEL, thresholds, rows=0.8)
    classifiers = [CropClassifier(LIGHT_CLASSIFIER)]
    plain = detection_stage(session, classifiers, thresholds, 0.5, LOOK).detect(half)
    found = detection_stage(session, classifiers, thresholds, 0.5, replace(LOOK, min_imgsz=640)).detect(half)
    lights = sum(d.cls in LIGHT_STATES for d in found)
    assert lights >= 1 and lights > sum(d.cls in LIGHT_STATES for d in plain)
    for d in plain:
        if d.box[3] - d.box[1] >= SMALL_PX:
            assert any(f.cls == d.cls and iou(f.box, d.box) > 0.5 for f in found), d
