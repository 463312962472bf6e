"""Feature-based stitching with OpenCV's Stitcher: the selectable alternative for rigs of unknown geometry.

It matches features between the views, so it can fail (too little texture or overlap); failure is returned as a
reason, never raised, so the preprocessor can fall back to the front view as the paper does.
"""

from __future__ import annotations

import cv2
import numpy as np

from tls_assist.config import PreprocessingConfig

_STATUS = {
    cv2.Stitcher_OK: "OK",
    cv2.Stitcher_ERR_NEED_MORE_IMGS: "ERR_NEED_MORE_IMGS",
    cv2.Stitcher_ERR_HOMOGRAPHY_EST_FAIL: "ERR_HOMOGRAPHY_EST_FAIL",
    cv2.Stitcher_ERR_CAMERA_PARAMS_ADJUST_FAIL: "ERR_CAMERA_PARAMS_ADJUST_FAIL",
}


class FeatureStitcher:
    """cv2.Stitcher (PANORAMA mode) over [left, front, right], resized and centre-cropped to the output size."""

    name = "feature"

    def __init__(self, config: PreprocessingConfig) -> None:
        self.height = int(config.output_height)
        self.width = int(config.output_width)
        self._stitcher = cv2.Stitcher_create(cv2.Stitcher_PANORAMA)

    def stitch(
        self, front: np.ndarray, left: np.ndarray, right: np.ndarray, out: np.ndarray | None = None
    ) -> tuple[np.ndarray | None, str]:
        """(panorama, "") from three RGB views, or (None, reason) when OpenCV cannot stitch them."""
        # views of very different pixel scale do not match: LMDrive's 400x300 sides next to its 1200x900 front
        # fail with ERR_NEED_MORE_IMGS on a textured scene that stitches once the sides are brought to the front's
        # height (tests/preprocessing). Same height = same pixel scale whenever the views share a FOV, as on the
        # known rigs; for other rigs it is still closer than the raw sizes.
        left, right = (self._to_height(v, front.shape[0]) for v in (left, right))
        try:
            status, pano = self._stitcher.stitch([left, front, right])
        except cv2.error as exc:
            # bad inputs surface as cv2.error rather than a status; the caller still gets a reason, not a crash
            return None, f"cv2.error: {str(exc).strip().splitlines()[-1]}"
        if status != cv2.Stitcher_OK:
            return None, _STATUS.get(status, f"status {status}")
        if pano is None or pano.size == 0:
            return None, "empty panorama"
        return self._fit(pano, out), ""

    @staticmethod
    def _to_height(view: np.ndarray, height: int) -> np.ndarray:
        if view.shape[0] == height:
            return view
        width = max(1, round(view.shape[1] * height / view.shape[0]))
        return cv2.resize(view, (width, height), interpolation=cv2.INTER_LINEAR)

    def _fit(self, pano: np.ndarray, out: np.ndarray | None) -> np.ndarray:
        # scale to cover the output (no black bars), then keep the centre, where the front view lies
        ph, pw = pano.shape[:2]
        scale = max(self.height / ph, self.width / pw)
        w, h = max(self.width, round(pw * scale)), max(self.height, round(ph * scale))
        interp = cv2.INTER_AREA if scale < 1.0 else cv2.INTER_LINEAR
        resized = cv2.resize(pano, (w, h), interpolation=interp)
        y0, x0 = (h - self.height) // 2, (w - self.width) // 2
        crop = resized[y0 : y0 + self.height, x0 : x0 + self.width]
        if out is None:
            return np.ascontiguousarray(crop)
        np.copyto(out, crop)
        return out
