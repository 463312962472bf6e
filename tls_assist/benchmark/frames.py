"""Three-view LMDrive inputs for the benchmark, made from the real CARLA frames the repository ships.

No real LMDrive three-view captures (front 1200x900, left/right 400x300, FOV 100, yaw -60/0/+60, one optical
centre) exist in this repository. The benchmark therefore SYNTHESISES them from the single-camera CARLA frames in
``examples/carla/`` (640x380, CARLA 0.9.5; their FOV is not recorded, CARLA's default of 90 degrees is assumed):

- ``reproject`` (default): each rig camera is rendered from the source frame by re-projection with the rig
  geometry (a pure rotation about the shared optical centre, the same model the geometric stitcher uses). Where
  the source camera sees a ray, the pixel is real image content; every other pixel (the outer parts of the side
  views, the top and bottom strips of the taller front view) is padding in the frame's mean colour. With a
  90-degree source the panorama has real content over about +-45 degrees of azimuth.
- ``surround``: the front view as in ``reproject``; each side view re-projected from another frame (the next
  two of the folder, in order) as if that frame's camera looked along the side camera's axis. The side views
  then hold real content as the agent's do (56 % of their pixels against 29 % in ``reproject``), at the price of
  three scenes meeting at the seams: realistic for timing, but the scene is not one place.
- ``crop``: the simple variant: front = the whole frame resized to 1200x900 (aspect changed), left / right =
  the left / right thirds of the frame resized to 400x300. Not geometrically consistent with the rig.

The views are delivered in CARLA's BGRA order (H x W x 4 uint8, alpha 255), so the benchmark times the colour
conversion exactly as the agent loop pays it. Building the views is not timed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

from tls_assist.config import RigConfig
from tls_assist.errors import InputError
from tls_assist.preprocessing.rig import Camera, rig_cameras

#: The repository's real CARLA frames (640x380 JPEG).
EXAMPLE_DIR = Path(__file__).resolve().parents[2] / "examples" / "carla"
#: CARLA's default camera FOV, assumed for the example frames (the data set does not record it).
SOURCE_FOV_DEG = 90.0
METHODS = ("reproject", "surround", "crop")
#: The rig's views in ``Pipeline.step``'s order.
VIEWS = ("front", "left", "right")


@dataclass(frozen=True)
class ThreeView:
    """One synthetic tick of the rig: BGRA views as CARLA delivers them."""

    source: str
    front: np.ndarray
    left: np.ndarray
    right: np.ndarray

    @property
    def views(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(front, left, right), the argument order of ``Pipeline.step``."""
        return self.front, self.left, self.right


def example_frames(folder: str | Path | None = None) -> list[Path]:
    """The ``*.jpg`` frames of ``folder`` (default: ``examples/carla``), sorted by name."""
    folder = Path(folder) if folder is not None else EXAMPLE_DIR
    frames = sorted(folder.glob("*.jpg"))
    if not frames:
        raise InputError(f"no *.jpg frames in {folder}: the benchmark needs real CARLA frames "
                         f"(the repository ships them in {EXAMPLE_DIR})")
    return frames


def check_source_fov(fov_deg: object, name: str = "source_fov_deg") -> float:
    """The source camera's horizontal FOV in degrees, a finite number strictly between 0 and 180 (a pinhole
    camera sees less than a half-space; 0 has no focal length); InputError naming ``name`` otherwise."""
    try:
        value = float(fov_deg)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        value = math.nan
    if isinstance(fov_deg, bool) or not (math.isfinite(value) and 0.0 < value < 180.0):
        raise InputError(f"{name} must be the source frames' horizontal field of view in degrees, a number "
                         f"strictly between 0 and 180 (CARLA's default is {SOURCE_FOV_DEG:g}), got {fov_deg!r}")
    return value


def _bgra(bgr: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2BGRA)


@lru_cache(maxsize=16)
def _reprojection_maps(source_hw: tuple[int, int], target: Camera, source_fov_deg: float):
    h, w = source_hw
    source = Camera("source", w, h, float(source_fov_deg), 0.0)
    x, y, seen = source.project(target.rays())
    mx = np.where(seen, np.clip(x - 0.5, 0.0, w - 1.0), -16.0).astype(np.float32)
    my = np.where(seen, np.clip(y - 0.5, 0.0, h - 1.0), -16.0).astype(np.float32)
    return mx, my, float(seen.mean())


