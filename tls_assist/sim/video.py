"""A video (``.mp4``/``.avi``) or a strip of frames (``.png``/``.jpg``) with the notice drawn on it."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from tls_assist.errors import InputError

VIDEO_SUFFIXES = (".mp4", ".avi")
STRIP_SUFFIXES = (".png", ".jpg", ".jpeg")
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


def check_suffix(path: str | Path, option: str = "--save-video") -> None:
    """InputError unless ``path`` ends in a suffix the sink writes."""
    suffix = Path(path).suffix.lower()
    if suffix not in VIDEO_SUFFIXES + STRIP_SUFFIXES:
        raise InputError(f"{option} {path}: {'no suffix' if not suffix else repr(suffix) + ' is not written'}; "
                         f"give a video ({'/'.join(VIDEO_SUFFIXES)}) or a strip of frames ({'/'.join(STRIP_SUFFIXES)})")


def _fourcc(suffix: str) -> int:
    return cv2.VideoWriter_fourcc(*("mp4v" if suffix == ".mp4" else "MJPG"))


def _open_failed(path: Path, option: str) -> InputError:
    other = next(s for s in VIDEO_SUFFIXES if s != path.suffix.lower())
    return InputError(f"{option} {path}: OpenCV could not open a {path.suffix} video writer here; try {other}, or a "
                      f"strip of frames ({'/'.join(STRIP_SUFFIXES)})")


def check_target(path: str | Path, option: str = "--save-video") -> None:
    """Before a run: the suffix is one the sink writes and, for a video, this OpenCV opens a writer for it (tried
    on a scratch file, so nothing is written at ``path``)."""
    import tempfile

    path = Path(path)
    check_suffix(path, option)
    suffix = path.suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        with tempfile.TemporaryDirectory() as tmp:
            writer = cv2.VideoWriter(str(Path(tmp) / f"probe{suffix}"), _fourcc(suffix), 10.0, (64, 64))
            ok = writer.isOpened()
            writer.release()
        if not ok:
            raise _open_failed(path, option)


class VideoSink:
    def __init__(self, path: str | Path, fps: float = 10.0) -> None:
        self.path = Path(path)
        self.fps = fps
        check_suffix(self.path, "video file")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.strip = self.path.suffix.lower() in STRIP_SUFFIXES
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
            self._writer = cv2.VideoWriter(str(self.path), _fourcc(self.path.suffix.lower()), self.fps,
                                           (img.shape[1], img.shape[0]))
            if not self._writer.isOpened():
                self._writer = None
                raise _open_failed(self.path, "video file")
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
