"""Hard negatives that look like traffic lights: lamp-coloured spots that are not a labelled light.

A new town brings false alarms of one kind: saturated red, amber, green or cyan spots in a dark surround (tail
lights, lit windows, hydrants, sign rims), while the towns a model trained on hold few of them in the colours of
a lamp. Two consumers:

* the light classifier's ``background`` crops (``crop_classifier.collect_crops``): head-shaped boxes around such
  spots, whose hue its training may turn at random (a green window is as much background as a blue one), and
  windows painted into the frame (a framed grid of bright panes in any hue: a real green lamp is as cyan as a
  window reflecting the sky, so only the shape tells them apart);
* the detector's training composites (``DatasetConfig.distractors_per_frame``): unlabelled look-alikes pasted
  like the real heads are (hard-edged, above the horizon, at head sizes), so that neither a pasted patch's edge
  nor a lamp colour alone makes a light; and (``DatasetConfig.windows_per_frame``) the same painted windows,
  unlabelled.

Pure numpy / OpenCV; no torch.
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from tls_assist.training import compose

# spot colours in OpenCV's HSV (hue 0-179): a lamp's red (wrapping around 0), amber and green through cyan, and
# the blue of windows, which a hue rotation turns into any lamp's colour. Wider and dimmer than the lit-lamp rule
# of detection/lamp_colour.py on purpose: a look-alike is what that rule would half accept.
SPOT_HUES = ((0, 8), (170, 179), (12, 32), (45, 130))
SPOT_MIN_SATURATION, SPOT_MIN_VALUE = 80, 110
SPOT_SIDE = (2, 40)  # px: a lamp of a 6-120 px head
#: a distractor is enlarged at most this much from the patch it is cut from (more would only blur it)
DISTRACTOR_MAX_UPSCALE = 3.0
WINDOW_HEIGHT = (10, 80)  # px: a window is a look-alike at the sizes of a head
WINDOW_PANES = ((1, 1), (2, 1), (1, 2), (2, 2), (3, 1), (3, 2))  # (rows, columns)


def colour_spot_boxes(image: np.ndarray, avoid: Sequence, rng: np.random.Generator, limit: int) -> list[tuple]:
    """Up to ``limit`` boxes shaped like a traffic-light head (or a lamp alone) around saturated spots of a
    lamp's colours in an RGB image, none of whose spots lies inside a box of ``avoid`` (the labelled lights)."""
    if limit <= 0:
        return []
    hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
    hue = hsv[..., 0]
    mask = np.zeros(hue.shape, np.uint8)
    for lo, hi in SPOT_HUES:
        mask |= ((hue >= lo) & (hue <= hi)).astype(np.uint8)
    mask &= (hsv[..., 1] >= SPOT_MIN_SATURATION) & (hsv[..., 2] >= SPOT_MIN_VALUE)
    n, _, stats, centres = cv2.connectedComponentsWithStats(mask, connectivity=8)
    spots = []
    for i in range(1, n):
        w, h, area = stats[i, cv2.CC_STAT_WIDTH], stats[i, cv2.CC_STAT_HEIGHT], stats[i, cv2.CC_STAT_AREA]
        cx, cy = centres[i]
        if (SPOT_SIDE[0] <= max(w, h) <= SPOT_SIDE[1] and area >= 3
                and not any(b[0] <= cx <= b[2] and b[1] <= cy <= b[3] for b in avoid)):
            spots.append((float(cx), float(cy), float(max(w, h))))
    boxes = []
    for k in rng.permutation(len(spots))[:limit]:
        cx, cy, d = spots[k]
        if rng.random() < 0.3:  # a box around the lit lamp alone, as the detector draws for far heads
            half_w = half_h = 0.8 * d
            top = cy - half_h
        else:  # a vertical three-lamp head with this spot as its top, middle or bottom lamp
            half_w, half_h = 0.8 * d, 1.7 * d
            top = cy - d * (0.6 + 1.1 * int(rng.integers(0, 3)))
        boxes.append((cx - half_w, top, cx + half_w, top + 2 * half_h))
    return boxes


