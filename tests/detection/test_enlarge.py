"""Small frames also seen enlarged to the detector's training scale: the views the inner detector gets, and which
of the enlarged view's boxes come back, in the frame's pixels."""

from __future__ import annotations

from dataclasses import replace

import cv2
import numpy as np
import pytest

from factories import LAMP_LOOK as LOOK, WindowSession
from tls_assist.config import DEFAULT_MODEL, LIGHT_CLASSIFIER
from tls_assist.detection import (CropClassifier, EnlargingDetector, OnnxDetector, StageOptions, TwoStageDetector,
                                  detection_stage, layers)
from tls_assist.detection.enlarge import SMALL_PX, WINDOW, WINDOW_FLOOR, WINDOW_SIDE
from tls_assist.detection.yolo_decode import plan_letterbox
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


# --- light windows: frames not enlarged whole, seen enlarged around their small light proposals ------------------

class LightWindowSession(WindowSession):
    """The window layers' session double with the frame's own pass (at its own floors) and 80 px windows seen 2x."""

    def __init__(self, proposed=(), windowed=()):
        super().__init__(proposed, windowed, window=(WINDOW, WINDOW_SIDE))

    def plan(self, hw):
        return plan_letterbox(hw, 1280, None)

    def detect(self, image):
        return self.detect_at(image, self.thresholds)


FRAME = np.zeros((380, 640, 3), np.uint8)
SMALL_RED = Detection("red", 0.5, (300.0, 100.0, 304.0, 112.0))  # a 12 px head: a window's job
NEAR_GREEN = Detection("green", 0.3, (310.0, 104.0, 314.0, 116.0))  # inside the same window
FAR_RED = Detection("red", 0.4, (600.0, 20.0, 604.0, 34.0))  # near the frame's corner: the window stays inside


@pytest.mark.parametrize("proposed, corners", [
    ([], []),  # nothing proposed, no window
    ([SMALL_RED], [(262, 66)]),  # centred on the proposal
    ([SMALL_RED, NEAR_GREEN], [(262, 66)]),  # one window holds both
    ([NEAR_GREEN, FAR_RED, SMALL_RED], [(262, 66), (560, 0)]),  # surest first; kept inside the frame
    ([replace(SMALL_RED, conf=WINDOW_FLOOR / 2)], []),  # too unsure to look at
    ([replace(SMALL_RED, conf=WINDOW_FLOOR)], [(262, 66)]),  # under the detector's floor, but worth a look
    ([replace(SMALL_RED, box=(300.0, 100.0, 310.0, 100.0 + SMALL_PX))], []),  # not small: seen well as it is
    ([replace(SMALL_RED, cls="stop")], []),  # signs get none: the enlarged view's small signs were false alarms
])
def test_small_light_proposals_open_windows(proposed, corners):
    session = LightWindowSession(proposed)
    EnlargingDetector(session, 640, light_windows=8).detect(FRAME)
    assert session.corners == ([corners] if corners else [[]])


def test_windows_stop_at_the_most_allowed():
    heads = [Detection("red", 0.9 - i / 100, (20.0 + 90 * i, 100.0, 24.0 + 90 * i, 112.0)) for i in range(6)]
    session = LightWindowSession(heads)
    EnlargingDetector(session, 640, light_windows=4).detect(FRAME)
    assert len(session.corners[0]) == 4 and session.corners[0][0][0] == 0  # the four surest, first at the edge


@pytest.mark.parametrize("windowed, joined", [
    ([Detection("red", 0.7, (299.0, 98.0, 305.0, 113.0))], True),  # a small light: joins the frame's
    ([Detection("red", 0.7, (280.0, 80.0, 310.0, 80.0 + SMALL_PX))], False),  # not small: the frame's own view's
    ([Detection("speed_30", 0.7, (299.0, 98.0, 311.0, 110.0))], False),  # signs are not taken from the windows
])
def test_the_windows_add_their_small_lights(windowed, joined):
    session = LightWindowSession([SMALL_RED], windowed)
    found = EnlargingDetector(session, 640, light_windows=8).detect(FRAME)
    assert found[0] == SMALL_RED or joined
    assert (windowed[0] in found) == joined and SMALL_RED in found


