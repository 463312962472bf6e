"""The three-view ticks the benchmark builds from the real CARLA frames."""

import cv2
import numpy as np
import pytest

from tls_assist.benchmark.frames import coverage, load_three_views, three_view
from tls_assist.config import RigConfig
from tls_assist.errors import InputError
from tls_assist.preprocessing import to_rgb

SHAPES = {"front": (900, 1200, 4), "left": (300, 400, 4), "right": (300, 400, 4)}


@pytest.mark.parametrize("method", ["reproject", "surround", "crop"])
def test_views_have_the_lmdrive_sizes_in_bgra(method, example_frames):
    tick = load_three_views(example_frames[:2], method=method)[1]
    assert tick.source == example_frames[1].name
    for name, view in zip(("front", "left", "right"), tick.views):
        assert view.shape == SHAPES[name] and view.dtype == np.uint8 and view.flags.c_contiguous
        assert (view[..., 3] == 255).all(), "alpha must be opaque as in CARLA's buffers"


@pytest.mark.parametrize("method", ["reproject", "surround", "crop"])
def test_channel_order_is_bgra(method):
    flat = three_view(np.full((380, 640, 3), (10, 20, 30), np.uint8), method=method)
    for view in flat.views:
        np.testing.assert_array_equal(view[450 % view.shape[0], 100], (10, 20, 30, 255))
        assert tuple(to_rgb(view, "bgra")[0, 0]) == (30, 20, 10)


def test_reprojection_keeps_the_centre_and_follows_the_rig():
    rng = np.random.default_rng(0)
    bgr = rng.integers(0, 256, (380, 640, 3), dtype=np.uint8)
    bgr = cv2.GaussianBlur(bgr, (0, 0), 3)
    tick = three_view(bgr)
    # the front camera looks where the source looks: its centre is the source's centre
    np.testing.assert_allclose(tick.front[449:451, 599:601, :3].mean((0, 1)),
                               bgr[189:191, 319:321].mean((0, 1)), atol=6)
    # a side view turned by 60 degrees sees the source (FOV 90) only on its inner side
    left_real = (tick.left[:, :, :3] != tick.left[0, 0, :3]).any(axis=2)
    assert left_real[:, 300:].mean() > 0.5 and left_real[:, :150].mean() < 0.05
    right_real = (tick.right[:, :, :3] != tick.right[0, -1, :3]).any(axis=2)
    assert right_real[:, :100].mean() > 0.5 and right_real[:, 250:].mean() < 0.05


def test_surround_takes_the_side_views_from_the_next_frames(tmp_path):
    rng = np.random.default_rng(1)
    paths = []
    for i in range(3):
        frame = cv2.GaussianBlur(rng.integers(0, 256, (380, 640, 3), dtype=np.uint8), (0, 0), 3)
        paths.append(tmp_path / f"{i}.png")
        cv2.imwrite(str(paths[-1]), frame)
    frames = [cv2.imread(str(p)) for p in paths]
    ticks = load_three_views(paths, method="surround")
    # each side camera looks along its source's axis: the centre of the side view is the source's centre
    for i, tick in enumerate(ticks):
        for view, source in ((tick.left, frames[(i + 1) % 3]), (tick.right, frames[(i + 2) % 3])):
            np.testing.assert_allclose(view[149:151, 199:201, :3].mean((0, 1)),
                                       source[189:191, 319:321].mean((0, 1)), atol=6)
    np.testing.assert_array_equal(ticks[0].front, load_three_views(paths[:1])[0].front)


def test_surround_fills_the_side_views():
    reprojected, surround = coverage(RigConfig()), coverage(RigConfig(), method="surround")
    assert surround["front"] == reprojected["front"]
    assert surround["left"] > 1.5 * reprojected["left"] and surround["right"] > 1.5 * reprojected["right"]


def test_coverage_is_a_share_per_view():
    share = coverage(RigConfig())
    assert set(share) == {"front", "left", "right"}
    assert share["left"] == pytest.approx(share["right"], abs=0.01)
    assert 0.2 < share["left"] < share["front"] < 1.0


def test_bad_input_is_refused(tmp_path):
    with pytest.raises(InputError, match="unknown three-view method"):
        three_view(np.zeros((380, 640, 3), np.uint8), method="warp")
    with pytest.raises(InputError, match="H x W x 3 uint8"):
        three_view(np.zeros((380, 640), np.uint8))
    broken = tmp_path / "x.jpg"
    broken.write_bytes(b"not a jpeg")
    with pytest.raises(InputError, match="cannot read"):
        load_three_views([broken])
