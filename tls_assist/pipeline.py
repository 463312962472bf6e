"""The seven stages wired together: the Python API behind every command and integration.

The core knows nothing of CARLA or of any agent: it takes frames (numpy arrays) and a config and returns a
``FrameResult`` with the decision and the reasons for it.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from tls_assist.config import PipelineConfig, load_config
from tls_assist.detection import CropClassifier, Detector, OnnxDetector, StageOptions, detection_stage
from tls_assist.detection.base import detect_explained
from tls_assist.detection.crop_classifier import proposal_thresholds
from tls_assist.errors import ConfigError, InputError, TlsAssistError
from tls_assist.lights import StateValidator, predict_relevant_state
from tls_assist.messages import MessageGenerator
from tls_assist.preprocessing import Preprocessor
from tls_assist.signs import filter_signs, prioritise_signs
from tls_assist.types import NONE, VIEW_SINGLE, VIEW_STITCHED, Detection, FrameResult


class _Clock:
    """Accumulates per-stage wall time in milliseconds."""

    def __init__(self) -> None:
        self.timings: dict[str, float] = {}
        self._last = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.timings[stage] = self.timings.get(stage, 0.0) + (now - self._last) * 1000.0
        self._last = now


class Pipeline:
    """``step(frame)`` or ``step(front, left=..., right=...)`` per tick; ``reset()`` at the start of each route.

    ``detectors`` lets a caller inject ready detectors ``{"lights": ..., "signs": ...}`` (the same object for both
    when one fused model serves both; ``panorama_detectors``, by default the same, see the stitched panorama);
    otherwise the models named in the config are loaded once, here, so a missing or broken model file fails at
    start-up and not in the driving loop. The stitched panorama is seen by stages of its own over the same
    sessions (``detection.panorama_focus_imgsz``, see :meth:`detectors_for`)."""

    def __init__(self, config: PipelineConfig | None = None, detectors: Mapping[str, Detector] | None = None,
                 load_detectors: bool = True, panorama_detectors: Mapping[str, Detector] | None = None) -> None:
        if config is not None and not isinstance(config, PipelineConfig):
            raise ConfigError(f"config must be a PipelineConfig, got {type(config).__name__}; for a YAML file use "
                              "Pipeline.from_config(path) (or load_config(path))")
        self.config = (config or PipelineConfig()).validate()
        self.preprocessor = Preprocessor(self.config.preprocessing)
        self.validator = StateValidator(self.config.lights.buffer_size, self.config.lights.state_weights,
                                        self.config.lights.priority)
        self.messages = MessageGenerator(self.config.messages)
        if detectors is not None:
            self.detectors = dict(detectors)
            self.panorama_detectors = self.detectors if panorama_detectors is None else dict(panorama_detectors)
        elif load_detectors:
            self.detectors, self.panorama_detectors = self._load_detectors()
        else:
            self.detectors = self.panorama_detectors = {}  # decision stages only (replay)
        self._frame_index = 0

    @classmethod
    def from_config(cls, path: str | Path | None = None, **overrides: Any) -> "Pipeline":
        """Build from a YAML file and dotted overrides, e.g. ``Pipeline.from_config(**{"lights.relevance": False})``."""
        return cls(load_config(path, overrides))

    def _load_detectors(self) -> tuple[dict[str, Detector], dict[str, Detector]]:
        """The detection stages of single frames and of the stitched panorama (``detection.focus_imgsz`` /
        ``panorama_focus_imgsz``; the build ``detection.int8`` picks for each), over one session per model file
        and the same classifiers; one dict twice when they agree."""
        det = self.config.detection
        second: dict[str, list[CropClassifier]] = {}
        proposals: dict[str, dict[str, float]] = {}
        families = {"lights": (self.config.lights.enabled, det.light_model, det.light_conf),
                    "signs": (self.config.signs.enabled, det.sign_model, det.sign_conf)}
        for family, (enabled, model, conf) in families.items():
            if enabled:
                path = det.classifier_file(family)
                second[family] = [CropClassifier(path)] if path is not None else []
                proposals[family] = proposal_thresholds(conf, second[family])
        def model_path(family: str, view: str) -> str:
            model = families[family][1]
            return str(Path(self.config.panorama_model_file(model) if view == VIEW_STITCHED
                            else det.model_file(model)).resolve())

        files = {view: {family: model_path(family, view) for family in proposals}
                 for view in (VIEW_SINGLE, VIEW_STITCHED)}
        # One session per distinct model file: a fused model runs once per frame for lights and signs.
        by_file: dict[str, dict[str, float]] = {}
        for view_files in files.values():
            for family, path in view_files.items():
                by_file.setdefault(path, {}).update(proposals[family])
        sessions = {path: OnnxDetector(path, thresholds, det.imgsz, det.nms_iou, det.threads, det.backend,
                                       det.precision, det.provider, det.rows)
                    for path, thresholds in by_file.items()}
        floors = {**det.light_conf, **det.sign_conf}

        def stages_with(view: str, options: StageOptions) -> dict[str, Detector]:
            detectors = {family: sessions[path] for family, path in files[view].items()}
            # the second look and the crop classifiers wrap the session they serve, so a fused model still runs
            # once per frame
            by_session: dict[int, tuple[Detector, list[CropClassifier]]] = {}
            for family, detector in detectors.items():
                by_session.setdefault(id(detector), (detector, []))[1].extend(second[family])
            stages = {key: detection_stage(d, cls, floors, det.nms_iou, options)
                      for key, (d, cls) in by_session.items()}
            return {family: stages[id(d)] for family, d in detectors.items()}

        options = StageOptions.from_config(det)
        single = stages_with(VIEW_SINGLE, options)
        if options.for_panorama() == options and files[VIEW_STITCHED] == files[VIEW_SINGLE]:
            return single, single
        return single, stages_with(VIEW_STITCHED, options.for_panorama())

    def detectors_for(self, view: str) -> dict[str, Detector]:
        """The detection stages that see a prepared frame of ``view``: the panorama's for a stitched one."""
        return self.panorama_detectors if view == VIEW_STITCHED else self.detectors

    def warm_up(self, detectors: bool = True) -> None:
        """Pay the one-off costs now, before driving starts: the stitcher's maps for the rig's view sizes and
        (with ``detectors``) the detectors' first inference. Leaves the temporal state untouched."""
        pre = self.config.preprocessing
        channels = 4 if pre.colour_order in ("bgra", "rgba") else 3
        rng = np.random.default_rng(0)
        views = [rng.integers(0, 255, (cam.height, cam.width, channels), dtype=np.uint8)
                 for cam in (pre.rig.front, pre.rig.left, pre.rig.right)]
        frames = [self.preprocessor.prepare(*views)] if pre.multi_view else []
        if detectors:  # single frames too: a missing view falls back to the front camera, maybe on another build
            frames.append(self.preprocessor.prepare(views[0]))
        for prepared in frames if detectors else ():
            for detector in {id(d): d for d in self.detectors_for(prepared.view).values()}.values():
                detector.detect(prepared.image)

    def reset(self) -> None:
        """Forget the temporal state (a new route)."""
        self.validator.reset()
        self.messages.reset()
        self._frame_index = 0

    # --- per frame -------------------------------------------------------------------------------------------

    def _next_frame(self) -> int:
        self._frame_index += 1
        return self._frame_index - 1

    def failed(self, error: str, source: str = "") -> FrameResult:
        """The record of a frame that could not be used at all (e.g. an undecodable file); the temporal state is
        left as it was."""
        return FrameResult(frame=self._next_frame(), source=source, error=error)

    def step(self, front: np.ndarray | None = None, left: np.ndarray | None = None,
             right: np.ndarray | None = None, *, source: str = "") -> FrameResult:
        """Run all stages on one tick. Bad input gives a result with ``error`` set and leaves the temporal state
        untouched, so one corrupt frame never costs the route its history."""
        frame = self._next_frame()
        clock = _Clock()
        try:
            prepared = self.preprocessor.prepare(front, left, right)
        except TlsAssistError as exc:
            return FrameResult(frame=frame, source=source, error=str(exc), timings_ms=clock.timings)
        clock.lap("preprocess")
        try:
            detections, changes = self._detect(prepared.image, self.detectors_for(prepared.view), clock)
            # decide on what the record holds, so that `tls-assist replay` reproduces every decision (a 9.96 px
            # sign recorded as 10.0 px would pass the height filter on replay only)
            detections = [d.recorded() for d in detections]
        except Exception as exc:  # noqa: BLE001 - any detector may be injected; its fault must not stop the loop
            error = (f"detection failed on this frame ({type(exc).__name__}: {exc}); the light and sign history is "
                     "kept, the next frame is tried afresh")
            return FrameResult(frame=frame, source=source, error=error, view=prepared.view,
                               image_size=prepared.size, timings_ms=clock.timings)
        reasons = [f"preprocessing: {r}" for r in prepared.reasons]
        reasons += [f"detection: {note}" for note in changes]
        result = self._decide(frame, source, detections, prepared.size, prepared.view, reasons, clock)
        result.image = prepared.image
        return result

    @staticmethod
    def _detect(image: np.ndarray, detectors: Mapping[str, Detector], clock: _Clock
                ) -> tuple[list[Detection], list[str]]:
        """All detections, and what the second look and the crop classifiers changed (any detector may be
        injected: only those with ``detect_explained`` explain themselves)."""
        seen: dict[int, list[Detection]] = {}
        notes: list[str] = []
        fused = len({id(d) for d in detectors.values()}) == 1  # one model for lights and signs
        for family, detector in detectors.items():
            if id(detector) not in seen:
                seen[id(detector)], changed = detect_explained(detector, image)
                notes += changed
                clock.lap("detection" if fused else f"{family}_detection")
        return [d for found in seen.values() for d in found], notes

    def decide(self, detections: Sequence[Detection], image_size: tuple[int, int], view: str = VIEW_SINGLE,
               source: str = "") -> FrameResult:
        """Stages 3-7 on given detections (``tls-assist replay``); advances the temporal state like ``step``.
        ``detections``: Detection objects or their dicts ({cls, conf, box}); anything else, or an ``image_size``
        that is no (height, width) of positive numbers, raises InputError and leaves the temporal state as it
        was."""
        found = [d if isinstance(d, Detection) else Detection.from_dict(d) for d in detections]
        size = checked_image_size(image_size)
        return self._decide(self._next_frame(), source, found, size, view, [], _Clock())

    def _decide(self, frame: int, source: str, detections: list[Detection], image_size: tuple[int, int],
                view: str, reasons: list[str], clock: _Clock) -> FrameResult:
        cfg = self.config
        kept = [d for d in detections if self._passes_threshold(d)]
        lights = [d for d in kept if d.is_light] if cfg.lights.enabled else []
        signs = [d for d in kept if d.is_sign] if cfg.signs.enabled else []
        counted: list[Detection] = []

        light_raw = light = NONE
        if cfg.lights.enabled:
            light_raw, decisive, why = predict_relevant_state(lights, cfg.lights.priority, cfg.lights.relevance)
            counted.extend(decisive)
            reasons.append(f"relevance: {why}")
            clock.lap("relevance")
            if cfg.lights.validation:
                light, why = self.validator.update(light_raw)
                reasons.append(f"validation: {why}")
            else:
                light = light_raw
            clock.lap("validation")

        sign = NONE
        if cfg.signs.enabled:
            filtered, dropped = filter_signs(signs, cfg.signs.min_height_px, cfg.signs.duplicate_iou)
            sign, why = prioritise_signs(filtered, cfg.signs.priority)
            counted.extend(d for d in filtered if d.cls == sign)
            reasons.extend(f"signs: {r}" for r in [*dropped, why])
            clock.lap("signs")

        light_message, sign_message, message = self.messages.compose_parts(light, sign)
        clock.lap("message")
        clock.timings["total"] = sum(clock.timings.values())
        return FrameResult(frame=frame, source=source, light=light, light_raw=light_raw, sign=sign, message=message,
                           light_message=light_message, sign_message=sign_message, detections=kept, counted=counted,
                           view=view, image_size=tuple(image_size), timings_ms=clock.timings, reasons=reasons)

    def _passes_threshold(self, detection: Detection) -> bool:
        det = self.config.detection
        table = det.light_conf if detection.is_light else det.sign_conf
        return detection.conf >= table[detection.cls]


def parse_replay_record(data: Any) -> tuple[list[Detection], tuple[int, int]]:
    """Validate one replay line: ``detections`` (list of {cls, conf, box}) and ``image_size`` [height, width]."""
    if not isinstance(data, Mapping):
        raise InputError(f"a replay record must be a JSON object, got {type(data).__name__}")
    for key in ("detections", "image_size"):
        if key not in data:
            raise InputError(f"replay record lacks {key!r} (needs 'detections' and 'image_size' [height, width])")
    if not isinstance(data["detections"], list):
        raise InputError(f"detections must be a list, got {type(data['detections']).__name__}")
    return [Detection.from_dict(d) for d in data["detections"]], checked_image_size(data["image_size"])


def checked_image_size(size: Any) -> tuple[int, int]:
    """``size`` as (height, width) in whole pixels; InputError unless it is two positive finite numbers."""
    if (not isinstance(size, (list, tuple)) or len(size) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and 0 < v < math.inf for v in size)):
        raise InputError(f"image_size must be [height, width] with positive finite numbers, got {size!r}")
    return int(size[0]), int(size[1])
