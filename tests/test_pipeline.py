"""The stages wired together, with a scripted detector standing in for the model (the real model is exercised
end to end in tests/cli and tests/detection)."""

import json

import numpy as np
import pytest
from factories import at

from tls_assist.config import DEFAULT_MODEL, INT8_7BIT_MODEL, INT8_MODEL, load_config
from tls_assist.pipeline import Pipeline, parse_replay_record
from tls_assist.errors import InputError


class ScriptedDetector:
    """Returns the next list of a script on each call and counts the calls."""

    class_names = ("red", "yellow", "green", "off", "stop", "yield", "speed_30", "speed_60", "speed_90")

    def __init__(self, script):
        self.script = list(script)
        self.calls = 0

    def detect(self, image):
        assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
        self.calls += 1
        return self.script.pop(0) if self.script else []


FRAME = np.random.default_rng(0).integers(0, 255, (380, 640, 3), dtype=np.uint8)


def make(script, **overrides):
    detector = ScriptedDetector(script)
    return Pipeline(load_config(overrides=overrides), detectors={"lights": detector, "signs": detector}), detector


def test_one_frame_through_all_stages():
    pipeline, detector = make([[at("red", 10), at("red", 40), at("green", 80), at("stop", 200, size=30)]])
    result = pipeline.step(FRAME)
    assert (result.light, result.light_raw, result.sign) == ("red", "red", "stop")
    assert result.message == "Red light ahead, stop the vehicle! Stop sign ahead, come to a complete stop."
    assert result.view == "single" and result.image_size == (380, 640)
    assert detector.calls == 1  # one fused model serves lights and signs
    assert {"preprocess", "detection", "relevance", "validation", "signs", "message", "total"} <= set(result.timings_ms)
    assert [d.cls for d in result.counted] == ["red", "red", "stop"]
    assert any(r.startswith("relevance: majority") for r in result.reasons)
    record = result.to_record()
    assert set(record) >= {"frame", "source", "light", "light_raw", "sign", "message", "detections", "view",
                           "timings_ms"}
    assert record["detections"][0] == {"cls": "red", "conf": 0.9, "box": [10.0, 100.0, 20.0, 120.0]}


@pytest.mark.parametrize(
    "overrides, expected",
    [
        # frames: [green green red] then [green] then [] ; columns: (light_raw, light) per frame, sign of frame 0
        ({}, [("green", "green"), ("green", "green"), ("none", "green")]),
        ({"lights.validation": False}, [("green", "green"), ("green", "green"), ("none", "none")]),
        # buffer [green, red]: W = 6 and 6, the tie goes to red; then [none, green, red]: green 4 > red 3
        ({"lights.relevance": False}, [("red", "red"), ("green", "red"), ("none", "green")]),
        ({"lights.relevance": False, "lights.validation": False}, [("red", "red"), ("green", "green"),
                                                                   ("none", "none")]),
        ({"lights.enabled": False}, [("none", "none")] * 3),
    ],
)
def test_light_ablations(overrides, expected):
    script = [[at("green", 0, 0.6), at("green", 40, 0.6), at("red", 80, 0.95)], [at("green", 0)], []]
    pipeline, _ = make(script, **overrides)
    got = [(r.light_raw, r.light) for r in (pipeline.step(FRAME) for _ in range(3))]
    assert got == expected


@pytest.mark.parametrize(
    "overrides, light, sign",
    [
        ({}, "red", "speed_30"),
        ({"signs.enabled": False}, "red", "none"),  # TLR-only
        ({"lights.enabled": False}, "none", "speed_30"),  # TSR-only
        ({"signs.min_height_px": 50}, "red", "none"),  # all signs too small
    ],
)
def test_module_ablations(overrides, light, sign):
    pipeline, _ = make([[at("red", 0), at("speed_30", 100, size=30), at("speed_90", 200, size=40)]], **overrides)
    result = pipeline.step(FRAME)
    assert (result.light, result.sign) == (light, sign)
    if sign == "none" and "signs.enabled" in overrides:
        assert not any(r.startswith("signs:") for r in result.reasons)


def test_per_class_thresholds_filter_detections():
    pipeline, _ = make([[at("red", 0, conf=0.3), at("green", 40, conf=0.9)]],
                       **{"detection.light_conf": {"red": 0.5, "yellow": 0.25, "green": 0.25, "off": 0.25}})
    result = pipeline.step(FRAME)
    assert result.light == "green" and [d.cls for d in result.detections] == ["green"]


