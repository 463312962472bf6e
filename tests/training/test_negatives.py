"""Look-alikes of traffic lights: lamp-coloured spots that are not lights, painted windows, and the unlabelled
heads pasted from them."""

import numpy as np
import pytest

from tls_assist.training.negatives import (WINDOW_HEIGHT, colour_spot_boxes, paint_windows,
                                           paste_distractors, turn_hue)


def _grey_with_spot(rgb, side: int) -> np.ndarray:
    image = np.full((120, 200, 3), 90, np.uint8)
    image[60:60 + side, 100:100 + side] = rgb
    return image


@pytest.mark.parametrize("rgb, side, avoid, limit, expected", [
    ((255, 30, 30), 6, [], 4, 1),  # a red lamp-sized spot
    ((40, 255, 120), 6, [], 4, 1),  # green
    ((40, 230, 255), 6, [], 4, 1),  # the cyan of a lit window
    ((255, 190, 0), 6, [], 4, 1),  # amber
    ((255, 30, 30), 6, [(95, 40, 115, 90)], 4, 0),  # a labelled light: not a background
    ((255, 30, 30), 6, [], 0, 0),  # asked for none
    ((255, 30, 30), 60, [], 4, 0),  # larger than any lamp
    ((150, 120, 120), 6, [], 4, 0),  # too pale to be lit
    ((40, 60, 255), 6, [], 4, 1),  # the blue of a window: recoloured in training
    ((200, 40, 255), 6, [], 4, 0),  # purple is neither
])
def test_colour_spot_boxes_find_lamp_coloured_spots_that_are_not_lights(rgb, side, avoid, limit, expected):
    boxes = colour_spot_boxes(_grey_with_spot(rgb, side), avoid, np.random.default_rng(0), limit)
    assert len(boxes) == expected
    for x1, y1, x2, y2 in boxes:  # around the spot, head-shaped (at least as tall as wide)
        assert x1 <= 103 <= x2 and y1 <= 63 <= y2 and y2 - y1 >= x2 - x1


def test_colour_spot_boxes_respect_the_limit_and_the_seed():
    image = np.full((120, 400, 3), 90, np.uint8)
    for x in range(20, 380, 40):
        image[50:56, x:x + 6] = (255, 30, 30)
    first = colour_spot_boxes(image, [], np.random.default_rng(3), 4)
    assert len(first) == 4 and first == colour_spot_boxes(image, [], np.random.default_rng(3), 4)


@pytest.mark.parametrize("shift, bgr, expected", [
    (0, (30, 30, 255), (30, 30, 255)),
    (60, (0, 0, 255), (0, 255, 0)),  # red turned a third of the way round is green
    (120, (0, 0, 255), (255, 0, 0)),
    (45, (90, 90, 90), (90, 90, 90)),  # grey has no hue
])
def test_turn_hue(shift, bgr, expected):
    out = turn_hue(np.full((2, 2, 3), bgr, np.uint8), shift)
    assert np.abs(out[0, 0].astype(int) - expected).max() <= 2


def _sky_frame():
    frame = np.full((380, 640, 3), 120, np.uint8)
    frame[300:306, 100:106] = (30, 30, 255)  # a tail light on the road
    return frame


def test_distractors_are_pasted_above_the_horizon_away_from_the_labels():
    frame = _sky_frame()
    label = (300.0, 20.0, 340.0, 170.0)
    out, boxes = paste_distractors(frame, np.random.default_rng(0), 6, [], [label])
    assert boxes and len(boxes) <= 6
    assert np.array_equal(frame, _sky_frame())  # the input is left alone
    for x1, y1, x2, y2 in boxes:
        assert 0 <= x1 < x2 <= 640 and 0 <= y1 < y2 <= 190  # above the horizon, inside the frame
        assert x2 <= label[0] - 2 or x1 >= label[2] + 2 or y2 <= label[1] - 2 or y1 >= label[3] + 2
    changed = np.argwhere(np.any(out != frame, axis=2))
    assert len(changed) and changed[:, 0].max() < 190
    assert np.array_equal(out[20:170, 300:340], frame[20:170, 300:340])  # the label's pixels are kept


def test_distractors_repeat_with_the_seed():
    frame = _sky_frame()
    light = (95.0, 295.0, 111.0, 311.0)  # the spot is a labelled light: no patch is cut around it
    first = paste_distractors(frame, np.random.default_rng(4), 3, [light], [light])
    again = paste_distractors(frame, np.random.default_rng(4), 3, [light], [light])
    assert first[1] == again[1] and np.array_equal(first[0], again[0])
    assert paste_distractors(frame, np.random.default_rng(4), 0, [], [])[1] == []


def test_windows_are_painted_as_bright_panes_away_from_the_labels():
    image = np.full((380, 640, 3), 90, np.uint8)
    label = (300.0, 20.0, 340.0, 170.0)
    out, boxes = paint_windows(image, [label], np.random.default_rng(0), 8)
    assert boxes and len(boxes) <= 8
    assert np.all(image == 90)  # the input is left alone
    assert np.array_equal(out[20:170, 300:340], image[20:170, 300:340])
    for x1, y1, x2, y2 in boxes:
        assert 0 <= x1 < x2 <= 640 and 0 <= y1 < y2 <= 380
        assert y2 - y1 <= WINDOW_HEIGHT[1] + 1
        assert x2 <= label[0] or x1 >= label[2] or y2 <= label[1] or y1 >= label[3]
        inside = out[int(y1):int(y2), int(x1):int(x2)]
        assert np.any(inside != 90)
    # each window is one colour of panes in a frame: its most saturated pixels are far from grey
    x1, y1, x2, y2 = (int(v) for v in boxes[0])
    pixels = out[y1:y2, x1:x2].reshape(-1, 3).astype(int)
    assert (pixels.max(axis=1) - pixels.min(axis=1)).max() >= 40


@pytest.mark.parametrize("n, shape", [(0, (380, 640, 3)), (5, (8, 8, 3))])  # none asked; no room for any
def test_windows_none_when_not_asked_or_no_room(n, shape):
    image = np.full(shape, 90, np.uint8)
    out, boxes = paint_windows(image, [], np.random.default_rng(1), n)
    assert boxes == [] and np.array_equal(out, image)


def test_windows_repeat_with_the_seed():
    image = np.full((380, 640, 3), 90, np.uint8)
    first = paint_windows(image, [], np.random.default_rng(5), 4)
    again = paint_windows(image, [], np.random.default_rng(5), 4)
    assert first[1] == again[1] and np.array_equal(first[0], again[0])
