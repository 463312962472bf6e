"""The second stage: crops cut around detections, and detections re-labelled or dropped by the classifier."""

import math

import cv2
import numpy as np
import pytest
from factories import FixedDetector

from tls_assist.config import INT8_MODEL, SIGN_CLASSIFIER
from tls_assist.detection import CropClassifier, OnnxDetector, TwoStageDetector
from tls_assist.detection.crop_classifier import BACKGROUND, crop_batch
from tls_assist.errors import ModelError
from tls_assist.types import ALL_CLASSES, Detection


def test_crop_is_centred_on_the_box_with_context():
    image = np.zeros((100, 200, 3), np.uint8)
    image[40:60, 90:110] = 255  # a 20 px white square
    crop = crop_batch(image, [(90, 40, 110, 60)], size=40, context=2.0)[0]
    assert crop.shape == (3, 40, 40) and crop.dtype == np.float32
    # context 2: the square fills the middle half of the crop
    assert crop[:, 12:28, 12:28].min() == pytest.approx(1.0)
    assert crop[:, :8, :8].max() == 0.0


def test_crop_of_a_box_at_the_border_replicates_the_edge():
    image = np.full((50, 50, 3), 7, np.uint8)
    crop = crop_batch(image, [(0, 0, 10, 10)], size=20, context=3.0)[0]
    assert np.allclose(crop, 7 / 255)


class FixedClassifier:
    """Stands in for the ONNX classifier: answers one probability row per box, in order."""

    classes = ["stop", "speed_30", "speed_90", BACKGROUND]
    family = frozenset(classes[:-1])
    path = "fixed"

    def __init__(self, rows):
        self.rows = np.array(rows, np.float32)

    def probabilities(self, image, boxes):
        return self.rows[: len(boxes)]


FLOORS = {c: 0.25 for c in ALL_CLASSES}


@pytest.mark.parametrize("det, probs, expected", [
    # relabelled, scored with the geometric mean of the two confidences
    (Detection("speed_30", 0.64, (0, 0, 20, 20)), [0, 0, 1.0, 0], [("speed_90", 0.8)]),
    # kept as is when the classifier agrees
    (Detection("stop", 0.81, (0, 0, 20, 20)), [1.0, 0, 0, 0], [("stop", 0.9)]),
    # dropped as background
    (Detection("stop", 0.9, (0, 0, 20, 20)), [0.1, 0, 0, 0.9], []),
    # dropped when the combined confidence falls below the class threshold
    (Detection("speed_30", 0.3, (0, 0, 20, 20)), [0, 0.2, 0, 0], []),
    # lights are not the classifier's business
    (Detection("red", 0.5, (0, 0, 8, 20)), [0, 0, 0, 1.0], [("red", 0.5)]),
])
def test_two_stage_relabels_drops_and_passes(det, probs, expected):
    two = TwoStageDetector(FixedDetector([det]), [FixedClassifier([probs])], FLOORS)
    got = two.detect(np.zeros((32, 32, 3), np.uint8))
    assert [(d.cls, round(d.conf, 3)) for d in got] == [(c, pytest.approx(p)) for c, p in expected]


def test_two_boxes_of_one_sign_merge_after_relabelling():
    found = [Detection("speed_30", 0.5, (0, 0, 20, 20)), Detection("speed_90", 0.4, (1, 0, 21, 20))]
    two = TwoStageDetector(FixedDetector(found), [FixedClassifier([[0, 0, 1, 0], [0, 0, 1, 0]])], FLOORS)
    got = two.detect(np.zeros((32, 32, 3), np.uint8))
    assert [(d.cls, d.box) for d in got] == [("speed_90", (0, 0, 20, 20))]
    assert got[0].conf == pytest.approx(math.sqrt(0.5))


@pytest.mark.parametrize("second, second_probs, kept", [
    ((4, 4, 16, 10), [1, 0, 0, 0], 1),  # a lamp-only box inside the head's box: the same object
    ((-10, -10, 30, 40), [1, 0, 0, 0], 1),  # a loose box around it (IoU 0.2 with it): the same object
    ((10, 0, 30, 20), [1, 0, 0, 0], 2),  # half of it beside the first: another object
    ((4, 4, 16, 10), [0, 1, 0, 0], 2),  # inside, but another class: NMS is per class
])
def test_a_box_mostly_inside_a_more_confident_one_of_its_class_is_that_object(second, second_probs, kept):
    found = [Detection("stop", 0.81, (0, 0, 20, 20)), Detection("stop", 0.64, second)]
    two = TwoStageDetector(FixedDetector(found), [FixedClassifier([[1, 0, 0, 0], second_probs])], FLOORS)
    got = two.detect(np.zeros((48, 48, 3), np.uint8))
    assert len(got) == kept and got[0].box == (0, 0, 20, 20)


