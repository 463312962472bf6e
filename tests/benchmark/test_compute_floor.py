"""The compute floor: the MACs counted from onnxruntime's profile, the convolution graphs it times, the floor.

Speed is measured, never asserted: the rate only has to be a positive number; the counts are exact."""

import numpy as np
import pytest

from tls_assist.benchmark import compute_floor as cf
from tls_assist.config import DEFAULT_MODEL

needs_model = pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason="the shipped model is not built yet")


def _event(op, ins, outs, name=None, **args):
    return {"cat": "Node", "name": name or f"/n/{op}_kernel_time",
            "args": {"op_name": op, "input_type_shape": [{"float": s} for s in ins],
                     "output_type_shape": [{"float": s} for s in outs], **args}}


@pytest.mark.parametrize("event, op, macs", [
    # a 3x3 convolution: output elements x input channels x 3 x 3
    (_event("Conv", [[1, 3, 576, 1280], [16, 3, 3, 3], [16]], [[1, 16, 288, 640]]), "Conv", 16 * 288 * 640 * 27),
    # depthwise: the kernel holds one input channel per group
    (_event("Conv", [[1, 64, 40, 40], [64, 1, 3, 3]], [[1, 64, 40, 40]]), "Conv", 64 * 40 * 40 * 9),
    # batched MatMul: output elements x the shared dimension
    (_event("MatMul", [[1, 4, 100, 32], [1, 4, 32, 100]], [[1, 4, 100, 100]]), "MatMul", 4 * 100 * 100 * 32),
    # Gemm: A's elements (M x K, either layout) x N
    (_event("Gemm", [[8, 20], [20, 5]], [[8, 5]]), "Gemm", 8 * 20 * 5),
    # not counted: other operators, and the profile's non-kernel events of a node
    (_event("Sigmoid", [[1, 16, 10, 10]], [[1, 16, 10, 10]]), None, 0),
    (_event("Conv", [[1, 3, 8, 8], [4, 3, 3, 3]], [[1, 4, 8, 8]], name="/n/Conv_fence_before"), None, 0),
])
def test_macs_of_one_profile_event(event, op, macs):
    counted = cf.macs_of([event, {"cat": "Session", "name": "model_run"}])
    assert sum(counted.values()) == macs
    if op is not None:
        assert counted[op] == macs


@pytest.mark.parametrize("int8", [False, True])
def test_the_convolution_graph_is_valid_onnx_and_onnxruntime_runs_it(int8, tmp_path):
    onnx = pytest.importorskip("onnx")
    import onnxruntime as ort

    data = cf.conv_model(8, 12, 20, int8=int8)
    model = onnx.load_from_string(data)
    onnx.checker.check_model(model)
    options = ort.SessionOptions()
    options.optimized_model_filepath = str(tmp_path / "optimised.onnx")
    session = ort.InferenceSession(data, options, providers=["CPUExecutionProvider"])
    x = np.random.default_rng(1).random((1, 8, 12, 20), np.float32)
    (y,) = session.run(None, {"x": x})
    assert y.shape == (1, 8, 12, 20) and y.dtype == (np.uint8 if int8 else np.float32)
    ops = {n.op_type for n in onnx.load(str(tmp_path / "optimised.onnx")).graph.node}
    if int8:
        assert "QLinearConv" in ops  # the rate is the quantised kernel's, not float with conversions
        return
    w = onnx.numpy_helper.to_array(next(i for i in model.graph.initializer if i.name == "w"))
    padded = np.pad(x[0], ((0, 0), (1, 1), (1, 1)))
    expected = np.zeros((8, 12, 20), np.float32)
    for dy in range(3):
        for dx in range(3):
            expected += np.einsum("oc,chw->ohw", w[:, :, dy, dx], padded[:, dy:dy + 12, dx:dx + 20])
    np.testing.assert_allclose(y[0], expected, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("int8", [False, True])
def test_network_macs_of_one_convolution_are_exact(int8, tmp_path):
    path = tmp_path / "conv.onnx"
    path.write_bytes(cf.conv_model(8, 16, 24, int8=int8))
    counted = cf.network_macs(path, (1, 8, 16, 24))
    assert counted["macs"] == counted["by_op"]["Conv"] == 8 * 8 * 9 * 16 * 24
    assert counted["int8"] is int8


@needs_model
def test_the_detectors_convolution_work_grows_with_its_input_area():
    small = cf.network_macs(DEFAULT_MODEL, (1, 3, 64, 128))
    large = cf.network_macs(DEFAULT_MODEL, (1, 3, 128, 256))
    assert small["int8"] is False and small["by_op"]["MatMul"] > 0  # the attention block
    assert large["by_op"]["Conv"] == 4 * small["by_op"]["Conv"]
    # the attention block's products grow with the square of its tokens
    assert large["by_op"]["MatMul"] > 4 * small["by_op"]["MatMul"]


def test_the_floor_is_the_work_over_the_rate(tmp_path, monkeypatch):
    path = tmp_path / "conv.onnx"
    path.write_bytes(cf.conv_model(64, 72, 160))
    monkeypatch.setattr(cf, "conv_rate", lambda threads, int8: {"macs_per_s": 1e10, "best_shape": [64, 72, 160]})
    floor = cf.compute_floor(path, (1, 64, 72, 160), threads=1, measured_ms=50.0)
    macs = 64 * 64 * 9 * 72 * 160  # 0.425 GMAC: 42.5 ms at 10 GMAC/s
    assert floor["gmacs"] == 0.425 and floor["floor_ms"] == 42.5 and floor["measured_ms"] == 50.0
    assert floor["floor_share"] == round(1e3 * macs / 1e10 / 50.0, 3) and floor["precision"] == "float32"
    assert cf.describe(floor) == ("the network's 0.42 GMAC at 1x64x72x160 at this CPU's best float32 convolution "
                                  "rate (10.0 GMAC/s, threads 1) take at least 42.5 ms (85 % of the 50.0 ms measured)")
    assert cf.floor_note(floor) == ("compute floor of the first pass 42.5 ms here (0.42 GMAC at 72x160, float32 at "
                                    "10.0 GMAC/s)")
    assert floor["disturbed"] is False
    # a rate taken while the machine was slower than during the timing gives a floor above the time: said so
    slower = cf.compute_floor(path, (1, 64, 72, 160), threads=1, measured_ms=40.0)
    assert slower["disturbed"] is True and cf.describe(slower).endswith("(other load), rerun")
    assert cf.floor_note(slower).endswith("; taken under other load, too high: rerun")


@pytest.mark.parametrize("int8", [False, True])
def test_the_rate_is_measured_on_the_listed_shapes(int8, monkeypatch):
    monkeypatch.setattr(cf, "RATE_SHAPES", ((8, 16, 16), (16, 8, 8)))
    rate = cf.conv_rate(threads=1, int8=int8, runs=2, warmup=1)
    assert rate["macs_per_s"] > 0 and tuple(rate["best_shape"]) in cf.RATE_SHAPES
