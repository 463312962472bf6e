"""Crops for the sign classifier: positives per labelled sign, backgrounds from lights, hard negatives and
random boxes (no torch needed for this part)."""

import shutil

import numpy as np

from tls_assist.training.crop_classifier import CLASSES, CROP_SIZE, collect_crops, confusion
from tls_assist.types import ALL_CLASSES, Detection


class OneFalseAlarm:
    """The detector of hard-negative mining: one sign false alarm far from any label, one on the label."""

    def detect(self, image):
        return [Detection("stop", 0.3, (5, 5, 25, 25)), Detection("yield", 0.9, (200, 100, 230, 130))]


def test_collect_crops_labels_every_source(tmp_path, example_frames):
    images, labels = tmp_path / "images", tmp_path / "labels"
    images.mkdir()
    labels.mkdir()
    for frame in example_frames[:2]:
        shutil.copy(frame, images / frame.name)
        # a yield sign at (200..230, 100..130) and a red light, in a 640 x 380 frame
        (labels / f"{frame.stem}.txt").write_text(
            f"{ALL_CLASSES.index('yield')} {215 / 640} {115 / 380} {30 / 640} {30 / 380}\n"
            f"{ALL_CLASSES.index('red')} {400 / 640} {50 / 380} {8 / 640} {20 / 380}\n")
    x, y, counts = collect_crops(images, labels, OneFalseAlarm(), np.random.default_rng(0), copies=3, jitter=0.1)
    assert x.shape[1:] == (3, CROP_SIZE, CROP_SIZE) and len(x) == len(y)
    assert counts["sign"] == 6 and counts["light"] == 2 and counts["hard_negative"] == 2
    assert (y == CLASSES.index("yield")).sum() == 6
    assert (y == CLASSES.index("background")).sum() == counts["light"] + counts["hard_negative"] + counts["random"]
    assert 0.0 <= float(x.min()) and float(x.max()) <= 1.0


def test_confusion_counts_and_accuracy():
    report = confusion(np.array([0, 0, 1, 5]), np.array([0, 1, 1, 5]))
    assert report["accuracy"] == 0.75
    assert report["per_class"]["stop"] == {"n": 2, "recall": 0.5}
    assert report["per_class"]["speed_30"]["recall"] is None
