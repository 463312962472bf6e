"""Which pixels look like a lit traffic-light lamp: bright, strongly saturated, in a red, amber or green hue band.

One rule serves two users: the dataset builder reads a CARLA light box's state from it
(``training/lamp_state.py``) and the detector's second look (``lamp_look.py``) finds lit lamps in a whole frame
with it. OpenCV HSV convention: H 0-180, S and V 0-255.

* red: hue <= 20 or >= 160; the true-red part (hue <= 6 or >= 160) needs more saturation (``RED_SAT_MIN``).
  CARLA 0.9.5 Town01/02 render the red lamp with a strong orange bloom (hue 7-17), Town03 a true red (hue
  170-180); amber was never seen below hue 22.
* amber: 21 <= hue <= 40
* green: 41 <= hue <= 100 (CARLA's green lamp sits at hue 60-72)
"""

from __future__ import annotations

import cv2
import numpy as np

#: Thresholds of the rule. Tuned once on a contact sheet of CARLA light boxes.
SAT_MIN = 100
VAL_MIN = 150
#: True-red pixels need more saturation: the pinkish top plate of heads seen from the back reaches S 100-150 at
#: that hue, a lit red lamp 170-255.
RED_SAT_MIN = 165
#: ... except in small heads: their 2-3 px lamp loses saturation to JPEG's chroma subsampling (S 110-170 in
#: Town03's distant reds, every one a lit lamp on the label sheets).
SMALL_RED_SAT_MIN = 110

LAMP_COLOURS: tuple[str, ...] = ("red", "yellow", "green")


def lit_mask(hsv: np.ndarray) -> np.ndarray:
    """uint8 mask (255 = lit) of the bright, strongly saturated pixels of an HSV image, whatever their hue."""
    return cv2.inRange(hsv, (0, SAT_MIN, VAL_MIN), (180, 255, 255))


def lit_masks(hsv: np.ndarray, red_sat_min: int = RED_SAT_MIN) -> dict[str, np.ndarray]:
    """uint8 masks (255 = lit) of lit red / yellow / green pixels of an HSV (OpenCV convention) image. The hue
    bands are single-channel thresholds (``extractChannel``: ``cv2.split`` was 10x slower on a 720x1280
    frame)."""
    hue, sat = cv2.extractChannel(hsv, 0), cv2.extractChannel(hsv, 1)
    lit = lit_mask(hsv)
    true_red = cv2.bitwise_and(cv2.bitwise_or(cv2.inRange(hue, 0, 6), cv2.inRange(hue, 160, 180)),
                               cv2.inRange(sat, red_sat_min, 255))
    red = cv2.bitwise_and(lit, cv2.bitwise_or(true_red, cv2.inRange(hue, 7, 20)))
    return {"red": red, "yellow": cv2.bitwise_and(lit, cv2.inRange(hue, 21, 40)),
            "green": cv2.bitwise_and(lit, cv2.inRange(hue, 41, 100))}
