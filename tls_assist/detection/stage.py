"""The detection stage around one detector session, assembled in one place so that the pipeline, `tls-assist
eval` and the latency measurements run the same thing."""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Mapping, Sequence

from tls_assist.detection.coarse_pass import CoarsePassDetector
from tls_assist.detection.crop_classifier import CropClassifier, TwoStageDetector
from tls_assist.detection.enlarge import EnlargingDetector
from tls_assist.detection.focus import FocusDetector
from tls_assist.detection.lamp_look import LampLookDetector
from tls_assist.detection.onnx_detector import OnnxDetector
from tls_assist.types import LIGHT_STATES


@dataclass(frozen=True)
class StageOptions:
    """Which layers wrap the detector session, and how: each field is the ``detection`` config entry of that
    name (its meaning and default are declared there); the defaults here leave every layer off."""

    focus_imgsz: int = 0
    panorama_focus_imgsz: int = 0
    coarse_factor: int = 0
    min_imgsz: int = 0
    small_light_windows: int = 0
    lamp_look_windows: int = 0
    lamp_look_zoom: float = 1.5
    lamp_look_rows: float = 1.0

    @classmethod
    def from_config(cls, detection) -> "StageOptions":
        """The options of a ``DetectionConfig``."""
        return cls(focus_imgsz=detection.focus_imgsz, panorama_focus_imgsz=detection.panorama_focus_imgsz,
                   coarse_factor=detection.coarse_factor,
                   # the detector would shrink anything larger than imgsz back to it
                   min_imgsz=min(detection.min_imgsz, detection.imgsz),
                   small_light_windows=detection.small_light_windows,
                   lamp_look_windows=detection.lamp_look_windows, lamp_look_zoom=detection.lamp_look_zoom,
                   # the second look searches no lower than the detector sees
                   lamp_look_rows=min(detection.lamp_look_rows, detection.rows))

    def for_panorama(self) -> "StageOptions":
        """The options a stitched panorama is seen with: ``panorama_focus_imgsz`` in place of ``focus_imgsz``, and
        no coarse pass: its objects (>= ~200 px tall at the first pass's scale) would fill half the panorama, a
        sign or head under ~1.5 m from the rig's cameras (focal length ~500 px), which no car on a road sees."""
        return replace(self, focus_imgsz=self.panorama_focus_imgsz, coarse_factor=0)

    def to_json(self) -> dict:
        return asdict(self)


def detection_stage(detector, classifiers: Sequence[CropClassifier], floors: Mapping[str, float], nms_iou: float,
                    options: StageOptions = StageOptions(), operating: Mapping[str, float] | None = None):
    """``detector`` (proposing at the floors :func:`proposal_thresholds` gives, or lower) seen coarse-to-fine on
    frames longer than ``focus_imgsz`` (:class:`FocusDetector`; 0 = never), with its coarse pass for objects too
    large for it (``coarse_factor`` > 1, :class:`CoarsePassDetector`) and, on frames with a longest side under
    ``min_imgsz``, a view enlarged toward it (at most 2x) for small objects, on frames seen at their own scale
    (that view included) up to ``small_light_windows`` windows around small light proposals enlarged
    (:class:`EnlargingDetector`; 0 = never), then the second look at lit lamps (``lamp_look_windows`` > 0 and the
    detector knows lights), then the crop classifiers holding each class to ``floors``. ``operating`` (default
    ``floors``): the thresholds of actual use where ``floors`` are lower (an evaluation's AP run), see
    :class:`LampLookDetector` and :class:`TwoStageDetector`."""
    operating = floors if operating is None else operating
    if options.focus_imgsz > 0:
        detector = FocusDetector(detector, options.focus_imgsz)
    if options.coarse_factor > 1:
        detector = CoarsePassDetector(detector, options.coarse_factor)
    if options.min_imgsz > 0 or options.small_light_windows > 0:
        detector = EnlargingDetector(detector, options.min_imgsz, options.small_light_windows)
    if options.lamp_look_windows > 0 and any(c in LIGHT_STATES for c in detector.class_names):
        detector = LampLookDetector(detector, options.lamp_look_windows, options.lamp_look_zoom,
                                    options.lamp_look_rows, operating)
    if classifiers:
        detector = TwoStageDetector(detector, classifiers, floors, nms_iou, operating)
    return detector


def layers(detector) -> list:
    """The layers of a detection stage, outermost first: e.g. TwoStageDetector, LampLookDetector,
    EnlargingDetector, CoarsePassDetector, FocusDetector, OnnxDetector (every wrapper keeps what it wraps in
    ``inner``)."""
    out = [detector]
    while "inner" in vars(out[-1]):
        out.append(vars(out[-1])["inner"])
    return out


def layer(detector, kind: type):
    """The first layer of ``detector`` that is a ``kind``, or None."""
    return next((d for d in layers(detector) if isinstance(d, kind)), None)


def first_pass_input(detector, hw: tuple[int, int]) -> list[int] | None:
    """The network input shape (NCHW) of the stage's first pass over a frame of ``hw`` pixels: the frame itself,
    or shrunk by the coarse-to-fine layer, cut to the rows the detector sees; None without an ONNX session."""
    inner = layer(detector, OnnxDetector)
    if inner is None:
        return None
    focus = layer(detector, FocusDetector)
    h, w = focus.shrunk_hw(hw) if focus is not None else hw
    return list(inner.plan((inner.seen_height(h), w)).buffer.shape)