def paint_windows(image: np.ndarray, avoid: Sequence, rng: np.random.Generator, n: int
                  ) -> tuple[np.ndarray, list[tuple]]:
    """A copy of an RGB (or BGR: every colour is drawn at random) image with up to ``n`` windows painted away from
    the ``avoid`` boxes and each other: a frame of one grey around a grid of bright, saturated panes of one random
    hue that darken downwards. Returns the image and one box per window: the whole window, or one of its panes
    (the detector boxes a lit pane as often as the window)."""
    out = image.copy()
    H, W = out.shape[:2]
    boxes: list[tuple] = []
    occupied = [tuple(b) for b in avoid]
    for _ in range(n):
        h = float(np.exp(rng.uniform(*np.log(WINDOW_HEIGHT))))
        w = h * float(rng.uniform(0.4, 1.6))
        if h + 2 > H or w + 2 > W:
            continue
        x1, y1 = int(rng.uniform(0, W - w)), int(rng.uniform(0, H - h))
        x2, y2 = int(round(x1 + w)), int(round(y1 + h))
        margin = 0.25 * max(w, h)  # the classifier's crop reaches beyond the box
        reach = (x1 - margin, y1 - margin, x2 + margin, y2 + margin)
        if compose.overlaps(reach, occupied):
            continue
        rows, cols = WINDOW_PANES[int(rng.integers(0, len(WINDOW_PANES)))]
        bar = max(1, int(round(h * rng.uniform(0.05, 0.12))))
        pane_h = (y2 - y1 - bar * (rows + 1)) / rows
        pane_w = (x2 - x1 - bar * (cols + 1)) / cols
        if pane_h < 2 or pane_w < 2:
            continue
        out[y1:y2, x1:x2] = int(rng.uniform(20, 230))
        hsv = np.array([[[rng.integers(0, 180), rng.integers(80, 256), rng.integers(140, 256)]]], np.uint8)
        colour = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0, 0].astype(np.float32)
        panes = []
        for r in range(rows):
            for c in range(cols):
                py1 = int(round(y1 + bar + r * (pane_h + bar)))
                px1 = int(round(x1 + bar + c * (pane_w + bar)))
                py2, px2 = int(round(py1 + pane_h)), int(round(px1 + pane_w))
                shade = np.linspace(1.0, rng.uniform(0.55, 1.0), py2 - py1, dtype=np.float32)[:, None, None]
                pane = colour * shade + rng.normal(0, 6, (py2 - py1, px2 - px1, 3)).astype(np.float32)
                out[py1:py2, px1:px2] = np.clip(pane, 0, 255).astype(np.uint8)
                panes.append((float(px1), float(py1), float(px2), float(py2)))
        if rng.random() < 0.5:
            out[y1:y2, x1:x2] = cv2.GaussianBlur(out[y1:y2, x1:x2], (3, 3), 0)
        window = (float(x1), float(y1), float(x2), float(y2))
        boxes.append(panes[int(rng.integers(0, len(panes)))] if len(panes) > 1 and rng.random() < 0.35 else window)
        occupied.append(reach)
    return out, boxes


def turn_hue(bgr: np.ndarray, shift: int) -> np.ndarray:
    """A BGR uint8 image with its hue turned by ``shift`` of OpenCV's 180 steps."""
    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    hsv[..., 0] = ((hsv[..., 0].astype(np.int32) + shift) % 180).astype(np.uint8)
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)


def paste_distractors(frame_bgr: np.ndarray, rng: np.random.Generator, n: int, lights: Sequence,
                      taken: Sequence) -> tuple[np.ndarray, list[tuple]]:
    """A copy of the frame with ``n`` unlabelled look-alikes of a traffic-light head pasted above the horizon:
    each a head-shaped patch of the frame around a lamp-coloured spot that is not one of the ``lights`` boxes
    (a random patch where there is none), its hue turned at random, pasted hard-edged away from the ``taken``
    boxes (the labels). Returns the frame and the pasted boxes."""
    out = frame_bgr.copy()
    H, W = out.shape[:2]
    rgb = cv2.cvtColor(frame_bgr, cv2.COLOR_BGR2RGB)
    spots = colour_spot_boxes(rgb, lights, rng, n)
    pasted: list[tuple] = []
    occupied = [tuple(b) for b in taken]
    for k in range(n):
        if k < len(spots):
            x1, y1, x2, y2 = spots[k]
        else:
            h = float(rng.uniform(8, 40))
            w = h * float(rng.uniform(0.35, 0.6))
            x1, y1 = float(rng.uniform(0, W - w)), float(rng.uniform(0, H - h))
            x2, y2 = x1 + w, y1 + h
        x1, y1 = int(max(0, round(x1))), int(max(0, round(y1)))
        x2, y2 = int(min(W, round(x2))), int(min(H, round(y2)))
        if x2 - x1 < 3 or y2 - y1 < 4:
            continue
        patch = turn_hue(frame_bgr[y1:y2, x1:x2], int(rng.integers(0, 180)))
        target_h = min(compose.sample_height(rng, compose.LIGHT_MIN_H, compose.LIGHT_MAX_H),
                       DISTRACTOR_MAX_UPSCALE * (y2 - y1))
        target_w = max(2, int(round(target_h * (x2 - x1) / (y2 - y1))))
        target_h = max(3, int(round(target_h)))
        cx, cy = compose.sample_light_place(rng, W, H, target_h)
        box = (cx - target_w / 2, cy - target_h / 2, cx + target_w / 2, cy + target_h / 2)
        bx1, by1 = int(round(box[0])), int(round(box[1]))
        if bx1 < 0 or by1 < 0 or bx1 + target_w > W or by1 + target_h > H or compose.overlaps(box, occupied):
            continue
        out[by1:by1 + target_h, bx1:bx1 + target_w] = cv2.resize(patch, (target_w, target_h),
                                                                  interpolation=cv2.INTER_LINEAR)
        placed = (float(bx1), float(by1), float(bx1 + target_w), float(by1 + target_h))
        pasted.append(placed)
        occupied.append(placed)
    return out, pasted
