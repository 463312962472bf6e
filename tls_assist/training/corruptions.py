"""Camera corruptions of the held-out frames: how the shipped detector holds up where the image is worse than
CARLA's clean render.

The models will also be measured on frames and photographs we do not have; a real camera adds sensor noise,
compression, motion and focus blur, haze, exposure and white-balance errors that the clean CARLA frames of the
training and validation data never show. As in ImageNet-C (Hendrycks and Dietterich, "Benchmarking Neural Network
Robustness to Common Corruptions and Perturbations", ICLR 2019), each corruption is applied to the held-out frames
at three severities, and the detector is scored on them as on the clean frames (``tls-assist eval``). The shipped
model never saw a corrupted training image, so for it the figures measure generalisation, not fit; a training run
may ask for corrupted tiles (``DatasetConfig.camera_corruption_p``), keeping some kinds unseen. The severities are
camera-like (level 2 is what a dash camera shows on an ordinary day), far milder than ImageNet-C's, because a
detector that sees 3-px-wide lights is measured here, not a classifier of whole objects.

Every corruption is a pure function of the frame, its severity and a seeded generator (the held-out sets are
reproducible bit for bit); frames are BGR uint8, as OpenCV reads them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import cv2
import numpy as np

#: Severity levels every corruption defines (1 = mild, 3 = strong).
LEVELS = (1, 2, 3)
#: The grey of the haze's airlight: a bright overcast sky.
HAZE_AIRLIGHT = 225.0


@dataclass(frozen=True)
class Corruption:
    """One kind of camera corruption: its ``meaning``, the parameter each severity uses, and how it is applied
    (``apply(frame_bgr, parameter, rng)``)."""

    name: str
    meaning: str
    parameters: tuple[float, float, float]
    apply: Callable[[np.ndarray, float, np.random.Generator], np.ndarray]

    def __call__(self, image: np.ndarray, level: int, rng: np.random.Generator) -> np.ndarray:
        if level not in LEVELS:
            raise ValueError(f"corruption severity must be one of {LEVELS}, got {level}")
        if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            raise ValueError(f"a corruption needs an H x W x 3 uint8 frame, got "
                             f"{getattr(image, 'shape', type(image).__name__)}")
        return self.apply(image, self.parameters[level - 1], rng)


def _clip(values: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(values), 0, 255).astype(np.uint8)


def _noise(image: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    return _clip(image.astype(np.float32) + rng.normal(0.0, sigma, image.shape).astype(np.float32))


def _jpeg(image: np.ndarray, quality: float, rng: np.random.Generator) -> np.ndarray:
    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise ValueError("OpenCV could not JPEG-encode the frame")
    return cv2.imdecode(buf, cv2.IMREAD_COLOR)


def _motion_blur(image: np.ndarray, length: float, rng: np.random.Generator) -> np.ndarray:
    # a horizontal smear: the camera yawing in a turn, the strongest motion blur a front camera sees
    n = int(length)
    return cv2.filter2D(image, -1, np.full((1, n), 1.0 / n, np.float32), borderType=cv2.BORDER_REFLECT)


def _defocus(image: np.ndarray, sigma: float, rng: np.random.Generator) -> np.ndarray:
    return cv2.GaussianBlur(image, (0, 0), sigmaX=sigma, sigmaY=sigma, borderType=cv2.BORDER_REFLECT)


def _haze(image: np.ndarray, alpha: float, rng: np.random.Generator) -> np.ndarray:
    # uniform haze (no depth map here): every pixel pulled toward a pale airlight, lamps lose contrast and colour
    return _clip(image.astype(np.float32) * (1.0 - alpha) + HAZE_AIRLIGHT * alpha)


def _underexposed(image: np.ndarray, gain: float, rng: np.random.Generator) -> np.ndarray:
    return _clip(image.astype(np.float32) * gain)


def _colour_cast(image: np.ndarray, strength: float, rng: np.random.Generator) -> np.ndarray:
    # a white-balance error, warm or cool by the frame's draw: red and blue gains pulled apart
    warm = 1.0 if rng.random() < 0.5 else -1.0
    gains = np.array([1.0 - warm * strength, 1.0, 1.0 + warm * strength], np.float32)  # B, G, R
    return _clip(image.astype(np.float32) * gains)


#: Every corruption, by name, with its parameter at severities 1 / 2 / 3.
CORRUPTIONS: dict[str, Corruption] = {c.name: c for c in (
    Corruption("noise", "Gaussian sensor noise, standard deviation in grey levels", (3.0, 6.0, 12.0), _noise),
    Corruption("jpeg", "JPEG compression, quality", (60.0, 35.0, 15.0), _jpeg),
    Corruption("motion_blur", "horizontal motion blur, length in pixels", (3.0, 5.0, 9.0), _motion_blur),
    Corruption("defocus", "Gaussian lens blur, sigma in pixels", (0.7, 1.2, 2.0), _defocus),
    Corruption("haze", "uniform haze, share of a pale airlight blended in", (0.15, 0.3, 0.45), _haze),
    Corruption("underexposed", "underexposure, gain on every pixel", (0.7, 0.5, 0.3), _underexposed),
    Corruption("colour_cast", "white-balance error, red and blue gains moved apart by this much (warm or cool)",
               (0.08, 0.15, 0.25), _colour_cast),
)}


def corruption_seed(seed: int, name: str, level: int, index: int) -> np.random.Generator:
    """The generator of one corrupted frame: a function of the dataset's seed, the corruption, its severity and the
    frame's index only, so that every held-out set is reproducible and each corruption's draws are its own."""
    return np.random.default_rng([seed, sorted(CORRUPTIONS).index(name), level, index])


def parse_corruptions(spec: str) -> list[tuple[str, int]]:
    """``noise:3`` -> [("noise", 3)]; a bare name is severity 2; ``all`` (or ``all:3``) every corruption at that
    severity. A ValueError says what is known."""
    name, _, level = spec.partition(":")
    if name != "all" and name not in CORRUPTIONS:
        raise ValueError(f"unknown corruption {name!r}; known: all, {', '.join(CORRUPTIONS)}")
    try:
        lv = int(level) if level else 2
    except ValueError:
        raise ValueError(f"corruption severity in {spec!r} must be an integer of {LEVELS}") from None
    if lv not in LEVELS:
        raise ValueError(f"corruption severity in {spec!r} must be one of {LEVELS}")
    return [(n, lv) for n in (CORRUPTIONS if name == "all" else (name,))]


def corrupted_split(source: str, name: str, level: int) -> str:
    """The held-out split of ``source``'s frames under one corruption: ``val`` -> ``val_noise2``."""
    return f"{source}_{name}{level}"