@pytest.mark.parametrize("hw, light_windows, focus, windows", [
    ((380, 640), 8, 0, True),  # the training scale, seen as it is: its small lights are seen enlarged
    ((760, 1280), 8, 0, True),
    ((190, 320), 8, 0, False),  # enlarged whole instead
    ((380, 640), 0, 0, False),  # off
    ((1080, 1920), 8, 0, False),  # letterboxed down by the detector: not seen at its own scale
    ((760, 1280), 8, 640, False),  # seen coarse-to-fine: the focus windows look at its small proposals
])
def test_which_frames_get_light_windows(hw, light_windows, focus, windows):
    session = LightWindowSession()
    session.detect_windows = lambda image, corners, size, side: []
    stage = detection_stage(session, [], {c: 0.25 for c in ALL_CLASSES}, 0.5,
                            StageOptions(min_imgsz=640, small_light_windows=light_windows, focus_imgsz=focus))
    enlarging = next(d for d in layers(stage) if isinstance(d, EnlargingDetector))
    assert enlarging.has_light_windows(hw) is windows


def test_the_enlarged_view_of_a_small_frame_gets_light_windows_of_its_own():
    windowed = Detection("red", 0.7, (299.0, 98.0, 305.0, 113.0))  # in the enlarged view's pixels
    session = LightWindowSession([SMALL_RED], [windowed])
    found = EnlargingDetector(session, 640, light_windows=8).detect(np.zeros((190, 320, 3), np.uint8))
    assert session.shapes == [(190, 320), (380, 640)]  # the frame as it is (no windows), then enlarged 2x
    assert session.corners == [[(262, 66)]]  # around the enlarged view's small proposal, in its pixels
    assert Detection("red", 0.7, (149.5, 49.0, 152.5, 56.5)) in found  # back in the frame's pixels


def test_the_frames_own_detections_are_those_at_the_detectors_floors():
    quiet = Detection("red", 0.04, (100.0, 100.0, 104.0, 112.0))  # opens a window, not reported itself
    session = LightWindowSession([SMALL_RED, quiet])
    found = EnlargingDetector(session, 640, light_windows=8).detect(FRAME)
    assert found == [SMALL_RED] and len(session.corners[0]) == 2
    assert session.floors[0][ALL_CLASSES.index("red")] == pytest.approx(WINDOW_FLOOR)  # lights proposed lower
    assert session.floors[0][ALL_CLASSES.index("stop")] == pytest.approx(0.0625)  # signs at their own floor


def test_a_session_double_without_floors_gets_no_windows():
    inner = Recording()
    assert EnlargingDetector(inner, 640, light_windows=8).detect(FRAME) == inner.detect(FRAME)[:1]


@pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason="the shipped model is not built yet")
def test_an_evaluation_run_lower_opens_the_same_light_windows_and_reports_what_the_pipeline_does(example_frames):
    frame = cv2.cvtColor(cv2.imread(str(example_frames[0])), cv2.COLOR_BGR2RGB)
    pipeline = EnlargingDetector(OnnxDetector(DEFAULT_MODEL, {c: 0.0625 for c in ALL_CLASSES}, rows=0.8), 640, 8)
    evaluation = EnlargingDetector(OnnxDetector(DEFAULT_MODEL, {c: 0.001 for c in ALL_CLASSES}, rows=0.8), 640, 8)
    proposed = [pipeline.inner.detect_at(frame, pipeline._proposal_floors),
                evaluation.inner.detect_at(frame, evaluation._proposal_floors)]
    windows = pipeline.windows(frame, proposed[0])
    assert windows == evaluation.windows(frame, proposed[1])
    ours = [(d.cls, round(d.conf, 4)) for d in pipeline.detect(frame)]
    assert ours == [(d.cls, round(d.conf, 4)) for d in evaluation.detect(frame) if d.conf >= 0.0625]
    plain = OnnxDetector(DEFAULT_MODEL, {c: 0.0625 for c in ALL_CLASSES}, rows=0.8).detect(frame)
    added = [d for d in pipeline.detect(frame) if d not in plain]  # the frame's own detections all stay
    assert len(added) + len(plain) == len(pipeline.detect(frame))
    assert all(d.cls in LIGHT_STATES and d.box[3] - d.box[1] < SMALL_PX for d in added)
