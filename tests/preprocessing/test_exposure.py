"""Underexposed frames brightened before detection."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from tls_assist.config import PreprocessingConfig, load_config
from tls_assist.errors import ConfigError
from tls_assist.preprocessing import Preprocessor
from tls_assist.preprocessing.exposure import MAX_GAIN, TARGET_P99, brighten_if_dark, luminance_p99
from tls_assist.training.dataset import default_data_root
from tls_assist.types import VIEW_SINGLE


def frame(level: int, hw=(120, 160)) -> np.ndarray:
    """A grey frame of ``level`` with a dimmer gradient below it, so the 99th percentile is ``level``."""
    image = np.full(hw + (3,), level, np.uint8)
    image[hw[0] // 2:] = np.linspace(0, level, hw[1], dtype=np.uint8)[None, :, None]
    return image


@pytest.mark.parametrize("level, dark_below, gain", [
    (150, 100, None),  # exposed well enough: left alone
    (50, 100, TARGET_P99 / 50),  # brought to the target
    (80, 100, TARGET_P99 / 80),
    (10, 100, MAX_GAIN),  # nearly black: the gain is capped, noise is not made into texture
    (50, 0, None),  # off
])
def test_dark_frames_are_brightened_by_one_gain(level, dark_below, gain):
    image = frame(level)
    before = image.copy()
    out, why = brighten_if_dark(image, dark_below)
    np.testing.assert_array_equal(image, before)  # the caller's frame is never changed
    if gain is None:
        assert out is image and why == ""
    else:
        assert out.dtype == np.uint8 and out.shape == image.shape
        assert luminance_p99(out) == pytest.approx(min(255, level * gain), abs=1)
        assert f"{gain:.1f}x" in why and "underexposed" in why


@pytest.mark.parametrize("bright_share, expected", [(0.02, 255), (0.005, 40)])
def test_luminance_p99_of_a_large_frame_from_its_subsample(bright_share, expected):
    image = np.full((720, 1280, 3), 40, np.uint8)
    rows = int(720 * bright_share)
    image[:rows] = 255
    assert luminance_p99(image) == expected


def test_brightening_keeps_the_colours_ratios():
    image = np.zeros((50, 50, 3), np.uint8)
    image[..., 0], image[..., 1] = 40, 20  # a dark orange
    out, _ = brighten_if_dark(image, 100)
    assert tuple(out[0, 0]) == (160, 80, 0)


@pytest.mark.parametrize("pixel, expected", [
    ((255, 60, 40), (255, 60, 40)),  # a lit red lamp at night: clipping channels apart would make it pale yellow
    ((100, 30, 20), (255, 76, 51)),  # brightened as far as its brightest channel allows, hue kept
])
def test_pixels_that_would_clip_keep_their_hue(pixel, expected):
    image = np.full((100, 100, 3), 20, np.uint8)  # a night scene: gain 4
    image[:3, :3] = pixel
    out, why = brighten_if_dark(image, 100)
    assert "4.0x" in why and tuple(out[0, 0]) == expected and tuple(out[50, 50]) == (80, 80, 80)


def test_the_preprocessor_brightens_a_dark_frame_and_says_so():
    dark = frame(40)
    out = Preprocessor(PreprocessingConfig()).prepare(dark)
    assert out.view == VIEW_SINGLE and luminance_p99(out.image) == pytest.approx(160, abs=1)
    assert len(out.reasons) == 1 and "brightened 4.0x" in out.reasons[0]
    off = Preprocessor(PreprocessingConfig(dark_below=0)).prepare(dark)
    assert off.reasons == () and np.array_equal(off.image, dark)


@pytest.mark.parametrize("value", [-1, 256])
def test_dark_below_outside_the_luminance_range_is_a_config_error(value):
    with pytest.raises(ConfigError, match="preprocessing.dark_below"):
        load_config(None, {"preprocessing.dark_below": value})


GTSRB = Path(default_data_root()) / "gtsrb_crops"


@pytest.mark.skipif(not GTSRB.is_dir(), reason="no GTSRB pack")
def test_a_dark_real_yield_sign_is_read_once_brightened():
    """A crop of a held-out GTSRB track (never trained on), shot in shade: the stage-7 detector found nothing in
    it as it is, the stage-8 one a yield at 0.46; brightened, both read the yield surely (0.85)."""
    from tls_assist.pipeline import Pipeline

    image = cv2.cvtColor(cv2.imread(str(GTSRB / "yield" / "00064_00012.png")), cv2.COLOR_BGR2RGB)
    assert luminance_p99(image) < 100
    as_is = Pipeline(load_config(None, {"preprocessing.dark_below": 0, "lights.validation": False})).step(image)
    brightened = Pipeline(load_config(None, {"lights.validation": False})).step(image)
    assert brightened.sign == "yield" and any("underexposed" in r for r in brightened.reasons)
    sure = max(d.conf for d in brightened.detections if d.cls == "yield")
    assert as_is.sign == "none" or max(d.conf for d in as_is.detections if d.cls == "yield") < sure - 0.2
