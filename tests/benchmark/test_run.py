"""The benchmark's result schema, the paper-models-missing path and the concurrent detector wrapper.

Speed is measured, never asserted: these tests only check what is reported and how."""

import json
import threading
from concurrent.futures import ThreadPoolExecutor

import pytest

from tls_assist.benchmark import cli, paper_models
from tls_assist.benchmark.run import BenchOptions, concurrent_detectors, make_config, paper_overrides, run_benchmark
from tls_assist.config import DEFAULT_MODEL
from tls_assist.types import LIGHT_STATES, SIGN_CLASSES, Detection

STAGE_KEYS = {"preprocess", "detection", "relevance", "validation", "signs", "message", "total"}


class FakeDetector:
    """Stands in for the ONNX model: one red light near the panorama's top, records the thread it ran on."""

    def __init__(self, classes, found=()):
        self.class_names = list(classes)
        self.found = list(found)
        self.threads = []
        self.shapes = []

    def detect(self, image):
        self.threads.append(threading.get_ident())
        self.shapes.append(getattr(image, "shape", None))
        return list(self.found)


def _tiny(tmp_path, **kw):
    defaults = dict(frames=2, warmup=1, stitch_runs=2, threads=(0,), paper_models_dir=tmp_path / "none")
    defaults.update(kw)
    return BenchOptions(**defaults)


def test_tiny_run_of_ours_has_the_json_schema(tmp_path, example_frames):
    fused = FakeDetector(LIGHT_STATES + SIGN_CLASSES, [Detection("red", 0.9, (600, 100, 610, 125))])
    result = run_benchmark(_tiny(tmp_path, frames_dir=example_frames[0].parent),
                           ours_detectors={"lights": fused, "signs": fused})
    json.loads(json.dumps(result))  # serialisable as is
    for key in ("pipeline_ms_p50", "pipeline_ms_p95", "fps", "peak_rss_mb", "stitch_ms_p50"):
        assert isinstance(result[key], (int, float)) and result[key] > 0, key
    assert result["paper_ms_p50"] is None and result["ratio"] is None and "paper_missing" in result
    assert STAGE_KEYS <= set(result["stages_ms"])
    for figures in result["stages_ms"].values():
        assert set(figures) == {"p50", "p95"} and figures["p95"] >= figures["p50"] >= 0
    ours = result["ours"]
    assert ours["frames"] == 2 and ours["warmup"] == 1 and ours["views"] == {"stitched": 2}
    assert ours["image_hw"] == [720, 1280] and ours["config"]["colour_order"] == "bgra"
    assert all(shape == (720, 1280, 3) for shape in fused.shapes)  # the panorama, once per frame
    assert len(fused.shapes) == 3  # 1 warm-up + 2 timed: the fused model runs once per frame
    machine = result["machine"]
    assert machine["cpu"]["logical_cores"] >= 1 and machine["memory_gib"] and machine["python"]
    assert "CPUExecutionProvider" in machine["backends"]["onnxruntime"]["providers"]
    assert machine["backends"]["openvino"]["available"] in (True, False)
    assert result["inputs"]["views_hwc"] == {"front": [900, 1200, 4], "left": [300, 400, 4], "right": [300, 400, 4]}
    assert result["stitching"]["stitch_ms"]["p50"] > 0 and result["stitching"]["maps_build_ms"] > 0
    assert result["targets_met"]["ratio_min"] is None
    assert any(b["provider"] == "CPUExecutionProvider" for b in result["backends"] if "provider" in b)


def test_missing_paper_models_are_explained(tmp_path, monkeypatch):
    for extra, expected in ((False, "pip install -e '.[train]'"), (True, "--build-paper-models")):
        monkeypatch.setattr(paper_models, "training_extra_available", lambda extra=extra: extra)
        message = paper_models.missing_message(tmp_path)
        assert expected in message and "tls-assist bench --build-paper-models" in message
        assert "--paper-models DIR" in message and "yolo11x_lights.onnx" in message and str(tmp_path) in message
    fused = FakeDetector(LIGHT_STATES + SIGN_CLASSES)
    result = run_benchmark(_tiny(tmp_path), ours_detectors={"lights": fused, "signs": fused})
    assert "--paper-models DIR" in result["paper_missing"]