def test_missing_or_foreign_classifier_files_are_model_errors(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        CropClassifier(tmp_path / "none.onnx")
    with pytest.raises(ModelError, match="is a folder, not an ONNX file"):
        CropClassifier(tmp_path)
    broken = tmp_path / "broken.onnx"
    broken.write_bytes(b"not onnx")
    with pytest.raises(ModelError, match="cannot be loaded"):
        CropClassifier(broken)
    with pytest.raises(ModelError, match="metadata"):
        CropClassifier(INT8_MODEL)  # a detector, not a classifier


def test_shipped_classifier_on_real_frames(example_frames):
    classifier = CropClassifier(SIGN_CLASSIFIER)
    assert BACKGROUND in classifier.classes and classifier.family <= set(ALL_CLASSES)
    detector = OnnxDetector(INT8_MODEL, {c: 0.25 for c in ALL_CLASSES}, imgsz=640)
    two = TwoStageDetector(detector, [classifier], {c: 0.25 for c in ALL_CLASSES})
    for path in example_frames[:4]:
        image = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
        plain, refined = detector.detect(image), two.detect(image)
        lights = [d for d in plain if d.is_light]
        assert [d for d in refined if d.is_light] == lights
        assert len([d for d in refined if d.is_sign]) <= len([d for d in plain if d.is_sign])
        probs = classifier.probabilities(image, [d.box for d in plain])
        assert probs.shape == (len(plain), len(classifier.classes))
        np.testing.assert_allclose(probs.sum(axis=1), 1.0, atol=1e-4)


class LightClassifier(FixedClassifier):
    classes = ["red", "green", BACKGROUND]
    family = frozenset(classes[:-1])


def test_each_classifier_refines_its_own_family():
    found = [Detection("green", 0.81, (0, 0, 8, 20)), Detection("stop", 0.64, (30, 0, 50, 20))]
    two = TwoStageDetector(FixedDetector(found), [FixedClassifier([[1.0, 0, 0, 0]]), LightClassifier([[0, 0, 1.0]])],
                           FLOORS)
    got = two.detect(np.zeros((32, 64, 3), np.uint8))
    assert [(d.cls, round(d.conf, 3)) for d in got] == [("stop", 0.8)]  # the "green" window was background


@pytest.mark.parametrize("second, second_probs, kept", [
    # a lamp read yellow inside the surer green head: the same head, which shows one state
    ((2, 12, 8, 20), [0, 1, 0, 0], [("green", (0, 0, 8, 20))]),
    # a red box overlapping the head by IoU > 0.5: the same head
    ((0, 2, 8, 20), [1, 0, 0, 0], [("green", (0, 0, 8, 20))]),
    # a head beside it, in another state: both stay
    ((10, 0, 18, 20), [1, 0, 0, 0], [("green", (0, 0, 8, 20)), ("red", (10, 0, 18, 20))]),
])
def test_a_light_box_inside_a_surer_head_is_that_head_whatever_its_state(second, second_probs, kept):
    class HeadClassifier(FixedClassifier):
        classes = ["red", "yellow", "green", BACKGROUND]
        family = frozenset(classes[:-1])

    found = [Detection("green", 0.81, (0, 0, 8, 20)), Detection("red", 0.64, second)]
    two = TwoStageDetector(FixedDetector(found), [HeadClassifier([[0, 0, 1, 0], second_probs])], FLOORS)
    got = two.detect(np.zeros((48, 48, 3), np.uint8))
    assert [(d.cls, d.box) for d in got] == kept


def test_two_classifiers_of_one_family_are_refused():
    with pytest.raises(ModelError, match="same classes"):
        TwoStageDetector(FixedDetector([]), [FixedClassifier([]), FixedClassifier([])], FLOORS)


def test_proposals_are_the_squared_floors_and_other_classes_keep_theirs():
    from tls_assist.detection.crop_classifier import proposal_thresholds

    assert proposal_thresholds({"stop": 0.5, "red": 0.2}, [FixedClassifier([])]) == {"stop": 0.25, "red": 0.2}
    assert proposal_thresholds({"stop": 0.5}, []) == {"stop": 0.5}
    # a weak proposal the classifier is sure of reaches the floor; a pass-through class is held to its own
    found = [Detection("stop", 0.3, (0, 0, 20, 20)), Detection("red", 0.1, (30, 0, 38, 20))]
    two = TwoStageDetector(FixedDetector(found), [FixedClassifier([[1.0, 0, 0, 0]])], {"stop": 0.5, "red": 0.2})
    assert [(d.cls, round(d.conf, 3)) for d in two.detect(np.zeros((32, 64, 3), np.uint8))] == [("stop", 0.548)]


def test_the_second_stage_explains_what_it_changed():
    found = [Detection("speed_30", 0.64, (10, 0, 30, 20)), Detection("stop", 0.9, (40, 0, 60, 20)),
             Detection("stop", 0.1, (70, 0, 90, 20))]  # the weak proposal's fate is not news
    rows = [[0, 0, 1.0, 0], [0, 0, 0.1, 0.9], [0, 0, 0, 1.0]]
    two = TwoStageDetector(FixedDetector(found), [FixedClassifier(rows)], FLOORS)
    kept, notes = two.detect_explained(np.zeros((32, 100, 3), np.uint8))
    assert [d.cls for d in kept] == ["speed_90"]
    assert notes == ["speed_30 0.64 at x=10 relabelled speed_90 (1.00)", "stop 0.90 at x=40 dropped as background (0.90)"]
