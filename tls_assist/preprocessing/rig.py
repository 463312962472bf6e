"""Camera geometry of a rig whose cameras share one optical centre and differ only in yaw.

Conventions (CARLA's, and the ones every map in this package is built with):
- camera frame: x right, y down, z forward (optical axis);
- rig frame: the front camera's frame at yaw 0; a positive yaw turns a camera to the right, about the y axis;
- pixel coordinates are continuous with pixel (i, j) covering [i, i + 1) x [j, j + 1), so the principal point of a
  W x H image is (W / 2, H / 2) and the centre of pixel index i lies at i + 0.5. cv2.remap samples at pixel
  centres, hence the ``- 0.5`` where a continuous coordinate becomes a remap index.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from tls_assist.config import CameraConfig, RigConfig

#: Order of the views everywhere in this package (left to right, as in the panorama).
VIEW_NAMES: tuple[str, ...] = ("left", "front", "right")


def focal_from_fov(width: float, fov_deg: float) -> float:
    """Focal length in pixels of a pinhole camera ``width`` pixels wide with horizontal FOV ``fov_deg``."""
    return width / (2.0 * math.tan(math.radians(fov_deg) / 2.0))


def intrinsics(width: int, height: int, fov_deg: float) -> np.ndarray:
    """3 x 3 camera matrix K: square pixels, principal point at the image centre (CARLA's cameras)."""
    f = focal_from_fov(width, fov_deg)
    return np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])


def yaw_rotation(yaw_deg: float) -> np.ndarray:
    """Rotation R taking camera-frame directions to rig-frame directions (d_rig = R @ d_cam).

    Its third column is the camera's optical axis in the rig frame, (sin yaw, 0, cos yaw): positive yaw looks right.
    """
    a = math.radians(yaw_deg)
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


@dataclass(frozen=True)
class Camera:
    """One pinhole camera of the rig at the size its images actually have."""

    name: str
    width: int
    height: int
    fov_deg: float
    yaw_deg: float

    @classmethod
    def from_config(cls, name: str, cam: CameraConfig) -> "Camera":
        return cls(name, int(cam.width), int(cam.height), float(cam.fov_deg), float(cam.yaw_deg))

    @property
    def focal(self) -> float:
        return focal_from_fov(self.width, self.fov_deg)

    @property
    def K(self) -> np.ndarray:
        return intrinsics(self.width, self.height, self.fov_deg)

    @property
    def R(self) -> np.ndarray:
        return yaw_rotation(self.yaw_deg)

    @property
    def axis(self) -> np.ndarray:
        """Optical axis as a unit vector in the rig frame."""
        return self.R[:, 2].copy()

    def aspect_matches(self, width: int, height: int, tolerance: float = 0.01) -> bool:
        """Whether an image of ``width`` x ``height`` can be this camera rescaled (same aspect ratio)."""
        return abs(width * self.height - self.width * height) <= tolerance * self.width * height

    def resized(self, width: int, height: int) -> "Camera":
        """The same camera delivering ``width`` x ``height`` images: the horizontal FOV stays, so f scales with W."""
        return Camera(self.name, int(width), int(height), self.fov_deg, self.yaw_deg)

    def project(self, rays_rig: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Continuous pixel coordinates (x, y) of rig-frame rays (..., 3) and whether this camera sees them."""
        cam = rays_rig @ self.R  # row vectors: (R^T d)^T = d^T R
        z = cam[..., 2]
        ahead = z > 1e-9
        safe_z = np.where(ahead, z, 1.0)
        f = self.focal
        x = f * cam[..., 0] / safe_z + self.width / 2.0
        y = f * cam[..., 1] / safe_z + self.height / 2.0
        seen = ahead & (x >= 0.0) & (x <= self.width) & (y >= 0.0) & (y <= self.height)
        return x, y, seen

    def rays(self) -> np.ndarray:
        """Rig-frame direction (not normalised) through the centre of every pixel, shape (H, W, 3)."""
        f = self.focal
        xs = (np.arange(self.width) + 0.5 - self.width / 2.0) / f
        ys = (np.arange(self.height) + 0.5 - self.height / 2.0) / f
        gx, gy = np.meshgrid(xs, ys)
        cam = np.stack([gx, gy, np.ones_like(gx)], axis=-1)
        return cam @ self.R.T


def rig_cameras(rig: RigConfig) -> dict[str, Camera]:
    """The rig's cameras by view name, in VIEW_NAMES order."""
    return {name: Camera.from_config(name, getattr(rig, name)) for name in VIEW_NAMES}
