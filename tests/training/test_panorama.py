"""A frame as the rig's stitched panorama shows it: the boxes follow the stitcher's geometry, and what is mostly
outside the panorama is left out."""

from __future__ import annotations

import numpy as np
import pytest

from tls_assist.config import PreprocessingConfig
from tls_assist.preprocessing import GeometricStitcher
from tls_assist.training import panorama

# the frame's centre is the front camera's axis: panorama column 640, row 450 (preprocessing.horizon_row); a
# 90-degree frame 640 wide has a focal length of 320 px, the front camera 503.5: objects grow 1.57x there
GROWN = 503.46 / 320


def test_boxes_on_the_axis_grow_by_the_ratio_of_the_focal_lengths():
    stitcher = GeometricStitcher(PreprocessingConfig())
    (box,) = panorama.panorama_boxes(np.array([[310.0, 180.0, 330.0, 200.0]]), (380, 640), stitcher, 90.0)
    half = 10 * GROWN
    assert box == pytest.approx((640 - half, 450 - half, 640 + half, 450 + half), abs=0.05)


def test_off_axis_the_cylinder_keeps_left_left_and_narrows():
    stitcher = GeometricStitcher(PreprocessingConfig())
    (box,) = panorama.panorama_boxes(np.array([[20.0, 100.0, 40.0, 140.0]]), (380, 640), stitcher, 90.0)
    assert box[2] < 640 - 200 and box[2] - box[0] < GROWN * 20 and box[3] - box[1] < GROWN * 40


@pytest.mark.parametrize("box, kept", [
    ((300.0, 150.0, 340.0, 230.0), True),  # near the middle
    ((300.0, 360.0, 340.0, 379.0), False),  # the frame's bottom rows lie below the panorama's last one
])
def test_as_panorama_gives_the_rig_panorama_and_the_boxes_inside_it(box, kept):
    frame = np.random.default_rng(0).integers(0, 255, (380, 640, 3), dtype=np.uint8)
    pano, boxes, index = panorama.as_panorama(frame, [box])
    assert pano.shape == (720, 1280, 3) and pano.dtype == np.uint8
    assert (index == [0]) == kept and len(boxes) == len(index)
    if kept:
        x1, y1, x2, y2 = boxes[0]
        assert 0 <= x1 < x2 <= 1280 and 0 <= y1 < y2 <= 720 and (y2 - y1) == pytest.approx(80 * GROWN, rel=0.05)
    assert panorama.source_fov() == 90.0 and panorama.source_fov(100) == 100.0
