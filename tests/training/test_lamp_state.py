"""Lamp-state rule: synthetic heads (table) and a regression check on the real CARLA pack."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest
from factories import head, hsv_colour

from tls_assist.detection.lamp_colour import lit_masks
from tls_assist.training import lamp_state as ls
from tls_assist.training.dataset import default_data_root

DATA = Path(default_data_root()) / "carla_od"


@pytest.mark.parametrize(
    "name, lamps, expected",
    [
        ("carla_town03_red_top", [(0.2, (176, 230, 240))], "red"),
        ("carla_town01_orange_bloom_red", [(0.2, (15, 200, 255))], "red"),
        ("amber_middle", [(0.5, (28, 220, 240))], "yellow"),
        ("green_bottom", [(0.8, (65, 230, 230))], "green"),
        ("split_red_amber_vote_top_is_red", [(0.15, (18, 200, 255)), (0.3, (24, 200, 255))], "red"),
        ("split_red_amber_vote_middle_is_yellow", [(0.5, (18, 200, 255)), (0.6, (24, 200, 255))], "yellow"),
        ("dark_facing_head", [], None),
        ("back_view_pink_plate_low_saturation", [(0.1, (172, 120, 190))], None),
        ("dim_lamp", [(0.5, (28, 220, 100))], None),
        ("grey_bright_not_saturated", [(0.2, (0, 20, 250))], None),
        ("red_and_green_both_lit_ambiguous", [(0.2, (176, 230, 240)), (0.8, (65, 230, 230))], None),
    ],
)
def test_classify_synthetic(name, lamps, expected):
    assert ls.classify_crop(head(lamps)).state == expected, name


@pytest.mark.parametrize(
    "name, height, lamp_hsv, expected",
    [  # a true-red lamp that JPEG's chroma subsampling left at S 130: lit in a small head, not in a large one
        ("small_head_desaturated_red", 12, (172, 130, 200), "red"),
        ("large_head_desaturated_red_is_a_back_plate", 30, (172, 130, 200), None),
        ("small_head_saturated_red", 12, (176, 230, 240), "red"),
        ("small_head_dim_red_side_view", 12, (167, 200, 95), None),  # angled heads: V under 150
    ],
)
def test_small_heads_accept_less_saturated_red(name, height, lamp_hsv, expected):
    img = head([(0.2, lamp_hsv)], h=height, w=max(5, height // 2))
    assert (height < ls.SMALL_HEAD_PX) == (height == 12)
    assert ls.classify_crop(img).state == expected, name


def test_blue_sky_is_not_a_lamp():
    sky = np.full((20, 8, 3), hsv_colour(110, 200, 230), np.uint8)
    assert ls.classify_crop(sky).state is None


@pytest.mark.parametrize("crop", [np.zeros((0, 5, 3), np.uint8), np.zeros((5, 0, 3), np.uint8),
                                  np.zeros((5, 5), np.uint8)])
def test_degenerate_crops_are_ignored(crop):
    assert ls.classify_crop(crop).state is None


def test_single_lit_pixel_is_not_enough():
    img = np.full((30, 12, 3), (40, 30, 30), np.uint8)
    img[5, 6] = hsv_colour(176, 230, 240)
    assert ls.classify_crop(img).state is None


@pytest.mark.parametrize(
    "row, size, expected",
    [
        ((0.5, 0.5, 0.1, 0.2), (640, 380), (288, 152, 352, 228)),
        ((0.0, 0.0, 0.1, 0.1), (640, 380), (0, 0, 32, 19)),  # clipped at the top-left
        ((1.0, 1.0, 0.1, 0.1), (640, 380), (608, 361, 640, 380)),  # clipped at the bottom-right
    ],
)
def test_yolo_to_xyxy(row, size, expected):
    assert ls.yolo_to_xyxy(row, *size) == expected


def test_classify_box_reads_the_right_region():
    img = np.full((100, 100, 3), 90, np.uint8)
    img[10:40, 10:22] = head([(0.8, (65, 230, 230))])
    assert ls.classify_box(img, (10, 10, 22, 40)).state == "green"
    assert ls.classify_box(img, (50, 50, 62, 80)).state is None


def test_mask_boxes_removes_the_lamp_and_keeps_the_rest():
    rng = np.random.default_rng(0)
    img = rng.integers(60, 120, size=(120, 160, 3), dtype=np.uint8)
    img[40:70, 70:82] = head([(0.2, (176, 230, 240))])
    box = (70, 40, 82, 70)
    assert ls.classify_box(img, box).state == "red"
    out = ls.mask_boxes(img, [box])
    assert out.shape == img.shape and out.dtype == img.dtype
    assert ls.classify_box(out, box).state is None
    assert not any(m.any() for m in lit_masks(cv2.cvtColor(out[40:70, 70:82], cv2.COLOR_BGR2HSV)).values())
    # far away from the box nothing changes
    np.testing.assert_array_equal(out[:10, :10], img[:10, :10])
    np.testing.assert_array_equal(out[100:, 130:], img[100:, 130:])
    # the input is not modified in place
    assert ls.classify_box(img, box).state == "red"


def test_mask_boxes_tolerates_empty_and_edge_boxes():
    img = np.full((50, 50, 3), 100, np.uint8)
    np.testing.assert_array_equal(ls.mask_boxes(img, []), img)
    out = ls.mask_boxes(img, [(0, 0, 5, 5), (45, 45, 50, 50), (10, 10, 10, 10)])
    assert out.shape == img.shape


@pytest.mark.skipif(not DATA.is_dir(), reason=f"CARLA data pack not present at {DATA}")
def test_real_carla_counts_regression():
    """Counts of the rule as checked on the label sheets (``python -m tls_assist.training.label_sheets``):
    red 488, yellow 11, green 103, ignored 455 of 1057 boxes (the small-head red rule turned 146 ignored
    Town03/04 heads into reds); allow a little slack for JPEG decoder differences."""
    counts: Counter = Counter()
    for lp in sorted((DATA / "labels").glob("*.txt")):
        rows = [l.split() for l in lp.read_text().splitlines() if l.strip() and l.split()[0] == "3"]
        if not rows:
            continue
        im = cv2.imread(str(DATA / "images" / f"{lp.stem}.jpg"))
        H, W = im.shape[:2]
        for r in rows:
            counts[ls.classify_box(im, ls.yolo_to_xyxy(r[1:], W, H)).state] += 1
    assert sum(counts.values()) == 1057
    expected = {"red": 488, "yellow": 11, "green": 103, None: 455}
    for k, v in expected.items():
        assert abs(counts[k] - v) <= max(2, 0.03 * v), (k, counts[k], v)
    assert counts["off"] == 0
