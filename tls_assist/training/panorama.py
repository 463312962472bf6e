"""A CARLA frame as the LMDrive rig's stitched panorama shows it, with its boxes carried along.

The pipeline sees the agent's three cameras stitched into one panorama that keeps the front camera's focal
length (503 px for LMDrive's rig), where the data pack's 640x380 frames have about 320 px (CARLA's default 90
degrees, assumed as the benchmark assumes it): the same light is 1.6x as large there, re-sampled, and the frame's
content fills only the panorama's middle. :func:`as_panorama` makes that view of any frame of the pack, its three
views re-projected from the frame as ``tls-assist bench`` makes them and stitched by the pipeline's own
preprocessing, and carries its boxes through the same geometry (:func:`panorama_boxes`). Used for the held-out
panorama sets (``val_sets.build_panorama_variant``) and for training composites (``DatasetConfig.panorama_p``).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Sequence

import numpy as np

#: Points per box edge carried into the panorama: its projection bends straight edges slightly.
EDGE_POINTS = 8
#: A carried box needs this share of its height inside the panorama's rows to stay a box.
MIN_INSIDE = 0.5


def source_fov(fov_deg: float | None = None) -> float:
    """The FOV of the pack's frames: ``fov_deg``, or the benchmark's assumption (CARLA's default)."""
    from tls_assist.benchmark.frames import SOURCE_FOV_DEG  # the benchmark's package is heavy: only when used

    return SOURCE_FOV_DEG if fov_deg is None else float(fov_deg)


@lru_cache(maxsize=1)
def _rig():
    """The shipped rig's preprocessing (BGRA views as CARLA delivers them, pixels never brightened) and its
    stitcher."""
    from tls_assist.config import PreprocessingConfig
    from tls_assist.preprocessing import GeometricStitcher, Preprocessor

    cfg = PreprocessingConfig(colour_order="bgra", dark_below=0.0)
    return cfg, Preprocessor(cfg), GeometricStitcher(cfg)


def panorama_boxes(boxes: np.ndarray, frame_hw: tuple[int, int], stitcher, fov_deg: float) -> np.ndarray:
    """Pixel boxes (N x 4, x1 y1 x2 y2) of a level frame of ``frame_hw`` with horizontal FOV ``fov_deg``, seen
    from the rig's optical centre looking ahead, as boxes of ``stitcher``'s panorama: the box around the
    projections of points along each edge."""
    from tls_assist.preprocessing.rig import focal_from_fov

    h, w = frame_hw
    f = focal_from_fov(w, fov_deg)
    t = np.linspace(0.0, 1.0, EDGE_POINTS)
    out = np.zeros((len(boxes), 4))
    for i, (x1, y1, x2, y2) in enumerate(np.asarray(boxes, float)):
        xs = np.concatenate([x1 + (x2 - x1) * t, x1 + (x2 - x1) * t, np.full_like(t, x1), np.full_like(t, x2)])
        ys = np.concatenate([np.full_like(t, y1), np.full_like(t, y2), y1 + (y2 - y1) * t, y1 + (y2 - y1) * t])
        points = [stitcher.panorama_point(((x - w / 2) / f, (y - h / 2) / f, 1.0)) for x, y in zip(xs, ys)]
        uv = np.array([p for p in points if p is not None])
        out[i] = (uv[:, 0].min(), uv[:, 1].min(), uv[:, 0].max(), uv[:, 1].max())
    return out


def as_panorama(image_bgr: np.ndarray, boxes: Sequence[Sequence[float]], fov_deg: float | None = None
                ) -> tuple[np.ndarray, list[tuple[float, float, float, float]], list[int]]:
    """``image_bgr`` (a level frame of FOV ``fov_deg``, default the benchmark's 90 degrees) as the rig's stitched
    panorama (BGR), its pixel ``boxes`` there (clipped to the panorama), and the indices of the boxes kept: a box
    with less than ``MIN_INSIDE`` of its height inside the panorama is left out."""
    import cv2

    from tls_assist.benchmark.frames import three_view

    fov_deg = source_fov(fov_deg)
    cfg, preprocessor, stitcher = _rig()
    pano = cv2.cvtColor(preprocessor.prepare(*three_view(image_bgr, cfg.rig, "reproject", fov_deg).views).image,
                        cv2.COLOR_RGB2BGR)
    ph, pw = pano.shape[:2]
    carried = panorama_boxes(np.asarray(boxes, float).reshape(-1, 4), image_bgr.shape[:2], stitcher, fov_deg)
    out, kept = [], []
    for i, (x1, y1, x2, y2) in enumerate(carried):
        cy1, cy2 = max(y1, 0.0), min(y2, float(ph))
        if cy2 - cy1 < MIN_INSIDE * (y2 - y1):
            continue
        out.append((max(x1, 0.0), cy1, min(x2, float(pw)), cy2))
        kept.append(i)
    return pano, out, kept
