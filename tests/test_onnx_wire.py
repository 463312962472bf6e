"""The ONNX wire format without the onnx package: the parameter count read from a file, and the small graphs
written (checked against the onnx package where it is installed)."""

from __future__ import annotations

import numpy as np
import pytest

from tls_assist.onnx_wire import count_parameters, int_field, len_field, model, node, tensor, value_info, varint


def raw_tensor(dims: list[int], packed: bool) -> bytes:
    if packed:
        body = len_field(1, b"".join(varint(d) for d in dims))
    else:
        body = b"".join(int_field(1, d) for d in dims)
    body += int_field(2, 1)  # data_type FLOAT
    body += len_field(9, b"\0" * 4 * int(np.prod(dims)))  # raw_data
    return body


@pytest.mark.parametrize("tensors, expected", [
    ([([3, 4], True), ([5], False)], 17),
    ([([16, 3, 3, 3], True), ([16], True)], 448),
    ([], 0),
])
def test_parameter_count_from_the_protobuf(tmp_path, tensors, expected):
    graph = len_field(1, len_field(4, b"Conv"))  # a node (ignored)
    graph += b"".join(len_field(5, raw_tensor(d, p)) for d, p in tensors)
    path = tmp_path / "m.onnx"
    path.write_bytes(int_field(1, 8) + len_field(7, graph))  # ir_version, graph
    assert count_parameters(path) == expected


@pytest.mark.parametrize("value, encoded", [(0, b"\x00"), (1, b"\x01"), (300, b"\xac\x02"),
                                            (-1, b"\xff" * 9 + b"\x01")])
def test_varint(value, encoded):
    assert varint(value) == encoded


def test_a_written_model_reads_back_with_the_onnx_package(tmp_path):
    onnx = pytest.importorskip("onnx")
    from onnx import numpy_helper

    weights = np.arange(2 * 3 * 3 * 3, dtype=np.float32).reshape(2, 3, 3, 3)
    scale = np.array(-5, np.int8)
    data = model([node("Conv", ["x", "w"], ["y"], pads=(1, 1, 1, 1))], [tensor("w", weights), tensor("k", scale)],
                 [value_info("x", 1, (1, 3, 4, 5))], [value_info("y", 1, (1, 2, 4, 5))], name="g", opset=17)
    m = onnx.load_from_string(data)
    onnx.checker.check_model(m)
    assert m.opset_import[0].version == 17 and m.graph.name == "g"
    (conv,) = m.graph.node
    assert conv.op_type == "Conv" and list(conv.input) == ["x", "w"] and list(conv.attribute[0].ints) == [1, 1, 1, 1]
    read = {t.name: numpy_helper.to_array(t) for t in m.graph.initializer}
    np.testing.assert_array_equal(read["w"], weights)
    assert read["k"].dtype == np.int8 and read["k"].shape == () and read["k"] == -5
    assert [d.dim_value for d in m.graph.input[0].type.tensor_type.shape.dim] == [1, 3, 4, 5]
    path = tmp_path / "m.onnx"
    path.write_bytes(data)
    assert count_parameters(path) == weights.size + 1
