"""Relight a CARLA red or green head as amber: synthetic yellow lights for the detector's training frames.

The training towns of the CARLA pack hold 8 readable yellow heads against 397 red and 90 green ones (yellow
lasts a few seconds of each cycle), so the detector never learned a CARLA amber head: on the held-out town it
boxes their lamp only, or calls them a speed limit. A CARLA 0.9.5 head is three lamps stacked at a pitch of
~0.3 of its box (lit-pixel centroids in the training towns: red 0.27, amber 0.58, green 0.87 of the height), so
a head is relit by swapping the band of its lit lamp with the band of the middle lamp (the dark middle lamp
takes the lit one's place) and turning the lit band's hue to CARLA's amber (lit-pixel hue median 29, spread
27-33 in OpenCV's 0-180 scale, against red 19 and green 64).

A result the dataset builder's own state rule (``lamp_state.classify_crop``) does not read as yellow is
discarded, so a relit head is labelled by the same rule as a rendered one. Pure numpy / OpenCV.
"""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from tls_assist.detection.lamp_colour import lit_mask
from tls_assist.training.lamp_state import classify_crop

#: Distance between two lamps of a CARLA head, as a share of the head box's height.
LAMP_PITCH = 0.3
#: Heads shorter than this have lamps of 1-2 px: too few rows to move a lamp band.
MIN_HEAD_PX = 10
AMBER_HUE = 29
AMBER_HUE_RANGE = (22, 38)
#: Per lit state: (median hue of its lit pixels, how much of a pixel's distance from that median it keeps
#: as amber, the hue band (signed, red wraps below 0) of the glow pixels that are turned).
SOURCE_HUES = {"red": (19.0, 0.25, (-20, 25)), "green": (64.0, 0.5, (35, 100))}
#: Pixels less saturated than this (housing, sky) keep their hue.
GLOW_SAT_MIN = 60


def relight_crop(crop_bgr: np.ndarray, state: str) -> np.ndarray | None:
    """The head crop (BGR) relit as amber, or None when it cannot be (a head too small, no lit lamp, the
    middle lamp's band outside the box, or a result the state rule does not read as yellow)."""
    if state not in SOURCE_HUES or crop_bgr.ndim != 3 or crop_bgr.shape[0] < MIN_HEAD_PX:
        return None
    h = crop_bgr.shape[0]
    hsv = cv2.cvtColor(crop_bgr, cv2.COLOR_BGR2HSV)
    rows, _ = np.nonzero(lit_mask(hsv))
    if rows.size < 2:
        return None
    lit_centre = rows.mean() + 0.5
    pitch = LAMP_PITCH * h
    middle_centre = lit_centre + pitch if state == "red" else lit_centre - pitch
    half = int(round(pitch / 2))
    lit_top, middle_top = int(round(lit_centre)) - half, int(round(middle_centre)) - half
    if half < 1 or min(lit_top, middle_top) < 0 or max(lit_top, middle_top) + 2 * half > h:
        return None
    lit_band = hsv[lit_top:lit_top + 2 * half].copy()
    dark_band = hsv[middle_top:middle_top + 2 * half].copy()
    median, keep, (lo, hi) = SOURCE_HUES[state]
    hue = lit_band[..., 0].astype(np.float32)
    signed = np.where(hue > 90, hue - 180, hue)
    glow = (lit_band[..., 1] >= GLOW_SAT_MIN) & (signed >= lo) & (signed <= hi)
    amber = np.clip(AMBER_HUE + (signed - median) * keep, *AMBER_HUE_RANGE)
    lit_band[..., 0] = np.where(glow, amber, hue).astype(np.uint8)
    out = hsv.copy()
    out[lit_top:lit_top + 2 * half] = dark_band
    out[middle_top:middle_top + 2 * half] = lit_band
    relit = cv2.cvtColor(out, cv2.COLOR_HSV2BGR)
    return relit if classify_crop(relit).state == "yellow" else None


def relight_boxes(image_bgr: np.ndarray, boxes: Sequence, rng: np.random.Generator, p: float
                  ) -> tuple[np.ndarray, list]:
    """Each red / green box of ``boxes`` (``[(state, (x1, y1, x2, y2))]``) relit as yellow with chance ``p``;
    returns the image (a copy if any head changed) and the boxes with their new states. One draw per red /
    green box, whether or not it can be relit, so the draws do not depend on the pixels."""
    out, new_boxes = image_bgr, []
    for state, box in boxes:
        if state in SOURCE_HUES and rng.random() < p:
            x1, y1, x2, y2 = (int(v) for v in box)
            relit = relight_crop(image_bgr[y1:y2, x1:x2], state)
            if relit is not None:
                if out is image_bgr:
                    out = image_bgr.copy()
                out[y1:y2, x1:x2] = relit
                state = "yellow"
        new_boxes.append((state, box))
    return out, new_boxes
