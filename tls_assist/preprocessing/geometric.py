"""Geometric stitching: the rig's three views warped onto one panorama with maps computed once per rig.

The cameras share one optical centre, so every panorama pixel is a ray and each view sees it at an exact pixel
(a pure rotation, no parallax). The panorama keeps the FRONT camera's focal length, so the front view keeps its
scale, with the front optical axis at column ``output_width / 2`` and row ``horizon_row`` (continuous pixel
coordinates, see ``rig.py``). Each panorama pixel takes the view whose optical axis is angularly nearest among
the views that see its ray, so the seams lie at the angular midpoints between neighbouring axes. Pixels no view
sees stay black.

Speed: the maps are fixed-point (cv2.convertMaps) and each view is remapped only over the bounding box of the
pixels it owns, straight into the output array (or a caller's pre-allocated one). For the LMDrive rig those
boxes are disjoint column strips that tile the panorama, so no mask and no clearing is needed; a view whose map
is an integer translation (the front view of the planar projection) is a plain slice copy.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Sequence

import cv2
import numpy as np

from tls_assist.config import PreprocessingConfig
from tls_assist.errors import ConfigError
from tls_assist.preprocessing.rig import VIEW_NAMES, Camera, rig_cameras

PROJECTIONS = ("cylindrical", "planar")
# remap index of pixels a view must leave black: far enough outside that bilinear sampling sees only the border
_OUTSIDE = -16.0
# maps are rebuilt for each new combination of view sizes; a few are kept for cameras that alternate sizes
_MAX_PLANS = 4

Sizes = tuple[tuple[int, int], ...]  # (height, width) per view, in VIEW_NAMES order


@dataclass
class _Part:
    """The panorama rectangle one view fills, and how."""

    view: int
    rows: slice
    cols: slice
    map1: np.ndarray | None = None
    map2: np.ndarray | None = None
    shift: tuple[int, int] | None = None  # (dy, dx): source index = panorama index + shift
    mask: np.ndarray | None = None  # H x W x 1 bool, where other views own pixels inside the rectangle
    scratch: np.ndarray | None = None


@dataclass
class _Plan:
    cameras: tuple[Camera, ...]
    parts: list[_Part]
    owner: np.ndarray  # int8 per panorama pixel: index into VIEW_NAMES, -1 = no view sees it
    tiled: bool  # the parts' rectangles cover the whole panorama, so every pixel is written on each call


class GeometricStitcher:
    """Warps [left, front, right] RGB views onto the configured panorama; see the module docstring."""

    name = "geometric"

    def __init__(self, config: PreprocessingConfig) -> None:
        if config.projection not in PROJECTIONS:
            raise ConfigError(f"unknown projection {config.projection!r}; expected one of {', '.join(PROJECTIONS)}")
        self.projection = config.projection
        self.height = int(config.output_height)
        self.width = int(config.output_width)
        self.cameras = rig_cameras(config.rig)
        # the rig's front focal length, not that of the delivered front size: the panorama stays the same
        # whatever size the front images come in
        self.focal = self.cameras["front"].focal
        self.cx = self.width / 2.0
        self.cy = float(config.horizon_row)
        self._plans: OrderedDict[Sizes, _Plan] = OrderedDict()
        self._plan(self.rig_sizes)  # build the maps of the configured rig now, not on the first frame

    # --- geometry ------------------------------------------------------------------------------------------

    @property
    def rig_sizes(self) -> Sizes:
        return tuple((self.cameras[n].height, self.cameras[n].width) for n in VIEW_NAMES)

    @property
    def cached_sizes(self) -> tuple[Sizes, ...]:
        """View-size combinations whose maps are built."""
        return tuple(self._plans)

    def panorama_rays(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Rig-frame rays (..., 3, not normalised) through continuous panorama coordinates (u, v)."""
        a = (np.asarray(u, float) - self.cx) / self.focal
        b = (np.asarray(v, float) - self.cy) / self.focal
        if self.projection == "cylindrical":
            return np.stack([np.sin(a), b, np.cos(a)], axis=-1)
        return np.stack([a, b, np.ones_like(a)], axis=-1)

    def panorama_point(self, ray: Sequence[float]) -> tuple[float, float] | None:
        """Continuous panorama coordinates (u, v) of a rig-frame ray; None if the projection cannot show it."""
        x, y, z = (float(c) for c in ray)
        if self.projection == "cylindrical":
            r = math.hypot(x, z)
            if r < 1e-12:
                return None
            return self.cx + self.focal * math.atan2(x, z), self.cy + self.focal * y / r
        if z <= 1e-12:
            return None
        return self.cx + self.focal * x / z, self.cy + self.focal * y / z

    def view_problem(self, name: str, height: int, width: int) -> str | None:
        """Why an image of this size cannot be used as view ``name``; None when it can (maybe rescaled)."""
        cam = self.cameras[name]
        if cam.aspect_matches(width, height):
            return None
        return (
            f"{name} view is {width}x{height} but the rig's {name} camera is {cam.width}x{cam.height}: a different "
            f"aspect ratio, so its intrinsics are unknown"
        )

    def _cameras_for(self, sizes: Sizes) -> tuple[Camera, ...]:
        return tuple(self.cameras[n].resized(w, h) for n, (h, w) in zip(VIEW_NAMES, sizes))

    def _owners(self, rays: np.ndarray, cameras: Sequence[Camera]):
        """Index of the owning view per ray (-1: none sees it) and each camera's continuous (x, y)."""
        unit = rays / np.linalg.norm(rays, axis=-1, keepdims=True)
        best = np.full(rays.shape[:-1], -np.inf)
        owner = np.full(rays.shape[:-1], -1, np.int8)
        coords = []
        for k, cam in enumerate(cameras):
            x, y, seen = cam.project(rays)
            coords.append((x, y))
            # cosine of the angle between ray and optical axis: larger = nearer; ties keep the earlier view
            score = np.where(seen, unit @ cam.axis, -np.inf)
            better = score > best
            owner[better] = k
            best = np.where(better, score, best)
        return owner, coords

    def _plan(self, sizes: Sizes) -> _Plan:
        plan = self._plans.get(sizes)
        if plan is not None:
            self._plans.move_to_end(sizes)
            return plan
        cameras = self._cameras_for(sizes)
        us, vs = np.meshgrid(np.arange(self.width) + 0.5, np.arange(self.height) + 0.5)
        owner, coords = self._owners(self.panorama_rays(us, vs), cameras)
        parts = []
        for k, cam in enumerate(cameras):
            part = self._part(k, cam, owner, *coords[k])
            if part is not None:
                parts.append(part)
        covered = np.zeros(owner.shape, bool)
        for part in parts:
            covered[part.rows, part.cols] = True
        plan = _Plan(cameras, parts, owner, bool(covered.all()))
        self._plans[sizes] = plan
        while len(self._plans) > _MAX_PLANS:
            self._plans.popitem(last=False)
        return plan

    def _part(self, k: int, cam: Camera, owner: np.ndarray, x: np.ndarray, y: np.ndarray) -> _Part | None:
        rows_any = np.flatnonzero((owner == k).any(axis=1))
        cols_any = np.flatnonzero((owner == k).any(axis=0))
        if rows_any.size == 0:
            return None
        rows = slice(int(rows_any[0]), int(rows_any[-1]) + 1)
        cols = slice(int(cols_any[0]), int(cols_any[-1]) + 1)
        sub = owner[rows, cols]
        mine = sub == k
        # continuous -> remap index; clipping keeps edge pixels from blending with the black border
        mx = np.where(mine, np.clip(x[rows, cols] - 0.5, 0.0, cam.width - 1.0), _OUTSIDE).astype(np.float32)
        my = np.where(mine, np.clip(y[rows, cols] - 0.5, 0.0, cam.height - 1.0), _OUTSIDE).astype(np.float32)
        part = _Part(k, rows, cols)
        if mine.all():
            dx = mx - np.arange(cols.start, cols.stop, dtype=np.float32)[None, :]
            dy = my - np.arange(rows.start, rows.stop, dtype=np.float32)[:, None]
            sx, sy = round(float(dx[0, 0])), round(float(dy[0, 0]))
            if np.abs(dx - sx).max() < 1e-3 and np.abs(dy - sy).max() < 1e-3:
                part.shift = (sy, sx)
                return part
        part.map1, part.map2 = cv2.convertMaps(mx, my, cv2.CV_16SC2)
        others = (sub != k) & (sub >= 0)
        if others.any():
            part.mask = (~others)[:, :, None]
            part.scratch = np.zeros((sub.shape[0], sub.shape[1], 3), np.uint8)
        return part

    # --- stitching -----------------------------------------------------------------------------------------

    def stitch(
        self, front: np.ndarray, left: np.ndarray, right: np.ndarray, out: np.ndarray | None = None
    ) -> tuple[np.ndarray | None, str]:
        """(panorama, "") from three H x W x 3 uint8 RGB views, or (None, reason) if a view cannot be used.

        The panorama is a new array unless ``out`` (output_height x output_width x 3 uint8, e.g. one buffer
        allocated up front and reused) is given, which is then overwritten and returned.
        """
        views = (left, front, right)
        for name, view in zip(VIEW_NAMES, views):
            if not (isinstance(view, np.ndarray) and view.dtype == np.uint8 and view.ndim == 3 and view.shape[2] == 3):
                is_array = isinstance(view, np.ndarray)
                got = f"shape {tuple(view.shape)} dtype {view.dtype}" if is_array else type(view).__name__
                return None, f"{name} view must be an H x W x 3 uint8 RGB array, got {got}"
            problem = self.view_problem(name, view.shape[0], view.shape[1])
            if problem:
                return None, problem
        sizes = tuple((v.shape[0], v.shape[1]) for v in views)
        plan = self._plan(sizes)
        if out is None:
            # a fresh array costs microseconds (measured), and the pipeline hands the image on in its result,
            # so a buffer shared between calls would change frames the caller still holds
            out = np.empty((self.height, self.width, 3), np.uint8)
        elif out.shape != (self.height, self.width, 3) or out.dtype != np.uint8:
            raise ValueError(f"out must be a {self.height} x {self.width} x 3 uint8 array, got {out.shape} {out.dtype}")
        if not plan.tiled:
            out.fill(0)
        for part in plan.parts:
            src = views[part.view]
            dst = out[part.rows, part.cols]
            if part.shift is not None:
                dy, dx = part.shift
                h, w = dst.shape[:2]
                y0, x0 = part.rows.start + dy, part.cols.start + dx
                np.copyto(dst, src[y0 : y0 + h, x0 : x0 + w])
                continue
            target = dst if part.mask is None else part.scratch
            done = cv2.remap(src, part.map1, part.map2, cv2.INTER_LINEAR, dst=target, borderMode=cv2.BORDER_CONSTANT)
            if done is not target:  # cv2 reallocated instead of writing in place: keep the result anyway
                np.copyto(target, done)
            if part.mask is not None:
                np.copyto(dst, part.scratch, where=part.mask)
        return out, ""

    # --- panorama -> view ----------------------------------------------------------------------------------

    def locate(self, u: float, v: float, sizes: Sizes | None = None) -> tuple[str, float, float] | None:
        """(view name, x, y): where continuous panorama point (u, v) comes from; None where no view sees it.

        ``sizes`` are the (height, width) of the views as delivered (default: the rig's).
        """
        cameras = self._cameras_for(sizes or self.rig_sizes)
        ray = self.panorama_rays(np.array([u]), np.array([v]))
        owner, coords = self._owners(ray, cameras)
        k = int(owner[0])
        if k < 0:
            return None
        return VIEW_NAMES[k], float(coords[k][0][0]), float(coords[k][1][0])

    def box_to_view(
        self, box: Sequence[float], sizes: Sizes | None = None
    ) -> tuple[str, tuple[float, float, float, float]] | None:
        """A panorama box (x1, y1, x2, y2) in the view that owns its centre, clipped to that view's image.

        The box outline is sampled, not just its corners, because straight lines bend between the projections.
        """
        x1, y1, x2, y2 = (float(c) for c in box)
        hit = self.locate((x1 + x2) / 2.0, (y1 + y2) / 2.0, sizes)
        if hit is None:
            return None
        name = hit[0]
        cam = self._cameras_for(sizes or self.rig_sizes)[VIEW_NAMES.index(name)]
        t = np.linspace(0.0, 1.0, 9)
        us = np.concatenate([x1 + (x2 - x1) * t, x1 + (x2 - x1) * t, np.full(9, x1), np.full(9, x2)])
        vs = np.concatenate([np.full(9, y1), np.full(9, y2), y1 + (y2 - y1) * t, y1 + (y2 - y1) * t])
        x, y, _ = cam.project(self.panorama_rays(us, vs))
        bx = np.clip([x.min(), y.min(), x.max(), y.max()], 0.0, [cam.width, cam.height, cam.width, cam.height])
        return name, (float(bx[0]), float(bx[1]), float(bx[2]), float(bx[3]))
