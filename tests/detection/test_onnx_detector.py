import cv2
import numpy as np
import pytest

from tls_assist.config import DEFAULT_MODEL, SIGN_CLASSIFIER
from tls_assist.detection import Detector, OnnxDetector
from tls_assist.errors import InputError, ModelError
from tls_assist.types import ALL_CLASSES, LIGHT_STATES, SIGN_CLASSES

ALL = {name: 0.25 for name in ALL_CLASSES}


@pytest.fixture(scope="module")
def detector():
    return OnnxDetector(DEFAULT_MODEL, ALL, imgsz=640)


def test_shipped_model_is_small_and_knows_all_nine_classes(detector):
    assert DEFAULT_MODEL.stat().st_size < 20 * 1024 * 1024
    assert detector.model_classes == list(ALL_CLASSES)
    assert isinstance(detector, Detector)


def test_detections_are_in_input_pixels(detector, example_frames):
    image = cv2.cvtColor(cv2.imread(str(example_frames[6])), cv2.COLOR_BGR2RGB)
    found = detector.detect(image)
    assert found, "no detection on a frame with a large red light"
    for d in found:
        assert 0 <= d.box[0] <= d.box[2] <= 640 and 0 <= d.box[1] <= d.box[3] <= 380
    # the same frame, twice as large, gives the same objects at twice the coordinates (letterbox mapping)
    big = cv2.resize(image, (1280, 760), interpolation=cv2.INTER_LINEAR)
    found_big = OnnxDetector(DEFAULT_MODEL, ALL, imgsz=640).detect(big)
    best, best_big = found[0], found_big[0]
    assert best.cls == best_big.cls
    np.testing.assert_allclose(np.array(best_big.box) / 2, best.box, atol=3)


def test_thresholds_restrict_the_classes(example_frames):
    image = cv2.cvtColor(cv2.imread(str(example_frames[6])), cv2.COLOR_BGR2RGB)
    signs_only = OnnxDetector(DEFAULT_MODEL, {c: 0.05 for c in SIGN_CLASSES}, imgsz=640)
    assert signs_only.class_names == list(SIGN_CLASSES)
    assert all(d.cls in SIGN_CLASSES for d in signs_only.detect(image))
    lights_only = OnnxDetector(DEFAULT_MODEL, {c: 0.05 for c in LIGHT_STATES}, imgsz=640)
    assert all(d.cls in LIGHT_STATES for d in lights_only.detect(image))


@pytest.mark.parametrize(
    "image, message_part",
    [
        (np.zeros((10, 10), np.uint8), "H x W x 3 uint8"),
        (np.zeros((10, 10, 4), np.uint8), "H x W x 3 uint8"),
        (np.zeros((10, 10, 3), np.float32), "H x W x 3 uint8"),
        ("not an image", "H x W x 3 uint8"),
    ],
)
def test_bad_images(detector, image, message_part):
    with pytest.raises(InputError, match=None) as info:
        detector.detect(image)
    assert message_part in str(info.value)


def test_missing_and_broken_model_files(tmp_path):
    with pytest.raises(ModelError, match="not found"):
        OnnxDetector(tmp_path / "missing.onnx", ALL)
    with pytest.raises(ModelError, match="is a folder, not an ONNX file"):
        OnnxDetector(tmp_path, ALL)
    broken = tmp_path / "broken.onnx"
    broken.write_bytes(b"\x08\x01garbage")
    with pytest.raises(ModelError, match="cannot be loaded"):
        OnnxDetector(broken, ALL)


def test_a_crop_classifier_given_as_the_detector_is_refused_when_loaded():
    # it has class names like a detector, but an N x classes output: it used to fail on the first frame
    expected = r"outputs shape \[.n., 6\]; a detector outputs N x 10 x anchors .4 box values and its 6 class"
    with pytest.raises(ModelError, match=expected):
        OnnxDetector(SIGN_CLASSIFIER, ALL)


def test_a_model_without_the_wanted_classes_is_refused():
    with pytest.raises(ModelError, match="knows none of the classes"):
        OnnxDetector(DEFAULT_MODEL, {"pedestrian": 0.5})


@pytest.mark.parametrize("precision", ["f32", "default"])
def test_openvino_backend_agrees_with_onnxruntime(example_frames, precision):
    pytest.importorskip("openvino", reason="OpenVINO is an optional extra ([openvino])")
    image = cv2.cvtColor(cv2.imread(str(example_frames[6])), cv2.COLOR_BGR2RGB)
    reference = OnnxDetector(DEFAULT_MODEL, ALL, imgsz=640).detect(image)
    found = OnnxDetector(DEFAULT_MODEL, ALL, imgsz=640, backend="openvino", precision=precision).detect(image)
    assert [d.cls for d in found] == [d.cls for d in reference]
    tolerance = 1e-3 if precision == "f32" else 0.05  # bf16 on CPUs with AMX
    for a, b in zip(found, reference):
        assert a.conf == pytest.approx(b.conf, abs=tolerance)
        np.testing.assert_allclose(a.box, b.box, atol=0.5 if precision == "f32" else 3)


def test_unknown_backend_is_refused():
    with pytest.raises(ModelError, match="unknown detection backend"):
        OnnxDetector(DEFAULT_MODEL, ALL, backend="tensorflow")


def test_an_unavailable_provider_is_refused_with_the_ones_there_are():
    with pytest.raises(ModelError, match="not available here; available: .*CPUExecutionProvider"):
        OnnxDetector(DEFAULT_MODEL, ALL, provider="NoSuchExecutionProvider")
    assert OnnxDetector(DEFAULT_MODEL, ALL).provider == "CPUExecutionProvider"


@pytest.mark.parametrize("rows", [0.5, 0.8, 1.0])
def test_the_detector_sees_the_top_rows_only(example_frames, rows):
    from tls_assist.types import iou

    image = cv2.cvtColor(cv2.imread(str(example_frames[6])), cv2.COLOR_BGR2RGB)
    full = OnnxDetector(DEFAULT_MODEL, ALL, imgsz=640).detect(image)
    top = OnnxDetector(DEFAULT_MODEL, ALL, imgsz=640, rows=rows)
    found = top.detect(image)
    assert top.seen(image).shape[0] == round(380 * rows)
    assert all(d.box[3] <= 380 * rows for d in found)
    # an object well inside the rows seen is found in the same place (frame coordinates)
    inside = [d for d in full if d.box[3] < 380 * rows - 10]
    assert inside, "no detection high enough on this frame"
    assert max(iou(d.box, inside[0].box) for d in found) > 0.8
