"""The detection stage around one detector session, assembled in one place so that the pipeline, `tls-assist
eval` and the latency measurements run the same thing."""

from __future__ import annotations

from typing import Mapping, Sequence

from tls_assist.detection.coarse_pass import CoarsePassDetector
from tls_assist.detection.crop_classifier import CropClassifier, TwoStageDetector
from tls_assist.detection.enlarge import EnlargingDetector
from tls_assist.detection.lamp_look import LampLookDetector
from tls_assist.types import LIGHT_STATES


def detection_stage(detector, classifiers: Sequence[CropClassifier], floors: Mapping[str, float], nms_iou: float,
                    lamp_look_windows: int = 0, lamp_look_zoom: float = 1.5, lamp_look_rows: float = 1.0,
                    operating: Mapping[str, float] | None = None, *, min_side: int = 0, coarse_factor: int = 0):
    """``detector`` (proposing at the floors :func:`proposal_thresholds` gives, or lower) with its coarse pass
    for objects too large for it (``coarse_factor`` > 1, :class:`CoarsePassDetector`) and, on frames with a
    longest side under ``min_side``, a view enlarged toward it (at most 2x) for small objects
    (:class:`EnlargingDetector`; 0 = never), then the second look at lit lamps (``lamp_look_windows`` > 0 and
    the detector knows lights), then the crop classifiers holding each class to ``floors``. ``operating``
    (default ``floors``): the thresholds of actual use where ``floors`` are lower (an evaluation's AP run), see
    :class:`LampLookDetector` and :class:`TwoStageDetector`."""
    if coarse_factor > 1:
        detector = CoarsePassDetector(detector, coarse_factor)
    if min_side > 0:
        detector = EnlargingDetector(detector, min_side)
    operating = floors if operating is None else operating
    if lamp_look_windows > 0 and any(c in LIGHT_STATES for c in detector.class_names):
        detector = LampLookDetector(detector, lamp_look_windows, lamp_look_zoom, lamp_look_rows, operating)
    if classifiers:
        detector = TwoStageDetector(detector, classifiers, floors, nms_iou, operating)
    return detector


def layers(detector) -> list:
    """The layers of a detection stage, outermost first: e.g. TwoStageDetector, LampLookDetector,
    EnlargingDetector, CoarsePassDetector, OnnxDetector (every wrapper keeps what it wraps in ``inner``)."""
    out = [detector]
    while "inner" in vars(out[-1]):
        out.append(vars(out[-1])["inner"])
    return out


def layer(detector, kind: type):
    """The first layer of ``detector`` that is a ``kind``, or None."""
    return next((d for d in layers(detector) if isinstance(d, kind)), None)
