"""The YOLO detector: loads an Ultralytics-exported ONNX model once and reuses session and buffers; runs on ONNX
Runtime (the default) or OpenVINO (``openvino_session.py``)."""

from __future__ import annotations

import ast
from pathlib import Path
from typing import Mapping, Sequence

import cv2
import numpy as np

from tls_assist.detection.yolo_decode import LetterboxPlan, decode_yolo, plan_letterbox
from tls_assist.errors import InputError, ModelError
from tls_assist.types import ALL_CLASSES, Detection


def read_class_names(metadata: Mapping[str, str], path: Path) -> list[str]:
    """Ultralytics stores ``names`` as the repr of a dict {id: name} in the ONNX metadata."""
    raw = metadata.get("names")
    if raw is None:
        raise ModelError(f"model {path} has no 'names' metadata; export it with Ultralytics (model.export(format='onnx'))")
    try:
        names = ast.literal_eval(raw)
    except (ValueError, SyntaxError):
        raise ModelError(f"model {path} has unreadable 'names' metadata: {raw[:80]!r}") from None
    if isinstance(names, dict):
        names = [names[k] for k in sorted(names)]
    return [str(n) for n in names]


def not_a_file(path: Path) -> str:
    """Why ``path`` cannot be read as a model file: what it is instead."""
    return "is a folder, not an ONNX file" if path.is_dir() else "not found"