def test_bad_frame_gives_an_error_and_keeps_the_history():
    pipeline, _ = make([[at("red", 0)], [], []])
    assert pipeline.step(FRAME).light == "red"
    bad = pipeline.step(np.zeros((10, 10), np.uint8))
    assert bad.error and "H x W x 3" in bad.error and bad.frame == 1
    # the validator still remembers the red of frame 0 (buffer: red, none)
    assert pipeline.step(FRAME).light == "red"


class FailingOnce(ScriptedDetector):
    """The script's detections, but the second call raises (or returns what is no detection)."""

    def __init__(self, script, fault):
        super().__init__(script)
        self.fault = fault

    def detect(self, image):
        found = super().detect(image)
        if self.calls == 2:
            if isinstance(self.fault, Exception):
                raise self.fault
            return self.fault
        return found


@pytest.mark.parametrize("fault, message_part", [
    (RuntimeError("session lost"), "detection failed on this frame (RuntimeError: session lost)"),
    ([{"cls": "red"}], "detection failed on this frame (AttributeError"),
])
def test_a_detector_fault_costs_its_frame_and_keeps_the_history(fault, message_part):
    detector = FailingOnce([[at("red", 0)], [at("red", 0)], [], []], fault)
    pipeline = Pipeline(load_config(), detectors={"lights": detector, "signs": detector})
    assert pipeline.step(FRAME).light == "red"
    failed = pipeline.step(FRAME)
    assert message_part in failed.error and failed.frame == 1 and failed.light == "none"
    # the validator still remembers the red of frame 0 (buffer: red, none)
    assert pipeline.step(FRAME).light == "red"


def test_a_config_that_is_no_config_is_refused_with_the_way_to_load_one():
    from tls_assist.errors import ConfigError

    with pytest.raises(ConfigError, match="config must be a PipelineConfig, got str; for a YAML file use"):
        Pipeline("my.yaml", detectors={})


@pytest.mark.parametrize("detections, size, message_part", [
    ([object()], (380, 640), "a detection must be an object with cls, conf and box"),
    ([{"cls": "red"}], (380, 640), "lacks conf, box"),
    ([], (-1, 640), "image_size must be [height, width] with positive finite numbers"),
    ([], (380,), "image_size must be"),
])
def test_decide_refuses_what_is_no_detection_and_keeps_the_history(detections, size, message_part):
    pipeline, _ = make([])
    assert pipeline.decide([at("red", 0)], (380, 640)).light == "red"
    with pytest.raises(InputError) as info:
        pipeline.decide(detections, size)
    assert message_part in str(info.value)
    after = pipeline.decide([{"cls": "red", "conf": 0.9, "box": [0, 100, 8, 120]}], (380, 640))  # a dict will do
    assert after.frame == 1 and after.light == "red"


def test_reset_starts_a_new_route():
    pipeline, _ = make([[at("red", 0)], []])
    pipeline.step(FRAME)
    pipeline.reset()
    result = pipeline.step(FRAME)
    assert result.light == "none" and result.frame == 0


def test_decide_matches_step():
    detections = [at("yellow", 0), at("speed_60", 100, size=30)]
    stepped = make([list(detections)])[0].step(FRAME)
    decided = Pipeline(load_config(), load_detectors=False).decide(detections, (380, 640))
    assert (decided.light, decided.light_raw, decided.sign, decided.message) == (
        stepped.light, stepped.light_raw, stepped.sign, stepped.message)


def test_separate_light_and_sign_detectors_are_timed_apart():
    lights, signs = ScriptedDetector([[at("red", 0)]]), ScriptedDetector([[at("stop", 50, size=30)]])
    pipeline = Pipeline(load_config(), detectors={"lights": lights, "signs": signs})
    result = pipeline.step(FRAME)
    assert (result.light, result.sign) == ("red", "stop")
    assert {"lights_detection", "signs_detection"} <= set(result.timings_ms)


@pytest.mark.parametrize(
    "record, message_part",
    [
        ([], "must be a JSON object"),
        ({"detections": []}, "lacks 'image_size'"),
        ({"image_size": [10, 10]}, "lacks 'detections'"),
        ({"detections": [], "image_size": [10]}, "image_size must be [height, width]"),
        ({"detections": [], "image_size": [-1, 10]}, "image_size must be [height, width]"),
        ({"detections": {}, "image_size": [10, 10]}, "detections must be a list"),
        ({"detections": [{"cls": "blue", "conf": 0.5, "box": [0, 0, 1, 1]}], "image_size": [10, 10]},
         "unknown detection class 'blue'"),
        ({"detections": [{"cls": "red", "conf": 1.5, "box": [0, 0, 1, 1]}], "image_size": [10, 10]},
         "confidence must lie in [0, 1]"),
        ({"detections": [{"cls": "red", "conf": 0.5, "box": [5, 0, 1, 1]}], "image_size": [10, 10]},
         "x2 >= x1"),
        ({"detections": [{"cls": "red", "conf": 0.5}], "image_size": [10, 10]}, "lacks box"),
        ({"detections": [{"cls": "red", "conf": "high", "box": [0, 0, 1, 1]}], "image_size": [10, 10]},
         "non-numeric"),
    ],
)
def test_replay_records_are_validated(record, message_part):
    with pytest.raises(InputError) as info:
        parse_replay_record(record)
    assert message_part in str(info.value)