def test_build_without_the_training_extra_is_a_usage_error(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(paper_models, "training_extra_available", lambda: False)
    code = cli.main(["--build-paper-models", "--paper-models", str(tmp_path), "--frames", "1"])
    assert code == 2
    assert "pip install -e '.[train]'" in capsys.readouterr().err


def test_cached_paper_models_are_found_and_configured(tmp_path):
    assert paper_models.find_paper_models(tmp_path) is None
    for path in paper_models.paper_model_paths(tmp_path).values():
        path.write_bytes(b"")
    paths = paper_models.find_paper_models(tmp_path)
    assert {p.name for p in paths.values()} == {"yolo11x_lights.onnx", "yolo11l_signs.onnx"}
    config = make_config(BenchOptions(overrides={"detection.imgsz": 640}), paper_overrides(paths))
    assert config.detection.light_model.endswith("yolo11x_lights.onnx")
    assert config.detection.sign_model.endswith("yolo11l_signs.onnx")
    assert config.detection.imgsz == 640 and config.preprocessing.colour_order == "bgra"
    det = config.detection  # the paper's stage: whole frame, no crop classifiers, no second look
    assert (det.rows, det.lamp_look_windows, det.sign_classifier, det.light_classifier) == (1.0, 0, "none", "none")
    classes = {m.family: m.classes for m in paper_models.PAPER_MODELS}
    assert classes == {"lights": LIGHT_STATES, "signs": SIGN_CLASSES}


def test_concurrent_wrapper_runs_signs_beside_lights_and_returns_the_same():
    lights = FakeDetector(LIGHT_STATES, [Detection("red", 0.9, (1, 1, 5, 9))])
    signs = FakeDetector(SIGN_CLASSES, [Detection("stop", 0.8, (10, 10, 30, 30))])
    with ThreadPoolExecutor(max_workers=1) as pool:
        wrapped = concurrent_detectors({"lights": lights, "signs": signs}, pool)
        for _ in range(2):
            assert wrapped["lights"].detect("img") == lights.found
            assert wrapped["signs"].detect("img") == signs.found
        assert wrapped["signs"].detect("img") == signs.found  # nothing pending: runs itself
    assert lights.threads[0] == threading.get_ident()
    assert signs.threads[0] != threading.get_ident()
    assert wrapped["lights"].class_names == list(LIGHT_STATES)


def test_parse_variant_and_threads():
    assert cli.parse_variant("detection.imgsz=640,preprocessing.output_height=448") == (
        "detection.imgsz=640,preprocessing.output_height=448",
        {"detection.imgsz": 640, "preprocessing.output_height": 448})
    with pytest.raises(Exception, match="KEY=VALUE"):
        cli.parse_variant("imgsz")
    assert cli._threads("1,2,0") == (1, 2, 0)


@pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason="the shipped model is not built yet")
def test_cli_tiny_run_with_the_shipped_model_writes_json(tmp_path, capsys):
    out = tmp_path / "bench.json"
    code = cli.main(["--frames", "2", "--warmup", "1", "--threads", "0", "--imgsz", "320", "--stitch-runs", "2",
                     "--paper-models", str(tmp_path / "none"), "--json", str(out), "--quiet"])
    assert code == 0
    table = capsys.readouterr().out
    assert "| ours (defaults + detection.imgsz=320)" in table and "paper row missing" in table
    data = json.loads(out.read_text())
    assert isinstance(data["pipeline_ms_p50"], float) and data["paper_ms_p50"] is None and data["ratio"] is None
    assert data["ours"]["detectors"][0]["input_shape"] == [1, 3, 160, 320]  # the top 0.8 of 720x1280, / 4
    assert data["ours"]["detectors"][0]["lamp_look"] == {"windows": 8, "zoom": 1.5, "rows": 0.65}
    floor = data["ours"]["detector_breakdown"][0]["compute_floor"]  # the network's least time on this CPU
    assert floor["input_shape"] == [1, 3, 160, 320] and floor["precision"] in ("float32", "int8")
    assert floor["measured_ms"] == round(data["ours"]["detector_breakdown"][0]["inference_ms"]["p50"], 1)
    assert "Compute floor (lights+signs): the network's" in table
    # the shipped model's other build, whichever this CPU runs by default
    quant = data["quantization"]
    assert quant["int8_model"] in ("tls_detector_int8.onnx", "tls_detector_int8_7bit.onnx") and quant["speedup"] > 0
    assert f"The int8 build (`{quant['int8_model']}`) against the float build (same run; ours ran " in table
    assert data["command"].startswith("tls-assist bench --frames 2")


