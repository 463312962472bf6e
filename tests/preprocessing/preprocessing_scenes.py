"""Synthetic scenes for the stitching tests: a 'world' is a function of unit ray direction (rig frame) -> RGB.

Rendering a world into each camera with the rig's intrinsics and yaw gives views that are exact up to
sampling, so a stitched panorama can be compared with the same world rendered straight into the panorama.
"""

from __future__ import annotations

import math

import numpy as np

from tls_assist.preprocessing.rig import Camera


def direction(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit ray; azimuth positive to the right, elevation positive up (image y points down)."""
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.sin(az) * math.cos(el), -math.sin(el), math.cos(az) * math.cos(el)])


def _unit(rays: np.ndarray) -> np.ndarray:
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def dot_world(towards: np.ndarray, sigma_rad: float = 0.01):
    """A bright Gaussian dot (in angle) on black, centred on direction ``towards``."""

    def world(unit: np.ndarray) -> np.ndarray:
        angle = np.arccos(np.clip(unit @ towards, -1.0, 1.0))
        value = 255.0 * np.exp(-0.5 * (angle / sigma_rad) ** 2)
        return np.repeat(value[..., None], 3, axis=-1)

    return world


def pattern_world(unit: np.ndarray) -> np.ndarray:
    """Smooth colourful pattern over azimuth and elevation, never black (values 28..228)."""
    az = np.arctan2(unit[..., 0], unit[..., 2])
    el = np.arctan2(-unit[..., 1], np.hypot(unit[..., 0], unit[..., 2]))
    r = 128 + 100 * np.sin(5 * az)
    g = 128 + 100 * np.sin(7 * el + 2 * az)
    b = 128 + 100 * np.cos(3 * az - 4 * el)
    return np.stack([r, g, b], axis=-1)


def _to_uint8(values: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(values), 0, 255).astype(np.uint8)


def render_view(cam: Camera, world) -> np.ndarray:
    return _to_uint8(world(_unit(cam.rays())))


def render_panorama(stitcher, world) -> np.ndarray:
    us, vs = np.meshgrid(np.arange(stitcher.width) + 0.5, np.arange(stitcher.height) + 0.5)
    return _to_uint8(world(_unit(stitcher.panorama_rays(us, vs))))


def render_rig(cameras: dict[str, Camera], world) -> dict[str, np.ndarray]:
    return {name: render_view(cam, world) for name, cam in cameras.items()}


def centroid(image: np.ndarray) -> tuple[float, float]:
    """Intensity-weighted centroid in continuous pixel coordinates (pixel centres at index + 0.5)."""
    weight = image[..., 0].astype(np.float64)
    total = weight.sum()
    assert total > 0, "the dot is not in the image"
    ys, xs = np.indices(weight.shape)
    return float((weight * (xs + 0.5)).sum() / total), float((weight * (ys + 0.5)).sum() / total)


def texture_world(seed: int = 1):
    """A random blotchy texture over azimuth and elevation: enough features for OpenCV's feature stitcher."""
    import cv2

    rng = np.random.default_rng(seed)
    coarse = rng.integers(0, 256, (256, 512, 3)).astype(np.uint8)
    texture = cv2.resize(coarse, (2048, 1024), interpolation=cv2.INTER_CUBIC)

    def world(unit: np.ndarray) -> np.ndarray:
        az = np.arctan2(unit[..., 0], unit[..., 2])
        el = np.arcsin(np.clip(-unit[..., 1], -1.0, 1.0))
        mx = ((az / np.pi + 1.0) / 2.0 * 2047).astype(np.float32)
        my = ((0.5 - el / np.pi) * 1023).astype(np.float32)
        return cv2.remap(texture, mx, my, cv2.INTER_LINEAR).astype(np.float64)

    return world
