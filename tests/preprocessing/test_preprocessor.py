import numpy as np
import pytest
from preprocessing_scenes import pattern_world, render_rig

from tls_assist.config import PreprocessingConfig
from tls_assist.errors import InputError
from tls_assist.preprocessing import Preprocessor
from tls_assist.preprocessing.rig import rig_cameras
from tls_assist.types import VIEW_FALLBACK, VIEW_SINGLE, VIEW_STITCHED

VIEWS = render_rig(rig_cameras(PreprocessingConfig().rig), pattern_world)
FRONT, LEFT, RIGHT = VIEWS["front"], VIEWS["left"], VIEWS["right"]


@pytest.fixture(scope="module")
def pre():
    return Preprocessor(PreprocessingConfig())


def test_front_only_is_single_view_unchanged_in_size(pre):
    out = pre.prepare(FRONT)
    assert out.view == VIEW_SINGLE and out.reasons == ()
    np.testing.assert_array_equal(out.image, FRONT)


def test_multi_view_off_ignores_the_side_views():
    out = Preprocessor(PreprocessingConfig(multi_view=False)).prepare(FRONT, LEFT, RIGHT)
    assert out.view == VIEW_SINGLE and out.size == (900, 1200)


def test_three_good_views_are_stitched(pre):
    out = pre.prepare(FRONT, LEFT, RIGHT)
    assert out.view == VIEW_STITCHED and out.reasons == () and out.size == (720, 1280)


def test_carla_bgra_views_stitch_to_the_same_panorama():
    bgra = {k: np.concatenate([v[..., ::-1], np.full(v.shape[:2] + (1,), 255, np.uint8)], axis=-1)
            for k, v in VIEWS.items()}
    out = Preprocessor(PreprocessingConfig(colour_order="bgra")).prepare(bgra["front"], bgra["left"], bgra["right"])
    expected = Preprocessor(PreprocessingConfig()).prepare(FRONT, LEFT, RIGHT)
    assert out.view == VIEW_STITCHED
    np.testing.assert_array_equal(out.image, expected.image)


def test_each_stitched_frame_is_its_own_array(pre):
    first = pre.prepare(FRONT, LEFT, RIGHT).image
    second = pre.prepare(FRONT, LEFT, RIGHT).image
    assert first is not second and not np.shares_memory(first, second)


BLANK_SIDE = np.zeros((300, 400, 3), np.uint8)
NEAR_BLANK = np.full((300, 400, 3), 77, np.uint8)
NEAR_BLANK[0, 0] = 80


@pytest.mark.parametrize(
    "left, right, reasons",
    [
        (None, RIGHT, ["left view missing"]),
        (LEFT, None, ["right view missing"]),
        (BLANK_SIDE, RIGHT, ["left view is blank (std 0.0 < 2.0)"]),
        (LEFT, NEAR_BLANK, ["right view is blank (std 0.0 < 2.0)"]),
        (BLANK_SIDE, None, ["left view is blank (std 0.0 < 2.0)", "right view missing"]),
        (LEFT, np.zeros((300, 400, 4), np.uint8),
         ["right view unusable: expected an H x W x 3 uint8 RGB array for colour_order 'rgb', "
          "got shape (300, 400, 4)"]),
        (LEFT.astype(np.float32), RIGHT, ["left view unusable: expected an H x W x 3 uint8 RGB array for colour_order "
                                          "'rgb', got dtype float32"]),
        ("not an image", RIGHT, ["left view unusable: expected an H x W x 3 uint8 RGB array for colour_order 'rgb', "
                                 "got str"]),
        (np.zeros((300, 500, 3), np.uint8) + LEFT[:, :1], RIGHT,
         ["left view is 500x300 but the rig's left camera is 400x300: a different aspect ratio"]),
    ],
    ids=["left-missing", "right-missing", "left-blank", "right-near-blank", "blank-and-missing", "right-4-channels",
         "left-float", "left-not-array", "left-aspect"],
)
def test_bad_side_views_fall_back_to_the_front_with_reasons(pre, left, right, reasons):
    out = pre.prepare(FRONT, left, right)
    assert out.view == VIEW_FALLBACK
    assert len(out.reasons) == len(reasons)
    for got, expected in zip(out.reasons, reasons):
        assert got.startswith(expected), got
    np.testing.assert_array_equal(out.image, FRONT)


def test_front_of_another_aspect_ratio_falls_back_to_itself(pre):
    front = np.pad(FRONT[:720], ((0, 0), (0, 80), (0, 0)), mode="edge")  # 1280 x 720
    out = pre.prepare(front, LEFT, RIGHT)
    assert out.view == VIEW_FALLBACK and out.size == (720, 1280)
    assert out.reasons[0].startswith("front view is 1280x720 but the rig's front camera is 1200x900")


@pytest.mark.parametrize(
    "front, message",
    [
        (None, "front view missing"),
        (np.zeros((900, 1200, 3), np.uint8), "front view is blank (std 0.0 < 2.0): nothing to fall back to"),
        (np.zeros((900, 1200), np.uint8), "front view unusable: expected an H x W x 3 uint8 RGB array"),
        (FRONT.astype(np.float64), "front view unusable: expected an H x W x 3 uint8 RGB array for colour_order 'rgb', "
                                   "got dtype float64"),
    ],
)
@pytest.mark.parametrize("sides", [(None, None), (LEFT, RIGHT)], ids=["single", "multi"])
def test_bad_front_view_raises(pre, front, message, sides):
    with pytest.raises(InputError) as info:
        pre.prepare(front, *sides)
    assert message in str(info.value)


@pytest.mark.parametrize("size", [(150, 200), (600, 800)])
def test_side_views_of_another_size_but_the_same_aspect_are_stitched(pre, size):
    cams = rig_cameras(PreprocessingConfig().rig)
    left = render_rig({"left": cams["left"].resized(size[1], size[0])}, pattern_world)["left"]
    out = pre.prepare(FRONT, left, RIGHT)
    assert out.view == VIEW_STITCHED and out.size == (720, 1280)


def _gradient(h, w):
    return np.tile(np.linspace(0, 255, w).astype(np.uint8)[None, :, None], (h, 1, 3))


def test_feature_stitcher_failure_falls_back_with_its_status():
    pre = Preprocessor(PreprocessingConfig(stitcher="feature"))
    out = pre.prepare(_gradient(900, 1200), _gradient(300, 400), _gradient(300, 400))
    assert out.view == VIEW_FALLBACK
    assert out.reasons == ("feature stitcher failed: ERR_NEED_MORE_IMGS",)
    assert out.size == (900, 1200)


def test_feature_stitcher_does_not_judge_side_sizes():
    # unknown rig: any side size is handed to OpenCV, which decides
    pre = Preprocessor(PreprocessingConfig(stitcher="feature"))
    out = pre.prepare(_gradient(900, 1200), _gradient(300, 500), _gradient(300, 400))
    assert out.reasons == ("feature stitcher failed: ERR_NEED_MORE_IMGS",)


def test_feature_stitcher_success_is_stitched():
    from preprocessing_scenes import texture_world

    views = render_rig(rig_cameras(PreprocessingConfig().rig), texture_world())
    out = Preprocessor(PreprocessingConfig(stitcher="feature")).prepare(views["front"], views["left"], views["right"])
    assert out.view == VIEW_STITCHED and out.size == (720, 1280) and out.reasons == ()
