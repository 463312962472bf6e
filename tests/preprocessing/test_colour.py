import numpy as np
import pytest

from tls_assist.errors import InputError
from tls_assist.preprocessing import to_rgb

RGB = np.random.default_rng(0).integers(0, 256, (30, 40, 3), dtype=np.uint8)
ALPHA = np.full((30, 40, 1), 255, np.uint8)
INPUTS = {
    "rgb": RGB,
    "bgr": RGB[..., ::-1],
    "bgra": np.concatenate([RGB[..., ::-1], ALPHA], axis=-1),
    "rgba": np.concatenate([RGB, ALPHA], axis=-1),
}


@pytest.mark.parametrize("order", list(INPUTS))
def test_each_order_converts_to_rgb(order):
    out = to_rgb(INPUTS[order], order)
    assert out.dtype == np.uint8 and out.shape == (30, 40, 3)
    assert out.flags.c_contiguous
    np.testing.assert_array_equal(out, RGB)


def test_rgb_that_is_already_contiguous_is_not_copied():
    assert to_rgb(RGB, "rgb") is RGB


def test_non_contiguous_rgb_is_made_contiguous():
    view = np.ascontiguousarray(RGB[..., ::-1])[..., ::-1]  # a strided view of RGB data
    out = to_rgb(view, "rgb")
    assert out.flags.c_contiguous
    np.testing.assert_array_equal(out, RGB)


@pytest.mark.parametrize("wrap", [bytes, bytearray, lambda a: np.frombuffer(bytes(a), np.uint8)])
def test_flat_carla_buffer_with_shape(wrap):
    raw = wrap(INPUTS["bgra"].tobytes())
    np.testing.assert_array_equal(to_rgb(raw, "bgra", shape=(30, 40)), RGB)


@pytest.mark.parametrize(
    "image, order, kwargs, message",
    [
        (np.zeros((300, 400, 3), np.uint8), "bgra", {},
         "expected an H x W x 4 uint8 BGRA array for colour_order 'bgra', got shape (300, 400, 3)"),
        (np.zeros((300, 400, 4), np.uint8), "rgb", {},
         "expected an H x W x 3 uint8 RGB array for colour_order 'rgb', got shape (300, 400, 4)"),
        (np.zeros((300, 400, 4), np.uint8), "bgr", {}, "H x W x 3 uint8 BGR array for colour_order 'bgr'"),
        (np.zeros((300, 400, 3), np.uint8), "rgba", {}, "H x W x 4 uint8 RGBA array for colour_order 'rgba'"),
        (np.zeros((300, 400), np.uint8), "rgb", {}, "got shape (300, 400)"),
        (np.zeros((300, 400, 3), np.float32), "rgb", {}, "got dtype float32"),
        (np.zeros((300, 400, 4), np.uint16), "bgra", {}, "got dtype uint16"),
        (np.zeros((0, 400, 3), np.uint8), "rgb", {}, "got an empty image of shape (0, 400, 3)"),
        ([[1, 2, 3]], "rgb", {}, "got list"),
        (None, "bgra", {}, "got NoneType"),
        (np.zeros(300 * 400 * 4, np.uint8), "bgra", {}, "got a flat buffer of 480000 values; pass shape="),
        (b"\x00" * 100, "bgra", {"shape": (30, 40)}, "flat uint8 buffer of 30 x 40 x 4 = 4800 bytes"),
        (np.zeros((30, 40, 3), np.uint8), "yuv", {},
         "unknown colour_order 'yuv'; expected one of rgb, bgr, bgra, rgba"),
    ],
)
def test_errors_say_what_was_given_and_what_is_expected(image, order, kwargs, message):
    with pytest.raises(InputError) as info:
        to_rgb(image, order, **kwargs)
    assert message in str(info.value)
