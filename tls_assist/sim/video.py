"""A video (``.mp4``/``.avi``) or a strip of frames (``.png``/``.jpg``) with the notice drawn on it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

STRIP_EVERY = 10  # a strip keeps every 10th frame (1 s) ...
STRIP_MAX = 24  # ... up to this many, 4 per row


def annotate(frame_rgb: np.ndarray, notice: str, reason: str, world: Any = None, s: float | None = None) -> np.ndarray:
    img = cv2.cvtColor(frame_rgb, cv2.COLOR_RGB2BGR)
    h, w = img.shape[:2]
    cv2.rectangle(img, (0, h - 54), (w, h), (0, 0, 0), -1)
    cv2.putText(img, notice or "(no notice)", (8, h - 32), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 255), 1,
                cv2.LINE_AA)
    extra = reason
    if world is not None:
        lights = " ".join(p.state for p in world.lights)
        extra = f"t={world.t:5.1f}s v={world.speed * 3.6:4.0f}km/h lights[{lights}] | {reason}"
    cv2.putText(img, extra, (8, h - 10), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (180, 220, 255), 1, cv2.LINE_AA)
    return img


class VideoSink:
    def __init__(self, path: str | Path, fps: float = 10.0) -> None:
        self.path = Path(path)
        self.fps = fps
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.strip = self.path.suffix.lower() in (".png", ".jpg", ".jpeg")
        self._writer: Any = None
        self._tiles: list[np.ndarray] = []
        self._n = 0

    def add(self, frame_rgb: np.ndarray, notice: str, reason: str, world: Any = None, s: float | None = None) -> None:
        img = annotate(frame_rgb, notice, reason, world, s)
        self._n += 1
        if self.strip:
            if (self._n - 1) % STRIP_EVERY == 0 and len(self._tiles) < STRIP_MAX:
                self._tiles.append(cv2.resize(img, (img.shape[1] // 2, img.shape[0] // 2)))
            return
        if self._writer is None:
            fourcc = cv2.VideoWriter_fourcc(*("mp4v" if self.path.suffix.lower() == ".mp4" else "MJPG"))
            self._writer = cv2.VideoWriter(str(self.path), fourcc, self.fps, (img.shape[1], img.shape[0]))
        self._writer.write(img)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.release()
        if self.strip and self._tiles:
            per_row = 4
            blank = np.zeros_like(self._tiles[0])
            rows = []
            for i in range(0, len(self._tiles), per_row):
                row = self._tiles[i:i + per_row]
                row += [blank] * (per_row - len(row))
                rows.append(np.hstack(row))
            cv2.imwrite(str(self.path), np.vstack(rows))
