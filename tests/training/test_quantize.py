"""The CPU speed-up of exported models: the DFL rewrite (exact) and static int8 (close to float)."""

import cv2
import numpy as np
import pytest

onnx = pytest.importorskip("onnx")
from onnx import TensorProto, helper, numpy_helper  # noqa: E402
import onnxruntime as ort  # noqa: E402

from tls_assist.cli.main import main as cli  # noqa: E402
from tls_assist.config import DEFAULT_MODEL, INT8_7BIT_MODEL, INT8_MODEL  # noqa: E402
from tls_assist.detection import OnnxDetector  # noqa: E402
from tls_assist.training.quantize import (calibration_frames, float_nodes, quantize_int8,  # noqa: E402
                                          rewrite_dfl_softmax)
from tls_assist.types import ALL_CLASSES  # noqa: E402


def _dfl_model(anchors: int = 7) -> "onnx.ModelProto":
    """The exported DFL block: (1, 64, A) -> Reshape (1, 4, 16, A) -> Transpose -> Softmax(1) -> Conv -> (1, 4, A)."""
    nodes = [
        helper.make_node("Reshape", ["x", "shape4"], ["r"], name="/model.23/dfl/Reshape"),
        helper.make_node("Transpose", ["r"], ["t"], perm=[0, 2, 1, 3], name="/model.23/dfl/Transpose"),
        helper.make_node("Softmax", ["t"], ["s"], axis=1, name="/model.23/dfl/Softmax"),
        helper.make_node("Conv", ["s", "bins"], ["c"], name="/model.23/dfl/conv/Conv"),
        helper.make_node("Reshape", ["c", "shape3"], ["y"], name="/model.23/dfl/Reshape_1"),
    ]
    inits = [numpy_helper.from_array(np.array([1, 4, 16, anchors], np.int64), "shape4"),
             numpy_helper.from_array(np.array([1, 4, anchors], np.int64), "shape3"),
             numpy_helper.from_array(np.arange(16, dtype=np.float32).reshape(1, 16, 1, 1), "bins")]
    graph = helper.make_graph(nodes, "dfl", [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 64, anchors])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 4, anchors])], inits)
    return helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])


def _run(model, feeds):
    return ort.InferenceSession(model.SerializeToString(), providers=["CPUExecutionProvider"]).run(None, feeds)[0]


def test_dfl_rewrite_is_exact_and_idempotent():
    model = _dfl_model()
    x = np.random.default_rng(0).normal(size=(1, 64, 7)).astype(np.float32) * 3
    before = _run(model, {"x": x})
    assert rewrite_dfl_softmax(model)
    ops = [n.op_type for n in model.graph.node]
    assert "Conv" not in ops and "MatMul" in ops
    assert [a.i for n in model.graph.node if n.op_type == "Softmax" for a in n.attribute] == [-1]
    np.testing.assert_allclose(_run(model, {"x": x}), before, rtol=1e-5, atol=1e-5)
    assert not rewrite_dfl_softmax(model)  # nothing left to rewrite


def test_a_softmax_that_is_not_the_dfl_is_left_alone():
    model = _dfl_model()
    model.graph.node[1].attribute[0].ints[:] = [0, 1, 2, 3]  # another permutation: not the exported pattern
    assert not rewrite_dfl_softmax(model)


def test_head_decoding_stays_float():
    names = ["/model.22/cv1/conv/Conv", "/model.23/cv2.0/cv2.0.0/conv/Conv", "/model.23/cv2.0/cv2.0.2/Conv",
             "/model.23/cv3.1/cv3.1.2/Conv", "/model.23/dfl/Softmax", "/model.23/Sigmoid"]
    graph = helper.make_graph([helper.make_node("Identity", ["a"], ["b"], name=n) for n in names], "g", [], [])
    assert float_nodes(helper.make_model(graph)) == names[2:]


def test_calibration_frames_leave_out_the_held_out_town(tmp_path):
    for name in ("Town01_1.jpg", "Town02_1.jpg", "Town03_1.png", "notes.txt"):
        (tmp_path / name).write_bytes(b"")
    assert [p.name for p in calibration_frames(tmp_path, ["Town02"], 10)] == ["Town01_1.jpg", "Town03_1.png"]


def _largest_int8_weight(model) -> int:
    weights = [numpy_helper.to_array(t) for t in model.graph.initializer
               if t.data_type == TensorProto.INT8 and len(t.dims) == 4]
    assert weights
    return int(max(np.abs(w.astype(np.int32)).max() for w in weights))