def reproject(source_bgr: np.ndarray, target: Camera, source_fov_deg: float = SOURCE_FOV_DEG) -> tuple[np.ndarray, float]:
    """Render rig camera ``target`` from a yaw-0 source frame; returns (BGR image, share of real pixels).

    Pixels whose ray the source does not see are filled with the source's mean colour.
    """
    mx, my, share = _reprojection_maps(tuple(source_bgr.shape[:2]), target, float(source_fov_deg))
    pad = tuple(float(c) for c in source_bgr.reshape(-1, 3).mean(axis=0))
    out = cv2.remap(source_bgr, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=pad)
    return out, share


def crop_views(source_bgr: np.ndarray, rig: RigConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The simple variant: (front, left, right) BGR = whole frame, left third, right third, resized to the rig."""
    w = source_bgr.shape[1]
    third = w // 3
    size = lambda cam: (int(cam.width), int(cam.height))  # noqa: E731 - cv2 wants (width, height)
    front = cv2.resize(source_bgr, size(rig.front), interpolation=cv2.INTER_AREA)
    left = cv2.resize(source_bgr[:, :third], size(rig.left), interpolation=cv2.INTER_AREA)
    right = cv2.resize(source_bgr[:, w - third:], size(rig.right), interpolation=cv2.INTER_AREA)
    return front, left, right


def _check_frame(frame) -> None:
    if not (isinstance(frame, np.ndarray) and frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8):
        raise InputError(f"source frame must be an H x W x 3 uint8 BGR array, got {getattr(frame, 'shape', frame)}")


def _targets(rig: RigConfig, method: str) -> dict[str, Camera]:
    """The camera each view is rendered as from its source frame: the rig's, or (``surround``) the side cameras
    turned to look along their source's axis."""
    cams = rig_cameras(rig)
    if method == "surround":
        cams = {n: c if n == "front" else replace(c, yaw_deg=0.0) for n, c in cams.items()}
    return cams


def three_view(source_bgr: np.ndarray, rig: RigConfig | None = None, method: str = "reproject",
               source_fov_deg: float = SOURCE_FOV_DEG, name: str = "",
               sides: tuple[np.ndarray, np.ndarray] | None = None) -> ThreeView:
    """One BGR frame -> the rig's three BGRA views (see the module docstring for ``method``); ``sides``: the
    (left, right) source frames of ``surround`` (default: ``source_bgr`` for both)."""
    rig = rig or RigConfig()
    if method not in METHODS:
        raise InputError(f"unknown three-view method {method!r}; expected one of {', '.join(METHODS)}")
    check_source_fov(source_fov_deg)
    for frame in (source_bgr, *(sides or ())):
        _check_frame(frame)
    if method == "crop":
        front, left, right = crop_views(source_bgr, rig)
    else:
        left, right = sides if method == "surround" and sides else (source_bgr, source_bgr)
        sources = dict(zip(VIEWS, (source_bgr, left, right)))
        cams = _targets(rig, method)
        front, left, right = (reproject(sources[n], cams[n], source_fov_deg)[0] for n in VIEWS)
    return ThreeView(name, _bgra(front), _bgra(left), _bgra(right))


def coverage(rig: RigConfig | None = None, source_size: tuple[int, int] = (380, 640),
             source_fov_deg: float = SOURCE_FOV_DEG, method: str = "reproject") -> dict[str, float]:
    """Share of each synthetic view's pixels that is real source content (the rest is padding)."""
    check_source_fov(source_fov_deg)
    cams = _targets(rig or RigConfig(), method)
    h, w = source_size
    dummy = np.zeros((h, w, 3), np.uint8)
    return {n: round(reproject(dummy, cams[n], source_fov_deg)[1], 3) for n in VIEWS}


def load_three_views(paths: Sequence[str | Path] | None = None, rig: RigConfig | None = None,
                     method: str = "reproject", source_fov_deg: float = SOURCE_FOV_DEG) -> list[ThreeView]:
    """Three-view BGRA ticks from real frames (default: every frame in ``examples/carla``); ``surround`` takes
    each tick's side views from the next two frames, in order, wrapping around."""
    paths = list(paths) if paths is not None else example_frames()
    frames = []
    for path in paths:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise InputError(f"cannot read image {path}")
        frames.append(bgr)
    n = len(frames)
    return [three_view(bgr, rig, method, source_fov_deg, name=Path(path).name,
                       sides=(frames[(i + 1) % n], frames[(i + 2) % n]))
            for i, (path, bgr) in enumerate(zip(paths, frames))]