@pytest.mark.parametrize("overrides, classifiers, stop_proposal, red_proposal", [
    ({}, ["light_classifier.onnx", "sign_classifier.onnx"], 0.0625, 0.0625),
    ({"detection.light_classifier": "none"}, ["sign_classifier.onnx"], 0.0625, 0.25),
    ({"detection.min_imgsz": 640}, ["light_classifier.onnx", "sign_classifier.onnx"], 0.0625, 0.0625),
])
def test_shipped_pipeline_wraps_the_fused_model_in_its_crop_classifiers(overrides, classifiers, stop_proposal,
                                                                         red_proposal):
    from tls_assist.detection import EnlargingDetector, LampLookDetector, TwoStageDetector
    from tls_assist.types import ALL_CLASSES

    pipeline = Pipeline.from_config(None, **overrides)
    lights, signs = pipeline.detectors["lights"], pipeline.detectors["signs"]
    assert lights is signs
    assert isinstance(signs, TwoStageDetector)
    assert [c.path.name for c in signs.classifiers] == classifiers
    assert isinstance(signs.inner, LampLookDetector)  # the second look sits between session and classifiers
    proposals = signs.inner.inner
    if "detection.min_imgsz" in overrides:  # the enlarged view of small frames adds proposals
        assert isinstance(proposals, EnlargingDetector) and proposals.min_side == 640
    floors = dict(zip(ALL_CLASSES, proposals.thresholds.tolist()))
    assert floors["stop"] == pytest.approx(stop_proposal) and floors["red"] == pytest.approx(red_proposal)


def test_frame_reasons_say_what_the_second_stage_changed():
    import numpy as np

    from tls_assist.detection import TwoStageDetector
    from tls_assist.detection.crop_classifier import BACKGROUND
    from tls_assist.types import ALL_CLASSES, Detection

    class Window:
        class_names = list(ALL_CLASSES)

        def detect(self, image):
            return [Detection("green", 0.6, (10, 10, 18, 30))]

    class SaysBackground:
        classes, family, path = ["green", BACKGROUND], frozenset({"green"}), "fixed"

        def probabilities(self, image, boxes):
            return np.array([[0.05, 0.95]] * len(boxes), np.float32)

    two = TwoStageDetector(Window(), [SaysBackground()], {c: 0.25 for c in ALL_CLASSES})
    pipeline = Pipeline(detectors={"lights": two, "signs": two})
    result = pipeline.step(np.random.default_rng(0).integers(0, 255, (120, 160, 3), dtype=np.uint8))
    assert result.light_raw == "none"
    assert "detection: green 0.60 at x=10 dropped as background (0.95)" in result.reasons


@pytest.mark.parametrize("overrides, looks", [
    ({}, True),
    ({"detection.lamp_look_windows": 0}, False),
    ({"lights.enabled": False}, False),  # a sign-only session has no lights to look for
])
def test_the_second_look_follows_the_config(overrides, looks):
    from tls_assist.detection import LampLookDetector, layer

    look = layer(Pipeline.from_config(None, **overrides).detectors["signs"], LampLookDetector)
    assert (look is not None) == looks
    if looks:
        assert (look.max_windows, look.zoom, look.rows) == (8, 1.5, 0.65)


@pytest.mark.parametrize("overrides, single, panorama", [
    ({}, 0, 640),  # shipped: single frames at full resolution, the stitched panorama coarse-to-fine at 640
    ({"detection.panorama_focus_imgsz": 0}, 0, 0),
    ({"detection.focus_imgsz": 960}, 960, 640),
    ({"detection.focus_imgsz": 640}, 640, 640),
])
def test_the_stitched_panorama_is_seen_by_its_own_stages(monkeypatch, overrides, single, panorama):
    from tls_assist.detection import CoarsePassDetector, FocusDetector, OnnxDetector, cpu_features, layer
    from tls_assist.types import VIEW_FALLBACK, VIEW_SINGLE, VIEW_STITCHED

    monkeypatch.setattr(cpu_features, "has_int8_dot_product", lambda flags=None: True)  # one build for both views
    pipeline = Pipeline.from_config(None, **overrides)
    sizes = {}
    for view in (VIEW_SINGLE, VIEW_FALLBACK, VIEW_STITCHED):
        focus = layer(pipeline.detectors_for(view)["lights"], FocusDetector)
        sizes[view] = 0 if focus is None else focus.max_side
    assert sizes == {VIEW_SINGLE: single, VIEW_FALLBACK: single, VIEW_STITCHED: panorama}
    # one session serves both, and a fused model still runs once per frame in each
    pano, frame = pipeline.detectors_for(VIEW_STITCHED), pipeline.detectors
    assert layer(pano["lights"], OnnxDetector) is layer(frame["lights"], OnnxDetector)
    assert pano["lights"] is pano["signs"]
    # the coarse pass for very large objects sees single frames only
    assert layer(frame["lights"], CoarsePassDetector) is not None and layer(pano["lights"], CoarsePassDetector) is None


