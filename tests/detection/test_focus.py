"""Large frames seen coarse-to-fine: which windows the shrunk pass's proposals open, what the windows replace
(a scripted session double), and the shipped model on two real CARLA frames side by side."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from factories import WindowSession
from tls_assist.config import DEFAULT_MODEL
from tls_assist.detection import FocusDetector, OnnxDetector
from tls_assist.detection.focus import SMALL_PX, STRIDE, WINDOW, WINDOW_FLOOR
from tls_assist.training.dataset import default_data_root
from tls_assist.types import ALL_CLASSES, LIGHT_STATES, Detection, iou

FRAME = np.zeros((720, 1280, 3), np.uint8)  # shrunk to 640 wide: half size


class Session(WindowSession):
    """The window layers' session double: ``shrunk`` in the shrunk frame's pixels, ``windowed`` in the frame's;
    the windows run at full resolution (not enlarged)."""

    def __init__(self, shrunk=(), windowed=(), floor=0.0625, rows=0.8):
        super().__init__(shrunk, windowed, floor, rows, window=(WINDOW, WINDOW))

    def detect(self, image):
        self.shapes.append(image.shape[:2])
        return []


def half(cls, conf, box):
    """A shrunk-pass detection given in frame pixels (the double reports it at half size)."""
    return Detection(cls, conf, tuple(v / 2 for v in box))


SMALL_RED = (400.0, 100.0, 410.0, 125.0)  # 25 px tall in the frame: a window's job
NEAR_RED = (430.0, 110.0, 440.0, 135.0)  # inside the same window
FAR_RED = (1000.0, 300.0, 1010.0, 325.0)
TALL_RED = (700.0, 40.0, 730.0, 40.0 + SMALL_PX - 10)  # small enough to open a window of its own
OVER_RED = (405.0, 40.0, 425.0, 40.0 + SMALL_PX + 10)  # too tall for one, but inside SMALL_RED's window
HUGE_STOP = (100.0, 50.0, 100.0 + SMALL_PX + 50, 50.0 + SMALL_PX + 50)  # left to the shrunk pass


@pytest.mark.parametrize("shrunk, expected_windows", [
    ([], 0),  # nothing proposed, no window
    ([half("red", 0.5, SMALL_RED)], 1),
    ([half("red", 0.5, SMALL_RED), half("red", 0.3, NEAR_RED)], 1),  # one window holds both
    ([half("red", 0.5, SMALL_RED), half("green", 0.3, FAR_RED)], 2),
    ([half("red", WINDOW_FLOOR / 2, SMALL_RED)], 0),  # too unsure to look at
    ([half("red", WINDOW_FLOOR, SMALL_RED)], 1),  # under the detector's floor, but worth a look
    ([half("stop", 0.9, HUGE_STOP)], 0),  # large: the shrunk pass sees it well
    ([half("red", 0.5, TALL_RED)], 1),
])
def test_small_proposals_open_windows(shrunk, expected_windows):
    session = Session(shrunk)
    focus = FocusDetector(session, 640)
    focus.detect(FRAME)
    assert session.shapes == [(360, 640)]  # one pass, over the frame shrunk to 640
    assert session.floors[0].max() <= WINDOW_FLOOR  # proposed down to the window floor
    corners = session.corners[0] if session.corners else []
    assert len(corners) == expected_windows
    for x, y in corners:  # on the network's grid, inside what the detector sees
        assert x % STRIDE == 0 and y % STRIDE == 0 or x == 1280 - WINDOW or y == 576 - WINDOW
        assert 0 <= x <= 1280 - WINDOW and 0 <= y <= 576 - WINDOW


def test_windows_stop_at_the_most_allowed_surest_first():
    shrunk = [half("red", 0.1 + i / 100, (20.0 + 170 * i, 100.0, 30.0 + 170 * i, 125.0)) for i in range(7)]
    session = Session(shrunk)
    FocusDetector(session, 640, max_windows=3).detect(FRAME)
    assert [x for x, _ in session.corners[0]] == sorted((x for x, _ in session.corners[0]), reverse=True)
    assert len(session.corners[0]) == 3


WINDOW_RED = Detection("red", 0.8, (401.0, 101.0, 410.0, 124.0))


@pytest.mark.parametrize("shrunk, windowed, expected", [
    # a small shrunk box inside a window is replaced by what the window saw there
    ([half("red", 0.5, SMALL_RED)], [WINDOW_RED], [("red", 0.8)]),
    ([half("red", 0.5, SMALL_RED)], [], []),  # ... even when the window saw nothing
    ([half("red", 0.5, TALL_RED)], [Detection("red", 0.7, (701.0, 41.0, 729.0, 129.0))], [("red", 0.7)]),
    # one too tall to open a window competes with the window's boxes (the crop classifiers' NMS settles them)
    ([half("red", 0.5, SMALL_RED), half("red", 0.6, OVER_RED)], [WINDOW_RED], [("red", 0.8), ("red", 0.6)]),
    ([half("stop", 0.9, HUGE_STOP)], [], [("stop", 0.9)]),  # no window: the shrunk box stands
    # a proposal under the detector's own floor opens a window but is not reported itself
    ([half("red", 0.03, SMALL_RED)], [WINDOW_RED], [("red", 0.8)]),
    ([half("red", 0.03, SMALL_RED)], [], []),
    # one object seen by two windows is reported once
    ([half("red", 0.5, SMALL_RED), half("green", 0.4, (560.0, 100.0, 570.0, 125.0))],
     [WINDOW_RED, Detection("red", 0.7, (402.0, 101.0, 411.0, 124.0))], [("red", 0.8)]),
])
def test_windows_replace_the_shrunk_pass_where_they_looked(shrunk, windowed, expected):
    found = FocusDetector(Session(shrunk, windowed), 640).detect(FRAME)
    assert [(d.cls, round(d.conf, 2)) for d in found] == expected


def test_shrunk_boxes_come_back_in_frame_pixels():
    found = FocusDetector(Session([half("stop", 0.9, HUGE_STOP)]), 640).detect(FRAME)
    assert found[0].box == pytest.approx(HUGE_STOP)


@pytest.mark.parametrize("hw", [(380, 640), (190, 320), (640, 640)])
def test_frames_no_larger_than_the_focus_size_are_seen_as_they_are(hw):
    session = Session([half("red", 0.5, SMALL_RED)])
    FocusDetector(session, 640).detect(np.zeros((*hw, 3), np.uint8))
    assert session.shapes == [hw] and session.corners == []


def test_a_model_with_a_fixed_input_shape_is_seen_at_full_resolution():
    session = Session([half("red", 0.5, SMALL_RED)])
    session.fixed_hw = (576, 1280)  # the shrunk frame would be letterboxed back to it: no work saved
    FocusDetector(session, 640).detect(FRAME)
    assert session.shapes == [(720, 1280)] and session.corners == []


def test_a_wrong_input_reaches_the_detector_error():
    session = Session()
    FocusDetector(session, 640).detect(np.zeros((720, 1280), np.uint8))  # 2-D: passed on untouched
    assert session.shapes == [(720, 1280)]


# --- the shipped model on real CARLA frames -----------------------------------------------------------------------

CARLA = Path(default_data_root()) / "carla_od" / "images"
needs_carla = pytest.mark.skipif(not CARLA.is_dir() or not Path(DEFAULT_MODEL).is_file(),
                                 reason="CARLA frames of shared/data or the shipped model missing")


#: Held-out Town02 frames with a light of 15 px or more, paired in file order
PAIRS = [("Town02_000600", "Town02_000660"), ("Town02_000780", "Town02_000840"), ("Town02_000900", "Town02_000960"),
         ("Town02_001020", "Town02_001080"), ("Town02_001140", "Town02_001680"), ("Town02_001740", "Town02_001800"),
         ("Town02_001860", "Town02_001920"), ("Town02_001980", "Town02_002040"), ("Town02_002100", "Town02_002460"),
         ("Town02_002520", "Town02_002580")]


def _pair(names=PAIRS[0]) -> np.ndarray:
    """Two CARLA frames side by side: 1280 px wide, every object at its own size."""
    frames = [cv2.cvtColor(cv2.imread(str(CARLA / f"{n}.jpg")), cv2.COLOR_BGR2RGB) for n in names]
    return np.ascontiguousarray(np.concatenate(frames, axis=1))


@needs_carla
def test_an_evaluation_run_lower_opens_the_same_windows_as_the_pipeline():
    pair = _pair()
    pipeline = FocusDetector(OnnxDetector(DEFAULT_MODEL, {c: 0.0625 for c in ALL_CLASSES}, rows=0.8), 640)
    evaluation = FocusDetector(OnnxDetector(DEFAULT_MODEL, {c: 0.001 for c in ALL_CLASSES}, rows=0.8), 640)
    windows = pipeline.windows(pair, pipeline.shrunk_pass(pair))
    assert windows and windows == evaluation.windows(pair, evaluation.shrunk_pass(pair))
    # and what the pipeline reports is what the evaluation reports at the pipeline's floor
    ours = [(d.cls, round(d.conf, 4)) for d in pipeline.detect(pair)]
    theirs = [(d.cls, round(d.conf, 4)) for d in evaluation.detect(pair) if d.conf >= 0.0625]
    assert ours == theirs


@needs_carla
def test_the_shipped_model_finds_the_lights_of_the_full_resolution_pass():
    thresholds = {c: 0.25 for c in ALL_CLASSES}
    full_pass = OnnxDetector(DEFAULT_MODEL, thresholds, rows=0.8)
    focus = FocusDetector(OnnxDetector(DEFAULT_MODEL, thresholds, rows=0.8), 640)
    lights = found = 0
    for names in PAIRS:
        pair = _pair(names)
        focused = [d for d in focus.detect(pair) if d.cls in LIGHT_STATES]
        for d in (d for d in full_pass.detect(pair) if d.cls in LIGHT_STATES):
            lights += 1
            found += any(f.cls == d.cls and iou(f.box, d.box) >= 0.5 for f in focused)
    # measured when written: 20 of the full pass's 21 lights, in the same state, at IoU >= 0.5
    assert lights >= 20 and found >= 0.9 * lights