@pytest.mark.parametrize("reduce_range, largest", [(True, 64), (False, 127)])
def test_quantize_a_small_convnet_keeps_its_outputs(tmp_path, example_frames, reduce_range, largest):
    rng = np.random.default_rng(1)
    w1 = numpy_helper.from_array((rng.normal(size=(8, 3, 3, 3)) * 0.3).astype(np.float32), "w1")
    w2 = numpy_helper.from_array((rng.normal(size=(4, 8, 1, 1)) * 0.3).astype(np.float32), "w2")
    nodes = [helper.make_node("Conv", ["images", "w1"], ["h"], pads=[1, 1, 1, 1], strides=[2, 2], name="/model.0/Conv"),
             helper.make_node("Relu", ["h"], ["a"], name="/model.0/Relu"),
             helper.make_node("Conv", ["a", "w2"], ["out"], name="/model.1/Conv")]
    graph = helper.make_graph(
        nodes, "tiny", [helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, "h", "w"])],
        [helper.make_tensor_value_info("out", TensorProto.FLOAT, None)], [w1, w2])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.metadata_props.add(key="names", value="{0: 'red'}")
    src, out = tmp_path / "tiny.onnx", tmp_path / "tiny_int8.onnx"
    onnx.save(model, str(src))
    info = quantize_int8(src, out, example_frames[:4], imgsz=320, panorama_hw=(180, 320), reduce_range=reduce_range)
    quantized = onnx.load(str(out))
    assert "QuantizeLinear" in {n.op_type for n in quantized.graph.node}
    # per channel, the largest weight takes the top of the range: 7 bits (no int16 pair sum can saturate) or 8
    assert _largest_int8_weight(quantized) == largest and ("7-bit" in info["weights"]) == reduce_range
    assert {p.key: p.value for p in quantized.metadata_props}["names"] == "{0: 'red'}"
    assert info["calibration_frames"] == 4
    image = cv2.resize(cv2.imread(str(example_frames[0])), (320, 192)).transpose(2, 0, 1)[None].astype(np.float32) / 255
    ref, q = _run(model, {"images": image}), _run(quantized, {"images": image})
    assert np.abs(q - ref).mean() < 0.05 * np.abs(ref).mean()


@pytest.mark.parametrize("path", [DEFAULT_MODEL, INT8_MODEL, INT8_7BIT_MODEL])
def test_shipped_builds_have_the_fast_dfl(path):
    model = onnx.load(str(path))
    axes = [a.i for n in model.graph.node if n.op_type == "Softmax" and "dfl" in n.name for a in n.attribute
            if a.name == "axis"]
    assert axes == [-1]
    assert path.stat().st_size < 20 * 1024 * 1024


@pytest.mark.parametrize("path, largest", [(INT8_MODEL, 127), (INT8_7BIT_MODEL, 64)])
def test_shipped_int8_builds_weight_ranges(path, largest):
    # the 7-bit build's uint8 x int8 products summed in pairs into int16 (CPUs without VNNI) cannot saturate:
    # 2 x 255 x 64 = 32640 < 32767
    assert _largest_int8_weight(onnx.load(str(path))) == largest


@pytest.mark.parametrize("build", [INT8_MODEL, INT8_7BIT_MODEL])
def test_shipped_int8_build_finds_what_the_float_build_finds(example_frames, build):
    thresholds = {c: 0.25 for c in ALL_CLASSES}
    fp32, int8 = (OnnxDetector(p, thresholds, imgsz=640) for p in (DEFAULT_MODEL, build))
    matched = total = 0
    for path in example_frames:
        image = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
        ref, got = fp32.detect(image), int8.detect(image)
        total += len(ref)
        for d in ref:
            matched += any(g.cls == d.cls and _iou(g.box, d.box) >= 0.5 for g in got)
    assert total >= 10
    assert matched / total >= 0.85, f"int8 build kept {matched}/{total} of the float build's detections"


def _iou(a, b) -> float:
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    return inter / ((a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter)


@pytest.mark.parametrize("args, message", [
    (["quantize", "/nonexistent/model.onnx"], "not found"),
    (["quantize", str(DEFAULT_MODEL), "--calib", "/nonexistent/frames"], "calibration folder"),
])
def test_quantize_cli_errors_are_clear(args, message, capsys):
    assert cli(args) == 2
    assert message in capsys.readouterr().err