@pytest.mark.skipif(not DEFAULT_MODEL.is_file(), reason="the shipped model is not built yet")
@pytest.mark.parametrize("focus, shape", [(0, [1, 3, 576, 1280]), (640, [1, 3, 288, 640])])
def test_detector_facts_name_the_first_pass_input_of_a_coarse_to_fine_stage(focus, shape):
    from tls_assist.benchmark.run import _detector_facts
    from tls_assist.config import load_config
    from tls_assist.pipeline import Pipeline
    from tls_assist.types import VIEW_STITCHED

    pipeline = Pipeline(load_config(None, {"detection.panorama_focus_imgsz": focus}))
    facts = _detector_facts(pipeline.detectors_for(VIEW_STITCHED), (720, 1280))[0]
    assert facts["input_shape"] == shape  # the top 0.8 of the panorama, shrunk to 640 with focus
    assert ("focus" in facts) == (focus > 0) and facts.get("focus", {"imgsz": 0})["imgsz"] == focus


def test_cli_json_on_stdout_with_a_stand_in_model(tmp_path, monkeypatch, capsys):
    from tls_assist.benchmark import run as run_module

    original = run_module.run_benchmark
    fused = FakeDetector(LIGHT_STATES + SIGN_CLASSES)
    monkeypatch.setattr(run_module, "run_benchmark",
                        lambda options, log: original(options, log, ours_detectors={"lights": fused, "signs": fused}))
    code = cli.main(["--frames", "2", "--warmup", "0", "--stitch-runs", "2", "--threads", "0",
                     "--paper-models", str(tmp_path), "--json"])
    assert code == 0
    captured = capsys.readouterr()
    data = json.loads(captured.out)  # stdout holds the JSON only
    for key in ("pipeline_ms_p50", "pipeline_ms_p95"):
        assert isinstance(data[key], float)
    assert "paper_ms_p50" in data and "ratio" in data and data["paper"] is None
    assert "# tls-assist bench" in captured.err and "| preprocess" in captured.err
    assert "--paper-models DIR" in captured.err  # the table says how to get the paper row


def _fake_phase_result(ms):
    return {"stages_ms": {"detection": {"p50": ms - 5}}, "detectors": [{"input_shape": [1, 3, 576, 1280]}],
            "pipeline_ms": {"p50": ms, "p95": ms + 10}, "fps": 1000 / ms, "frames": 2, "peak_rss_mb": 300.0,
            "detections_per_frame": 1.0, "cpu": {"other_cpu_share": 0.0}}


@pytest.mark.parametrize("flags, int8, backend, multi_view, other, shipped, int8_model", [
    ({"avx2"}, "auto", "onnxruntime", True, "never", "int8", "tls_detector_int8_7bit.onnx"),  # the panorama's build
    ({"avx2"}, "auto", "onnxruntime", False, "always", "float", "tls_detector_int8_7bit.onnx"),  # what int8 would buy
    ({"avx512_vnni"}, "auto", "onnxruntime", True, "never", "int8", "tls_detector_int8.onnx"),  # what int8 buys
    ({"avx2"}, "always", "onnxruntime", True, "never", "int8", "tls_detector_int8_7bit.onnx"),
    ({"avx2"}, "never", "onnxruntime", True, None, None, None),  # int8 turned off: nothing to compare
    ({"avx512_vnni"}, "auto", "openvino", True, None, None, None),  # OpenVINO runs float
])
def test_the_benchmark_compares_the_other_build_of_the_shipped_model(monkeypatch, tmp_path, flags, int8, backend,
                                                                    multi_view, other, shipped, int8_model):
    from tls_assist.benchmark import run as run_module
    from tls_assist.detection import cpu_features

    monkeypatch.setattr(cpu_features, "cpu_flags", lambda: frozenset(flags))
    asked = []

    def phase(label, config, *args, **kwargs):
        asked.append(config.detection.int8)
        return _fake_phase_result(80.0 if config.detection.int8 == "always" else 100.0)

    monkeypatch.setattr(run_module, "_phase", phase)
    options = _tiny(tmp_path, overrides={"detection.int8": int8, "detection.backend": backend,
                                         "preprocessing.multi_view": multi_view})
    base = make_config(options)
    ours = _fake_phase_result(100.0 if shipped == "float" else 80.0)
    q = run_module._other_build(options, base, ours, [], 2, 1, lambda _: None, "CPUExecutionProvider")
    if other is None:
        assert q is None and asked == []
        return
    assert asked == [other] and q["shipped"] == shipped and q["int8_model"] == int8_model
    assert q["speedup"] == 1.25 and q["int8"]["pipeline_ms_p50"] == 80.0 and q["float"]["pipeline_ms_p50"] == 100.0
