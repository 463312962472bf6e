"""Annotated frames for people: boxes with class and confidence, the notice and the view mode on top."""

from __future__ import annotations

import cv2
import numpy as np

from tls_assist.types import FrameResult

# BGR colours per class, chosen so a state can be read at a glance
COLOURS = {
    "red": (40, 40, 230), "yellow": (0, 210, 255), "green": (60, 200, 60), "off": (150, 150, 150),
    "stop": (30, 30, 180), "yield": (255, 255, 255), "speed_30": (255, 160, 60), "speed_60": (255, 120, 40),
    "speed_90": (255, 80, 20),
}


def annotate(image_rgb: np.ndarray, result: FrameResult) -> np.ndarray:
    """A BGR copy of ``image_rgb`` with the result drawn on it, ready for cv2.imwrite."""
    canvas = cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR)
    counted = {id(d) for d in result.counted}
    for det in result.detections:
        x1, y1, x2, y2 = (int(round(v)) for v in det.box)
        colour = COLOURS.get(det.cls, (255, 0, 255))
        cv2.rectangle(canvas, (x1, y1), (x2, y2), colour, 2 if id(det) in counted else 1)
        cv2.putText(canvas, f"{det.cls} {det.conf:.2f}", (x1, max(10, y1 - 3)), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    colour, 1, cv2.LINE_AA)
    banner = f"[{result.view}] light={result.light} (raw {result.light_raw}) sign={result.sign}"
    for row, text in enumerate([banner, result.message or "(no message)"]):
        y = 18 + 20 * row
        cv2.putText(canvas, text, (8, y), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(canvas, text, (8, y), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA)
    return canvas
