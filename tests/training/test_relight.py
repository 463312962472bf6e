"""Relighting CARLA heads as amber: synthetic heads (table), the builder's rule reads the result, and the real
training-town heads."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from factories import head

from tls_assist.detection.lamp_colour import lit_mask
from tls_assist.training import label_sheets, lamp_state, relight
from tls_assist.training.dataset import default_data_root

DATA = Path(default_data_root()) / "carla_od"


def lit_centre(crop: np.ndarray) -> float:
    rows, _ = np.nonzero(lit_mask(cv2.cvtColor(crop, cv2.COLOR_BGR2HSV)))
    return (rows.mean() + 0.5) / crop.shape[0]


@pytest.mark.parametrize(
    "name, lamps, state, height",
    [  # lamps where CARLA renders them: red at 0.27 of the box, green at 0.87 (lit-pixel centroids)
        ("town01_orange_bloom_red", [(0.27, (15, 200, 255))], "red", 30),
        ("town03_true_red", [(0.27, (176, 230, 240))], "red", 30),
        ("green", [(0.85, (65, 230, 230))], "green", 30),
        ("small_red_head", [(0.27, (15, 220, 255))], "red", 14),
    ],
)
def test_lit_lamp_moves_to_the_middle_and_turns_amber(name, lamps, state, height):
    crop = head(lamps, h=height, w=max(6, height // 3 + 2))
    assert lamp_state.classify_crop(crop).state == state, name
    relit = relight.relight_crop(crop, state)
    assert relit is not None and relit.shape == crop.shape, name
    assert lamp_state.classify_crop(relit).state == "yellow", name
    assert 0.4 < lit_centre(relit) < 0.7, name


@pytest.mark.parametrize(
    "name, crop, state",
    [
        ("dark_head", head([]), "red"),
        ("too_small", head([(0.27, (15, 200, 255))], h=8, w=4), "red"),
        ("middle_lamp_outside_the_box", head([(0.9, (15, 200, 255))]), "red"),  # a red lamp at the bottom
        ("yellow_is_not_relit", head([(0.55, (28, 220, 240))]), "yellow"),
        ("grey_crop", np.full((30, 10), 90, np.uint8), "red"),
    ],
)
def test_heads_that_cannot_be_relit(name, crop, state):
    assert relight.relight_crop(crop, state) is None, name


def test_relight_boxes_changes_only_relit_heads_and_draws_once_per_red_or_green_box():
    frame = np.full((60, 80, 3), 120, np.uint8)
    red_box, green_box, sign_box = (5, 5, 17, 35), (40, 5, 52, 35), (60, 40, 75, 55)
    frame[5:35, 5:17] = head([(0.27, (15, 200, 255))])
    frame[5:35, 40:52] = head([(0.85, (65, 230, 230))])
    boxes = [("red", red_box), ("green", green_box), ("stop", sign_box)]
    kept, same = relight.relight_boxes(frame, boxes, np.random.default_rng(0), 0.0)
    assert kept is frame and same == boxes
    rng = np.random.default_rng(0)
    out, relit = relight.relight_boxes(frame, boxes, rng, 1.0)
    assert [s for s, _ in relit] == ["yellow", "yellow", "stop"] and [b for _, b in relit] == [red_box, green_box,
                                                                                                 sign_box]
    assert out is not frame and np.array_equal(out[40:55, 60:75], frame[40:55, 60:75])
    assert np.array_equal(frame[5:35, 5:17], head([(0.27, (15, 200, 255))]))  # the input is left as it was
    follow = np.random.default_rng(0)
    follow.random(2)  # two draws: the red and the green box, none for the sign
    assert rng.random() == follow.random()


@pytest.mark.skipif(not DATA.is_dir(), reason=f"CARLA data pack not present at {DATA}")
def test_most_training_town_heads_are_relit():
    """On the real pack (training towns): 391 of the 487 red / green heads were relit and read as yellow when
    the rule was written; the rest are under 10 px or have their lit lamp too close to the box's edge."""
    cases, pixels = label_sheets.light_labels(DATA.parent, ["Town01", "Town03", "Town04"])
    heads = [c for c in cases if c.state in relight.SOURCE_HUES]
    relit = 0
    for c in heads:
        x1, y1, x2, y2 = (int(v) for v in c.box)
        relit += relight.relight_crop(pixels[c.image][y1:y2, x1:x2], c.state) is not None
    assert len(heads) > 400 and relit >= 0.75 * len(heads)
