"""Composites: paste sign icons, real GTSRB sign crops and real traffic-light heads onto CARLA frames at
plausible places (signs at the roadside, lights above the road).

Sources (see ``shared/data``):

* ``icons/DE_*.png``: RGBA renders, 256 px high (DE_205 yield, DE_206 stop, DE_274_30/60/90). The label is the
  bounding box of the opaque pixels.
* ``gtsrb_crops/<class>/*.png`` with ``labels.csv``: real photos of stop, yield, speed_30, speed_60. The crop has
  a ~10 % background border; the label is the sign ROI from ``labels.csv``, never the crop border. The crop is
  pasted as a photo patch with feathered edges (its background border blends into the frame).
* ``tl_crops/<state>/*.jpg`` with ``manifest.csv``: real photos of red, yellow and green heads, tightly cropped,
  so the label is the whole crop. CARLA renders one style of head; these teach the detector what heads in
  photographs look like (the light classifier learns from the same package split).

Everything is deterministic from the ``numpy.random.Generator`` passed in. Pure numpy / OpenCV.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import cv2
import numpy as np

ICON_FILES: dict[str, str] = {
    "yield": "DE_205.png",
    "stop": "DE_206.png",
    "speed_30": "DE_274_30.png",
    "speed_60": "DE_274_60.png",
    "speed_90": "DE_274_90.png",
}
GTSRB_CLASSES: tuple[str, ...] = ("stop", "yield", "speed_30", "speed_60")

#: Sign heights in pixels of the 640x380 frame.
MIN_H = 8
MAX_H = 80
#: A CARLA sign (origin ``carla``, :mod:`carla_signs`) is pasted at most this many times its own height.
CARLA_MAX_ZOOM = 2.0
#: Origins whose patches carry their own light (a flat render, a photo), not the frame's: the ones that
#: :func:`expose_to_scene` may darken.
OWN_LIGHT_ORIGINS = ("icon", "gtsrb")
#: The range of a darkened sign's white over the scene around it (:func:`expose_to_scene`): the nine typed
#: CARLA signs of the training towns span 1.1-2.9x (median 1.5x).
SCENE_EXPOSURE_RATIO = (1.1, 3.0)


@dataclass(frozen=True)
class PasteSource:
    """One pasteable object (a sign or a traffic-light head): BGRA patch plus the object's box inside the patch
    ``(x1, y1, x2, y2)``."""

    cls: str
    patch: np.ndarray  # uint8 HxWx4 (alpha 255 = opaque)
    roi: tuple[int, int, int, int]
    origin: str  # "icon", "gtsrb", "carla" (CARLA's own signs) or "tl_real"
    track: str = ""


def gtsrb_track(file_name: str) -> str:
    """Track id (one physical sign) of a GTSRB file: the first 5 digits of the file name."""
    return Path(file_name).name[:5]


def load_icons(icons_dir: str | Path) -> list[PasteSource]:
    out = []
    for cls, name in ICON_FILES.items():
        im = cv2.imread(str(Path(icons_dir) / name), cv2.IMREAD_UNCHANGED)
        if im is None or im.ndim != 3 or im.shape[2] != 4:
            raise FileNotFoundError(f"icon {name} missing or not RGBA under {icons_dir}")
        ys, xs = np.nonzero(im[..., 3] > 127)
        out.append(PasteSource(cls, im, (int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1), "icon"))
    return out


def read_gtsrb_labels(gtsrb_dir: str | Path) -> list[dict]:
    with open(Path(gtsrb_dir) / "labels.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        r["track"] = gtsrb_track(r["file"])
    return rows


def split_gtsrb_tracks(rows: Sequence[dict], val_fraction: float = 0.2, seed: int = 0) -> dict[str, set]:
    """Deterministic per-class hold-out of whole tracks: returns ``{"train": {(cls, track)}, "val": {...}}``."""
    rng = np.random.default_rng(seed)
    out: dict[str, set] = {"train": set(), "val": set()}
    for cls in sorted({r["cls"] for r in rows}):
        tracks = sorted({r["track"] for r in rows if r["cls"] == cls})
        n_val = max(1, int(round(val_fraction * len(tracks))))
        perm = rng.permutation(len(tracks))
        val = {tracks[i] for i in perm[:n_val]}
        for t in tracks:
            out["val" if t in val else "train"].add((cls, t))
    return out


def load_gtsrb(gtsrb_dir: str | Path, keys: set | None = None) -> list[PasteSource]:
    """GTSRB crops as BGRA patches (feathered alpha) with their ROI; ``keys`` filters ``(cls, track)``."""
    out = []
    for r in read_gtsrb_labels(gtsrb_dir):
        if keys is not None and (r["cls"], r["track"]) not in keys:
            continue
        im = cv2.imread(str(Path(gtsrb_dir) / r["file"]), cv2.IMREAD_COLOR)
        if im is None:
            continue
        h, w = im.shape[:2]
        roi = (int(r["roi_x1"]), int(r["roi_y1"]), min(w, int(r["roi_x2"]) + 1), min(h, int(r["roi_y2"]) + 1))
        alpha = feather_alpha(h, w, roi)
        out.append(PasteSource(r["cls"], np.dstack([im, alpha]), roi, "gtsrb", r["track"]))
    return out


def feather_alpha(h: int, w: int, roi: Sequence[int]) -> np.ndarray:
    """Opaque over the ROI, fading out towards the crop border (so the photo border blends in)."""
    x1, y1, x2, y2 = roi
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float32)
    dx = np.maximum(np.maximum(x1 - xx, xx - (x2 - 1)), 0) / max(1.0, x1, w - x2)
    dy = np.maximum(np.maximum(y1 - yy, yy - (y2 - 1)), 0) / max(1.0, y1, h - y2)
    a = np.clip(1.0 - 1.6 * np.maximum(dx, dy), 0, 1)
    return (a * 255).astype(np.uint8)


#: Head heights in pixels of the 640x380 frame for pasted real lights (the CARLA training towns' lights run
#: from 8 px to over 100 px; the crops are 33-214 px tall, so upscaling beyond ~90 px would only blur them).
LIGHT_MIN_H = 10
LIGHT_MAX_H = 90
REAL_LIGHT_STATES: tuple[str, ...] = ("red", "yellow", "green")


def load_real_lights(tl_dir: str | Path, split: str) -> list[PasteSource]:
    """The ``tl_crops`` heads of one package split ("train" or "test") as opaque BGRA patches whose ROI is the
    whole crop."""
    manifest = Path(tl_dir) / "manifest.csv"
    if not manifest.is_file():
        raise FileNotFoundError(f"{manifest} missing: the tl_crops pack is needed for real-light composites")
    out = []
    with open(manifest, newline="") as fh:
        for r in csv.DictReader(fh):
            if r["package_split"] != split or r["cls"] not in REAL_LIGHT_STATES:
                continue
            im = cv2.imread(str(Path(tl_dir) / r["file"]), cv2.IMREAD_COLOR)
            if im is None:
                continue
            h, w = im.shape[:2]
            out.append(PasteSource(r["cls"], np.dstack([im, np.full((h, w), 255, np.uint8)]), (0, 0, w, h),
                                  "tl_real", Path(r["file"]).stem))
    return out


@dataclass(frozen=True)
class Placed:
    cls: str
    box: tuple[float, float, float, float]  # x1 y1 x2 y2 in frame pixels
    origin: str
    exposed: bool = False  # darkened to the scene's light (:func:`expose_to_scene`)


def sample_height(rng: np.random.Generator, lo: int = MIN_H, hi: int = MAX_H) -> float:
    """Log-uniform sign height: many small (distant) signs, some large."""
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def sample_place(rng: np.random.Generator, frame_w: int, frame_h: int, sign_h: float,
                 horizon: float | None = None) -> tuple[float, float]:
    """Centre (x, y) of a sign: ~75 % right roadside, the rest left; bottom edge at or a bit above the horizon
    for far (small) signs, higher above it for near (large) ones."""
    horizon = frame_h * 0.5 if horizon is None else horizon
    near = (sign_h - MIN_H) / (MAX_H - MIN_H)  # 0 far .. 1 near
    if rng.random() < 0.75:
        x = rng.uniform(0.52 + 0.1 * (1 - near), 0.98) * frame_w
    else:
        x = rng.uniform(0.02, 0.45 - 0.1 * (1 - near)) * frame_w
    lift = sign_h * rng.uniform(0.3, 1.6) + near * rng.uniform(0, 0.12) * frame_h
    y_bottom = horizon + rng.uniform(-0.04, 0.06) * frame_h + sign_h * 0.4 - lift
    y = y_bottom - sign_h / 2
    return float(x), float(y)


def sample_light_place(rng: np.random.Generator, frame_w: int, frame_h: int, head_h: float,
                       horizon: float | None = None) -> tuple[float, float]:
    """Centre (x, y) of a traffic-light head: anywhere across the frame, above the horizon by 1-4 head heights
    (a head hangs 2-5 m above the camera, so its height in the image above the horizon scales with its size),
    kept inside the frame."""
    horizon = frame_h * 0.5 if horizon is None else horizon
    x = rng.uniform(0.03, 0.97) * frame_w
    y = horizon - head_h * rng.uniform(1.0, 4.0)
    return float(x), float(max(y, head_h / 2 + 1))


def _jitter_patch(src: PasteSource, target_h: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Scale (sign ROI to ``target_h`` px), squeeze, rotate, blur and colour-jitter a patch.
    Returns (BGRA patch, 4 corner points of the sign ROI in the patch)."""
    patch = src.patch
    x1, y1, x2, y2 = src.roi
    s = target_h / float(y2 - y1)
    sx = s * rng.uniform(0.8, 1.05)  # yaw of the sign relative to the camera
    ang = rng.uniform(-7, 7)
    h, w = patch.shape[:2]
    c = np.array([w / 2, h / 2])
    M = cv2.getRotationMatrix2D((float(c[0]), float(c[1])), ang, 1.0)
    M = np.diag([sx, s]) @ M  # scale after rotation
    corners = np.array([[0, 0], [w, 0], [w, h], [0, h]], np.float32)
    pts = corners @ M[:, :2].T + M[:, 2]
    off = pts.min(axis=0)
    M[:, 2] -= off
    size = np.ceil(pts.max(axis=0) - off).astype(int) + 1
    # Anti-alias: downscale with INTER_AREA first when shrinking a lot.
    if s < 0.5:
        pre = max(1, int(round(1 / (2 * s))))
        small = cv2.resize(patch, (max(1, w // pre), max(1, h // pre)), interpolation=cv2.INTER_AREA)
        Mp = M.copy()
        Mp[:, :2] = M[:, :2] * pre
        warped = cv2.warpAffine(small, Mp, (int(size[0]), int(size[1])), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
    else:
        warped = cv2.warpAffine(patch, M, (int(size[0]), int(size[1])), flags=cv2.INTER_LINEAR,
                                borderMode=cv2.BORDER_CONSTANT, borderValue=(0, 0, 0, 0))
    roi_pts = np.array([[x1, y1], [x2, y1], [x2, y2], [x1, y2]], np.float32) @ M[:, :2].T + M[:, 2]
    bgr = warped[..., :3].astype(np.float32)
    # Brightness / contrast / per-channel colour jitter.
    if src.origin in ("gtsrb", "tl_real"):  # real photos are often dark already: mostly brighten, stretch contrast
        bgr = (bgr - bgr.mean()) * rng.uniform(1.0, 1.5) + bgr.mean() + rng.uniform(-10, 45)
    elif src.origin == "carla":  # CARLA's own render, in the frames' light already: a mild change only
        bgr = (bgr - bgr.mean()) * rng.uniform(0.85, 1.15) + bgr.mean() + rng.uniform(-20, 20)
    else:
        bgr = (bgr - 128) * rng.uniform(0.7, 1.2) + 128 + rng.uniform(-40, 30)
    bgr *= rng.uniform(0.88, 1.12, size=3)
    if src.origin == "icon":  # flat renders: add some texture noise
        bgr += rng.normal(0, rng.uniform(2, 8), size=bgr.shape)
    bgr = np.clip(bgr, 0, 255).astype(np.uint8)
    sigma = rng.uniform(0, 0.6) + (0.4 if target_h > 30 and rng.random() < 0.3 else 0)
    if sigma > 0.15:
        bgr = cv2.GaussianBlur(bgr, (0, 0), sigma)
    return np.dstack([bgr, warped[..., 3]]), roi_pts


def luminance(bgr: np.ndarray) -> np.ndarray:
    """Per-pixel luminance (Rec. 601, as OpenCV's grey) of a BGR or BGRA array, float32."""
    return bgr[..., :3].astype(np.float32) @ np.array([0.114, 0.587, 0.299], np.float32)


def expose_to_scene(patch: np.ndarray, frame_bgr: np.ndarray, center: tuple[float, float], ratio: float
                    ) -> np.ndarray:
    """``patch`` (BGRA) darkened so that its brightest tenth (a sign's white) is ``ratio`` times the median
    luminance of the frame around ``center`` (three patch sizes wide), as a sign rendered in the scene's light
    is; never brightened. Why: CARLA 0.9.5 renders its signs in the frame's dim light (the training towns' own
    signs: white at 1.1-2.9x the scene around them), while an icon pasted as it is shows white at 3.8x."""
    h, w = patch.shape[:2]
    H, W = frame_bgr.shape[:2]
    x, y = int(round(center[0])), int(round(center[1]))
    around = frame_bgr[max(0, y - 3 * h // 2):min(H, y + 3 * h // 2), max(0, x - 3 * w // 2):min(W, x + 3 * w // 2)]
    opaque = patch[..., 3] > 127
    if around.size == 0 or not opaque.any():
        return patch
    white = float(np.percentile(luminance(patch)[opaque], 90))
    gain = min(1.0, ratio * float(np.median(luminance(around))) / max(white, 1.0))
    out = patch.copy()
    out[..., :3] = (patch[..., :3].astype(np.float32) * gain).astype(np.uint8)  # gain <= 1: nothing to clip
    return out


def paste(frame_bgr: np.ndarray, src: PasteSource, center: tuple[float, float], target_h: float,
          rng: np.random.Generator, occlude_p: float = 0.12, pole: bool = True,
          exposure: float | None = None) -> Placed | None:
    """Paste ``src`` into ``frame_bgr`` (in place) centred at ``center`` with sign height ``target_h``;
    ``exposure``: a ratio for :func:`expose_to_scene` (``None``: the patch's own light).
    Returns the label (sign box clipped to the frame) or ``None`` if too little of it is visible."""
    H, W = frame_bgr.shape[:2]
    patch, roi_pts = _jitter_patch(src, target_h, rng)
    if exposure is not None:
        patch = expose_to_scene(patch, frame_bgr, center, exposure)
    ph, pw = patch.shape[:2]
    rc = roi_pts.mean(axis=0)
    ox = int(round(center[0] - rc[0]))
    oy = int(round(center[1] - rc[1]))
    bx1, by1 = roi_pts.min(axis=0) + (ox, oy)
    bx2, by2 = roi_pts.max(axis=0) + (ox, oy)
    # Pole: a thin grey post from the sign's bottom downwards (drawn first, the sign covers its top).
    if pole and rng.random() < 0.7:
        pw_px = max(1, int(round((bx2 - bx1) * rng.uniform(0.05, 0.1))))
        px = int(round((bx1 + bx2) / 2))
        length = (by2 - by1) * rng.uniform(1.0, 3.0)
        g = int(rng.uniform(70, 170))
        cv2.rectangle(frame_bgr, (px - pw_px // 2, int(by2) - 1), (px - pw_px // 2 + pw_px - 1, int(by2 + length)),
                      (g, g, g), -1)
    x0, y0 = max(0, ox), max(0, oy)
    x1e, y1e = min(W, ox + pw), min(H, oy + ph)
    if x1e <= x0 or y1e <= y0:
        return None
    sub = patch[y0 - oy:y1e - oy, x0 - ox:x1e - ox]
    a = sub[..., 3:4].astype(np.float32) / 255.0
    dst = frame_bgr[y0:y1e, x0:x1e].astype(np.float32)
    frame_bgr[y0:y1e, x0:x1e] = (sub[..., :3] * a + dst * (1 - a)).astype(np.uint8)
    # Optional partial occlusion by a background-coloured block (foliage / post / vehicle edge).
    if rng.random() < occlude_p:
        bw, bh = bx2 - bx1, by2 - by1
        side = rng.integers(4)
        frac = rng.uniform(0.15, 0.35)
        if side == 0:
            ob = (bx1, by1, bx1 + frac * bw, by2)
        elif side == 1:
            ob = (bx2 - frac * bw, by1, bx2, by2)
        elif side == 2:
            ob = (bx1, by2 - frac * bh, bx2, by2)
        else:
            ob = (bx1, by1, bx2, by1 + frac * bh)
        col = tuple(int(v) for v in rng.integers(20, 140, size=3))
        cv2.rectangle(frame_bgr, (int(ob[0]), int(ob[1])), (int(math.ceil(ob[2])), int(math.ceil(ob[3]))), col, -1)
    cx1, cy1, cx2, cy2 = max(0.0, bx1), max(0.0, by1), min(float(W), bx2), min(float(H), by2)
    full = (bx2 - bx1) * (by2 - by1)
    if cx2 <= cx1 or cy2 <= cy1 or (cx2 - cx1) * (cy2 - cy1) < 0.6 * full:
        return None
    return Placed(src.cls, (float(cx1), float(cy1), float(cx2), float(cy2)), src.origin, exposure is not None)


def overlaps(box: Sequence[float], others: Sequence[Sequence[float]], margin: float = 2.0) -> bool:
    for o in others:
        if box[0] < o[2] + margin and o[0] < box[2] + margin and box[1] < o[3] + margin and o[1] < box[3] + margin:
            return True
    return False


def compose_frame(frame_bgr: np.ndarray, sources: Sequence[PasteSource], rng: np.random.Generator, n_signs: int,
                  avoid: Sequence[Sequence[float]] = (), icon_p: float = 0.4, lights: bool = False,
                  carla_p: float = 0.0, exposure_p: float = 0.0,
                  exposure_rng: np.random.Generator | None = None,
                  exposure_ratio: tuple[float, float] = SCENE_EXPOSURE_RATIO) -> tuple[np.ndarray, list[Placed]]:
    """Paste ``n_signs`` signs (``lights``: traffic-light heads) into a copy of the frame, avoiding the ``avoid``
    boxes (existing objects). ``icon_p`` is the share of icon sources where both kinds exist for a class;
    ``carla_p`` the share of CARLA's own signs (origin ``carla``) where a class has them (0: never, and the
    draws stay those of a build without them). ``exposure_p``: the share of icons and GTSRB crops darkened to
    the scene's light (:func:`expose_to_scene`, a ratio drawn from ``exposure_ratio``), drawn from
    ``exposure_rng`` (default ``rng``) so that ``rng``'s draws stay those of a build without it."""
    out = frame_bgr.copy()
    H, W = out.shape[:2]
    exposure_rng = rng if exposure_rng is None else exposure_rng
    by_cls: dict[str, dict[str, list[PasteSource]]] = {}
    for s in sources:
        by_cls.setdefault(s.cls, {}).setdefault(s.origin, []).append(s)
    classes = sorted(by_cls)
    placed: list[Placed] = []
    taken = [tuple(b) for b in avoid]
    for _ in range(n_signs):
        for _attempt in range(6):
            cls = classes[int(rng.integers(len(classes)))]
            kinds = by_cls[cls]
            if "carla" in kinds and carla_p and rng.random() < carla_p:
                kind = "carla"
            elif "icon" in kinds and "gtsrb" in kinds:
                kind = "icon" if rng.random() < icon_p else "gtsrb"
            else:
                kind = next((k for k in kinds if k != "carla"), "carla")
            pool = kinds[kind]
            src = pool[int(rng.integers(len(pool)))]
            if lights:
                h = sample_height(rng, LIGHT_MIN_H, LIGHT_MAX_H)
                cx, cy = sample_light_place(rng, W, H, h)
            else:
                h = sample_height(rng)
                if src.origin == "carla":  # a CARLA sign has few pixels: enlarged further, it is only a blur
                    h = min(h, CARLA_MAX_ZOOM * (src.roi[3] - src.roi[1]))
                cx, cy = sample_place(rng, W, H, h)
            est_w = h * (src.roi[2] - src.roi[0]) / (src.roi[3] - src.roi[1])
            est = (cx - est_w / 2 - 2, cy - h / 2 - 2, cx + est_w / 2 + 2, cy + h / 2 + 2 + 2 * h)
            if overlaps(est, taken):
                continue
            exposure = None
            if exposure_p and src.origin in OWN_LIGHT_ORIGINS and exposure_rng.random() < exposure_p:
                exposure = float(exposure_rng.uniform(*exposure_ratio))
            p = paste(out, src, (cx, cy), h, rng, exposure=exposure)
            if p is not None:
                placed.append(p)
                taken.append(est)
            break
    return out, placed
