import numpy as np
import pytest

from tls_assist.detection.yolo_decode import PAD_VALUE, decode_yolo, plan_letterbox


@pytest.mark.parametrize(
    "image_hw, imgsz, fixed, input_hw, scale",
    [
        ((380, 640), 1280, None, (384, 640), 1.0),  # never upscaled, padded to stride 32
        ((720, 1280), 1280, None, (736, 1280), 1.0),
        ((900, 1200), 640, None, (480, 640), 640 / 1200),
        ((720, 1280), 640, (640, 640), (640, 640), 0.5),  # static-shape model
    ],
)
def test_letterbox_plan(image_hw, imgsz, fixed, input_hw, scale):
    plan = plan_letterbox(image_hw, imgsz, fixed)
    assert plan.buffer.shape == (1, 3, *input_hw)
    assert plan.scale == pytest.approx(scale, rel=1e-3)
    image = np.full((*image_hw, 3), 255, np.uint8)
    buffer = plan.fill(image)
    assert buffer.max() == pytest.approx(1.0)
    top, left = plan.offset_yx
    if top:
        assert buffer[0, 0, 0, 0] == pytest.approx(PAD_VALUE)


def _raw(boxes_xywh, class_scores, nc=9):
    """A (1, 4 + nc, N) tensor like Ultralytics' ONNX export."""
    n = len(boxes_xywh)
    out = np.zeros((1, 4 + nc, n), np.float32)
    for i, (box, scores) in enumerate(zip(boxes_xywh, class_scores)):
        out[0, :4, i] = box
        for cls, p in scores.items():
            out[0, 4 + cls, i] = p
    return out


def test_decode_maps_back_to_image_pixels_and_applies_per_class_thresholds():
    plan = plan_letterbox((900, 1200), 640, None)  # scale 0.5333, input 480 x 640, pad top 0
    raw = _raw(
        [(320, 240, 16, 32), (100, 100, 10, 10), (500, 200, 20, 20)],
        [{0: 0.9}, {4: 0.2}, {2: 0.5}],
    )
    thresholds = np.array([0.25, 0.25, 0.6, 0.25, 0.1, 0.25, 0.25, 0.25, 0.25], np.float32)
    boxes, scores, classes = decode_yolo(raw, plan, (900, 1200), thresholds, 0.5)
    assert classes.tolist() == [0, 4]  # class 2 at 0.5 is under its 0.6 threshold
    s = plan.scale
    top = plan.offset_yx[0]
    np.testing.assert_allclose(boxes[0], [(312) / s, (224 - top) / s, 328 / s, (256 - top) / s], rtol=1e-4)
    assert scores.tolist() == pytest.approx([0.9, 0.2])


def test_decode_nms_is_per_class():
    plan = plan_letterbox((640, 640), 640, None)
    raw = _raw([(100, 100, 20, 40), (101, 101, 20, 40), (100, 100, 20, 40)], [{0: 0.9}, {0: 0.8}, {2: 0.7}])
    thresholds = np.full(9, 0.25, np.float32)
    _, scores, classes = decode_yolo(raw, plan, (640, 640), thresholds, 0.5)
    assert sorted(classes.tolist()) == [0, 2]  # the second red box is suppressed, the green one is not
    assert scores.tolist() == pytest.approx([0.9, 0.7])


def test_decode_empty():
    plan = plan_letterbox((640, 640), 640, None)
    boxes, scores, classes = decode_yolo(_raw([(1, 1, 1, 1)], [{0: 0.01}]), plan, (640, 640), np.full(9, 0.25), 0.5)
    assert boxes.shape == (0, 4) and scores.size == 0 and classes.size == 0


def test_boxes_are_clipped_to_the_image():
    plan = plan_letterbox((640, 640), 640, None)
    boxes, _, _ = decode_yolo(_raw([(5, 5, 40, 40)], [{1: 0.9}]), plan, (640, 640), np.full(9, 0.25), 0.5)
    assert boxes[0, 0] == 0 and boxes[0, 1] == 0
