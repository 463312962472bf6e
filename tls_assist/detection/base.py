"""What the pipeline needs from a detector; any object with these members will do (e.g. a test double)."""

from __future__ import annotations

from typing import Protocol, Sequence, runtime_checkable

import numpy as np

from tls_assist.types import Detection


@runtime_checkable
class Detector(Protocol):
    #: Class names the model can output, restricted to tls_assist.types.ALL_CLASSES.
    class_names: Sequence[str]

    def detect(self, image: np.ndarray) -> list[Detection]:
        """Detections in pixel coordinates of ``image`` (H x W x 3 uint8 RGB), most confident first."""
        ...


def detect_explained(detector: Detector, image: np.ndarray) -> tuple[list[Detection], list[str]]:
    """A detector's detections and its notes on what its later layers changed (the second look, the crop
    classifiers); a detector without ``detect_explained`` explains nothing."""
    explain = getattr(detector, "detect_explained", None)
    if explain is None:
        return detector.detect(image), []
    found, notes = explain(image)
    return found, list(notes)


def in_frame_pixels(detections: Sequence[Detection], view_hw: tuple[int, int], frame_hw: tuple[int, int]
                    ) -> list[Detection]:
    """Detections made on a resized view of a frame (``view_hw`` pixels), their boxes in the frame's
    (``frame_hw``) pixels: the exact ratios of the two sizes, since rounding made the view's sides."""
    sy, sx = view_hw[0] / frame_hw[0], view_hw[1] / frame_hw[1]
    return [Detection(d.cls, d.conf, (d.box[0] / sx, d.box[1] / sy, d.box[2] / sx, d.box[3] / sy))
            for d in detections]
