from pathlib import Path

import pytest
import yaml

from tls_assist.config import (DEFAULT_CONFIG_FILE, DEFAULT_MODEL, INT8_7BIT_MODEL, INT8_MODEL, PipelineConfig,
                               default_yaml, load_config, parameter_table)
from tls_assist.errors import ConfigError

README = Path(__file__).resolve().parents[1] / "README.md"


def test_defaults_are_the_papers():
    config = load_config()
    assert config.lights.buffer_size == 3
    assert config.lights.state_weights == {"red": 3.0, "green": 2.0, "yellow": 1.0, "off": 0.0, "none": 0.0}
    assert config.lights.priority == ["red", "yellow", "green", "off"]
    assert config.signs.priority == ["stop", "yield", "speed_30", "speed_60", "speed_90"]
    assert (config.preprocessing.output_height, config.preprocessing.output_width) == (720, 1280)
    assert config.lights.relevance and config.lights.validation and config.lights.enabled and config.signs.enabled


def test_shipped_default_yaml_is_generated_from_the_declarations():
    assert DEFAULT_CONFIG_FILE.read_text() == default_yaml(), "run: tls-assist config --yaml > tls_assist/default.yaml"


def test_default_yaml_loads_back_to_the_defaults():
    assert load_config(DEFAULT_CONFIG_FILE) == PipelineConfig()


def test_readme_parameter_table_is_current():
    assert parameter_table() in README.read_text(), "run: tls-assist config --markdown and paste it into README.md"


@pytest.mark.parametrize(
    "overrides, check",
    [
        ({"lights.relevance": False}, lambda c: c.lights.relevance is False),
        ({"signs.min_height_px": 12}, lambda c: c.signs.min_height_px == 12.0),
        ({"messages.phrases": "lmdrive"}, lambda c: c.messages.phrases == "lmdrive"),
        ({"lights.buffer_size": 5}, lambda c: c.lights.buffer_size == 5),
        ({"detection.light_conf": {"red": 0.5, "yellow": 0.4, "green": 0.3, "off": 0.9}},
         lambda c: c.detection.light_conf["off"] == 0.9),
        ({"preprocessing.rig.front.fov_deg": 90}, lambda c: c.preprocessing.rig.front.fov_deg == 90.0),
        ({"detection.light_conf.red": 0.3},
         lambda c: c.detection.light_conf == {"red": 0.3, "yellow": 0.25, "green": 0.25, "off": 0.25}),
        ({"lights.state_weights": {"yellow": 1.5}}, lambda c: c.lights.state_weights["yellow"] == 1.5
         and c.lights.state_weights["red"] == 3.0),
    ],
)
def test_overrides(overrides, check):
    assert check(load_config(overrides=overrides))


