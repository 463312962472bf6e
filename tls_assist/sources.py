"""Frame sources for the command line: image files, folders of frames (sorted by name) and video files.

Images are read with OpenCV, i.e. in BGR order. A frame that cannot be decoded is yielded with ``error`` set, so
one corrupt file costs one record, not the run.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import zip_longest
from pathlib import Path
from typing import Iterator, Sequence

import cv2
import numpy as np

from tls_assist.errors import InputError

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".bmp", ".tif", ".tiff", ".webp", ".ppm"}
VIDEO_SUFFIXES = {".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v", ".mpg", ".mpeg"}


@dataclass
class Frame:
    source: str
    image: np.ndarray | None  # H x W x 3 uint8 BGR, or None when unreadable
    error: str | None = None


def check_input(path: str | Path) -> None:
    """Raise InputError unless ``path`` can be a frame source (checked before any model is loaded)."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"input {path} does not exist")
    if path.is_dir():
        if not frame_files(path):
            raise InputError(f"folder {path} holds no image or video files ({', '.join(sorted(IMAGE_SUFFIXES))})")
    elif path.suffix.lower() not in IMAGE_SUFFIXES | VIDEO_SUFFIXES:
        raise InputError(f"input {path} is neither an image ({', '.join(sorted(IMAGE_SUFFIXES))}) nor a video "
                         f"({', '.join(sorted(VIDEO_SUFFIXES))})")


def frame_files(folder: Path) -> list[Path]:
    """The image and video files of a folder, sorted by name (a subfolder named like one is no frame); [] for
    anything that is not a folder."""
    if not folder.is_dir():
        return []
    return sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES | VIDEO_SUFFIXES and p.is_file())


def _expand(path: Path) -> list[Path]:
    return frame_files(path) if path.is_dir() else [path]


def read_image(path: Path) -> Frame:
    data = np.fromfile(str(path), dtype=np.uint8) if path.stat().st_size else np.zeros(0, np.uint8)
    image = cv2.imdecode(data, cv2.IMREAD_COLOR) if data.size else None
    if image is None:
        return Frame(str(path), None, f"cannot decode image {path}: the file is empty, corrupt or not an image")
    return Frame(str(path), image)


def _read_video(path: Path) -> Iterator[Frame]:
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        yield Frame(str(path), None, f"cannot open video {path}: corrupt or a codec OpenCV lacks")
        return
    index = 0
    try:
        while True:
            ok, image = capture.read()
            if not ok:
                break
            yield Frame(f"{path}#{index}", image)
            index += 1
    finally:
        capture.release()
    if index == 0:
        yield Frame(str(path), None, f"video {path} has no decodable frames")


def iter_frames(inputs: Sequence[str | Path]) -> Iterator[Frame]:
    """All frames of all inputs, in order. Raises InputError up front for a path that cannot be a source."""
    paths = [Path(p) for p in inputs]
    for path in paths:
        check_input(path)
    for path in paths:
        for item in _expand(path):
            if item.suffix.lower() in VIDEO_SUFFIXES:
                yield from _read_video(item)
            else:
                yield read_image(item)


def count_frames(inputs: Sequence[str | Path]) -> int | None:
    """Number of frames for the progress bar (None when a video's length is unknown)."""
    total = 0
    for path in map(Path, inputs):
        for item in _expand(path) if path.exists() else []:
            if item.suffix.lower() in VIDEO_SUFFIXES:
                capture = cv2.VideoCapture(str(item))
                n = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) if capture.isOpened() else 0
                capture.release()
                if n <= 0:
                    return None
                total += n
            else:
                total += 1
    return total


def iter_multi_view(left: str | Path, front: str | Path, right: str | Path
                    ) -> Iterator[tuple[Frame, Frame | None, Frame | None]]:
    """(front, left, right) per tick, matched by sorted order. A side stream that runs out yields None, which the
    pipeline turns into a fallback to the front view; the run ends with the front stream."""
    streams = [iter_frames([front]), iter_frames([left]), iter_frames([right])]
    for front_frame, left_frame, right_frame in zip_longest(*streams):
        if front_frame is None:
            return
        yield front_frame, left_frame, right_frame
