"""Lamp-only light boxes completed to their head by the second stage."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from factories import FixedDetector

from tls_assist.config import LIGHT_CLASSIFIER
from tls_assist.detection import CropClassifier, TwoStageDetector
from tls_assist.detection.crop_classifier import BACKGROUND
from tls_assist.detection.light_heads import HEAD_ASPECT, MAX_COMPLETIONS, MIN_LAMP_PX, head_hypotheses
from tls_assist.training.dataset import default_data_root
from tls_assist.types import ALL_CLASSES, Detection, iou

FLOORS = {c: 0.25 for c in ALL_CLASSES}


@pytest.mark.parametrize("box, image_height, expected", [
    # a 10 px lamp: heads of three lamps with it on top, in the middle, at the bottom
    ((100, 100, 110, 110), 380, [(100, 100, 110, 130), (100, 90, 110, 120), (100, 80, 110, 110)]),
    # a lamp with its bloom, taller than wide: the lamp's centre stays the centre of its third
    ((100, 100, 110, 116), 380, [(100, 103, 110, 133), (100, 93, 110, 123), (100, 83, 110, 113)]),
    # near the top and bottom of the image the heads are clipped to it
    ((0, 2, 10, 12), 25, [(0, 2, 10, 25), (0, 0, 10, 22), (0, 0, 10, 12)]),
    # already head-shaped, or too small a lamp: nothing to complete
    ((100, 100, 110, 100 + 10 * HEAD_ASPECT), 380, []),
    ((100, 100, 100 + MIN_LAMP_PX - 1, 100 + MIN_LAMP_PX - 1), 380, []),
])
def test_head_hypotheses(box, image_height, expected):
    assert head_hypotheses(box, image_height) == [pytest.approx(h) for h in expected]


class HeadReader:
    """A light classifier double that reads ``state`` at ``prob`` only from the crop of one head box, and
    background from anything else; remembers the boxes it was asked about."""

    classes = ["red", "yellow", "green", BACKGROUND]
    family = frozenset(classes[:-1])
    path = "head reader"

    def __init__(self, head, state="yellow", prob=0.95):
        self.head, self.state, self.prob, self.asked = head, state, prob, []

    def probabilities(self, image, boxes):
        self.asked.extend(boxes)
        rows = np.zeros((len(boxes), len(self.classes)), np.float32)
        for row, box in zip(rows, boxes):
            sure = iou(box, self.head) > 0.9
            row[self.classes.index(self.state if sure else BACKGROUND)] = self.prob if sure else 1.0
            row[-1] += 0.0 if not sure else 1.0 - self.prob
        return rows


LAMP = (100, 100, 110, 110)
MIDDLE_HEAD = (100, 90, 110, 120)


@pytest.mark.parametrize("proposal, reader, expected", [
    # a lamp-only box read as background: replaced by the head the classifier is sure of, with its state
    (Detection("red", 0.64, LAMP), HeadReader(MIDDLE_HEAD), [("yellow", MIDDLE_HEAD)]),
    # the classifier unsure of every head: the lamp stays background and is dropped
    (Detection("red", 0.64, LAMP), HeadReader(MIDDLE_HEAD, prob=0.6), []),
    # a weak proposal (the pipeline proposes down to the square of the floor) completed and scored as usual
    (Detection("red", 0.09, LAMP), HeadReader(MIDDLE_HEAD, prob=1.0), [("yellow", MIDDLE_HEAD)]),
    # a head-shaped box the classifier rejects is not stretched further
    (Detection("red", 0.64, MIDDLE_HEAD), HeadReader((100, 60, 110, 150)), []),
    # a lamp the classifier accepts keeps its own box
    (Detection("yellow", 0.64, LAMP), HeadReader(LAMP), [("yellow", LAMP)]),
])
def test_lamp_only_boxes_are_completed_to_a_head_the_classifier_is_sure_of(proposal, reader, expected):
    two = TwoStageDetector(FixedDetector([proposal]), [reader], FLOORS)
    got, notes = two.detect_explained(np.zeros((380, 640, 3), np.uint8))
    assert [(d.cls, d.box) for d in got] == [(c, pytest.approx(b)) for c, b in expected]
    assert any("completed to its head" in n for n in notes) == bool(expected and expected[0][1] != proposal.box)


def test_only_background_lamps_of_the_light_family_are_completed():
    sign_reader = HeadReader(MIDDLE_HEAD)
    sign_reader.classes = ["stop", "speed_30", "speed_90", BACKGROUND]
    sign_reader.state, sign_reader.family = "stop", frozenset(sign_reader.classes[:-1])
    two = TwoStageDetector(FixedDetector([Detection("stop", 0.64, LAMP)]), [sign_reader], FLOORS)
    assert two.detect(np.zeros((380, 640, 3), np.uint8)) == []
    assert sign_reader.asked == [LAMP]  # a sign's box is never stretched into a head


needs_data = pytest.mark.skipif(not (Path(default_data_root()) / "carla_od" / "images").is_dir(),
                                reason="no CARLA pack")


@needs_data
def test_the_shipped_classifier_completes_a_real_amber_lamp():
    """Town02 (held out) renders an amber lamp as a bloom over a 6 px head; the detector boxed only the bloom.
    The shipped classifier calls that crop background, and the head around it yellow."""
    image = cv2.cvtColor(cv2.imread(str(Path(default_data_root()) / "carla_od/images/Town02_003000.jpg")),
                         cv2.COLOR_BGR2RGB)
    head = (373.0, 157.0, 379.0, 186.0)  # the labelled head (label sheets: yellow)
    bloom = (372.7, 163.8, 382.9, 179.1)  # the detector's proposal of it
    classifier = CropClassifier(LIGHT_CLASSIFIER)
    assert classifier.classes[int(np.argmax(classifier.probabilities(image, [bloom])[0]))] == BACKGROUND
    two = TwoStageDetector(FixedDetector([Detection("yellow", 0.4, bloom)]), [classifier], FLOORS)
    [light] = two.detect(image)
    assert light.cls == "yellow" and iou(light.box, head) >= 0.5


def test_at_most_max_completions_lamps_a_frame_are_tried_the_surest_first():
    lamps = [Detection("red", 0.3 + 0.1 * i, (100 + 20 * i, 100, 110 + 20 * i, 110))
             for i in range(MAX_COMPLETIONS + 2)]
    reader = HeadReader(MIDDLE_HEAD)
    TwoStageDetector(FixedDetector(lamps), [reader], FLOORS).detect(np.zeros((380, 640, 3), np.uint8))
    completed = reader.asked[len(lamps):]  # after the one crop per proposal, three heads per lamp tried
    assert len(completed) == 3 * MAX_COMPLETIONS
    assert {h[0] for h in completed} == {d.box[0] for d in lamps[-MAX_COMPLETIONS:]}


@needs_data
def test_the_shipped_pipeline_tells_the_agent_of_the_held_out_amber_light():
    """End to end, shipped config: the frame's only light is the amber head above. The stage-7 detector boxed
    only the lamp's bloom (background to the light classifier), so the frame had no light until head completion
    (the unit test above keeps that case); the stage-8 detector boxes head and bloom together, which the
    classifier reads as yellow. Either way the agent is
    told of the amber light and of no speed limit (the round lamp was once also proposed as a 30 sign)."""
    from tls_assist.config import load_config
    from tls_assist.pipeline import Pipeline

    image = cv2.cvtColor(cv2.imread(str(Path(default_data_root()) / "carla_od/images/Town02_003000.jpg")),
                         cv2.COLOR_BGR2RGB)
    result = Pipeline(load_config()).step(image)
    assert result.error is None and result.light_raw == "yellow"
    assert "yellow" in result.light_message.lower() or "amber" in result.light_message.lower()
    [light] = [d for d in result.detections if d.is_light]
    x1, y1, x2, y2 = light.box
    assert x1 <= 376 <= x2 and y1 <= 171.5 <= y2  # on the labelled head (its centre)
    assert not any(d.cls.startswith("speed") for d in result.detections)


@pytest.mark.parametrize("conf, completed", [(0.05, False), (0.07, True)])  # the pipeline proposes down to 0.0625
def test_an_evaluation_at_a_low_floor_completes_the_lamps_the_pipeline_completes(conf, completed):
    """`tls-assist eval` asks for everything down to a low floor (for AP) and passes the operating thresholds:
    which lamps are completed follows the latter, as in the pipeline."""
    low = {c: 0.001 for c in ALL_CLASSES}
    two = TwoStageDetector(FixedDetector([Detection("red", conf, LAMP)]), [HeadReader(MIDDLE_HEAD)], low,
                           operating=FLOORS)
    got = two.detect(np.zeros((380, 640, 3), np.uint8))
    assert [d.box for d in got if d.cls == "yellow"] == ([pytest.approx(MIDDLE_HEAD)] if completed else [])
    # the lamp itself stays background when it is not completed: nothing is reported at all
    assert len(got) == int(completed)


class SignReader:
    """A sign classifier double that reads every crop as ``sign`` at 0.9."""

    classes = ["stop", "speed_30", BACKGROUND]
    family = frozenset(classes[:-1])
    path = "sign reader"

    def __init__(self, sign="speed_30"):
        self.sign = sign

    def probabilities(self, image, boxes):
        rows = np.zeros((len(boxes), len(self.classes)), np.float32)
        rows[:, self.classes.index(self.sign)] = 0.9
        rows[:, -1] = 0.1
        return rows


ELSEWHERE = (300, 100, 312, 112)


@pytest.mark.parametrize("lights, reader, floors, signs_left", [
    # the lamp completed to a head: the sign the detector also saw on the lamp is that lamp
    ([Detection("red", 0.64, LAMP)], HeadReader(MIDDLE_HEAD), FLOORS, [ELSEWHERE]),
    # no head completed (the classifier unsure of every head): the sign stays
    ([Detection("red", 0.64, LAMP)], HeadReader(MIDDLE_HEAD, prob=0.6), FLOORS, [LAMP, ELSEWHERE]),
    # a light read from its own box at under SURE_HEAD_CONF is no proof against the sign (a red head's box around
    # a sign on its pole): sqrt(0.64 x 0.95) = 0.78
    ([Detection("yellow", 0.64, MIDDLE_HEAD)], HeadReader(MIDDLE_HEAD), FLOORS, [LAMP, ELSEWHERE]),
    # one read at sqrt(0.9 x 0.95) = 0.92, surer than the sign (sqrt(0.5 x 0.9) = 0.67), is: its lamp is no sign
    ([Detection("yellow", 0.9, MIDDLE_HEAD)], HeadReader(MIDDLE_HEAD), FLOORS, [ELSEWHERE]),
    # a sure red one is not (a photo's red rim, a stop sign on its pole boxed as a red head)
    ([Detection("red", 0.9, MIDDLE_HEAD)], HeadReader(MIDDLE_HEAD, state="red"), FLOORS, [LAMP, ELSEWHERE]),
    # a completed head too weak to be reported at the operating threshold proves nothing either
    ([Detection("red", 0.07, LAMP)], HeadReader(MIDDLE_HEAD, prob=0.8), FLOORS, [LAMP, ELSEWHERE]),
])
def test_signs_on_the_lamp_of_a_completed_or_sure_head_are_dropped(lights, reader, floors, signs_left):
    signs = [Detection("stop", 0.5, LAMP), Detection("stop", 0.5, ELSEWHERE)]
    two = TwoStageDetector(FixedDetector(lights + signs), [SignReader(), reader], floors)
    got, notes = two.detect_explained(np.zeros((380, 640, 3), np.uint8))
    assert sorted(d.box for d in got if d.cls == "speed_30") == sorted(signs_left)
    assert any("dropped: the lamp of the" in n for n in notes) == (len(signs_left) == 1)


def test_a_sign_surer_than_the_head_around_it_stays():
    """A sure head does not take a sign surer than itself (a sign on its pole boxed with a head)."""
    two = TwoStageDetector(FixedDetector([Detection("yellow", 0.9, MIDDLE_HEAD), Detection("stop", 0.99, LAMP)]),
                           [SignReader(), HeadReader(MIDDLE_HEAD, prob=0.75)], FLOORS)
    got = two.detect(np.zeros((380, 640, 3), np.uint8))  # head sqrt(0.9 x 0.75) = 0.82, sign sqrt(0.99 x 0.9) = 0.94
    assert {d.cls for d in got} == {"yellow", "speed_30"}


def test_an_evaluation_at_a_low_floor_drops_the_lamp_signs_the_pipeline_drops():
    """At a low floor a completed head under the operating threshold is still reported (for AP), but the sign on
    its lamp stays, as in the pipeline."""
    low = {c: 0.001 for c in ALL_CLASSES}
    lights = [Detection("red", 0.07, LAMP)]  # completed (>= 0.0625), reported at sqrt(0.07 x 0.8) = 0.24 < 0.25
    two = TwoStageDetector(FixedDetector(lights + [Detection("stop", 0.5, LAMP)]),
                           [SignReader(), HeadReader(MIDDLE_HEAD, prob=0.8)], low, operating=FLOORS)
    got = two.detect(np.zeros((380, 640, 3), np.uint8))
    assert {d.cls for d in got} == {"yellow", "speed_30"}
