"""How the detection stage is assembled around a session, and how its layers are found again."""

from __future__ import annotations

import numpy as np
import pytest

from tls_assist.config import LIGHT_CLASSIFIER, DetectionConfig
from tls_assist.detection import (CoarsePassDetector, CropClassifier, EnlargingDetector, FocusDetector,
                                  LampLookDetector, StageOptions, TwoStageDetector, detection_stage, layer, layers)
from tls_assist.detection.base import detect_explained
from tls_assist.types import ALL_CLASSES, Detection


class Session:
    model_classes = class_names = list(ALL_CLASSES)
    thresholds = np.full(len(ALL_CLASSES), 0.25, np.float32)

    def detect(self, image):
        return []


@pytest.mark.parametrize("options, classifiers, kinds", [
    (StageOptions(lamp_look_windows=8), True, [TwoStageDetector, LampLookDetector, Session]),
    (StageOptions(), True, [TwoStageDetector, Session]),
    (StageOptions(lamp_look_windows=8), False, [LampLookDetector, Session]),
    (StageOptions(), False, [Session]),
    (StageOptions(focus_imgsz=640), False, [FocusDetector, Session]),
    (StageOptions(focus_imgsz=640, coarse_factor=8, min_imgsz=640, lamp_look_windows=8), True,
     [TwoStageDetector, LampLookDetector, EnlargingDetector, CoarsePassDetector, FocusDetector, Session]),
])
def test_layers_outermost_first(options, classifiers, kinds):
    second = [CropClassifier(LIGHT_CLASSIFIER)] if classifiers else []
    stage = detection_stage(Session(), second, {c: 0.25 for c in ALL_CLASSES}, 0.5, options)
    assert [type(d) for d in layers(stage)] == kinds
    assert isinstance(layer(stage, Session), Session)
    assert (layer(stage, LampLookDetector) is not None) == (options.lamp_look_windows > 0)


def test_options_from_the_config_cap_what_the_detector_would_undo():
    shipped = StageOptions.from_config(DetectionConfig())
    assert shipped == StageOptions(focus_imgsz=0, panorama_focus_imgsz=640, coarse_factor=8, min_imgsz=640,
                                   small_light_windows=8, lamp_look_windows=8, lamp_look_zoom=1.5, lamp_look_rows=0.65)
    small = StageOptions.from_config(DetectionConfig(imgsz=320, rows=0.5))
    assert small.min_imgsz == 320 and small.lamp_look_rows == 0.5
    assert set(shipped.to_json()) == {"focus_imgsz", "panorama_focus_imgsz", "coarse_factor", "min_imgsz",
                                      "small_light_windows", "lamp_look_windows", "lamp_look_zoom", "lamp_look_rows"}


@pytest.mark.parametrize("focus, panorama, coarse, seen_with, same", [
    (0, 640, 8, 640, False),  # the shipped default: single frames at full resolution, the panorama coarse-to-fine
    (0, 0, 0, 0, True),
    (0, 0, 8, 0, False),  # the coarse pass never runs on the panorama
    (640, 640, 0, 640, True),
    (960, 0, 0, 0, False),
])
def test_the_panorama_options_differ_only_in_the_focus_size_and_the_coarse_pass(focus, panorama, coarse, seen_with,
                                                                                same):
    options = StageOptions(focus_imgsz=focus, panorama_focus_imgsz=panorama, coarse_factor=coarse,
                           lamp_look_windows=8)
    pano = options.for_panorama()
    assert pano.focus_imgsz == seen_with and pano.coarse_factor == 0 and (pano == options) == same
    assert {**pano.to_json(), "focus_imgsz": focus, "coarse_factor": coarse} == options.to_json()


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