@pytest.mark.parametrize("int8_dot_product, overrides, single, panorama", [
    (True, {}, INT8_MODEL, INT8_MODEL),
    (False, {}, DEFAULT_MODEL, INT8_7BIT_MODEL),  # auto: the 7-bit build where the panorama's speed target binds
    (False, {"detection.int8": "always"}, INT8_7BIT_MODEL, INT8_7BIT_MODEL),
    (False, {"detection.int8": "never"}, DEFAULT_MODEL, DEFAULT_MODEL),
    (False, {"preprocessing.multi_view": False}, DEFAULT_MODEL, DEFAULT_MODEL),  # never stitches: no second build
    (True, {"detection.int8": "never"}, DEFAULT_MODEL, DEFAULT_MODEL),
])
def test_each_view_runs_the_build_detection_int8_picks(monkeypatch, int8_dot_product, overrides, single, panorama):
    from tls_assist.detection import OnnxDetector, cpu_features, layer
    from tls_assist.types import VIEW_STITCHED

    monkeypatch.setattr(cpu_features, "has_int8_dot_product", lambda flags=None: int8_dot_product)
    pipeline = Pipeline.from_config(None, **overrides)
    builds = {view: {family: layer(stage, OnnxDetector) for family, stage in stages.items()}
              for view, stages in (("single", pipeline.detectors), ("stitched", pipeline.detectors_for(VIEW_STITCHED)))}
    assert builds["single"]["lights"].path == single and builds["stitched"]["lights"].path == panorama
    for sessions in builds.values():  # the fused model runs once per frame for both families, in each view
        assert sessions["lights"] is sessions["signs"]
    assert (builds["single"]["lights"] is builds["stitched"]["lights"]) == (single == panorama)


def test_a_stitched_frame_goes_to_the_panorama_stages_and_a_single_one_does_not():
    single, panorama = ScriptedDetector([]), ScriptedDetector([])
    pipeline = Pipeline(detectors={"lights": single, "signs": single},
                        panorama_detectors={"lights": panorama, "signs": panorama})
    rng = np.random.default_rng(0)
    front = rng.integers(0, 255, (900, 1200, 3), dtype=np.uint8)
    side = rng.integers(0, 255, (300, 400, 3), dtype=np.uint8)
    assert pipeline.step(front).view == "single" and (single.calls, panorama.calls) == (1, 0)
    assert pipeline.step(front, left=side, right=side).view == "stitched" and (single.calls, panorama.calls) == (1, 1)
    assert pipeline.step(front, left=side).view == "fallback" and (single.calls, panorama.calls) == (2, 1)


@pytest.mark.parametrize("detection", [
    ("speed_30", 0.9, (107.5, 181.0, 114.1, 190.96)),  # 9.96 px tall: recorded as 10.0, the height floor
    ("speed_30", 0.24996, (100.0, 100.0, 110.0, 125.0)),  # under the confidence floor: not recorded at all
    ("red", 0.24996, (10.0, 10.0, 18.0, 30.0)),
    ("red", 0.6, (10.0, 10.0, 18.0, 30.0)),
])
def test_a_replay_of_the_record_reproduces_the_decision(detection):
    import numpy as np

    from tls_assist.types import ALL_CLASSES, Detection

    class Fixed:
        class_names = list(ALL_CLASSES)

        def detect(self, image):
            return [Detection(*detection)]

    image = np.random.default_rng(0).integers(0, 255, (380, 640, 3), dtype=np.uint8)
    live = Pipeline(detectors={"lights": Fixed(), "signs": Fixed()}).step(image)
    record = json.loads(json.dumps(live.to_record()))
    found, size = parse_replay_record(record)
    replayed = Pipeline(detectors={"lights": Fixed(), "signs": Fixed()}).decide(found, size)
    assert (replayed.light_raw, replayed.sign, replayed.message) == (live.light_raw, live.sign, live.message)
