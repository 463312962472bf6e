"""Detection stage: one detector interface, an ONNX Runtime backend for Ultralytics-format YOLO models, a second
look at lit lamps the detector did not propose, and the crop classifiers that re-label its detections."""

from tls_assist.detection.base import Detector
from tls_assist.detection.crop_classifier import CropClassifier, TwoStageDetector
from tls_assist.detection.lamp_look import LampLookDetector
from tls_assist.detection.onnx_detector import OnnxDetector
from tls_assist.detection.stage import detection_stage, layer, layers

__all__ = ["CropClassifier", "Detector", "LampLookDetector", "OnnxDetector", "TwoStageDetector", "detection_stage",
           "layer", "layers"]
