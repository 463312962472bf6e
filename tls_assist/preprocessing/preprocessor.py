"""The preprocessing stage: frames in the configured colour order -> the one RGB image the detectors see.

Decisions the paper leaves open, taken here:
- A side view that is missing or unusable never raises: the frame falls back to the front view, with a reason
  per problem (both sides are checked, so one frame reports everything wrong with it). The front view cannot be
  replaced, so a missing, malformed or blank front view raises InputError.
- A front view whose aspect ratio differs from the rig's is a usable image but cannot be stitched: fallback.
- "Blank" is the largest per-channel standard deviation below ``min_view_std``: a single flat colour (a black
  frame, a frozen grey sensor) has no structure whatever that colour is.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from tls_assist.config import PreprocessingConfig
from tls_assist.errors import ConfigError, InputError
from tls_assist.preprocessing.colour import to_rgb
from tls_assist.preprocessing.exposure import brighten_if_dark
from tls_assist.preprocessing.feature import FeatureStitcher
from tls_assist.preprocessing.geometric import GeometricStitcher
from tls_assist.types import VIEW_FALLBACK, VIEW_SINGLE, VIEW_STITCHED, PreparedFrame


def view_std(image: np.ndarray) -> float:
    """Largest per-channel pixel standard deviation (cv2.meanStdDev: ~0.1 ms for a 1200 x 900 view)."""
    _, std = cv2.meanStdDev(image)
    return float(std.max())


class Preprocessor:
    """``prepare(front, left, right)`` per frame; stateless apart from the stitcher's precomputed maps."""

    def __init__(self, config: PreprocessingConfig | None = None) -> None:
        self.config = config or PreprocessingConfig()
        stitchers = {"geometric": GeometricStitcher, "feature": FeatureStitcher}
        if self.config.stitcher not in stitchers:
            raise ConfigError(f"unknown stitcher {self.config.stitcher!r}; expected one of {', '.join(stitchers)}")
        # built on the first multi-view frame: the geometric maps take 0.2-0.5 s, which single-view runs (the CLI
        # on single images) should not pay; call ``stitcher`` once up front to pay it before driving starts
        self._stitcher: GeometricStitcher | FeatureStitcher | None = None

    @property
    def stitcher(self) -> GeometricStitcher | FeatureStitcher:
        if self._stitcher is None:
            cls = GeometricStitcher if self.config.stitcher == "geometric" else FeatureStitcher
            self._stitcher = cls(self.config)
        return self._stitcher

    def prepare(self, front: Any, left: Any = None, right: Any = None) -> PreparedFrame:
        """The detector input of one frame.

        - only ``front`` given, or ``multi_view`` off: the front view in RGB, its size unchanged (view "single");
        - all three given and usable: the stitched panorama, output_height x output_width (view "stitched");
        - otherwise: the front view, with ``reasons`` saying why it was not stitched (view "fallback").

        An underexposed result is brightened (``dark_below``, see ``exposure.py``), with a reason.
        """
        frame = self._assemble(front, left, right)
        image, why = brighten_if_dark(frame.image, self.config.dark_below)
        return frame if not why else PreparedFrame(image, frame.view, frame.reasons + (why,))

    def _assemble(self, front: Any, left: Any, right: Any) -> PreparedFrame:
        cfg = self.config
        front_rgb = self._front(front)
        if not cfg.multi_view or (left is None and right is None):
            return PreparedFrame(front_rgb, VIEW_SINGLE)

        reasons: list[str] = []
        sides: dict[str, np.ndarray] = {}
        for name, view in (("left", left), ("right", right)):
            rgb, problem = self._side(name, view)
            if problem:
                reasons.append(problem)
            else:
                sides[name] = rgb
        if cfg.stitcher == "geometric":
            problem = self.stitcher.view_problem("front", front_rgb.shape[0], front_rgb.shape[1])
            if problem:
                reasons.append(problem)
        if reasons:
            return PreparedFrame(front_rgb, VIEW_FALLBACK, tuple(reasons))

        pano, why = self.stitcher.stitch(front_rgb, sides["left"], sides["right"])
        if pano is None:
            return PreparedFrame(front_rgb, VIEW_FALLBACK, (f"{cfg.stitcher} stitcher failed: {why}",))
        return PreparedFrame(pano, VIEW_STITCHED)

    def _front(self, front: Any) -> np.ndarray:
        if front is None:
            raise InputError("front view missing: it is required, there is nothing to fall back to")
        try:
            rgb = to_rgb(front, self.config.colour_order)
        except InputError as exc:
            raise InputError(f"front view unusable: {exc}") from None
        std = view_std(rgb)
        if std < self.config.min_view_std:
            raise InputError(
                f"front view is blank (std {std:.1f} < {self.config.min_view_std}): nothing to fall back to; a black "
                "or frozen camera? (preprocessing.min_view_std sets what counts as blank)"
            )
        return rgb

    def _side(self, name: str, view: Any) -> tuple[np.ndarray | None, str]:
        if view is None:
            return None, f"{name} view missing"
        try:
            rgb = to_rgb(view, self.config.colour_order)
        except InputError as exc:
            return None, f"{name} view unusable: {exc}"
        if self.config.stitcher == "geometric":
            problem = self.stitcher.view_problem(name, rgb.shape[0], rgb.shape[1])
            if problem:
                return None, problem
        std = view_std(rgb)
        if std < self.config.min_view_std:
            return None, f"{name} view is blank (std {std:.1f} < {self.config.min_view_std})"
        return rgb, ""
