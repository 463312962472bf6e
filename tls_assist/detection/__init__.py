"""Detection stage: one detector interface, an ONNX Runtime backend for Ultralytics-format YOLO models, and the
crop classifier that re-labels detected signs as a second stage."""

from tls_assist.detection.base import Detector
from tls_assist.detection.crop_classifier import CropClassifier, TwoStageDetector
from tls_assist.detection.onnx_detector import OnnxDetector

__all__ = ["CropClassifier", "Detector", "OnnxDetector", "TwoStageDetector"]