@pytest.mark.parametrize(
    "text, message_part",
    [
        ("lights: {relevanse: false}", "unknown config key 'lights.relevanse'"),
        ("lights: {buffer_size: two}", "'lights.buffer_size' must be of type int"),
        ("lights: {buffer_size: 0}", "buffer_size must be >= 1"),
        ("messages: {phrases: klingon}", "must be one of paper, lmdrive"),
        ("lights: {enabled: false}\nsigns: {enabled: false}", "nothing would be detected"),
        ("lights: [1, 2]", "lights must be a mapping"),
        ("lights: {relevance: 'no'}", "must be of type bool"),
        ("lights: {priority: [red, green]}", "must list each of"),
        ("detection: {light_conf: {red: 2, yellow: 0.2, green: 0.2, 'off': 0.2}}", "must lie in [0, 1]"),
        ("detection: {imgsz: 1000}", "multiple of 32"),
        ("detection: {lamp_look_windows: -1}", "lamp_look_windows must be >= 0"),
        ("detection: {min_imgsz: -640}", "min_imgsz must be >= 0"),
        ("detection: {coarse_factor: -8}", "coarse_factor must be >= 0"),
        ("detection: {int8: on}", "'detection.int8' must be of type str, got True (YAML reads an unquoted on"),
        ("detection: {int8: fast}", "must be one of auto, always, never"),
        ("detection: {focus_imgsz: 100}", "focus_imgsz must be 0 (off) or at least 160"),
        ("detection: {focus_imgsz: -640}", "focus_imgsz must be 0 (off) or at least 160"),
        ("detection: {lamp_look_zoom: 0.5}", "lamp_look_zoom must lie in [1, 4]"),
        ("detection: {lamp_look_rows: 0}", "lamp_look_rows must lie in (0, detection.rows = 0.8]"),
        ("detection: {lamp_look_rows: 0.9}", "lamp_look_rows must lie in (0, detection.rows = 0.8]"),
        ("detection: {rows: 1.5}", "detection.rows must lie in (0, 1]"),
        ("lights: {relevance: [", "not valid YAML"),
        ("detection: {threads: -1}", "detection.threads must be >= 0"),
        ("detection: {light_conf: {purple: 0.3}}", "detection.light_conf has no key purple: its keys are red, yellow"),
        ("detection: {light_conf: {off: 0.3}}", "has no key False: its keys are red, yellow, green, off (YAML reads an"),
        ("lights: {buffer_size: .inf}", "'lights.buffer_size' must be of type int, got inf"),
        ("signs: {min_height_px: -5}", "signs.min_height_px must be a number >= 0"),
        ("signs: {min_height_px: .nan}", "signs.min_height_px must be a number >= 0"),
        ("signs: {duplicate_iou: 7}", "signs.duplicate_iou must lie in (0, 1]"),
        ("lights: {state_weights: {red: -100, yellow: 1, green: 2, 'off': 0, none: 0}}",
         "lights.state_weights.red must be a number >= 0"),
        ("lights: {state_weights: {red: .nan, yellow: 1, green: 2, 'off': 0, none: 0}}",
         "lights.state_weights.red must be a number >= 0"),
        ("preprocessing: {min_view_std: .nan}", "min_view_std must be a number >= 0"),
        ("preprocessing: {min_view_std: -1}", "min_view_std must be a number >= 0"),
        ("preprocessing: {rig: {front: {fov_deg: 0}}}", "preprocessing.rig.front.fov_deg must lie in (0, 180)"),
        ("preprocessing: {rig: {left: {fov_deg: 180}}}", "preprocessing.rig.left.fov_deg must lie in (0, 180)"),
        ("preprocessing: {rig: {right: {yaw_deg: 400}}}", "preprocessing.rig.right.yaw_deg must lie in [-180, 180]"),
        ("preprocessing: {rig: {front: {width: 0}}}", "preprocessing.rig.front.width and height must be >= 1"),
    ],
)
def test_bad_config_files_say_what_is_wrong(tmp_path, text, message_part):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=None) as info:
        load_config(path)
    assert message_part in str(info.value)


def test_a_config_file_that_is_no_text_says_so(tmp_path):
    path = tmp_path / "model.yaml"
    path.write_bytes(b"\xff\xfe\x00binary")
    with pytest.raises(ConfigError, match="model.yaml is not UTF-8 text .byte 0.: is it a YAML file"):
        load_config(path)


def test_a_yaml_error_names_the_file(tmp_path):
    path = tmp_path / "mine.yaml"
    path.write_text("lights: {relevance: [\n")
    with pytest.raises(ConfigError, match=r"in .*mine\.yaml, line 2") as info:
        load_config(path)
    assert "<unicode string>" not in str(info.value)


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config file"):
        load_config(tmp_path / "nope.yaml")


def test_off_is_a_state_not_a_boolean():
    # YAML 1.1 reads an unquoted off as false; the generated file must quote it
    data = yaml.safe_load(default_yaml())
    assert "off" in data["lights"]["priority"]


