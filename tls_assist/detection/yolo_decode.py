"""Letterboxing in and box decoding out, for Ultralytics-exported YOLO models (no torch needed)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

PAD_VALUE = 114 / 255.0  # Ultralytics pads letterboxes with grey 114


@dataclass
class LetterboxPlan:
    """How one input size maps onto the network input; computed once per input size and reused."""

    scale: float
    resized_hw: tuple[int, int]
    offset_yx: tuple[int, int]
    buffer: np.ndarray  # (1, 3, H, W) float32, padding already filled in

    def fill(self, image: np.ndarray) -> np.ndarray:
        h, w = self.resized_hw
        if image.shape[:2] != (h, w):
            image = cv2.resize(image, (w, h), interpolation=cv2.INTER_LINEAR)
        top, left = self.offset_yx
        # one contiguous channel at a time: twice as fast as normalising the strided HWC -> CHW view at once
        for c, channel in enumerate(cv2.split(image)):
            np.multiply(channel, np.float32(1.0 / 255.0), out=self.buffer[0, c, top : top + h, left : left + w],
                        casting="unsafe")
        return self.buffer


def plan_letterbox(image_hw: tuple[int, int], imgsz: int, fixed_hw: tuple[int, int] | None, stride: int = 32
                   ) -> LetterboxPlan:
    """Scale the longest side to ``imgsz`` (never up: upscaling adds cost, not detail) and pad to the stride,
    or to ``fixed_hw`` for models exported with a static input shape."""
    h, w = image_hw
    if fixed_hw is not None:
        scale = min(fixed_hw[0] / h, fixed_hw[1] / w, 1.0)
    else:
        scale = min(imgsz / max(h, w), 1.0)
    rh, rw = max(1, round(h * scale)), max(1, round(w * scale))
    if fixed_hw is not None:
        ih, iw = fixed_hw
    else:
        ih, iw = -(-rh // stride) * stride, -(-rw // stride) * stride
    top, left = (ih - rh) // 2, (iw - rw) // 2
    buffer = np.full((1, 3, ih, iw), PAD_VALUE, dtype=np.float32)
    return LetterboxPlan(scale=rh / h if h else scale, resized_hw=(rh, rw), offset_yx=(top, left), buffer=buffer)


def decode_yolo(output: np.ndarray, plan: LetterboxPlan, image_hw: tuple[int, int], class_thresholds: np.ndarray,
                nms_iou: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(1, 4 + nc, N) raw predictions -> boxes (M, 4) in image pixels, scores (M,), class ids (M,).

    ``class_thresholds`` holds one confidence floor per class (inf for classes to ignore). NMS is per class.
    """
    pred = output[0]
    if pred.shape[0] != 4 + class_thresholds.shape[0]:
        pred = pred.T  # some exporters write (N, 4 + nc)
    scores_all = pred[4:]
    cls = scores_all.argmax(axis=0)
    scores = scores_all[cls, np.arange(scores_all.shape[1])]
    keep = scores >= class_thresholds[cls]
    if not keep.any():
        return np.zeros((0, 4), np.float32), np.zeros(0, np.float32), np.zeros(0, np.int64)
    cx, cy, bw, bh = pred[:4, keep]
    scores, cls = scores[keep], cls[keep]
    top, left = plan.offset_yx
    boxes = np.stack([cx - bw / 2 - left, cy - bh / 2 - top, cx + bw / 2 - left, cy + bh / 2 - top], axis=1)
    boxes /= plan.scale
    h, w = image_hw
    np.clip(boxes[:, 0::2], 0, w, out=boxes[:, 0::2])
    np.clip(boxes[:, 1::2], 0, h, out=boxes[:, 1::2])
    xywh = np.concatenate([boxes[:, :2], boxes[:, 2:] - boxes[:, :2]], axis=1)
    idx = cv2.dnn.NMSBoxesBatched(xywh.tolist(), scores.tolist(), cls.tolist(), 0.0, nms_iou)
    idx = np.asarray(idx, dtype=np.int64).reshape(-1)
    order = idx[np.argsort(-scores[idx])]
    return boxes[order].astype(np.float32), scores[order].astype(np.float32), cls[order]
