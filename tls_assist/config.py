"""The one place where every parameter is declared, with its default and meaning.

The defaults are the paper's. ``default.yaml`` (shipped next to this file) and the README's parameter table are
generated from these declarations (``tls-assist config --yaml`` / ``--markdown``) and a test checks they agree.
The dataset builder declares its settings with the same :func:`param` (``training/dataset.py``), and its README
table comes from the same :func:`parameter_table`.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import yaml

from tls_assist.errors import ConfigError

PACKAGE_DIR = Path(__file__).resolve().parent
#: The shipped fused model: float (OpenVINO, GPUs) and its static int8 builds (onnxruntime on the CPU): full-range
#: weights for CPUs with int8 dot products, 7-bit weights for the others (``tls_assist/training/quantize.py``).
DEFAULT_MODEL = PACKAGE_DIR / "models" / "tls_detector.onnx"
INT8_MODEL = PACKAGE_DIR / "models" / "tls_detector_int8.onnx"
INT8_7BIT_MODEL = PACKAGE_DIR / "models" / "tls_detector_int8_7bit.onnx"
SIGN_CLASSIFIER = PACKAGE_DIR / "models" / "sign_classifier.onnx"
LIGHT_CLASSIFIER = PACKAGE_DIR / "models" / "light_classifier.onnx"
SHIPPED_CLASSIFIERS = {"signs": SIGN_CLASSIFIER, "lights": LIGHT_CLASSIFIER}
#: The value of ``detection.light_model`` / ``sign_model`` that picks the shipped build for the backend.
SHIPPED = "shipped"
DEFAULT_CONFIG_FILE = PACKAGE_DIR / "default.yaml"


def param(default: Any, meaning: str, choices: tuple[Any, ...] | None = None) -> Any:
    """Declare a parameter: its default, what it means, and optionally its allowed values."""
    meta = {"meaning": meaning, "choices": choices}
    if isinstance(default, (dict, list)):
        return field(default_factory=lambda d=default: _copy(d), metadata=meta)
    return field(default=default, metadata=meta)


def _copy(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _copy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_copy(v) for v in value]
    return value


@dataclass
class CameraConfig:
    yaw_deg: float = param(0.0, "yaw of the camera about the shared optical centre, degrees, positive = right")
    fov_deg: float = param(100.0, "horizontal field of view, degrees")
    width: int = param(1200, "image width in pixels the camera delivers")
    height: int = param(900, "image height in pixels the camera delivers")


def _side_camera(yaw: float) -> CameraConfig:
    return CameraConfig(yaw_deg=yaw, fov_deg=100.0, width=400, height=300)


@dataclass
class RigConfig:
    """LMDrive's / BEVDriver's front cameras (one optical centre, yaw -60/0/+60)."""

    left: CameraConfig = field(default_factory=lambda: _side_camera(-60.0))
    front: CameraConfig = field(default_factory=CameraConfig)
    right: CameraConfig = field(default_factory=lambda: _side_camera(60.0))


@dataclass
class PreprocessingConfig:
    colour_order: str = param(
        "rgb", "channel order of the frames handed to the Python API (the CLI reads files itself)",
        ("rgb", "bgr", "bgra", "rgba"),
    )
    multi_view: bool = param(True, "stitch left/front/right into one panorama when all three views are given")
    stitcher: str = param(
        "geometric", "geometric: warp maps computed once from the rig; feature: OpenCV feature matching (unknown rigs)",
        ("geometric", "feature"),
    )
    projection: str = param("cylindrical", "panorama surface of the geometric stitcher", ("cylindrical", "planar"))
    output_height: int = param(720, "panorama height in pixels (the paper's crop)")
    output_width: int = param(1280, "panorama width in pixels (the paper's crop)")
    horizon_row: int = param(
        450, "panorama row of the front camera's optical axis; above the centre keeps overhead lights in the crop"
    )
    min_view_std: float = param(2.0, "a view whose pixel standard deviation is below this is blank and unusable")
    dark_below: float = param(
        100.0, "a frame whose 99th-percentile luminance (0-255) is below this is underexposed and brightened "
        "toward 200, at most 4x, each pixel's hue kept (real photos at dusk or in shade; CARLA's daylight frames are "
        "never: their lowest is 145); 0 = off"
    )
    rig: RigConfig = field(default_factory=RigConfig)


@dataclass
class DetectionConfig:
    light_model: str = param(
        SHIPPED, "ONNX model for traffic lights; shipped = the fused model in the build detection.int8 picks"
    )
    sign_model: str = param(
        SHIPPED, "ONNX model for traffic signs; when it is the light model's file it runs once for both"
    )
    sign_classifier: str = param(
        SHIPPED, "second stage that re-labels each detected sign from a crop (digits, background); shipped = "
        "the shipped classifier, none = the detector's own sign classes"
    )
    light_classifier: str = param(
        SHIPPED, "second stage for the detected lights (red / yellow / green / background); shipped = the shipped "
        "classifier, none = the detector's own states"
    )
    backend: str = param(
        "onnxruntime", "inference engine; openvino needs the [openvino] extra", ("onnxruntime", "openvino")
    )
    provider: str = param(
        "CPUExecutionProvider", "onnxruntime execution provider, e.g. CUDAExecutionProvider on a GPU machine"
    )
    precision: str = param(
        "default", "OpenVINO inference precision (default = bf16 on CPUs with AMX, else f32)", ("default", "f32", "bf16")
    )
    int8: str = param(
        "auto", "which build of the shipped model onnxruntime runs on the CPU: auto = int8 where the CPU has int8 "
        "dot-product instructions (VNNI, AMX); elsewhere the 7-bit int8 build for the stitched panorama (about 1.3x "
        "faster than float there and as accurate on the held-out town seen as the rig's panorama) and float for "
        "single frames (where the 7-bit build costs about two lights and two false alarms on the held-out town); "
        "always = int8 for every frame (the 7-bit build on CPUs without the instructions); never = float",
        ("auto", "always", "never")
    )
    threads: int = param(0, "CPU threads of the inference session; 0 lets the backend choose")
    imgsz: int = param(1280, "longest side of the detector input in pixels (letterboxed, stride 32)")
    coarse_factor: int = param(
        8, "a second pass over the frame shrunk this many times more than the first finds objects too large for "
        "it (over ~200 px tall at the first pass's scale, e.g. in a photo taken at a crossing); its large "
        "detections join the first pass's, in place of its less confident boxes on the same object; single frames "
        "only (in the stitched panorama such an object would be under ~1.5 m from the camera); 0 = off"
    )
    min_imgsz: int = param(
        640, "frames whose longest side is shorter are also seen enlarged toward it (at most 2x, the training "
        "tiles' largest enlargement), and that view's detections under 25 px tall (in the frame's pixels) join "
        "the frame's own: small street scenes hold small objects the detector finds at the scale of its training "
        "frames (640 px wide); larger frames are seen once; at most detection.imgsz is used; 0 = off"
    )
    small_light_windows: int = param(
        8, "frames the detector sees at their own scale (longest side at least detection.min_imgsz, not letterboxed "
        "down, not coarse-to-fine), and the enlarged view of smaller ones: up to this many 80 px windows around "
        "light proposals under 25 px tall (at least 0.03 sure) are seen enlarged 2x, and their lights under 25 px "
        "join the frame's: a head of 10-15 px is 2.5-4 px wide, too few pixels for a box to reach IoU 0.5 "
        "(held-out real heads of 10-15 px at full size: recall 0.750 -> 0.844; CARLA's at half size 0.6 -> 0.7; "
        "0.5-1.6 windows a frame there, ~3-4 ms each on a 2-core CPU); 0 = off"
    )
    focus_imgsz: int = param(
        0, "frames whose longest side is longer are first seen shrunk to it, and only their small proposals "
        "(under 100 px tall) at full resolution, in up to 8 windows of 160 px (coarse-to-fine, as AutoFocus): "
        "the detection stage on a 720x1280 panorama about 2x faster at 640 on a 2-core CPU (1.4-2.8x in six runs), "
        "at some cost in light precision and in lights of 10-15 px (tls_assist/detection/README.md); 0 = every frame "
        "at full resolution"
    )
    panorama_focus_imgsz: int = param(
        640, "the same for the stitched panorama (in place of detection.focus_imgsz): the panorama keeps the front "
        "camera's focal length (503 px for LMDrive's rig), so its lights and signs appear about 1.6x as large as "
        "in the 640x380 CARLA frames the detector was trained on, and seen at half size they come back near that "
        "scale (on the held-out town as the rig's panorama: the detection stage 2.2-2.7x faster on a 2-core CPU, two of "
        "107 lights and a little light precision lost, six sign false alarms fewer; tls_assist/detection/README.md); "
        "0 = the panorama at full resolution"
    )
    nms_iou: float = param(0.5, "IoU above which two boxes of one class are the same object")
    rows: float = param(
        0.8, "top fraction of each frame the detector sees: lights and signs stand above the road (in the CARLA "
        "training frames 99 % of them end above 0.55 of the height); below lie road and bonnet"
    )
    lamp_look_windows: int = param(
        8, "second look: at most this many windows per frame around lit red / amber / green spots that no light "
        "proposal covers are enlarged and run through the detector again, their lights added; 0 = off"
    )
    lamp_look_zoom: float = param(1.5, "enlargement of the second look's windows (frame pixels to network pixels)")
    lamp_look_rows: float = param(
        0.65, "top fraction of the frame the second look searches for lamps: lights hang above the horizon (row "
        "0.5 of a level front camera, preprocessing.horizon_row = 0.625 of the panorama); below it lie tail lights"
    )
    light_conf: dict = param(
        {"red": 0.25, "yellow": 0.25, "green": 0.25, "off": 0.25}, "confidence threshold per light state"
    )
    sign_conf: dict = param(
        {"stop": 0.25, "yield": 0.25, "speed_30": 0.25, "speed_60": 0.25, "speed_90": 0.25},
        "confidence threshold per sign class",
    )

    def model_file(self, model: str, stitched: bool = False) -> str:
        """The file a ``light_model`` / ``sign_model`` value names for single frames, or for the stitched panorama
        (``stitched``): ``shipped`` becomes, for onnxruntime on the CPU, the int8 build on a CPU with int8
        dot-product instructions (about 1.5x faster there, float's accuracy); on the others, where int8 sums in
        int16 kernels that can saturate (``detection/cpu_features.py``), the 7-bit int8 build, whose sums cannot,
        for the panorama (the speed target binds there, and on the held-out panoramas it is as accurate) and float
        for single frames (``detection.int8`` auto; ``always``: the int8 builds for both; ``never``: float).
        OpenVINO runs float (bf16 on AMX CPUs, faster than its int8 path) and so do GPUs."""
        if model != SHIPPED:
            return model
        if self.backend != "onnxruntime" or self.provider != "CPUExecutionProvider" or self.int8 == "never":
            return str(DEFAULT_MODEL)
        from tls_assist.detection.cpu_features import has_int8_dot_product  # here: detection/ pulls in OpenCV

        if has_int8_dot_product():
            return str(INT8_MODEL)
        return str(INT8_7BIT_MODEL if self.int8 == "always" or stitched else DEFAULT_MODEL)

    def classifier_file(self, family: str, value: str | None = None) -> str | None:
        """The crop classifier file of ``family`` (signs / lights) that ``value`` names (default: the configured
        one), or None when its second stage is off."""
        if value is None:
            value = {"signs": self.sign_classifier, "lights": self.light_classifier}[family]
        if value == "none":
            return None
        return str(SHIPPED_CLASSIFIERS[family]) if value == SHIPPED else value


@dataclass
class LightsConfig:
    enabled: bool = param(True, "traffic light recognition (TLR) on; off = TSR-only")
    relevance: bool = param(True, "relevance prediction (majority vote); off = the single most confident light")
    validation: bool = param(True, "state validation (weighted temporal buffer); off = this frame's state")
    buffer_size: int = param(3, "N, frames in the validation buffer (the current one and N-1 past)")
    state_weights: dict = param(
        {"red": 3.0, "green": 2.0, "yellow": 1.0, "off": 0.0, "none": 0.0},
        "S(c), criticality of each state in the validation score",
    )
    priority: list = param(["red", "yellow", "green", "off"], "order that breaks ties (relevance and validation)")


@dataclass
class SignsConfig:
    enabled: bool = param(True, "traffic sign recognition (TSR) on; off = TLR-only")
    min_height_px: float = param(10.0, "signs with a box shorter than this are too far away to act on")
    duplicate_iou: float = param(0.3, "same-class boxes overlapping more than this are one sign")
    priority: list = param(["stop", "yield", "speed_30", "speed_60", "speed_90"], "most to least important")


@dataclass
class MessagesConfig:
    phrases: str = param("paper", "phrase bank: the paper's templates or LMDrive's training phrases", ("paper", "lmdrive"))
    paraphrase: str = param(
        "first", "which of a bank's paraphrases to use: always the first, or a seeded random one", ("first", "random")
    )
    seed: int = param(0, "seed of the random paraphrase choice")
    separator: str = param(" ", "text between the light message and the sign message")


@dataclass
class PipelineConfig:
    preprocessing: PreprocessingConfig = field(default_factory=PreprocessingConfig)
    detection: DetectionConfig = field(default_factory=DetectionConfig)
    lights: LightsConfig = field(default_factory=LightsConfig)
    signs: SignsConfig = field(default_factory=SignsConfig)
    messages: MessagesConfig = field(default_factory=MessagesConfig)

    def panorama_model_file(self, model: str) -> str:
        """The file ``model`` (a ``light_model`` / ``sign_model`` value) names for the stitched panorama
        (``DetectionConfig.model_file``); the single frames' where ``preprocessing.multi_view`` is off and no
        panorama is ever made."""
        return self.detection.model_file(model, stitched=self.preprocessing.multi_view)

    def validate(self) -> "PipelineConfig":
        """Check cross-field rules; raises ConfigError with the key that is wrong."""
        if not (self.lights.enabled or self.signs.enabled):
            raise ConfigError("lights.enabled and signs.enabled are both false: nothing would be detected")
        if self.lights.buffer_size < 1:
            raise ConfigError(f"lights.buffer_size must be >= 1, got {self.lights.buffer_size}")
        _check_keys("lights.state_weights", self.lights.state_weights, ("red", "yellow", "green", "off", "none"))
        _check_keys("detection.light_conf", self.detection.light_conf, ("red", "yellow", "green", "off"))
        _check_keys("detection.sign_conf", self.detection.sign_conf, ("stop", "yield", "speed_30", "speed_60", "speed_90"))
        _check_permutation("lights.priority", self.lights.priority, ("red", "yellow", "green", "off"))
        _check_permutation("signs.priority", self.signs.priority, ("stop", "yield", "speed_30", "speed_60", "speed_90"))
        for state, weight in self.lights.state_weights.items():
            if not 0.0 <= weight < math.inf:
                raise ConfigError(f"lights.state_weights.{state} must be a number >= 0, got {weight}")
        if not 0.0 <= self.signs.min_height_px < math.inf:
            raise ConfigError(f"signs.min_height_px must be a number >= 0 (0 = keep every sign), got "
                              f"{self.signs.min_height_px}")
        if not 0.0 < self.signs.duplicate_iou <= 1.0:
            raise ConfigError(f"signs.duplicate_iou must lie in (0, 1], got {self.signs.duplicate_iou}")
        for key, value in (*self.detection.light_conf.items(), *self.detection.sign_conf.items()):
            if not 0.0 <= float(value) <= 1.0:
                raise ConfigError(f"confidence threshold for {key} must lie in [0, 1], got {value}")
        if self.detection.imgsz < 32 or self.detection.imgsz % 32:
            raise ConfigError(f"detection.imgsz must be a multiple of 32 and >= 32, got {self.detection.imgsz}")
        if not 0.0 < self.detection.nms_iou <= 1.0:
            raise ConfigError(f"detection.nms_iou must lie in (0, 1], got {self.detection.nms_iou}")
        if self.detection.coarse_factor < 0:
            raise ConfigError(f"detection.coarse_factor must be >= 0 (0 = off), got {self.detection.coarse_factor}")
        for key in ("focus_imgsz", "panorama_focus_imgsz"):
            value = getattr(self.detection, key)
            if value != 0 and value < 160:
                raise ConfigError(f"detection.{key} must be 0 (off) or at least 160 (a window's side), got {value}")
        if self.detection.min_imgsz < 0:
            raise ConfigError(f"detection.min_imgsz must be >= 0 (0 = off), got {self.detection.min_imgsz}")
        if self.detection.small_light_windows < 0:
            raise ConfigError("detection.small_light_windows must be >= 0 (0 = off), got "
                              f"{self.detection.small_light_windows}")
        if self.detection.lamp_look_windows < 0:
            raise ConfigError("detection.lamp_look_windows must be >= 0 (0 = off), got "
                              f"{self.detection.lamp_look_windows}")
        if not 0.0 < self.detection.rows <= 1.0:
            raise ConfigError(f"detection.rows must lie in (0, 1], got {self.detection.rows}")
        if not 0.0 < self.detection.lamp_look_rows <= self.detection.rows:
            raise ConfigError(f"detection.lamp_look_rows must lie in (0, detection.rows = {self.detection.rows}], "
                              f"got {self.detection.lamp_look_rows}")
        if not 1.0 <= self.detection.lamp_look_zoom <= 4.0:
            raise ConfigError(f"detection.lamp_look_zoom must lie in [1, 4], got {self.detection.lamp_look_zoom}")
        if self.detection.threads < 0:
            raise ConfigError(f"detection.threads must be >= 0 (0 = the backend's choice), got {self.detection.threads}")
        pre = self.preprocessing
        if not 0.0 <= pre.min_view_std < math.inf:
            raise ConfigError(f"preprocessing.min_view_std must be a number >= 0 (0 = no blank check), got "
                              f"{pre.min_view_std}")
        for name in ("left", "front", "right"):
            _check_camera(f"preprocessing.rig.{name}", getattr(pre.rig, name))
        if not 0.0 <= pre.dark_below <= 255.0:
            raise ConfigError(f"preprocessing.dark_below must lie in [0, 255] (0 = off), got {pre.dark_below}")
        if pre.output_height < 32 or pre.output_width < 32 or not 0 <= pre.horizon_row < pre.output_height:
            raise ConfigError("preprocessing.output_height/width must be >= 32 and horizon_row inside the panorama")
        return self


def _check_camera(name: str, camera: CameraConfig) -> None:
    # the warp maps divide by tan(fov / 2) and by the sizes: a bad value would fail deep inside the stitcher
    if not 0.0 < camera.fov_deg < 180.0:
        raise ConfigError(f"{name}.fov_deg must lie in (0, 180) degrees, got {camera.fov_deg}")
    if not -180.0 <= camera.yaw_deg <= 180.0:
        raise ConfigError(f"{name}.yaw_deg must lie in [-180, 180] degrees, got {camera.yaw_deg}")
    if camera.width < 1 or camera.height < 1:
        raise ConfigError(f"{name}.width and height must be >= 1 pixel, got {camera.width} x {camera.height}")


def _check_keys(name: str, mapping: Mapping, expected: tuple[str, ...]) -> None:
    if set(mapping) != set(expected):
        unknown = [str(k) for k in mapping if k not in expected]
        raise ConfigError(f"{name} has no key {', '.join(unknown)}: its keys are {', '.join(expected)}"
                          + (" (YAML reads an unquoted off as false: quote it, 'off')" if "False" in unknown else ""))


def _check_permutation(name: str, values: list, expected: tuple[str, ...]) -> None:
    if sorted(values) != sorted(expected):
        raise ConfigError(f"{name} must list each of {', '.join(expected)} once, got {values}")


# --- loading -------------------------------------------------------------------------------------------------


def _merge(obj: Any, data: Mapping[str, Any], prefix: str) -> None:
    if not isinstance(data, Mapping):
        raise ConfigError(f"{prefix.rstrip('.') or 'the config'} must be a mapping of keys, got {type(data).__name__}")
    hints = typing.get_type_hints(type(obj))
    fields = {f.name: f for f in dataclasses.fields(obj)}
    for key, value in data.items():
        name = f"{prefix}{key}"
        if key not in fields:
            known = ", ".join(fields)
            raise ConfigError(f"unknown config key {name!r}; known keys here: {known}")
        current = getattr(obj, key)
        if value is None and key.endswith("_model"):
            setattr(obj, key, SHIPPED)
            continue
        if dataclasses.is_dataclass(current):
            _merge(current, value, name + ".")
            continue
        out = _coerce(name, value, hints[key], fields[key].metadata.get("choices"))
        # a mapping updates the one it replaces: `--set detection.light_conf.red=0.3` changes red alone
        setattr(obj, key, {**current, **out} if isinstance(out, dict) else out)


def _coerce(name: str, value: Any, hint: Any, choices: tuple | None) -> Any:
    try:
        if hint is bool:
            if not isinstance(value, bool):
                raise TypeError
            out: Any = value
        elif hint is int:
            if isinstance(value, bool) or float(value) != int(value):
                raise TypeError
            out = int(value)
        elif hint is float:
            if isinstance(value, bool):
                raise TypeError
            out = float(value)
        elif hint is str:
            if not isinstance(value, str):
                raise TypeError
            out = value
        elif hint is dict:
            if not isinstance(value, Mapping):
                raise TypeError
            out = {str(k): float(v) for k, v in value.items()}
        elif hint is list:
            if not isinstance(value, list):
                raise TypeError
            out = [str(v) for v in value]
        else:  # pragma: no cover - every declared hint is handled above
            out = value
    except (TypeError, ValueError, OverflowError):  # OverflowError: int(.inf)
        # YAML 1.1 reads an unquoted yes / no / on / off as a boolean
        quote = " (YAML reads an unquoted on / off / yes / no as true or false: quote the word)" \
            if hint is str and isinstance(value, bool) else ""
        raise ConfigError(f"config key {name!r} must be of type {hint.__name__}, got {value!r}{quote}") from None
    if choices and out not in choices:
        raise ConfigError(f"config key {name!r} must be one of {', '.join(map(str, choices))}, got {out!r}")
    return out


def load_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> PipelineConfig:
    """Defaults, then the YAML file (if any), then dotted ``overrides`` such as ``{"lights.relevance": False}``."""
    config = PipelineConfig()
    if path is not None:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"cannot read config file {path}: {exc.strerror}") from None
        except UnicodeDecodeError as exc:
            raise ConfigError(f"config file {path} is not UTF-8 text (byte {exc.start}): is it a YAML file? "
                              "(`tls-assist config --yaml` prints one to start from)") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"config file {path} is not valid YAML: {exc}".replace('"<unicode string>"', str(path))
                              ) from None
        _merge(config, data or {}, "")
    for dotted, value in (overrides or {}).items():
        *parents, leaf = dotted.split(".")
        nested: dict[str, Any] = {leaf: value}
        for parent in reversed(parents):
            nested = {parent: nested}
        _merge(config, nested, "")
    return config.validate()


def config_to_dict(config: PipelineConfig) -> dict[str, Any]:
    return dataclasses.asdict(config)


# --- documentation generated from the declarations ----------------------------------------------------------


def _walk(obj: Any, prefix: str = ""):
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        if dataclasses.is_dataclass(value):
            yield from _walk(value, f"{prefix}{f.name}.")
        else:
            yield f"{prefix}{f.name}", value, f.metadata


def _shown(value: Any) -> str:
    """A default as YAML writes it in flow style (a tuple as a list)."""
    if isinstance(value, tuple):
        value = list(value)
    shown = yaml.safe_dump(value, default_flow_style=True, sort_keys=False).strip()
    return shown.removesuffix("\n...").removesuffix("...").strip()


def parameter_table(config: Any = None) -> str:
    """Markdown table of every key of ``config`` (a dataclass of :func:`param` fields; the pipeline's by default),
    its default and its meaning (the READMEs embed them). A field whose default depends on the machine says what
    it is instead (its ``shown`` metadata)."""
    rows = ["| key | default | meaning |", "|---|---|---|"]
    for key, value, meta in _walk(config if config is not None else PipelineConfig()):
        shown = meta.get("shown") or f"`{_shown(value)}`"
        choices = meta.get("choices")
        extra = f" ({' / '.join(map(str, choices))})" if choices else ""
        rows.append(f"| `{key}` | {shown} | {meta.get('meaning', '')}{extra} |")
    return "\n".join(rows) + "\n"


def default_yaml() -> str:
    """The commented default config, generated so it can never drift from the declarations."""
    lines = [
        "# tls-assist default configuration (generated by `tls-assist config --yaml`; the defaults are the paper's).",
        "# Copy it, change what you need and pass it with --config FILE. Unknown keys are an error.",
    ]

    def emit(obj: Any, indent: int) -> None:
        pad = "  " * indent
        for f in dataclasses.fields(obj):
            value = getattr(obj, f.name)
            if dataclasses.is_dataclass(value):
                lines.append(f"{pad}{f.name}:")
                emit(value, indent + 1)
                continue
            meaning = f.metadata.get("meaning", "")
            choices = f.metadata.get("choices")
            if choices:
                meaning += f" ({' | '.join(map(str, choices))})"
            if f.name.endswith("_model"):
                meaning += "; a relative path is read from the current directory"
            dumped = yaml.safe_dump({f.name: value}, default_flow_style=True, width=1000, sort_keys=False).strip()
            lines.append(f"{pad}# {meaning}")
            lines.append(f"{pad}{dumped[1:-1]}")

    emit(PipelineConfig(), 0)
    return "\n".join(lines) + "\n"
