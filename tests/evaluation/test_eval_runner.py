"""The evaluation runner sees frames as the pipeline does."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tls_assist.evaluation.dataset import load_dataset
from tls_assist.evaluation.runner import predict
from tls_assist.preprocessing.exposure import luminance_p99
from tls_assist.types import ALL_CLASSES


class RecordingDetector:
    """Reports nothing; remembers the 99th-percentile luminance of each frame it was shown."""

    model_classes = class_names = list(ALL_CLASSES)

    def __init__(self):
        self.seen = []

    def detect(self, image):
        self.seen.append(luminance_p99(image))
        return []


@pytest.mark.parametrize("dark_below, seen, brightened", [(100.0, [160, 180], 1), (0.0, [40, 180], 0)])
def test_underexposed_frames_are_brightened_as_preprocessing_does(tmp_path: Path, dark_below, seen, brightened):
    images = tmp_path / "images"
    images.mkdir()
    for name, level in (("dark.png", 40), ("bright.png", 180)):
        cv2.imwrite(str(images / name), np.full((48, 64, 3), level, np.uint8))
    dataset = load_dataset(tmp_path, names=list(ALL_CLASSES))
    detector = RecordingDetector()
    _, _, _, count = predict(detector, dataset, np.arange(len(ALL_CLASSES)), dark_below=dark_below)
    assert sorted(detector.seen) == seen and count == brightened
