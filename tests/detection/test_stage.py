"""How the detection stage is assembled around a session, and how its layers are found again."""

from __future__ import annotations

import pytest

from tls_assist.config import LIGHT_CLASSIFIER
from tls_assist.detection import CropClassifier, LampLookDetector, TwoStageDetector, detection_stage, layer, layers
from tls_assist.detection.base import detect_explained
from tls_assist.types import ALL_CLASSES, Detection


class Session:
    model_classes = class_names = list(ALL_CLASSES)
    thresholds = None

    def detect(self, image):
        return []


@pytest.mark.parametrize("windows, classifiers, kinds", [
    (8, True, [TwoStageDetector, LampLookDetector, Session]),
    (0, True, [TwoStageDetector, Session]),
    (8, False, [LampLookDetector, Session]),
    (0, False, [Session]),
])
def test_layers_outermost_first(windows, classifiers, kinds):
    second = [CropClassifier(LIGHT_CLASSIFIER)] if classifiers else []
    stage = detection_stage(Session(), second, {c: 0.25 for c in ALL_CLASSES}, 0.5, windows)
    assert [type(d) for d in layers(stage)] == kinds
    assert isinstance(layer(stage, Session), Session)
    assert (layer(stage, LampLookDetector) is not None) == (windows > 0)


class Explaining(Session):
    def detect_explained(self, image):
        return [Detection("red", 0.9, (0, 0, 4, 8))], ("red 0.90 found by a second look",)


@pytest.mark.parametrize("detector, n_found, notes", [
    (Session(), 0, []),  # a plain detector (or a test double) explains nothing
    (Explaining(), 1, ["red 0.90 found by a second look"]),
])
def test_detect_explained_of_any_detector(detector, n_found, notes):
    found, said = detect_explained(detector, None)
    assert len(found) == n_found and said == notes and isinstance(said, list)
