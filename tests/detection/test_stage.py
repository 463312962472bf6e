"""How the detection stage is assembled around a session, and how its layers are found again."""

from __future__ import annotations

import pytest

from tls_assist.config import LIGHT_CLASSIFIER
from tls_assist.detection import CropClassifier, LampLookDetector, TwoStageDetector, detection_stage, layer, layers
from tls_assist.types import ALL_CLASSES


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
