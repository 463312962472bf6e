"""Small frames enlarged to the detector's training scale: what the inner layers see, and the boxes and notes that
come back in the frame's pixels."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tls_assist.config import DEFAULT_MODEL, LIGHT_CLASSIFIER
from tls_assist.detection import (CropClassifier, EnlargingDetector, OnnxDetector, TwoStageDetector, detection_stage,
                                  layers)
from tls_assist.types import ALL_CLASSES, LIGHT_STATES, Detection


class Recording:
    """A detector that reports one box at fixed pixels of whatever it is given, and remembers the shapes."""

    model_classes = class_names = list(ALL_CLASSES)
    thresholds = None

    def __init__(self):
        self.seen = []

    def detect(self, image):
        return self.detect_explained(image)[0]

    def detect_explained(self, image):
        self.seen.append(image.shape)
        return [Detection("red", 0.9, (100.0, 40.0, 110.0, 80.0))], ["red 0.90 at x=100 found by a second look"]


@pytest.mark.parametrize("hw, min_side, seen_hw, box", [
    ((190, 320), 640, (380, 640), (50.0, 20.0, 55.0, 40.0)),  # half size: enlarged 2x, boxes halved back
    ((300, 400), 640, (480, 640), (62.5, 25.0, 68.75, 50.0)),  # 1.6x
    ((480, 360), 640, (640, 480), (75.0, 30.0, 82.5, 60.0)),  # portrait: the longest side is the height
    ((380, 640), 640, (380, 640), (100.0, 40.0, 110.0, 80.0)),  # the training scale already: untouched
    ((720, 1280), 640, (720, 1280), (100.0, 40.0, 110.0, 80.0)),  # larger frames are never shrunk here
])
def test_small_frames_reach_the_inner_layers_enlarged(hw, min_side, seen_hw, box):
    inner = Recording()
    found, notes = EnlargingDetector(inner, min_side).detect_explained(np.zeros((*hw, 3), np.uint8))
    assert inner.seen == [(*seen_hw, 3)]
    assert found[0].box == pytest.approx(box) and found[0].cls == "red" and found[0].conf == 0.9
    assert notes == [f"red 0.90 at x={box[0]:.0f} found by a second look"]


def test_the_frame_handed_in_is_not_changed():
    frame = np.full((190, 320, 3), 7, np.uint8)
    EnlargingDetector(Recording(), 640).detect(frame)
    assert frame.shape == (190, 320, 3) and (frame == 7).all()


@pytest.mark.parametrize("min_side, kinds", [
    (640, [EnlargingDetector, TwoStageDetector, Recording]),
    (0, [TwoStageDetector, Recording]),
])
def test_the_stage_enlarges_outside_every_other_layer(min_side, kinds):
    stage = detection_stage(Recording(), [CropClassifier(LIGHT_CLASSIFIER)], {c: 0.25 for c in ALL_CLASSES}, 0.5,
                            min_side=min_side)
    assert [type(d) for d in layers(stage)] == kinds


def test_a_wrong_input_reaches_the_detector_as_given():
    class Strict(Recording):
        def detect_explained(self, image):
            raise ValueError(f"got {image.shape}")

    with pytest.raises(ValueError, match=r"got \(10, 10\)"):  # a grey frame is not enlarged into another shape
        EnlargingDetector(Strict(), 640).detect(np.zeros((10, 10), np.uint8))


def test_the_shipped_stage_on_a_half_size_frame_sees_it_at_full_size(example_frames):
    """On the real model: the half-size frame gives the boxes of the stage run on the same frame enlarged by
    hand, in half-size pixels, and more lights than the half-size frame seen as it is."""
    thresholds = {c: 0.25 for c in ALL_CLASSES}
    full = cv2.cvtColor(cv2.imread(str(example_frames[0])), cv2.COLOR_BGR2RGB)
    half = cv2.resize(full, (full.shape[1] // 2, full.shape[0] // 2), interpolation=cv2.INTER_AREA)
    session = OnnxDetector(DEFAULT_MODEL, thresholds, rows=0.8)
    plain = detection_stage(session, [], thresholds, 0.5, 8, 1.5, 0.65)
    enlarging = detection_stage(session, [], thresholds, 0.5, 8, 1.5, 0.65, min_side=640)
    by_hand = plain.detect(cv2.resize(half, (640, 380), interpolation=cv2.INTER_LINEAR))
    found = enlarging.detect(half)
    assert [d.cls for d in found] == [d.cls for d in by_hand]
    assert np.allclose([d.box for d in found], [np.divide(d.box, [2, 2, 2, 2]) for d in by_hand], atol=1e-3)
    lights = sum(d.cls in LIGHT_STATES for d in found)
    assert lights >= 1 and lights > sum(d.cls in LIGHT_STATES for d in plain.detect(half))
