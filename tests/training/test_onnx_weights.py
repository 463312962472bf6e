"""A trainable checkpoint rebuilt from the shipped ONNX export (``tls-assist train --init MODEL.onnx``).

The rebuild itself needs torch + Ultralytics (the ``[train]`` extra) and is skipped without them; the checks of
what the file must be run with the runtime's onnx."""

import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper  # noqa: E402

from tls_assist.config import DEFAULT_MODEL  # noqa: E402
from tls_assist.errors import ModelError  # noqa: E402
from tls_assist.training import onnx_weights  # noqa: E402
from tls_assist.types import ALL_CLASSES  # noqa: E402


def test_shipped_export_carries_names_and_fused_weights():
    tensors, meta = onnx_weights._onnx_tensors(DEFAULT_MODEL)
    assert list(onnx_weights._class_names(meta).values()) == list(ALL_CLASSES)
    assert tensors["model.0.conv.weight"].shape == (16, 3, 3, 3)  # YOLO11n's first layer
    assert "model.0.conv.bias" in tensors and "model.0.bn.weight" not in tensors  # Conv + BN fused


@pytest.mark.parametrize("content, message", [
    (b"not an onnx file", "not a readable ONNX file"),
    (None, "no `names` metadata"),
])
def test_unusable_files_are_refused_with_a_reason(tmp_path, content, message):
    path = tmp_path / "model.onnx"
    if content is None:  # a valid ONNX graph that Ultralytics did not export
        graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "g",
                                  [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1])],
                                  [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1])])
        onnx.save(helper.make_model(graph), str(path))
    else:
        path.write_bytes(content)
    with pytest.raises(ModelError, match=message):
        tensors, meta = onnx_weights._onnx_tensors(path)
        onnx_weights._class_names(meta)


def test_rebuilt_checkpoint_computes_what_the_export_computes(tmp_path, example_frames):
    torch = pytest.importorskip("torch", reason="the [train] extra (torch, Ultralytics) is not installed")
    pytest.importorskip("ultralytics", reason="the [train] extra (torch, Ultralytics) is not installed")
    import onnxruntime as ort

    torch.set_num_threads(2)
    model = onnx_weights.unfused_model(DEFAULT_MODEL, "yolo11n.yaml")
    x = onnx_weights._image_batch(example_frames[:2], 320)
    session = ort.InferenceSession(str(DEFAULT_MODEL), providers=["CPUExecutionProvider"])
    expected = session.run(None, {session.get_inputs()[0].name: x.numpy()})[0]

    model.eval()
    with torch.no_grad():
        identity_bn = model(x)[0].numpy()
    used = onnx_weights.calibrate_batchnorm(model, example_frames, 320)
    with torch.no_grad():
        calibrated = model(x)[0].numpy()
    assert used == len(example_frames)
    for out in (identity_bn, calibrated):  # boxes in pixels of a 320 input, class scores in [0, 1]
        np.testing.assert_allclose(out[:, :4], expected[:, :4], atol=5e-3)
        np.testing.assert_allclose(out[:, 4:], expected[:, 4:], atol=1e-4)
    bn = model.model[0].bn
    assert not torch.allclose(bn.running_var, torch.ones_like(bn.running_var))  # real statistics now

    info = onnx_weights.checkpoint_from_onnx(DEFAULT_MODEL, tmp_path / "init.pt", example_frames[:4])
    from ultralytics import YOLO

    loaded = YOLO(info["checkpoint"])
    assert list(loaded.names.values()) == list(ALL_CLASSES)
    assert info["batchnorm_calibration_images"] == 4


def test_a_model_of_another_size_is_refused():
    pytest.importorskip("torch", reason="the [train] extra (torch, Ultralytics) is not installed")
    pytest.importorskip("ultralytics", reason="the [train] extra (torch, Ultralytics) is not installed")
    with pytest.raises(ModelError, match="not an export of yolo11s.yaml"):
        onnx_weights.unfused_model(DEFAULT_MODEL, "yolo11s.yaml")
