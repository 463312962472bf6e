"""Detection stage: one detector interface, an ONNX Runtime backend for Ultralytics-format YOLO models."""

from tls_assist.detection.base import Detector
from tls_assist.detection.onnx_detector import OnnxDetector

__all__ = ["Detector", "OnnxDetector"]
