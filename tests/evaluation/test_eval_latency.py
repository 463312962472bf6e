"""Model size (parameter count without the onnx package) and the latency helpers."""

from __future__ import annotations

import numpy as np
import pytest

from tls_assist.evaluation import latency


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


def test_a_compute_floor_that_fails_leaves_the_timing_and_says_why(monkeypatch):
    from tls_assist.config import DEFAULT_MODEL

    if not DEFAULT_MODEL.is_file():
        pytest.skip("the shipped model is not built yet")

    def broken(*args, **kwargs):
        raise RuntimeError("profiling is not available")

    monkeypatch.setattr(latency, "compute_floor", broken)
    out = latency.measure_latency(DEFAULT_MODEL, {"red": 0.25}, 320, 0.5,
                                  {latency.PANORAMA_NAME: latency.panorama_from(None)}, threads=(1,), runs=1,
                                  warmup=0, backends=["onnxruntime-cpu"])
    (row,) = out["rows"]
    assert row["median_ms"] > 0 and "compute_floor" not in row
    # (a busy machine adds a note of its own on the timing)
    assert "compute floor not measured (1 threads): profiling is not available" in out["notes"]


@pytest.mark.parametrize("panorama_model, pano_file, shared", [
    (None, "tls_detector.onnx", True),  # the row's own model on both inputs, one stage
    ("tls_detector.onnx", "tls_detector.onnx", True),  # named, but the same file
    ("tls_detector_int8_7bit.onnx", "tls_detector_int8_7bit.onnx", False),  # the build the pipeline's panorama runs
])
def test_the_panorama_is_timed_on_the_build_the_pipeline_runs_there(panorama_model, pano_file, shared):
    from tls_assist.config import DEFAULT_MODEL
    from tls_assist.detection import OnnxDetector, layer

    if not DEFAULT_MODEL.is_file():
        pytest.skip("the shipped model is not built yet")
    other = None if panorama_model is None else DEFAULT_MODEL.parent / panorama_model
    single, pano = latency.make_stages(DEFAULT_MODEL, {"red": 0.25}, 320, 0.5, 1, panorama_model=other)
    assert layer(pano, OnnxDetector).path.name == pano_file and layer(single, OnnxDetector).path == DEFAULT_MODEL
    assert (pano is single) == shared
    out = latency.measure_latency(DEFAULT_MODEL, {"red": 0.25}, 320, 0.5,
                                  {latency.PANORAMA_NAME: latency.panorama_from(None), "64x64": np.zeros((64, 64, 3),
                                                                                                        np.uint8)},
                                  threads=(1,), runs=1, warmup=0, backends=["onnxruntime-cpu"], panorama_model=other)
    assert {r["input"]: r["model"] for r in out["rows"]} == {latency.PANORAMA_NAME: pano_file,
                                                           "64x64": "tls_detector.onnx"}