def open_session(source: Path | bytes, threads: int, providers: list[str], what: str, optimise_graph: bool = True,
                 profile_dir: str | Path | None = None):
    """An onnxruntime session of a model file (or serialised model), quiet, with ``threads`` intra-op threads (0 =
    its choice); a model onnxruntime cannot read is a ModelError naming ``what`` it was meant to be. Without
    ``optimise_graph`` the graph runs as written: a QDQ (int8) model as dequantise -> float operator -> quantise,
    the integer arithmetic of a CPU with int8 dot products up to rounding, whatever this CPU has (the fused kernels
    of CPUs without them sum in int16, see ``tls_assist/training/quantize.py``). ``profile_dir``: onnxruntime's
    profile of every run goes there (``session.end_profiling()`` names the file)."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.log_severity_level = 3
    if threads > 0:
        options.intra_op_num_threads = threads
    if not optimise_graph:
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    if profile_dir is not None:
        options.enable_profiling = True
        options.profile_file_prefix = str(Path(profile_dir) / "ort")
    name = "(a serialised model)" if isinstance(source, bytes) else source
    try:
        return ort.InferenceSession(source if isinstance(source, bytes) else str(source), options, providers=providers)
    except Exception as exc:  # onnxruntime raises its own exception types for corrupt files
        raise ModelError(f"{what} {name} cannot be loaded by onnxruntime ({exc}); it is corrupt or not an ONNX "
                         "model") from None


def top_rows(height: int, fraction: float) -> int:
    """How many rows the top ``fraction`` of a frame ``height`` rows tall holds (at least one)."""
    return height if fraction >= 1.0 else max(1, int(round(height * fraction)))


def _check_detection_output(shape: Sequence, classes: int, path: Path) -> None:
    """A ModelError unless ``shape`` can be a YOLO head's output, N x (4 + classes) x anchors (or its transpose):
    another ONNX file with class names (a crop classifier, say) would otherwise load and fail on its first frame."""
    channels = 4 + classes
    known = [d for d in shape[1:] if isinstance(d, int)]  # an exporter may leave either side symbolic
    if len(shape) != 3 or (len(known) == 2 and channels not in known):
        raise ModelError(f"model {path} outputs shape {list(shape)}; a detector outputs N x {channels} x anchors "
                         f"(4 box values and its {classes} class scores): is this a detector's ONNX export? (a crop "
                         "classifier goes in detection.sign_classifier / light_classifier)")


class OnnxDetector:
    """A YOLO detector on ONNX Runtime (CPU). ``thresholds`` maps class name -> confidence floor; classes absent
    from it are never reported, so one fused model can serve as the light detector and the sign detector."""

    def __init__(self, model_path: str | Path, thresholds: Mapping[str, float], imgsz: int = 1280,
                 nms_iou: float = 0.5, threads: int = 0, backend: str = "onnxruntime",
                 precision: str = "default", provider: str = "CPUExecutionProvider", rows: float = 1.0,
                 optimise_graph: bool = True) -> None:
        """``rows``: the top fraction of each frame the network sees (``detection.rows``); ``optimise_graph``:
        onnxruntime's graph optimisations (off only to measure, see :func:`open_session`)."""
        import onnxruntime as ort

        self.path = Path(model_path)
        if not self.path.is_file():
            raise ModelError(f"model file {self.path} {not_a_file(self.path)}; point detection.light_model / "
                             "sign_model at an ONNX file, or reinstall tls-assist to restore the shipped model")
        available = ort.get_available_providers()
        if provider not in available:
            raise ModelError(f"onnxruntime provider {provider!r} is not available here; available: "
                             f"{', '.join(available)} (detection.provider)")
        providers = [provider] if provider == "CPUExecutionProvider" else [provider, "CPUExecutionProvider"]
        self.session = open_session(self.path, threads, providers, "model file", optimise_graph)
        model_input = self.session.get_inputs()[0]
        if len(model_input.shape) != 4:
            raise ModelError(f"model {self.path} takes input of shape {model_input.shape}; expected N x 3 x H x W")
        self.input_name = model_input.name
        h, w = model_input.shape[2:]
        self.fixed_hw = (h, w) if isinstance(h, int) and isinstance(w, int) else None
        self.model_classes = read_class_names(self.session.get_modelmeta().custom_metadata_map, self.path)
        _check_detection_output(self.session.get_outputs()[0].shape, len(self.model_classes), self.path)
        self.class_names = [n for n in self.model_classes if n in thresholds]
        if not self.class_names:
            raise ModelError(f"model {self.path} knows none of the classes asked for ({', '.join(thresholds)}); "
                             f"its classes are {', '.join(self.model_classes)}")
        unknown = [n for n in self.class_names if n not in ALL_CLASSES]
        if unknown:
            raise ModelError(f"model {self.path} has classes tls-assist does not know: {unknown}")
        self.thresholds = np.array([thresholds.get(n, np.inf) for n in self.model_classes], dtype=np.float32)
        self.imgsz = imgsz
        self.nms_iou = nms_iou
        self.rows = float(rows)
        self.backend = backend
        if backend == "openvino":
            from tls_assist.detection.openvino_session import OpenVinoSession

            # onnxruntime above read the file's shape and class names; OpenVINO only runs it
            self.session = OpenVinoSession(str(self.path), precision, threads)
        elif backend != "onnxruntime":
            raise ModelError(f"unknown detection backend {backend!r}; expected onnxruntime or openvino")
        self.provider = self.session.get_providers()[0]  # what really runs it (onnxruntime may fall back to CPU)
        self._plans: dict[tuple[int, int], LetterboxPlan] = {}

    def detect(self, image: np.ndarray) -> list[Detection]:
        return self.detect_at(image, self.thresholds)

    def detect_at(self, image: np.ndarray, thresholds: np.ndarray) -> list[Detection]:
        """``detect`` with other confidence floors (one per entry of ``model_classes``)."""
        if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise InputError(f"detector input must be an H x W x 3 uint8 RGB array, got "
                             f"{getattr(image, 'shape', type(image).__name__)}")
        return self._run(self.seen(image), thresholds)

    def seen(self, image: np.ndarray) -> np.ndarray:
        """The part of a frame the network sees: its top ``rows`` (a view, whose pixel coordinates are the
        frame's)."""
        return image[: self.seen_height(image.shape[0])]

    def seen_height(self, height: int) -> int:
        return top_rows(height, self.rows)

    def plan(self, hw: tuple[int, int]) -> LetterboxPlan:
        """The letterbox of an input of ``hw`` pixels (the part of a frame the network sees), made once."""
        plan = self._plans.get(hw)
        if plan is None:
            plan = self._plans[hw] = plan_letterbox(hw, self.imgsz, self.fixed_hw)
        return plan

    def _run(self, image: np.ndarray, thresholds: np.ndarray | None = None) -> list[Detection]:
        hw = image.shape[:2]
        plan = self.plan(hw)
        return self._decoded(self.session.run(None, {self.input_name: plan.fill(image)})[0], plan, hw, thresholds)

    def _decoded(self, output: np.ndarray, plan: LetterboxPlan, hw: tuple[int, int],
                 thresholds: np.ndarray | None = None) -> list[Detection]:
        thresholds = self.thresholds if thresholds is None else thresholds
        boxes, scores, classes = decode_yolo(output, plan, hw, thresholds, self.nms_iou)
        return [Detection(self.model_classes[c], float(min(s, 1.0)), tuple(b)) for b, s, c in
                zip(boxes.tolist(), scores.tolist(), classes.tolist())]

    def detect_windows(self, image: np.ndarray, corners: Sequence[tuple[int, int]], size: int, side: int
                       ) -> list[Detection]:
        """Detections in the ``size`` x ``size`` windows of ``image`` at ``corners`` (top-left x, y), each
        resized to ``side`` x ``side`` for the network. Boxes in image pixels; a box cut by its window's edge
        is left out (the object reaches outside the window). onnxruntime runs all windows as one batch (about
        30 % cheaper per window than one call each); OpenVINO and models with a fixed input shape one window per
        call, so that OpenVINO compiles one input shape only."""
        if not corners:
            return []
        windows = [cv2.resize(image[y:y + size, x:x + size], (side, side), interpolation=cv2.INTER_LINEAR)
                   for x, y in corners]
        if self.backend == "onnxruntime" and self.fixed_hw is None:
            plan = self.plan((side, side))
            batch = np.stack([plan.fill(w)[0].copy() for w in windows])
            outputs = self.session.run(None, {self.input_name: batch})[0]
            per_window = [self._decoded(outputs[i:i + 1], plan, (side, side)) for i in range(len(windows))]
        else:
            per_window = [self._run(w) for w in windows]
        scale = side / size
        out: list[Detection] = []
        for (x, y), found in zip(corners, per_window):
            for d in found:
                x1, y1, x2, y2 = d.box
                if min(x1, y1) >= 1 and max(x2, y2) <= side - 1:
                    out.append(Detection(d.cls, d.conf, (x1 / scale + x, y1 / scale + y, x2 / scale + x,
                                                         y2 / scale + y)))
        return out