@pytest.mark.parametrize("backend, provider, int8, cpu_flags, model, expected", [
    ("onnxruntime", "CPUExecutionProvider", "auto", {"avx512f", "avx512_vnni"}, "shipped", INT8_MODEL),
    ("onnxruntime", "CPUExecutionProvider", "auto", {"avx2", "amx_int8"}, "shipped", INT8_MODEL),
    ("onnxruntime", "CPUExecutionProvider", "auto", None, "shipped", INT8_MODEL),  # flags unreadable: as before
    ("onnxruntime", "CPUExecutionProvider", "auto", {"avx2", "avx512f"}, "shipped", DEFAULT_MODEL),  # no dot product
    ("onnxruntime", "CPUExecutionProvider", "always", {"avx2"}, "shipped", INT8_7BIT_MODEL),  # sums cannot saturate
    ("onnxruntime", "CPUExecutionProvider", "always", {"avx512_vnni"}, "shipped", INT8_MODEL),
    ("onnxruntime", "CPUExecutionProvider", "never", {"avx512_vnni"}, "shipped", DEFAULT_MODEL),
    ("onnxruntime", "CUDAExecutionProvider", "always", {"avx512_vnni"}, "shipped", DEFAULT_MODEL),
    ("openvino", "CPUExecutionProvider", "always", {"avx512_vnni"}, "shipped", DEFAULT_MODEL),
    ("onnxruntime", "CPUExecutionProvider", "always", {"avx2"}, "/some/model.onnx", "/some/model.onnx"),
])
def test_shipped_model_resolves_to_the_build_for_the_backend_and_cpu(monkeypatch, backend, provider, int8, cpu_flags,
                                                                      model, expected):
    from tls_assist.detection import cpu_features

    monkeypatch.setattr(cpu_features, "cpu_flags", lambda: None if cpu_flags is None else frozenset(cpu_flags))
    config = load_config(None, {"detection.backend": backend, "detection.provider": provider, "detection.int8": int8})
    assert config.detection.model_file(model) == str(expected)
    assert Path(expected).is_file() or model != "shipped"


@pytest.mark.parametrize("int8, cpu_flags, single, stitched", [
    ("auto", {"avx2"}, DEFAULT_MODEL, INT8_7BIT_MODEL),  # the panorama, where the speed target binds, on 7 bits
    ("auto", {"avx512_vnni"}, INT8_MODEL, INT8_MODEL),
    ("always", {"avx2"}, INT8_7BIT_MODEL, INT8_7BIT_MODEL),
    ("never", {"avx2"}, DEFAULT_MODEL, DEFAULT_MODEL),
])
def test_the_stitched_panorama_may_run_another_build(monkeypatch, int8, cpu_flags, single, stitched):
    from tls_assist.detection import cpu_features

    monkeypatch.setattr(cpu_features, "cpu_flags", lambda: frozenset(cpu_flags))
    det = load_config(None, {"detection.int8": int8}).detection
    assert (det.model_file("shipped"), det.model_file("shipped", stitched=True)) == (str(single), str(stitched))
    assert det.model_file("/some/model.onnx", stitched=True) == "/some/model.onnx"
    # a pipeline that never stitches runs the single frames' build
    config = load_config(None, {"detection.int8": int8})
    assert config.panorama_model_file("shipped") == str(stitched)
    config = load_config(None, {"detection.int8": int8, "preprocessing.multi_view": False})
    assert config.panorama_model_file("shipped") == str(single)


def test_null_model_means_the_shipped_one(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("detection:\n  light_model: null\n")
    assert load_config(path).detection.light_model == "shipped"


def test_the_fast_cpu_example_config_loads_and_picks_the_fast_builds(monkeypatch):
    from tls_assist.detection import cpu_features

    monkeypatch.setattr(cpu_features, "cpu_flags", lambda: frozenset({"avx2"}))
    path = Path(__file__).resolve().parents[1] / "examples" / "configs" / "fast-cpu.yaml"
    det = load_config(path).detection
    assert det.focus_imgsz == 640 and det.model_file("shipped") == str(INT8_7BIT_MODEL)
    shipped = PipelineConfig().detection  # everything else as shipped
    assert (det.imgsz, det.lamp_look_windows, det.rows) == (shipped.imgsz, shipped.lamp_look_windows, shipped.rows)
