"""Model size (parameter count without the onnx package) and the latency helpers."""

from __future__ import annotations

import numpy as np
import pytest

from tls_assist.evaluation import latency


def varint(n: int) -> bytes:
    out = bytearray()
    while True:
        b = n & 0x7F
        n >>= 7
        out.append(b | (0x80 if n else 0))
        if not n:
            return bytes(out)


def field(number: int, payload: bytes) -> bytes:  # length-delimited
    return varint(number << 3 | 2) + varint(len(payload)) + payload


def tensor(dims: list[int], packed: bool) -> bytes:
    if packed:
        body = field(1, b"".join(varint(d) for d in dims))
    else:
        body = b"".join(varint(1 << 3 | 0) + varint(d) for d in dims)
    body += varint(2 << 3 | 0) + varint(1)  # data_type FLOAT
    body += field(9, b"\0" * 4 * int(np.prod(dims)))  # raw_data
    return body


@pytest.mark.parametrize("tensors, expected", [
    ([([3, 4], True), ([5], False)], 17),
    ([([16, 3, 3, 3], True), ([16], True)], 448),
    ([], 0),
])
def test_parameter_count_from_the_protobuf(tmp_path, tensors, expected):
    graph = field(1, field(4, b"Conv"))  # a node (ignored)
    graph += b"".join(field(5, tensor(d, p)) for d, p in tensors)
    model = varint(1 << 3 | 0) + varint(8) + field(7, graph)  # ir_version, graph
    path = tmp_path / "m.onnx"
    path.write_bytes(model)
    assert latency.count_parameters_protobuf(path) == expected


def test_unreadable_file_gives_no_parameter_count(tmp_path):
    path = tmp_path / "bad.onnx"
    path.write_bytes(b"\xff" * 3)
    params, how = latency.count_parameters(path)
    assert params is None and how.startswith("unreadable")


def test_time_calls_reports_median_and_p95():
    calls = []
    stats = latency.time_calls(lambda: calls.append(1), runs=7, warmup=2)
    assert len(calls) == 9 and stats["runs"] == 7 and stats["warmup"] == 2
    assert 0 <= stats["min_ms"] <= stats["median_ms"] <= stats["p95_ms"]


def test_backends_skip_with_a_note():
    backends, notes = latency.available_backends()
    assert backends[0] == "onnxruntime-cpu"
    for name in ("openvino-cpu", "onnxruntime-cuda"):
        assert name in backends or any(n.startswith(name) for n in notes)


@pytest.mark.parametrize("desc, name", [
    ("Ultralytics YOLO11n model trained on data.yaml", "YOLO11n"), ("", "tls_detector"),
])
def test_model_size_name(desc, name):
    assert latency.model_size_name({"description": desc, "path": "/x/tls_detector.onnx"}) == name


def test_panorama_is_720x1280():
    assert latency.panorama_from(None).shape == (720, 1280, 3)
    assert latency.panorama_from(np.zeros((380, 640, 3), np.uint8)).shape == (720, 1280, 3)
