"""The second look at lit lamps: spot finding (table of synthetic spots), window choice and merging (a recording
test double for the session), and the window mapping on the shipped model with a real frame."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from factories import LAMP_LOOK as LOOK
from factories import det
from tls_assist.config import DEFAULT_MODEL, LIGHT_CLASSIFIER
from tls_assist.detection import (CropClassifier, LampLookDetector, OnnxDetector, StageOptions, TwoStageDetector,
                                  detection_stage)
from tls_assist.detection.lamp_look import INPUT_SIDE, lamp_spots
from tls_assist.types import ALL_CLASSES, LIGHT_STATES, iou

RED, AMBER, GREEN = (255, 40, 20), (255, 190, 0), (40, 255, 90)


def scene(spots=(), size=(200, 320)) -> np.ndarray:
    """A dark grey RGB frame with filled rectangles (x, y, w, h, colour)."""
    image = np.full((*size, 3), 40, np.uint8)
    for x, y, w, h, colour in spots:
        image[y:y + h, x:x + w] = colour
    return image


@pytest.mark.parametrize("spot, found", [
    ((100, 50, 4, 4, RED), True),            # a small lit red lamp
    ((100, 50, 3, 3, AMBER), True),
    ((100, 50, 5, 5, GREEN), True),
    ((100, 50, 1, 1, RED), True),            # a distant head's one-pixel lamp
    ((100, 50, 30, 30, RED), False),         # too large for a lamp the detector misses: a sign, a wall
    ((100, 50, 2, 10, RED), False),          # a streak, not a round lamp
    ((100, 50, 4, 4, (150, 110, 110)), False),  # dull pink: not lit
    ((100, 50, 4, 4, (90, 20, 10)), False),     # dark red: not lit
    ((100, 50, 4, 4, (240, 240, 240)), False),  # white: not saturated
])
def test_lamp_spots(spot, found):
    spots = lamp_spots(scene([spot]))
    assert bool(spots) == found
    if found:
        x, y, w, h, _ = spot
        cx, cy, area = spots[0]
        assert (cx, cy, area) == pytest.approx((x + (w - 1) / 2, y + (h - 1) / 2, w * h))


def test_spots_come_largest_first():
    spots = lamp_spots(scene([(20, 20, 2, 2, RED), (200, 20, 6, 6, GREEN), (100, 20, 4, 4, AMBER)]))
    assert [s[2] for s in spots] == [36, 16, 4]


class FakeSession:
    """Stands in for OnnxDetector: fixed first-pass detections, and records the windows it is asked to run."""

    model_classes = list(ALL_CLASSES)
    class_names = list(ALL_CLASSES)

    def __init__(self, found=(), in_windows=()):
        self.found, self.in_windows, self.asked = list(found), list(in_windows), []
        self.thresholds = np.full(len(ALL_CLASSES), 0.0625, np.float32)

    def detect(self, image):
        return list(self.found)

    def detect_windows(self, image, corners, size, side):
        self.asked.append((list(corners), size, side))
        return list(self.in_windows)


LAMP = (150, 80, 4, 4, RED)  # centre (151.5, 81.5)


@pytest.mark.parametrize("found, windows", [
    ([], 1),                                               # nothing proposed there: look again
    ([det("red", 0.3, (145, 75, 158, 110))], 0),           # a light proposal covers the lamp
    ([det("red", 0.03, (145, 75, 158, 110))], 0 + 1),      # ... but not one below the proposal floor
    ([det("yield", 0.3, (140, 70, 162, 92))], 1),          # a weak sign proposal on a lamp: a head taken for a sign
    ([det("stop", 0.8, (140, 70, 162, 92))], 0),           # a sure sign: its red is no lamp
    ([det("red", 0.9, (10, 10, 20, 40))], 1),              # a light elsewhere covers nothing here
])
def test_which_lamps_get_a_second_look(found, windows):
    session = FakeSession(found)
    LampLookDetector(session, max_windows=8, zoom=1.5).detect(scene([LAMP]))
    assert sum(len(c) for c, _, _ in session.asked) == windows


def test_windows_hold_their_lamp_inside_the_frame_and_do_not_repeat():
    look = LampLookDetector(FakeSession(), max_windows=8, zoom=1.5)
    size = look.window
    assert size == round(INPUT_SIDE / 1.5)
    frame = scene([(2, 3, 4, 4, RED), (310, 190, 4, 4, GREEN), (150, 80, 4, 4, RED), (156, 84, 3, 3, AMBER)])
    corners = look.windows(frame, [])
    assert len(corners) == 3  # the amber lamp lies in the central half of the red one's window
    for x, y in corners:
        assert 0 <= x <= 320 - size and 0 <= y <= 200 - size
    assert LampLookDetector(FakeSession(), max_windows=2).windows(frame, []) == corners[:2]
    assert LampLookDetector(FakeSession(), max_windows=0).windows(frame, []) == []
    assert look.windows(frame[:50, :50], []) == []  # smaller than a window: no second look


def test_only_new_lights_are_added_and_explained():
    known = det("red", 0.9, (10, 10, 20, 40))
    session = FakeSession([known], in_windows=[
        det("red", 0.7, (148, 78, 156, 104)),   # the head at the lamp: added
        det("red", 0.6, (149, 79, 157, 105)),   # the same head again: dropped
        det("yield", 0.9, (100, 100, 120, 120)),  # the look adds lights only
        det("green", 0.8, (11, 11, 21, 41)),    # a head the first pass already has
    ])
    found, notes = LampLookDetector(session).detect_explained(scene([LAMP]))
    assert [(d.cls, d.conf) for d in found] == [("red", 0.9), ("red", 0.7)]
    assert notes == ["red 0.70 at x=148 found by a second look at a lit lamp"]


def test_the_stage_explains_through_the_classifier():
    session = FakeSession(in_windows=[det("red", 0.7, (148, 78, 156, 104))])
    stage = detection_stage(session, [CropClassifier(LIGHT_CLASSIFIER)], {c: 0.25 for c in ALL_CLASSES}, 0.5,
                            StageOptions(lamp_look_windows=4))
    assert isinstance(stage, TwoStageDetector) and isinstance(stage.inner, LampLookDetector)
    _, notes = stage.detect_explained(scene([LAMP]))
    assert any("second look" in n for n in notes)
    assert detection_stage(session, [], {}, 0.5, StageOptions(lamp_look_windows=0)) is session
    signs_only = FakeSession()
    signs_only.class_names = ["stop", "yield"]
    assert detection_stage(signs_only, [], {}, 0.5, StageOptions(lamp_look_windows=8)) is signs_only


@pytest.fixture(scope="module")
def lights_session():
    return OnnxDetector(DEFAULT_MODEL, {c: 0.25 for c in LIGHT_STATES}, imgsz=640)


@pytest.mark.parametrize("zoom", [1.0, 1.25, 1.5])  # the large head of this frame fills a 2x window
def test_window_boxes_map_back_to_the_frame(lights_session, example_frames, zoom):
    image = cv2.cvtColor(cv2.imread(str(example_frames[6])), cv2.COLOR_BGR2RGB)
    first = lights_session.detect(image)
    assert first, "no light on the frame with a large red light"
    light = first[0]
    size = round(INPUT_SIDE / zoom)
    cx, cy = (light.box[0] + light.box[2]) / 2, (light.box[1] + light.box[3]) / 2
    h, w = image.shape[:2]
    corner = (int(min(max(0, cx - size / 2), w - size)), int(min(max(0, cy - size / 2), h - size)))
    again = lights_session.detect_windows(image, [corner], size, INPUT_SIDE)
    assert max(iou(d.box, light.box) for d in again if d.cls == light.cls) > 0.7
    for d in again:  # every box lies inside its window
        assert corner[0] <= d.box[0] <= d.box[2] <= corner[0] + size
        assert corner[1] <= d.box[1] <= d.box[3] <= corner[1] + size


@pytest.mark.parametrize("weak_conf, window_conf, kept", [
    (0.10, 0.70, ["window"]),            # a weak first-pass box on the head: the enlarged view replaces it
    (0.20, 0.15, ["first"]),             # ... unless the window is less sure
    (0.30, 0.90, ["first"]),             # a light at the operating floor stands
])
def test_window_and_first_pass_lights_on_one_head(weak_conf, window_conf, kept):
    first = det("red", weak_conf, (146, 76, 157, 110))
    window = det("red", window_conf, (147, 77, 156, 106))
    session = FakeSession([first], in_windows=[window])
    look = LampLookDetector(session, cover_floors={c: 0.25 for c in ALL_CLASSES})
    found = look.detect(scene([LAMP]))
    assert found == [{"first": first, "window": window}[k] for k in kept]


def _rounded(d):
    return d.cls, round(d.conf, 4), tuple(round(v, 2) for v in d.box)


def test_eval_keeps_what_the_pipeline_keeps(example_frames):
    """`tls-assist eval` runs the detector at 0.001 (for AP) and filters at the operating thresholds; the
    pipeline proposes at the two-stage floors. With the second look on, both must report the same."""
    from tls_assist.config import SIGN_CLASSIFIER
    from tls_assist.detection.crop_classifier import proposal_thresholds

    classifiers = [CropClassifier(SIGN_CLASSIFIER), CropClassifier(LIGHT_CLASSIFIER)]
    operating = {c: 0.25 for c in ALL_CLASSES}
    low = {c: 0.001 for c in ALL_CLASSES}
    in_operation = detection_stage(OnnxDetector(DEFAULT_MODEL, proposal_thresholds(operating, classifiers)),
                                   classifiers, operating, 0.5, LOOK)
    in_eval = detection_stage(OnnxDetector(DEFAULT_MODEL, low), classifiers, low, 0.5, LOOK, operating)
    looked = 0
    for path in example_frames:
        image = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
        looked += bool(in_operation.inner.windows(image, in_operation.inner.inner.detect(image)))
        expected = sorted(_rounded(d) for d in in_operation.detect(image))
        got = sorted(_rounded(d) for d in in_eval.detect(image) if d.conf >= operating[d.cls])
        assert got == expected, path.name
    assert looked, "no example frame had a lamp to look at"


def test_a_batch_of_windows_finds_what_one_window_at_a_time_finds(example_frames):
    session = OnnxDetector(DEFAULT_MODEL, {c: 0.01 for c in ALL_CLASSES}, imgsz=640)
    image = cv2.cvtColor(cv2.imread(str(example_frames[6])), cv2.COLOR_BGR2RGB)
    corners, size = [(0, 0), (300, 100), (533, 273)], 107
    batched = session.detect_windows(image, corners, size, INPUT_SIDE)
    one_by_one = []
    for x, y in corners:
        window = cv2.resize(image[y:y + size, x:x + size], (INPUT_SIDE, INPUT_SIDE), interpolation=cv2.INTER_LINEAR)
        s = INPUT_SIDE / size
        one_by_one += [(d.cls, (d.box[0] / s + x, d.box[1] / s + y, d.box[2] / s + x, d.box[3] / s + y))
                       for d in session.detect(window)
                       if min(d.box[:2]) >= 1 and max(d.box[2:]) <= INPUT_SIDE - 1]
    assert one_by_one, "nothing detected in any window"
    assert [d.cls for d in batched] == [c for c, _ in one_by_one]
    np.testing.assert_allclose([d.box for d in batched], [b for _, b in one_by_one], atol=1e-3)
