"""Camera corruptions of the held-out frames: each kind on synthetic frames (what it does to pixels, seeded,
severities ordered), the severity parser, and bad input."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from tls_assist.training import corruptions as C


def textured(h: int = 96, w: int = 128) -> np.ndarray:
    """A frame with edges, flat areas and every channel in use (BGR)."""
    rng = np.random.default_rng(0)
    img = np.full((h, w, 3), (90, 120, 150), np.uint8)
    img[20:60, 30:50] = (20, 20, 230)  # a red block
    img[10:80, 80:84] = (250, 250, 250)  # a thin bright post
    img[70:90, 5:60] = rng.integers(0, 256, (20, 55, 3), dtype=np.uint8)
    return img


def change(name: str, level: int, image: np.ndarray | None = None) -> float:
    image = textured() if image is None else image
    out = C.CORRUPTIONS[name](image, level, C.corruption_seed(0, name, level, 0))
    return float(np.abs(out.astype(np.float32) - image).mean())


@pytest.mark.parametrize("name", sorted(C.CORRUPTIONS))
def test_a_corruption_keeps_the_frame_shape_and_is_reproducible(name):
    image = textured()
    first = C.CORRUPTIONS[name](image, 2, C.corruption_seed(0, name, 2, 3))
    again = C.CORRUPTIONS[name](image, 2, C.corruption_seed(0, name, 2, 3))
    assert first.shape == image.shape and first.dtype == np.uint8
    assert np.array_equal(first, again)
    assert not np.array_equal(first, image)


@pytest.mark.parametrize("name", sorted(C.CORRUPTIONS))
def test_a_higher_severity_changes_the_frame_more(name):
    assert 0 < change(name, 1) < change(name, 2) < change(name, 3)


@pytest.mark.parametrize("name, level, expected", [
    ("haze", 2, 0.3 * C.HAZE_AIRLIGHT),  # black pulled toward the airlight
    ("underexposed", 1, 0.0),  # black stays black
])
def test_black_frames_under_haze_and_underexposure(name, level, expected):
    out = C.CORRUPTIONS[name](np.zeros((8, 8, 3), np.uint8), level, C.corruption_seed(0, name, level, 0))
    assert np.allclose(out, expected, atol=0.5)


def test_underexposure_scales_every_pixel_by_its_gain():
    image = np.full((4, 4, 3), 200, np.uint8)
    assert np.all(C.CORRUPTIONS["underexposed"](image, 2, C.corruption_seed(0, "underexposed", 2, 0)) == 100)


def test_noise_has_the_standard_deviation_of_its_severity():
    flat = np.full((200, 200, 3), 128, np.uint8)
    out = C.CORRUPTIONS["noise"](flat, 3, C.corruption_seed(0, "noise", 3, 0)).astype(np.float32)
    assert abs(out.std() - 12.0) < 0.5 and abs(out.mean() - 128) < 0.5


def test_a_colour_cast_moves_red_and_blue_apart_and_keeps_green():
    grey = np.full((4, 4, 3), 100, np.uint8)
    casts = {tuple(C.CORRUPTIONS["colour_cast"](grey, 3, C.corruption_seed(0, "colour_cast", 3, i))[0, 0])
             for i in range(20)}
    assert casts == {(125, 100, 75), (75, 100, 125)}  # B, G, R: cool or warm by the frame's draw


def test_motion_blur_smears_sideways_only_and_defocus_both_ways():
    post = np.zeros((41, 41, 3), np.uint8)
    post[:, 20] = 255  # a vertical line
    bar = post.transpose(1, 0, 2).copy()  # a horizontal one
    blur = C.CORRUPTIONS["motion_blur"]
    smeared = blur(post, 3, None)  # 9 px long
    assert smeared[20, 16, 0] > 0 and smeared[20, 20, 0] < 255  # widened, dimmer
    assert np.array_equal(blur(bar, 3, None), bar)  # a smear along the line changes nothing
    defocus = C.CORRUPTIONS["defocus"]
    assert defocus(post, 2, None)[20, 19, 0] > 0 and defocus(bar, 2, None)[19, 20, 0] > 0


def test_jpeg_is_the_frame_compressed_at_its_quality():
    image = textured()
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 35])
    assert ok and np.array_equal(C.CORRUPTIONS["jpeg"](image, 2, None), cv2.imdecode(buf, cv2.IMREAD_COLOR))


def test_each_frame_and_corruption_draws_its_own_numbers():
    draws = {float(C.corruption_seed(0, n, lv, i).random()) for n in C.CORRUPTIONS for lv in C.LEVELS
             for i in range(3)}
    assert len(draws) == len(C.CORRUPTIONS) * len(C.LEVELS) * 3
    assert C.corruption_seed(1, "noise", 2, 0).random() != C.corruption_seed(0, "noise", 2, 0).random()


@pytest.mark.parametrize("spec, expected", [
    ("noise", [("noise", 2)]),
    ("haze:3", [("haze", 3)]),
    ("jpeg:1", [("jpeg", 1)]),
    ("all", [(n, 2) for n in C.CORRUPTIONS]),
    ("all:1", [(n, 1) for n in C.CORRUPTIONS]),
])
def test_corruption_specs(spec, expected):
    assert C.parse_corruptions(spec) == expected


@pytest.mark.parametrize("spec, message", [
    ("fog", "unknown corruption 'fog'; known: all, noise"),
    ("noise:4", "must be one of (1, 2, 3)"),
    ("noise:x", "must be an integer"),
])
def test_bad_corruption_specs_say_what_is_known(spec, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        C.parse_corruptions(spec)


@pytest.mark.parametrize("image, level, message", [
    (np.zeros((8, 8, 3), np.uint8), 4, "severity must be one of"),
    (np.zeros((8, 8), np.uint8), 2, r"H x W x 3 uint8 frame, got \(8, 8\)"),
    (np.zeros((8, 8, 3), np.float32), 2, "uint8 frame"),
])
def test_bad_frames_and_severities_are_refused(image, level, message):
    with pytest.raises(ValueError, match=message):
        C.CORRUPTIONS["noise"](image, level, C.corruption_seed(0, "noise", 2, 0))


def test_split_names():
    assert C.corrupted_split("val", "noise", 2) == "val_noise2"
    assert C.corrupted_split("val_tl_real", "colour_cast", 3) == "val_tl_real_colour_cast3"
