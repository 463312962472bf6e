"""Detection stage: one detector interface, an ONNX Runtime backend for Ultralytics-format YOLO models, a coarse
pass for objects too large for it, a second look at lit lamps it did not propose, the crop classifiers that
re-label its detections (lamp-only light boxes completed to their head first), and small frames enlarged to the
detector's training scale; the stitched panorama (and other large frames when asked) seen coarse-to-fine."""

from tls_assist.detection.base import Detector
from tls_assist.detection.coarse_pass import CoarsePassDetector
from tls_assist.detection.crop_classifier import CropClassifier, TwoStageDetector
from tls_assist.detection.enlarge import EnlargingDetector
from tls_assist.detection.focus import FocusDetector
from tls_assist.detection.lamp_look import LampLookDetector
from tls_assist.detection.onnx_detector import OnnxDetector
from tls_assist.detection.stage import StageOptions, detection_stage, first_pass_input, layer, layers

__all__ = ["CoarsePassDetector", "CropClassifier", "Detector", "EnlargingDetector", "FocusDetector", "LampLookDetector",
           "OnnxDetector", "StageOptions", "TwoStageDetector", "detection_stage", "first_pass_input", "layer",
           "layers"]
